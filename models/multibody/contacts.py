r"""Rigid contacts and the constrained forward dynamics they impose (Crocoddyl's ``ContactModel3D/6D``,
``ContactModelMultiple`` and ``DifferentialActionModelContactFwdDynamics``).

A contact on a frame constrains its acceleration, ``Jc(q) a + a₀(q, v) = 0``, where ``Jc`` (nc × nv) is
the frame Jacobian's linear rows (3D: a point foot) or all six rows (6D: a flat foot) and ``a₀`` the
acceleration drift plus the Baumgarte stabilisation ``a₀ += Kp e(q) + Kd vc(q, v)``. The dynamics solve

.. math::
    \begin{bmatrix} M & J_c^\top \\ J_c & 0 \end{bmatrix}
    \begin{bmatrix} a \\ -\lambda \end{bmatrix} = \begin{bmatrix} \tau - b \\ -a_0 \end{bmatrix}

through its Schur complement (Pinocchio's ``forwardDynamics``, with ``damping`` on the diagonal of
``Jc M⁻¹ Jcᵀ``): ``λ = −(Jc M⁻¹ Jcᵀ + εI)⁻¹ (Jc a_free + a₀)``, ``a = a_free + M⁻¹ Jcᵀ λ`` with
``a_free = M⁻¹ (τ − b)``. The forces ``λ`` of each contact are named expressions of the node's
``(x, u)``: :meth:`ContactFwdDynamics.force` returns the very SX nodes the dynamics use, so a cost on a
force shares the dynamics' subgraph and its derivatives are exact.

``reference``: ``"local"`` (the frame's axes) or ``"local_world_aligned"`` (its origin, the world's
axes; Crocoddyl's ``WORLD`` means the same for contacts). The forces are expressed in it.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from ...ocp.validation import positive
from ...ocp.actions.lq import tangent_jacobian
from ...ocp.intermediates import Curvature, Intermediate, SymbolMemo, resolve
from ...ocp.linalg import cholesky_factor, cholesky_solve
from ...ocp.parameters import Parameter, constant, expression, stacked_default, stacked_symbol
from .actuation import ActuationAbstract
from .dynamics import FreeFwdDynamics
from .robot import REFERENCE_FRAMES, Robot
from .se3 import log6


def _reference(reference: str) -> str:
    if reference == "world":
        return "local_world_aligned"
    if reference not in REFERENCE_FRAMES:
        raise ValueError(f"reference: expected one of {REFERENCE_FRAMES + ('world',)}, got {reference!r}")
    return reference


def _gains(gains) -> np.ndarray:
    g = np.asarray(gains, dtype=float).reshape(-1) if np.ndim(gains) else None
    if g is None or g.size != 2 or not np.all(np.isfinite(g)):
        raise ValueError(f"gains: expected two finite Baumgarte gains (Kp, Kd), got {gains!r}")
    return g


def rotation_blocks(R: ca.SX, m: ca.SX) -> ca.SX:
    """``blockdiag(R, R) m`` for a (6, k) motion or force stacked (linear, angular)."""
    return ca.vertcat(ca.mtimes(R, m[:3, :]), ca.mtimes(R, m[3:, :]))


class RigidConstraint:
    """A frame whose motion a contact or an impulse constrains: ``robot``, ``frame``, ``reference``,
    ``nc`` constrained directions (3: the origin's linear motion, 6: the whole spatial motion),
    ``name`` (default: the frame's) and the constraint Jacobian :meth:`jacobian`."""

    nc: int

    def __init__(self, robot: Robot, frame: str, reference: str, name: str | None):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        self.robot, self.frame, self.frame_index = robot, frame, robot.frame_id(frame)
        self.reference = _reference(reference)
        if name is not None and (not isinstance(name, str) or not name):
            raise ValueError(f"name: expected a non-empty string, got {name!r}")
        self.name = frame if name is None else name
        self.parameters: tuple = ()

    def jacobian(self, q: ca.SX) -> ca.SX:
        """``Jc (nc, nv)`` in the constraint's reference: the frame Jacobian's linear rows (3D) or all
        of it (6D), rotated to the world's axes for ``"local_world_aligned"``."""
        J = self.robot.frame_jacobian(self.frame, "local")(q)
        J = J if self.nc == 6 else J[:3, :]
        if self.reference == "local":
            return J
        R = self.robot.frame_placement(self.frame)(q)[1]
        return rotation_blocks(R, J) if self.nc == 6 else ca.mtimes(R, J)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.frame!r}, reference={self.reference!r})"


class ContactAbstract(RigidConstraint):
    """A rigid contact: its Jacobian ``Jc(q)`` (:meth:`jacobian`) and constrained acceleration
    ``Jc a + a₀(q, v)`` (:meth:`acceleration`), with Baumgarte ``gains`` (Kp, Kd)."""

    def __init__(self, robot: Robot, frame: str, reference: str, gains, name: str | None):
        super().__init__(robot, frame, reference, name)
        self.gains = _gains(gains)

    def acceleration(self, q: ca.SX, v: ca.SX, a: ca.SX) -> ca.SX:
        """``Jc a + a₀`` (nc,): the constrained directions' acceleration for the joint acceleration
        ``a``, Baumgarte terms included (zero when the contact holds)."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.frame!r}, reference={self.reference!r}, gains={self.gains.tolist()})"


class Contact3D(ContactAbstract):
    r"""A point contact: the frame origin's acceleration is zero (3 directions).

    ``a₀ = α_c + Kp Rᵀ (p − p*) + Kd ν`` in the frame (``α_c`` the classical acceleration drift,
    ``ν`` the linear velocity, ``p*`` = ``target`` (3,), a Parameter ``"<name>.target"`` unless one
    is given), rotated to the world's axes for ``"local_world_aligned"``. The force ``λ`` (3,) is the
    linear force on the robot at the frame origin. Crocoddyl: ``ContactModel3D(state, id, xref, type,
    nu, gains)``.
    """

    nc = 3

    def __init__(self, robot: Robot, frame: str, reference: str = "local", gains: Sequence[float] = (0.0, 0.0),
                 target: Sequence[float] | np.ndarray | Parameter = (0.0, 0.0, 0.0), name: str | None = None):
        super().__init__(robot, frame, reference, gains, name)
        target = constant(target, "target", size=3)
        self.target = target if isinstance(target, Parameter) else Parameter(f"{self.name}.target", 3, target)
        self.parameters = (self.target,)

    def acceleration(self, q, v, a):
        robot, kp, kd = self.robot, self.gains[0], self.gains[1]
        a0 = robot.frame_classical_acceleration(self.frame, "local")(q, v, a)
        p, R = robot.frame_placement(self.frame)(q)
        if kp != 0:
            a0 += kp * ca.mtimes(R.T, p - expression(self.target))
        if kd != 0:
            a0 += kd * robot.frame_velocity(self.frame, "local")(q, v)[:3]
        return a0 if self.reference == "local" else ca.mtimes(R, a0)


class Contact6D(ContactAbstract):
    r"""A flat contact: the frame's spatial acceleration is zero (6 directions, linear then angular).

    ``a₀ = a_f + Kp log₆(M*⁻¹ M_f) + Kd v_f`` in the frame (``a_f`` the spatial acceleration drift,
    ``v_f`` the spatial velocity, ``M*`` = ``target`` placement: a ``pinocchio.SE3`` or a
    ``(rotation, translation)`` pair; Parameters ``"<name>.rotation"`` / ``"<name>.translation"``
    unless given), both halves rotated to the world's axes for ``"local_world_aligned"``. The force
    ``λ`` (6,) is the wrench (force, torque) on the robot at the frame origin. Crocoddyl:
    ``ContactModel6D(state, id, pref, type, nu, gains)``.
    """

    nc = 6

    def __init__(self, robot: Robot, frame: str, reference: str = "local", gains: Sequence[float] = (0.0, 0.0),
                 target=None, name: str | None = None):
        super().__init__(robot, frame, reference, gains, name)
        if target is None:
            R, p = np.eye(3), np.zeros(3)
        else:
            R, p = (target.rotation, target.translation) if hasattr(target, "rotation") else target
        R = constant(R, "target rotation", shape=(3, 3))
        p = constant(p, "target translation", size=3)
        self.target_rotation = R if isinstance(R, Parameter) else Parameter(f"{self.name}.rotation", (3, 3), R)
        self.target_translation = p if isinstance(p, Parameter) else Parameter(f"{self.name}.translation", 3, p)
        self.parameters = (self.target_rotation, self.target_translation)

    def acceleration(self, q, v, a):
        robot, kp, kd = self.robot, self.gains[0], self.gains[1]
        a0 = robot.frame_acceleration(self.frame, "local")(q, v, a)
        p, R = robot.frame_placement(self.frame)(q)
        if kp != 0:
            Rt = expression(self.target_rotation).T
            a0 += kp * log6(ca.mtimes(Rt, R), ca.mtimes(Rt, p - expression(self.target_translation)))
        if kd != 0:
            a0 += kd * robot.frame_velocity(self.frame, "local")(q, v)
        return a0 if self.reference == "local" else rotation_blocks(R, a0)


def kkt_intermediates(primal, dual, x, u, Minv, MinvJt, L, R1x, R1u, R2x):
    r"""The solution ``(z, λ)`` of a contact KKT system ``F₁ = M·z-term − Jcᵀλ − … = 0``, ``F₂ = Jc z + … = 0``
    as two :class:`~crocas.ocp.intermediates.Intermediate` objects with implicit-function derivatives (the caller keeps them):
    ``dλ = G⁻¹ (Jc M⁻¹ R₁ − R₂)``, ``dz = M⁻¹ (Jcᵀ dλ − R₁)``, where ``R₁, R₂`` are the partial
    derivatives of ``F₁, F₂`` at fixed ``(z, λ)`` (tangent in x; ``∂F₂/∂u = 0``) and ``L`` the Cholesky
    factor of ``G = Jc M⁻¹ Jcᵀ (+ εI)``. ``primal``/``dual``: ``(name, value, symbol used in R)``."""
    JMinv = MinvJt.T
    dlam_x = cholesky_solve(L, ca.mtimes(JMinv, R1x) - R2x)
    dlam_u = cholesky_solve(L, ca.mtimes(JMinv, R1u)) if R1u.size2() else ca.SX(dlam_x.size1(), 0)
    dz_x = ca.mtimes(MinvJt, dlam_x) - ca.mtimes(Minv, R1x)
    dz_u = ca.mtimes(MinvJt, dlam_u) - ca.mtimes(Minv, R1u)
    z = Intermediate(primal[0], primal[1], x, u, dz_x, dz_u)
    lam = Intermediate(dual[0], dual[1], x, u, dlam_x, dlam_u)
    # the Jacobians are written with the intermediates' own symbols
    subs = [primal[2], dual[2]], [z.sym, lam.sym]
    z.jac_x, z.jac_u, lam.jac_x, lam.jac_u = ca.substitute([z.jac_x, z.jac_u, lam.jac_x, lam.jac_u], *subs)
    return z, lam


def check_constraints(robot: Robot, contacts, kind: type | tuple = ContactAbstract, what: str = "contacts") -> dict:
    """``{name: constraint}`` from a list of ``kind`` objects on ``robot``'s frames, names unique."""
    kinds = " / ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
    if isinstance(contacts, RigidConstraint) or not isinstance(contacts, (list, tuple)):
        raise ValueError(f"{what}: expected a list of {kinds} objects, got {type(contacts).__name__}")
    out: dict = {}
    for c in contacts:
        if not isinstance(c, kind):
            raise ValueError(f"{what}: expected {kinds} objects, got {type(c).__name__}")
        if c.robot.model is not robot.model and list(c.robot.model.names) != list(robot.model.names):
            raise ValueError(f"{what}: contact {c.name!r} is on robot {c.robot.name!r}, expected {robot.name!r}")
        if c.name in out:
            raise ValueError(f"{what}: two contacts are called {c.name!r}, expected unique names")
        out[c.name] = c
    return out


def kkt_curvature(state, x, u, z, lam, residual, Jc, Minv, MinvJt, L) -> Curvature:
    r"""The :class:`~crocas.ocp.intermediates.Curvature` of the solution ``w = (z, λ)`` of a KKT system
    ``R(y, w) = (R₁, R₂) = 0`` with ``K_w = ∂R/∂w = [M −Jcᵀ; Jc D]`` (``D = G − Jc M⁻¹ Jcᵀ`` diagonal; contacts: ``z = a``, impulses: ``z = v⁺``), set on
    both: ``∇²_{(δx, δu)}(w_zᵀz + w_λᵀλ)`` by the implicit function theorem. Differentiating ``μᵀR`` twice along
    ``(y, w(y))`` in the chart ``y = (δx, δu)`` of ``(x ⊕ δx, u + δu)`` gives ``Σⱼ (K_wᵀμ)ⱼ ∇²wⱼ = −J_ywᵀ ∇²(μᵀR) J_yw``
    with ``J_yw = [I; W]`` (``W = ∂w/∂y``, the intermediates' Jacobians; returned as the factors ``−(H_yy, H_yw, H_ww)``
    of :class:`~crocas.ocp.intermediates.Curvature`) and ``∇²(μᵀR)`` by AD of ``residual(x, u, z, λ) -> (R₁, R₂)`` (RNEA, the constraint kinematics; ``μ`` held constant) — a fraction of the code of AD through the
    Schur-complement solve; and their parameter Jacobians ``∂w/∂p = −K_w⁻¹ ∂R/∂p`` (``jac_p``).
    ``K_wᵀμ = (w_z, w_λ)`` by the system's own factors (``L``: of ``G = Jc M⁻¹ Jcᵀ + D``):
    ``μ₂ = G⁻¹(w_λ + Jc M⁻¹ w_z)``, ``μ₁ = M⁻¹(w_z − Jcᵀμ₂)``."""
    nz, nl, nu = z.sym.size1(), lam.sym.size1(), u.size1()
    dx, du = ca.SX.sym("dx", state.ndx), ca.SX.sym("du", nu)
    zs, ls, m1, m2 = ca.SX.sym("z", nz), ca.SX.sym("lambda", nl), ca.SX.sym("mu1", nz), ca.SX.sym("mu2", nl)
    R1, R2 = residual(state.integrate(x, dx), u + du, zs, ls)
    y = ca.vertcat(dx, du)
    H, _ = ca.hessian(ca.dot(m1, R1) + ca.dot(m2, R2), ca.vertcat(y, zs, ls))
    n = y.size1()
    H = ca.substitute(H, y, ca.DM.zeros(n))

    R1n, R2n = ca.substitute([R1, R2], [y, zs, ls], [ca.DM.zeros(n), z.sym, lam.sym])

    last: dict = {}

    def jac_p(p):   # ∂w/∂p = −K_w⁻¹ ∂R/∂p, by the same factors as the state and control Jacobians (once per p)
        key = tuple(e.element_hash() for e in ca.vertsplit(p))
        if last.get("key") != key:
            R1p, R2p = ca.jacobian(R1n, p), ca.jacobian(R2n, p)
            dlam = cholesky_solve(L, ca.mtimes(MinvJt.T, R1p) - R2p)
            last.update(key=key, value=(ca.mtimes(MinvJt, dlam) - ca.mtimes(Minv, R1p), dlam))
        return last["value"]

    z.jac_p, lam.jac_p = (lambda p: jac_p(p)[0]), (lambda p: jac_p(p)[1])

    def fn(w_z, w_l):
        mu2 = cholesky_solve(L, w_l + ca.mtimes(MinvJt.T, w_z))
        mu1 = ca.mtimes(Minv, w_z - ca.mtimes(Jc.T, mu2))
        Hk = ca.substitute([H], [zs, ls, m1, m2], [z.sym, lam.sym, mu1, mu2])[0]
        return -Hk[:n, :n], -Hk[:n, n:], -Hk[n:, n:]

    return Curvature([z, lam], fn)


class ForceSource:
    """What contact and impulse dynamics share: named forces of their constraints (``constraints``:
    ``{name: constraint}``) as expressions of a node's ``(x, u)``, and a numeric read-out of them."""

    constraints: dict
    state: object
    nu: int
    nc: int
    damping: float

    def _switches(self, switchable) -> None:
        """With ``switchable``, each constraint's status is the run-time parameter ``<name>.active`` (exactly 1:
        on, or 0: off — any other value is refused; Crocoddyl's ``changeContactStatus``): the rows of an inactive one are masked out of the KKT
        system — its force is 0 and the others' dynamics those of the model without it, to round-off — so
        one model (one compiled kernel) serves every subset of its constraints."""
        if not isinstance(switchable, (bool, np.bool_)):
            raise ValueError(f"switchable: expected True or False, got {switchable!r}")
        self.switchable = bool(switchable)
        # a switch: exactly 0 or 1 (a value between would blend the forces, and quasi_static reads it as on)
        self._active = {n: Parameter(f"{n}.active", 1, 1.0, allowed=(0.0, 1.0)) for n in self.constraints} if switchable else {}

    def _row_mask(self) -> ca.SX | None:
        """The status of each constraint row (nc,) as parameter symbols, None if not switchable."""
        if not self._active:
            return None
        return ca.vertcat(*[ca.repmat(self._active[n].sym, c.nc, 1) for n, c in self.constraints.items()])

    def active_rows(self, values: dict | None) -> np.ndarray:
        """Which constraint rows (nc,) are on for the parameter ``values`` ``{name: value}`` (all without them)."""
        values = values if self._active and values else {}
        on = [float(np.ravel(values.get(f"{n}.active", 1.0))[0]) != 0.0 for n in self.constraints]
        return np.repeat(on, [c.nc for c in self.constraints.values()]).astype(bool)

    def _factor(self, q: ca.SX):
        """``(Jc, M⁻¹, M⁻¹Jcᵀ, L)`` at ``q``: the stacked constraint Jacobian (inactive rows zero) and the
        Cholesky factor ``L`` of ``G = Jc M⁻¹ Jcᵀ + εI`` (``+ I`` on inactive rows), the pieces of the KKT
        Schur complement."""
        Jc = ca.vertcat(*[c.jacobian(q) for c in self.constraints.values()])
        s = self._row_mask()
        if s is not None:
            Jc = Jc * ca.repmat(s, 1, Jc.size2())
        Minv = self.robot.minverse(q)
        MinvJt = ca.mtimes(Minv, Jc.T)
        G = ca.mtimes(Jc, MinvJt) + self.damping * ca.SX.eye(self.nc)
        if s is not None:
            G = G + ca.diag(1.0 - s)
        return Jc, Minv, MinvJt, cholesky_factor(G)

    def _dual_diagonal(self) -> ca.SX:
        """The diagonal ``ε + (1 − s)`` (nc,) of ``G − Jc M⁻¹ Jcᵀ``: the damping, and 1 on the rows of inactive
        constraints (whose force it makes 0)."""
        s = self._row_mask()
        return self.damping * ca.SX.ones(self.nc) + (0.0 if s is None else 1.0 - s)

    def _masked(self, rows: ca.SX) -> ca.SX:
        """``rows`` (nc, ·) with the rows of inactive constraints zero."""
        s = self._row_mask()
        return rows if s is None else rows * ca.repmat(s, 1, rows.size2())

    def _split(self, lam: ca.SX) -> dict:
        """The stacked forces ``λ`` (nc,) as ``{name: λ_c}``."""
        forces, k = {}, 0
        for name, c in self.constraints.items():
            forces[name] = lam[k : k + c.nc]
            k += c.nc
        return forces

    def force(self, x: ca.SX, u: ca.SX | None, contact: str) -> ca.SX:
        """The force ``λ`` (nc,) of ``contact`` (by name) at the node's ``(x, u)``, in its reference. At pure
        symbols it is an :mod:`~crocas.ocp.intermediates` symbol (exact, cheap derivatives inside crocas'
        models); to build a Function of your own from it, pass the outputs through
        ``crocas.ocp.intermediates.resolve`` (or use :meth:`forces_function`)."""
        if contact not in self.constraints:
            raise ValueError(f"contact: no contact called {contact!r} in {self!r}, expected one of {list(self.constraints)}")
        return self._solve(x, u)[1][contact]

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        """The run-time parameters of the constraints (e.g. contact targets), in declaration order, then
        their statuses if switchable."""
        return tuple(p for c in self.constraints.values() for p in c.parameters) + tuple(self._active.values())

    def forces_function(self) -> ca.Function:
        """``(x, u, p) -> λ`` per constraint (outputs named after them); ``p`` stacks :attr:`parameters`.
        Built once per dynamics object."""
        if getattr(self, "_forces_fn", None) is None:
            x, u = ca.SX.sym("x", self.state.nx), ca.SX.sym("u", self.nu)
            p = stacked_symbol(self.parameters)
            names = list(self.constraints)
            self._forces_fn = ca.Function("forces", [x, u, p], resolve([self.force(x, u, n) for n in names]),
                                          ["x", "u", "p"], names)
        return self._forces_fn

    def forces(self, x, u=None, p=None, values: dict | None = None) -> dict[str, np.ndarray]:
        """Numeric forces ``{name: λ}`` at a state (and control), parameters at their defaults unless
        ``p`` (stacked as :attr:`parameters`) or ``values`` (``{name: value}``, e.g. a node's, from
        ``crocas.ocp.parameters.unstacked(model.parameters, problem.node_parameters(t))``) say otherwise."""
        u = np.zeros(self.nu) if u is None else u
        if p is None:
            p = stacked_default(self.parameters, values)
        out = self.forces_function()(x=x, u=u, p=p)
        return {n: np.asarray(out[n]).ravel() for n in self.constraints}


class ContactFwdDynamics(ForceSource, FreeFwdDynamics):
    r"""``ẋ = (v, a)`` of a multibody system under rigid ``contacts`` (see the module docstring).

    ``contacts``: a list of :class:`Contact3D` / :class:`Contact6D` (names unique; the active set of
    this model — a phase with other contacts is another model). ``actuation`` and ``armature`` as for
    :class:`FreeFwdDynamics` (default: ``"floating_base"`` when the robot has a free-flyer root).
    ``damping`` ε ≥ 0 regularises ``Jc M⁻¹ Jcᵀ`` (Crocoddyl's ``JMinvJt_damping``). ``switchable``: each
    contact's status is the run-time parameter ``<contact>.active`` (Crocoddyl's ``changeContactStatus``;
    see :meth:`ForceSource._switches`) — one compiled model for every subset of ``contacts``, at the cost
    of the whole set's KKT system at every node. Crocoddyl:
    ``DifferentialActionModelContactFwdDynamics(state, actuation, contacts, costs, JMinvJt_damping)``.
    """

    def __init__(self, robot: Robot, contacts: Sequence[ContactAbstract], actuation: str | ActuationAbstract | None = None,
                 armature: Sequence[float] | np.ndarray | None = None, damping: float = 0.0, switchable: bool = False):
        if actuation is None:
            actuation = "floating_base" if isinstance(robot, Robot) and robot.has_free_flyer else "full"
        super().__init__(robot, armature=armature, actuation=actuation)
        self.contacts = self.constraints = check_constraints(self.robot, contacts)
        self.damping = positive(damping, "damping", strict=False)
        self.nc = sum(c.nc for c in self.contacts.values())
        self._switches(switchable)
        self._memo = SymbolMemo(owner=self)

    def _solve(self, x: ca.SX, u: ca.SX) -> tuple[ca.SX, dict]:
        return self._memo.get([x, u], lambda: self._kkt(x, u))

    def _kkt(self, x, u):
        robot = self.robot
        q, v = x[: robot.nq], x[robot.nq :]
        if not self.contacts:   # a flight phase: free dynamics (with their closed-form derivatives)
            return self.free_acceleration(x, u), {}
        a_free = robot.aba(q, v, self.tau(x, u))
        Jc, Minv, MinvJt, L = self._factor(q)
        zero = ca.SX.zeros(robot.nv)
        a0 = self._masked(ca.vertcat(*[c.acceleration(q, v, zero) for c in self.contacts.values()]))
        lam = -cholesky_solve(L, ca.mtimes(Jc, a_free) + a0)
        a = a_free + ca.mtimes(MinvJt, lam)
        if x.is_valid_input() and u.is_valid_input():   # at the node's own symbols: closed-form derivatives
            a, lam = self._memo.keep(self._intermediates(x, u, a, lam, Jc, Minv, MinvJt, L))
        return a, self._split(lam)

    def _intermediates(self, x, u, a_val, lam_val, Jc, Minv, MinvJt, L):
        r"""``a`` and ``λ`` as :class:`~crocas.ocp.intermediates.Intermediate` symbols with their
        implicit-function derivatives. At the solution ``F₁ = rnea(q, v, a) − Jcᵀλ − τ(x, u) = 0`` and
        ``F₂ = Jc a + a₀ = 0``, so ``dλ = G⁻¹ (Jc M⁻¹ R₁ − R₂)`` and ``da = M⁻¹ (Jcᵀ dλ − R₁)`` for the
        partial derivatives ``R₁, R₂`` of ``F₁, F₂`` at fixed ``(a, λ)`` (``G = Jc M⁻¹ Jcᵀ + εI``);
        ``∂rnea/∂(q, v)`` from the bridge's analytic RNEA derivatives (Crocoddyl's calcDiff)."""
        robot, state = self.robot, self.state
        a_s, lam_s = ca.SX.sym("a", robot.nv), ca.SX.sym("lambda", self.nc)
        q, v = x[: robot.nq], x[robot.nq :]
        def tangent(e):
            return tangent_jacobian(e, state, x)

        _, dtau_dq, dtau_dv, _ = robot.rnea_derivatives(q, v, a_s)
        tau = self.tau(x, u)
        R1x = ca.horzcat(dtau_dq, dtau_dv) - tangent(ca.mtimes(Jc.T, lam_s)) - tangent(tau)
        R1u = -ca.jacobian(tau, u)
        R2x = tangent(self._masked(ca.vertcat(*[c.acceleration(q, v, a_s) for c in self.contacts.values()])))
        z, lam = kkt_intermediates(("a", a_val, a_s), ("lambda", lam_val, lam_s), x, u, Minv, MinvJt, L, R1x, R1u, R2x)
        def residual(xc, uc, a, lam):
            q, v = xc[: robot.nq], xc[robot.nq :]
            Jq = self._masked(ca.vertcat(*[c.jacobian(q) for c in self.contacts.values()]))
            acc = self._masked(ca.vertcat(*[c.acceleration(q, v, a) for c in self.contacts.values()]))
            return robot.rnea(q, v, a) - ca.mtimes(Jq.T, lam) - self.tau(xc, uc), acc + self._dual_diagonal() * lam

        kkt_curvature(state, x, u, z, lam, residual, Jc, Minv, MinvJt, L)
        return z, lam


    def xdot(self, x: ca.SX, u: ca.SX) -> ca.SX:
        return resolve([self.node_xdot(x, u)])[0]

    def _quasi_static_columns(self, values: dict | None) -> np.ndarray:
        return np.concatenate([np.ones(self.nu, dtype=bool), self.active_rows(values)])

    def node_xdot(self, x: ca.SX, u: ca.SX) -> ca.SX:
        return ca.vertcat(x[self.robot.nq :], self._solve(x, u)[0])

    def constraint_jacobians(self, q: ca.SX) -> list[ca.SX]:
        return [c.jacobian(q) for c in self.contacts.values()]

    def acceleration(self, x: ca.SX, u: ca.SX) -> ca.SX:
        """The constrained joint acceleration ``a`` (nv,) at the node's ``(x, u)``."""
        return self._solve(x, u)[0]

    def __repr__(self) -> str:
        return f"ContactFwdDynamics({self.robot.name!r}, contacts={list(self.contacts)}, nu={self.nu})"
