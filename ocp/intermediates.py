r"""Named intermediate quantities with supplied derivatives: ``z = h(x, u)`` whose tangent Jacobians
``(Zx, Zu)`` the model that defines it knows in closed form (the implicit-function derivatives of a
constrained solve: contact accelerations and forces).

An :class:`Intermediate` is a plain SX symbol standing for ``h(x, u)`` inside expressions. Derivatives
are taken by the chain rule, ``dE/dx = ∂E/∂x + ∂E/∂z · Zx`` (:func:`jacobians`), so CasADi never
differentiates through ``h``; before a Function is built, :func:`resolve` substitutes every intermediate
by its value, once, so all outputs share one subgraph. Differentiating with respect to other symbols
than the ``(x, u)`` an intermediate was defined at resolves it first (plain AD, always correct). To second
order, intermediates may supply their curvature (a :class:`Curvature`: ``∇²(Σ wᵢᵀzᵢ)`` in closed form), which
:func:`lagrangian_hessian` uses; without it the second derivatives are plain AD of the resolved values.
"""

from __future__ import annotations

import weakref
from typing import Callable, Sequence

import casadi as ca

#: element hash of each scalar of each intermediate's symbol -> the intermediate, weakly: whoever
#: defines an intermediate keeps it (a model's dynamics, as long as they live). While the intermediate
#: lives its symbol does, so the hash (a node address) cannot be reused by another node; once it is
#: collected its entries go, and an expression still holding its symbol is refused as having a free symbol.
_REGISTRY: "weakref.WeakValueDictionary[int, Intermediate]" = weakref.WeakValueDictionary()


def _hashes(x: ca.SX) -> tuple[int, ...]:
    return tuple(x.nz[i].element_hash() for i in range(x.nnz()))


class Intermediate:
    """``z = value(x, u)`` (n,) with tangent Jacobians ``jac_x`` (n × ndx) and ``jac_u`` (n × nu) at the
    pure symbols ``x``, ``u``; ``sym`` is the symbol that stands for it in expressions. The Jacobians
    may contain intermediate symbols (they are resolved with everything else). ``curvature``: the
    :class:`Curvature` of the group it belongs to, or None (the definer sets it)."""

    def __init__(self, name: str, value: ca.SX, x: ca.SX, u: ca.SX, jac_x: ca.SX, jac_u: ca.SX):
        n = value.size1()
        if value.size2() != 1 or jac_x.size1() != n or jac_u.size1() != n or jac_u.size2() != u.size1():
            raise ValueError(f"{name}: expected a column value with Jacobians of {n} rows, got shapes "
                             f"{value.shape}, {jac_x.shape}, {jac_u.shape}")
        self.name, self.value, self.jac_x, self.jac_u = name, value, jac_x, jac_u
        self.curvature: Curvature | None = None
        #: optional ``p -> ∂z/∂p`` (n × np) at fixed ``(x, u)`` for the stacked parameter symbol ``p`` of a node, in
        #: closed form (:func:`parameter_jacobian`; without it, AD of the value)
        self.jac_p: Callable[[ca.SX], ca.SX] | None = None
        self.at = (_hashes(x), _hashes(u))
        #: The model quantity it belongs to (set by :meth:`SymbolMemo.keep`: the dynamics that define it),
        #: weakly; None when no one claimed it.
        self.owner: Callable[[], object] | None = None
        self.sym = ca.SX.sym(name, n)
        for h in _hashes(self.sym):
            _REGISTRY[h] = self

    def __repr__(self) -> str:
        return f"Intermediate({self.name!r}, n={self.sym.size1()})"


class Curvature:
    """The second-order term of the chain rule for a group of intermediates defined together (e.g. a contact
    system's accelerations and forces) — ``∇²_{(δx, δu)}(Σᵢ wᵢᵀ zᵢ)`` in the tangent chart ``x ⊕ δx`` of the node, for
    weights ``wᵢ`` (nᵢ,) held constant — in closed form, e.g. through RNEA instead of AD through ABA, factored
    through the members' Jacobians ``W = [Z₁; …; Zₖ]`` (Σnᵢ × (ndx + nu)):

        ∇²(Σᵢ wᵢᵀ zᵢ) = Cyy + Cyz W + (Cyz W)ᵀ + Wᵀ Czz W,     (Cyy, Cyz, Czz) = fn(w₁, …, wₖ)

    so that :func:`lagrangian_hessian` adds ``Cyz, Czz`` to the cost's own ``E_yz, E_zz`` and forms one product with
    ``W`` for both. The expressions may contain the members' symbols. Setting it on the members is the definer's
    promise that it is exact."""

    def __init__(self, members: Sequence[Intermediate], fn: Callable[..., ca.SX]):
        self.members, self.fn = tuple(members), fn
        for z in self.members:
            z.curvature = self


class SymbolMemo:
    """Expressions computed once per node: keyed by the element hashes of the node's symbols, so that every
    caller (the dynamics, each residual) gets the same SX nodes. It also owns the node's intermediates
    (:meth:`keep`), on behalf of ``owner`` (the dynamics object), which becomes their :attr:`Intermediate.owner`.
    A declaration-time cache: a model, once built, never writes to it."""

    def __init__(self, owner: object | None = None):
        self._cache: dict = {}
        self._kept: list = []
        self._owner = None if owner is None else weakref.ref(owner)

    def keep(self, intermediates) -> list[ca.SX]:
        """Hold ``intermediates`` as long as the memo (the registry only refers to them weakly), marked as the
        owner's; their symbols."""
        for z in intermediates:
            z.owner = self._owner
        self._kept.extend(intermediates)
        return [z.sym for z in intermediates]

    def get(self, key_exprs: Sequence[ca.SX], build):
        key = tuple(e.element_hash() for x in key_exprs for e in ca.vertsplit(x))
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]


def owners_in(exprs: Sequence[ca.SX]) -> list[object]:
    """The owners (see :class:`SymbolMemo`) of the intermediates in ``exprs``, each once, in first-seen order."""
    owners: dict[int, object] = {}
    for z in intermediates_in(exprs):
        owner = z.owner() if z.owner is not None else None
        if owner is not None:
            owners.setdefault(id(owner), owner)
    return list(owners.values())


def intermediates_in(exprs: Sequence[ca.SX]) -> list[Intermediate]:
    """The intermediates whose symbols occur in ``exprs``, in first-seen order."""
    seen: dict[int, Intermediate] = {}
    for e in exprs:
        for s in ca.symvar(e):
            z = _REGISTRY.get(s.element_hash())
            if z is not None:
                seen.setdefault(id(z), z)
    return list(seen.values())


def resolve(exprs: Sequence[ca.SX], keep: Sequence[Intermediate] = ()) -> list[ca.SX]:
    """``exprs`` with every intermediate replaced by its value (in one substitution per level, so
    the values are shared by all outputs) — but those of ``keep``, whose symbols stay (a Function's inputs)."""
    exprs, kept = list(exprs), {id(z) for z in keep}
    for _ in range(16):
        found = [z for z in intermediates_in(exprs) if id(z) not in kept]
        if not found:
            return exprs
        exprs = ca.substitute(exprs, [z.sym for z in found], [z.value for z in found])
    raise RuntimeError("intermediates: values refer to each other more than 16 levels deep")


def jacobians(expr: ca.SX, x: ca.SX, u: ca.SX, tangent_map: ca.SX | None) -> tuple[ca.SX, ca.SX]:
    """``(dE/dδx, dE/du)``: tangent-space Jacobians of ``expr`` (``tangent_map`` = ∂x/∂δx, None for
    the identity), through the supplied Jacobians of the intermediates defined at ``(x, u)``."""
    at = (_hashes(x), _hashes(u))
    found = intermediates_in([expr])
    foreign = [z for z in found if z.at != at]
    if foreign:   # defined elsewhere (another point, a stage of an integrator): plain AD through them
        expr = ca.substitute([expr], [z.sym for z in foreign], [z.value for z in foreign])[0]
        return jacobians(expr, x, u, tangent_map)
    Ex = ca.jacobian(expr, x)
    if tangent_map is not None:
        Ex = ca.mtimes(Ex, tangent_map)
    Eu = ca.jacobian(expr, u)
    for z in found:
        Ez = ca.jacobian(expr, z.sym)
        if Ez.nnz():
            Ex = Ex + ca.mtimes(Ez, z.jac_x)
            Eu = Eu + ca.mtimes(Ez, z.jac_u)
    return Ex, Eu


def curvature_groups(exprs: Sequence[ca.SX], x: ca.SX, u: ca.SX) -> list[Curvature] | None:
    """The :class:`Curvature` groups of the intermediates in ``exprs``, in first-seen order (their members, in this
    order, are the rows of :func:`lagrangian_hessian`'s ``Z``), when its chain rule applies to them: there are some,
    all are defined at ``(x, u)``, all have a curvature and no group reads another's members. None otherwise."""
    at = (_hashes(x), _hashes(u))
    found = intermediates_in(list(exprs))
    if not found or any(z.at != at or z.curvature is None for z in found):
        return None
    groups = list({id(z.curvature): z.curvature for z in found}.values())
    for c in groups:   # nested (a group reading another's): plain AD
        read = intermediates_in([e for m in c.members for e in (m.value, m.jac_x, m.jac_u)])
        if {id(w) for w in read} - {id(m) for m in c.members}:
            return None
    return groups


def curvature_jacobian(groups: Sequence[Curvature]) -> ca.SX:
    """``Z = [Z₁; …; Zₖ]``: the tangent Jacobians ``[jac_x, jac_u]`` of the groups' members, stacked in order."""
    return ca.vertcat(*[ca.horzcat(z.jac_x, z.jac_u) for c in groups for z in c.members])


def lagrangian_hessian(expr: ca.SX, x: ca.SX, u: ca.SX, state, groups: Sequence[Curvature] | None = None,
                       Z: ca.SX | None = None) -> tuple[ca.SX, ca.SX] | None:
    r"""``(H, g)``: the Hessian ((ndx + nu) × (ndx + nu)) and gradient of the scalar ``expr`` in the tangent chart
    ``y = (δx, δu)`` of ``(x ⊕ δx, u + δu)`` at ``δ = 0`` (``state`` gives ``⊕``), by the second-order chain rule
    through the intermediates defined at ``(x, u)``, with their supplied :class:`Curvature` instead of AD through
    their values: for ``E(y, z(y))`` with ``Z = ∂z/∂y = [jac_x, jac_u]`` (tangent Jacobians),

        ∇²E = E_yy + E_yz Z + Zᵀ E_zy + Zᵀ E_zz Z + Σ_groups curvature(E_z),      ∇E = E_y + Zᵀ E_z

    (``E_z`` held constant in the curvature), the curvature's factors added to ``E``'s before the products with
    ``Z``. The outputs still contain the intermediates' symbols (:func:`resolve` them); their derivatives in parameters are :func:`parameter_jacobian`'s. None when the rule does not apply — no
    intermediate, one defined elsewhere, one without a curvature, nested ones — and plain AD through the values is
    the way.

    ``groups``: the groups to use (:func:`curvature_groups` of ``expr`` by default; given, they must include every
    group ``expr`` reads — members it does not read get weight 0); ``Z``: what stands for
    :func:`curvature_jacobian` of them in the result (e.g. a symbol, when another Function computes it). With a
    symbol ``Z``, :func:`parameter_jacobian` of ``g`` holds ``Z`` constant: exact only where the Jacobians do not
    depend on the parameters — otherwise substitute :func:`curvature_jacobian` back into ``g`` first."""
    found = curvature_groups([expr], x, u)
    if found is None:
        return None
    if groups is None:
        groups = found
    elif {id(c) for c in found} - {id(c) for c in groups}:
        raise ValueError("groups: expected every curvature group the expression reads, got a subset")
    ndx, nu = state.ndx, u.size1()
    dx, du = ca.SX.sym("dx", ndx), ca.SX.sym("du", nu)
    y = ca.vertcat(dx, du)
    chart = ca.substitute([expr], [x, u], [state.integrate(x, dx), u + du])[0]
    every = [m for c in groups for m in c.members]   # the groups' members in order (those E does not read: weight 0)
    zs = ca.vertcat(*[z.sym for z in every])
    if Z is None:
        Z = curvature_jacobian(groups)
    H_all, g_all = ca.hessian(chart, ca.vertcat(y, zs))
    H_all, g_all = (ca.substitute(e, y, ca.DM.zeros(ndx + nu)) for e in (H_all, g_all))
    n = ndx + nu
    Hyy, Hyz, Hzz = H_all[:n, :n], H_all[:n, n:], H_all[n:, n:]
    Ey, Ez = g_all[:n], g_all[n:]
    k = 0
    for c in groups:   # each group's members are consecutive in zs
        start, weights = k, []
        for m in c.members:
            weights.append(Ez[k : k + m.sym.size1()])
            k += m.sym.size1()
        Cyy, Cyz, Czz = c.fn(*weights)
        rows = slice(start, k)
        Hyy = Hyy + Cyy
        Hyz[:, rows] = Hyz[:, rows] + Cyz
        if Czz.nnz():
            Hzz[rows, rows] = Hzz[rows, rows] + Czz
    return _symmetric_chain(Hyy, Hyz, Hzz, Z), Ey + ca.mtimes(Z.T, Ez)


def _symmetric_chain(Hyy: ca.SX, Hyz: ca.SX, Hzz: ca.SX, Z: ca.SX) -> ca.SX:
    """``Hyy + Hyz Z + (Hyz Z)ᵀ + Zᵀ Hzz Z`` (symmetric, n × n) from its lower triangle: each entry below the diagonal
    computed once and stored on both sides (the products are most of a legged robot's exact-Hessian kernel)."""
    n = Hyy.size1()
    cross = ca.mtimes(Hyz, Z)
    rows = [k for k in range(Hzz.size1()) if Hzz[k, :].nnz()]   # the rows of Hzz Z that can be non-zero
    P = ca.mtimes(Hzz[rows, :], Z) if rows else None
    H = ca.SX(n, n)
    for j in range(n):
        col = Hyy[j:, j] + cross[j:, j] + cross[j, j:].T
        if P is not None:
            col = col + ca.mtimes(Z[rows, j:].T, P[:, j])
        for i in range(j, n):
            e = col[i - j]
            if e.nnz():
                H[i, j] = e
                if i != j:
                    H[j, i] = e
    return H


def parameter_jacobian(expr: ca.SX, p: ca.SX) -> ca.SX:
    """``d expr / dp`` (m × np) for an ``expr`` that may contain intermediates' symbols: ``∂/∂p`` at fixed
    intermediates plus, for those whose values depend on ``p``, ``∂expr/∂z · ∂z/∂p`` with ``∂z/∂p`` the
    intermediate's :attr:`Intermediate.jac_p` or AD of its value."""
    J = ca.jacobian(expr, p)
    if not p.numel():
        return J
    for z in intermediates_in([expr]):
        value = resolve([z.value])[0]
        if ca.depends_on(value, p):
            Zp = z.jac_p(p) if z.jac_p is not None else ca.jacobian(value, p)
            J = J + ca.mtimes(ca.jacobian(expr, z.sym), Zp)
    return J


def factored_jacobians(expr: ca.SX, x: ca.SX, u: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX] | None:
    """``(Ez, Zx, Zu)`` with ``dE/dδx = Ez Zx`` and ``dE/du = Ez Zu`` when ``expr`` (m,) depends on ``(x, u)``
    only through intermediates defined there, of which it reads fewer than m entries (``Ez``: m × k,
    those k entries, e.g. a cone's m facets of a contact's k force components); else None.

    A Gauss-Newton Hessian ``Jᵀ H J`` of such a residual is then ``Zᵀ (Ezᵀ H Ez) Z``: a k × k middle
    instead of m × m, which matters in scalar SX code (a Talos foot's wrench cone: m = 17, k = 6)."""
    at = (_hashes(x), _hashes(u))
    found = intermediates_in([expr])
    if not found or any(z.at != at for z in found):
        return None
    if ca.jacobian(expr, x).nnz() or ca.jacobian(expr, u).nnz():
        return None
    Ez = ca.jacobian(expr, ca.vertcat(*[z.sym for z in found]))
    used = [j for j in range(Ez.size2()) if Ez[:, j].nnz()]
    if len(used) >= expr.size1():
        return None
    Zx, Zu = ca.vertcat(*[z.jac_x for z in found]), ca.vertcat(*[z.jac_u for z in found])
    return Ez[:, used], Zx[used, :], Zu[used, :]
