r"""The solver backend protocol: what every backend computes for the DDP family, and where it writes it.

A backend evaluates the three phases of an iteration over the whole horizon of one
:class:`~crocas.ocp.ShootingProblem`, in place, on the stacked buffers of a :class:`Workspace`:

- :meth:`Backend.derivatives` — at the iterate ``(xs, us)``, every node's ``Fx, Fu, Lx, Lu, Lxx, Lxu, Luu``
  (the terminal node's ``Lx, Lxx``), the total cost, the gaps ``fs₀ = x0 ⊖ xs₀``,
  ``fsₜ₊₁ = f(xsₜ, usₜ) ⊖ xsₜ₊₁`` and their ∞-norm;
- :meth:`Backend.backward` — a backward pass at regularisation ``μ``: Crocoddyl's Riccati recursion
  (``"riccati"``) or a variant (``"box"``: the box-QP gains of the nodes with control limits; ``"intro"``: the
  gains on the nodes' linearised equality constraints ``workspace.eq``, Crocoddyl's ``SolverIntro``), giving
  ``Vx, Vxx, K, k, Qx, Qu, Qxx, Qxu, Quu`` and the expected-improvement terms ``dg_u, dq_u, dg_f, dq_f``;
- :meth:`Backend.forward` — the (gap-closing) nonlinear rollout at step length ``α``:
  ``x̂ = x ⊕ (α−1)c·fs``, ``û = us − αk − K(xs ⊖ x̂)``, its cost and FDDP's ``dv = −Σ fsᵀVxx(xs ⊖ x̂)``.

Every phase reports failure as ``False`` (a non-positive-definite ``Quu``, a value that is not finite or
reaches :data:`BLOWUP`), never by raising: the algorithm decides what to do (more regularisation, a
shorter step). A failed backward pass keeps the previous gains (two output sets, swapped on success).

Stacked layout (column blocks per node, column-major): ``xs`` (nx, T+1), ``us`` (nu, T), ``fs``
(ndx, T+1), ``Fx`` (ndx, T·ndx), ``Fu`` (ndx, T·nu), ``Lx`` (ndx, T), ``Lu`` (nu, T), ``Lxx`` (ndx, T·ndx),
``Lxu`` (ndx, T·nu), ``Luu`` (nu, T·nu), ``Lx_T`` (ndx, 1), ``Lxx_T`` (ndx, ndx); ``Vx`` (ndx, T+1), ``Vxx``
(ndx, (T+1)·ndx), ``K`` (nu, T·ndx), ``k`` (nu, T), ``Q*`` per node. Gains follow Crocoddyl's sign
convention ``uₜ ← usₜ − α kₜ − Kₜ (xsₜ ⊖ xₜ)`` with ``k = Quu⁻¹Qu``, ``K = Quu⁻¹Qux``.

Three backends implement it (``SolverOptions.backend``): ``"compiled"`` (generated and hand-written C,
the default), ``"interpreted"`` (CasADi Functions in CasADi's virtual machine) and ``"reference"``
(NumPy, node by node: the readable oracle the tests hold the others to). Adding a backward-pass variant
means one module per backend, registered in its ``BACKWARD`` table; the algorithms never look at which
backend they run on.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

#: Like Crocoddyl's ``raiseIfNaN``: a trial cost, state or value derivative of this size or larger (or
#: NaN/inf) fails the forward or backward pass like a non-finite one.
BLOWUP = 1e30

#: The node derivatives of :meth:`Backend.derivatives` (besides ``cost, fs, ffeas``), stacked.
DERIVATIVES = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "Lx_T", "Lxx_T")
#: What a backward pass writes (``ok`` its success flag).
BACKWARD_OUTPUTS = ("Vx", "Vxx", "K", "k", "Qx", "Qu", "Qxx", "Qxu", "Quu", "Quuk", "ok", "dg_u", "dq_u", "dg_f", "dq_f")
#: The step lengths of the box QP's projected line search (Crocoddyl 3.2's ``BoxQP``), in every backend.
BOXQP_ALPHAS = tuple(2.0**-n for n in range(10))
#: The backward-pass variants every backend offers.
VARIANTS = ("riccati", "box", "intro")
#: The ``"intro"`` variant's equality strategies (Crocoddyl's ``EqualitySolverType``: ``LuNull``, ``QrNull``, ``Schur``).
EQ_SOLVERS = ("lu_null", "qr_null", "schur")


def column_major(rows: int, cols: int) -> np.ndarray:
    """A zero (rows, cols) float64 array in column-major order (what CasADi's buffers read and write)."""
    return np.zeros((rows, cols), order="F")


def derivative_arrays(T: int, ndx: int, nu: int) -> dict[str, np.ndarray]:
    """Fresh stacked arrays of :data:`DERIVATIVES` for a horizon ``T``."""
    F = column_major
    return {"Fx": F(ndx, T * ndx), "Fu": F(ndx, T * nu), "Lx": F(ndx, T), "Lu": F(nu, T), "Lxx": F(ndx, T * ndx),
            "Lxu": F(ndx, T * nu), "Luu": F(nu, T * nu), "Lx_T": F(ndx, 1), "Lxx_T": F(ndx, ndx)}


def backward_arrays(T: int, ndx: int, nu: int) -> dict[str, np.ndarray]:
    """Fresh stacked arrays of :data:`BACKWARD_OUTPUTS` for a horizon ``T``."""
    F = column_major
    out = {"Vx": F(ndx, T + 1), "Vxx": F(ndx, (T + 1) * ndx), "K": F(nu, T * ndx), "k": F(nu, T), "Qx": F(ndx, T),
           "Qu": F(nu, T), "Qxx": F(ndx, T * ndx), "Qxu": F(ndx, T * nu), "Quu": F(nu, T * nu), "Quuk": F(nu, T)}
    out.update({k: F(1, 1) for k in ("ok", "dg_u", "dq_u", "dg_f", "dq_f")})
    return out


@dataclass
class Workspace:
    """The stacked per-horizon buffers of one solver (Aligator's ``Workspace``): everything a solve
    mutates lives here, never on the problem or its models.

    ``xs`` (nx, T+1) and ``us`` (nu, T) are the iterate — *replaced* by each accepted step, never written,
    so a reference to them stays valid; ``xs_try``, ``us_try`` the last trial of :meth:`Backend.forward`.
    ``fs`` and ``deriv`` hold the last derivative pass, ``back`` the gains of the last successful backward
    pass (``{}`` before the first), ``k_prev`` (nu, T) the box QPs' warm start (Crocoddyl keeps it between
    iterations and solves). Scalars: ``cost, ffeas`` of the iterate, ``cost_try, dv`` of the trial.
    """

    T: int
    nx: int
    ndx: int
    nu: int
    xs: np.ndarray = field(init=False)
    us: np.ndarray = field(init=False)
    fs: np.ndarray = field(init=False)
    deriv: dict = field(init=False, default_factory=dict)
    back: dict = field(init=False, default_factory=dict)
    xs_try: np.ndarray = field(init=False)
    us_try: np.ndarray = field(init=False)
    k_prev: np.ndarray = field(init=False)
    #: The ``"intro"`` variant's equality rows at the iterate (``h, Hx, Hu, rows, method``: see
    #: :func:`~crocas.ocp.backend.reference.intro.intro_riccati`), set by the solver before each backward pass.
    eq: dict = field(init=False, default_factory=dict)
    cost: float = field(init=False, default=float("nan"))
    ffeas: float = field(init=False, default=0.0)
    cost_try: float = field(init=False, default=float("nan"))
    dv: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        T, nx, ndx, nu = self.T, self.nx, self.ndx, self.nu
        self.xs, self.us = column_major(nx, T + 1), column_major(nu, T)
        self.xs_try, self.us_try = column_major(nx, T + 1), column_major(nu, T)
        self.fs = column_major(ndx, T + 1)
        self.k_prev = column_major(nu, T)

    def set_iterate(self, xs: np.ndarray, us: np.ndarray) -> None:
        """The iterate from stacked (nx, T+1) and (nu, T) arrays (copied)."""
        self.xs, self.us = np.array(xs, dtype=float, order="F"), np.array(us, dtype=float, order="F")

    def accept_trial(self) -> None:
        """The last trial becomes the iterate (the arrays are handed over, not copied)."""
        self.xs, self.us, self.cost = self.xs_try, self.us_try, self.cost_try


class Backend(ABC):
    """The three phases of a DDP iteration over ``problem``'s horizon, in place on :attr:`workspace`
    (see the module docstring). Subclasses are built with the problem, whether the rollout clamps the
    controls to their boxes (``clamp``, box solvers), the threads evaluating the node derivatives
    (``nthreads``), the box QP of the ``"box"`` variant (``boxqp``) and the backward-pass ``variants`` the
    solver will ask for (all of them prepared — compiled — when the backend is built)."""

    #: The name ``SolverOptions.backend`` selects it by.
    name: str = "abstract"

    def __init__(self, problem, clamp: bool = False, nthreads: int = 1, boxqp: str = "active_set",
                 variants: tuple[str, ...] = ("riccati",)):
        unknown = [v for v in variants if v not in VARIANTS]
        if unknown:
            raise ValueError(f"variants: expected backward-pass variants among {VARIANTS}, got {unknown}")
        self.problem, self.clamp, self.nthreads, self.boxqp = problem, bool(clamp), int(nthreads), boxqp
        #: The backward-pass variants this backend was built for (what :meth:`backward` accepts).
        self.variants = tuple(variants)
        self.workspace = Workspace(problem.T, problem.nx, problem.ndx, problem.nu)

    @abstractmethod
    def derivatives(self) -> bool:
        """Node derivatives, cost, gaps and their ∞-norm at the workspace's iterate, ``problem.x0`` and the
        problem's parameters; False if any of them is not finite."""

    @abstractmethod
    def backward(self, variant: str, preg: float, infeas: bool) -> bool:
        """The backward pass ``variant`` (one of :attr:`variants`) at regularisation ``preg``, with the gap
        terms when ``infeas``; on success its outputs become ``workspace.back`` (and its ``k`` the box QPs'
        next warm start ``workspace.k_prev``), else the previous gains stay."""

    def _check_variant(self, variant: str) -> None:
        if variant not in self.variants:
            raise ValueError(f"variant: this {self.name} backend was built for the backward passes {self.variants}, "
                             f"got {variant!r}")

    @abstractmethod
    def forward(self, alpha: float, from_x0: bool, infeas: bool) -> bool:
        """The rollout at step length ``alpha`` into ``workspace.xs_try, us_try`` (``cost_try``, ``dv``):
        from ``x0`` itself when ``from_x0`` (``c = 0``), else shifted by ``(α−1)·fs`` at every node (FDDP
        closing gaps); False if the trial's cost or a state is not finite or reaches :data:`BLOWUP`."""

    def limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The box variant's data: ``u_lb``, ``u_ub`` (nu, T) of every node (padded nodes unbounded) and
        which nodes have limits (T,)."""
        p = self.problem
        nodes = [g.node for g in p.groups for _ in range(g.size)]
        lb = np.array([m.u_lb for m in nodes]).reshape(p.T, p.nu).T
        ub = np.array([m.u_ub for m in nodes]).reshape(p.T, p.nu).T
        return np.asfortranarray(lb), np.asfortranarray(ub), np.array([m.has_control_limits for m in nodes])
