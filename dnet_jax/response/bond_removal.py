"""Linear response to removing a bond: the building block of the stress propagator.

A relaxed network in which bond ``o`` carries tension ``T0`` is cut there: the rest of the
network now feels the force dipole ``T0 q_o`` (``q_o``: ``-e_o`` on node i, ``+e_o`` on node
j) and relaxes by ``du = H'^{-1} T0 q_o``, with ``H'`` the Hessian without the bond.

* `removal_response`: exact first order at any relaxed (pre-strained) state, one CG solve on
  the masked Hessian (autodiff Hessian-vector products); vmappable over origins.
* `removal_propagators`: the ``eps0 -> 0`` limit, where the Hessian is the stiffness matrix
  ``K = sum_b k_b q_b q_b^T`` of the stress-free network, shared by all origins. By
  Sherman-Morrison ``(K - k_o q_o q_o^T)^{-1} q_o = K^{-1} q_o / (1 - k_o q_o . K^{-1} q_o)``,
  so each origin is one solve with the same ``K``: a CG vmapped over right-hand sides, or one
  sparse LU (`removal_propagators_direct`, SciPy, host-side and fast).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..energy import bond_vectors, spring_constants
from ..loading import UNIAXIAL
from ..network import Network
from .linear import CGSettings, LinearSolve, cg_solve, hvp_fn, preconditioner


class RemovalResponse(eqx.Module):
    """Linear response of a relaxed network to removing one bond.

    Attributes:
        du: real non-affine displacement of the nodes, shape ``(n, 2)``.
        d_sigma_yy: change of every bond's Kirkwood ``Sigma_yy`` contribution, shape ``(b,)``
            (the removed bond's is minus its old contribution: it carries nothing after).
        d_tension: change of every bond's stress ``sigma_sb = mu (l - l0) / l0``, ``(b,)``
            (the removed bond's is minus its old tension).
        tension0: the removed bond's ``sigma_sb`` before removal.
        solve: the CG solve behind ``du``.

    Examples:
        >>> import dataclasses
        >>> [f.name for f in dataclasses.fields(RemovalResponse)]
        ['du', 'd_sigma_yy', 'd_tension', 'tension0', 'solve']
    """

    du: Float[Array, "n 2"]
    d_sigma_yy: Float[Array, " b"]
    d_tension: Float[Array, " b"]
    tension0: Float[Array, ""]
    solve: LinearSolve


def removal_response(net: Network, positions, box, bond,
                     settings: CGSettings = CGSettings()) -> RemovalResponse:
    """Remove ``bond`` from a force-balanced state and solve the relaxation to first order.

    Removing a tensed bond leaves its two nodes with the force dipole it exerted (computed
    exactly as the force of the network without it); ``H' du = F`` with ``H'`` the Hessian
    without the bond gives the displacement, and the bond quantities change by their
    directional derivatives along ``du``. Jit-compatible; ``jax.vmap`` over ``bond`` batches
    many origins (each a different mask, so a different Hessian).

    Examples:
        Cutting the weak bond of a stretched ring: nothing carries load after, so every bond's
        tension falls by its old value (0.1 at a 10 % stretch).

        >>> import jax, numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.loading import strained_box
        >>> ring = toy.ring()      # a ring of 3 along y, one weak
        >>> box = strained_box(ring.box, 0.1)       # the affine state is an equilibrium

        >>> r = jax.jit(removal_response)(ring, ring.positions, box, 1)     # (compiled: faster)
        >>> round(float(r.tension0), 9), np.asarray(r.d_tension).round(9).tolist()
        (0.1, [-0.1, -0.1, -0.1])
    """
    from ..energy import bond_stress_contributions, bond_tensions, real_forces

    removed = net.with_intact(net.intact.at[bond].set(False))
    valid = removed.node_valid[:, None]
    f = jnp.where(valid, real_forces(removed, positions, box), 0.0)
    sol = cg_solve(hvp_fn(removed, positions, box), f,
                   preconditioner(removed, positions, box, settings), settings)

    def quantities(t):
        s = positions + t * sol.x  # a real displacement (jax-md's transform convention)
        return (UNIAXIAL.reported(bond_stress_contributions(removed, s, box)),
                bond_tensions(removed, s, box))

    (_, _), (dc, dt) = jax.jvp(quantities, (jnp.zeros(()),), (jnp.ones(()),))
    c0 = UNIAXIAL.reported(bond_stress_contributions(net, positions, box)[bond])
    t0 = bond_tensions(net, positions, box)[bond]
    return RemovalResponse(du=sol.x, d_sigma_yy=dc.at[bond].set(-c0),
                           d_tension=dt.at[bond].set(-t0), tension0=t0, solve=sol)


def _bond_frame(net: Network, positions, box):
    """``(e, l, k, i, j)``: unit bond vectors ``(b, 2)``, lengths, spring constants of active
    bonds (0 for the others) and end-node indices."""
    d = bond_vectors(net, positions, box)
    l = jnp.linalg.norm(d, axis=-1)
    e = d / jnp.where(l > 0, l, 1.0)[:, None]
    k = jnp.where(net.active, spring_constants(net), 0.0)
    return e, l, k, net.bonds[:, 0], net.bonds[:, 1]


def stiffness_hvp(net: Network, positions, box):
    """``v -> K v`` with the stiffness part of the Hessian, ``sum_b k_b e_b e_b^T`` over active
    bonds, assembled explicitly (cheaper than autodiff for many right-hand sides).

    At a stress-free state (a generated network at zero strain) this *is* the Hessian; under
    tension the full Hessian adds ``T_b / l_b (I - e_b e_b^T)``, which is ``O(strain)``.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> kv = stiffness_hvp(net, net.positions, net.box)
        >>> (np.asarray(kv(np.array([[0.0, 1.0], [0.0, 0.0]]))) + 0.0).round(6).tolist()
        [[0.0, 1.666667], [0.0, -1.666667]]
    """
    e, _, k, i, j = _bond_frame(net, positions, box)
    n = positions.shape[0]

    def apply(v):
        stretch = k * jnp.sum(e * (v[j] - v[i]), axis=-1)  # k e.(v_j - v_i) per bond
        f = stretch[:, None] * e
        return jax.ops.segment_sum(f, j, n) - jax.ops.segment_sum(f, i, n)

    return apply


def removal_propagators(net: Network, origins, settings: CGSettings = CGSettings()):
    """The eps0 -> 0 limit of removing each origin bond, per unit of its tension.

    At the stress-free state the Hessian is ``K = sum_b k_b q_b q_b^T`` with the dipole
    vectors ``q_b`` (``-e_b`` on node i, ``+e_b`` on node j). Removing bond ``o`` under tension
    ``T0`` loads the rest with ``T0 q_o``, and by Sherman-Morrison

        (K - k_o q_o q_o^T)^{-1} q_o = K^{-1} q_o / (1 - k_o q_o . K^{-1} q_o),

    so every origin needs one solve with the *same* ``K``: one vmapped CG over right-hand
    sides. Returns ``(d_tension, solve)``: the change of every bond's tension per unit
    ``T0``, shape ``(o, b)`` (the origin's own is -1), and the batched `LinearSolve`.

    Examples:
        The ring again, at rest: removing any one of its three bonds unloads the other two
        entirely (-1 per unit of the removed bond's tension).

        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> dt, sol = removal_propagators(ring, [0, 1])
        >>> np.asarray(dt).round(9).tolist(), bool(sol.converged.all())
        ([[-1.0, -1.0, -1.0], [-1.0, -1.0, -1.0]], True)
    """
    s, box = net.positions, net.box
    e, _, k, i, j = _bond_frame(net, s, box)
    n = s.shape[0]
    hvp = stiffness_hvp(net, s, box)
    pre = preconditioner(net, s, box, settings)  # one factor for every origin

    def one(o):
        q = jnp.zeros((n, 2), s.dtype).at[i[o]].add(-e[o]).at[j[o]].add(e[o])
        sol = cg_solve(hvp, q, pre, settings)
        x = sol.x
        du = x / (1.0 - k[o] * jnp.vdot(q, x))
        dt = k * jnp.sum(e * (du[j] - du[i]), axis=-1)
        return dt.at[o].set(-1.0), sol

    return jax.vmap(one)(jnp.asarray(origins))


def stiffness_matrix(net: Network, positions=None, box=None):
    """The stiffness Hessian ``sum_b k_b q_b q_b^T`` as a SciPy sparse matrix ``(2n, 2n)``
    (degree of freedom ``2 * node + axis``), built on the host. At a stress-free state it is
    the Hessian; see :func:`stiffness_hvp`.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> K = stiffness_matrix(net)                  # dof 2 * node + axis; k = 1 / 0.6 along y
        >>> K.shape, K.toarray()[1].round(6).tolist()
        ((4, 4), [0.0, 1.666667, 0.0, -1.666667])
    """
    import numpy as np
    import scipy.sparse as sp

    s = net.positions if positions is None else positions
    box = net.box if box is None else box
    e, _, k, i, j = (np.asarray(x) for x in _bond_frame(net, s, box))
    blocks = k[:, None, None] * e[:, :, None] * e[:, None, :]  # (b, 2, 2)
    rows, cols, vals = [], [], []
    for a, b, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
        for p in range(2):
            for q in range(2):
                rows.append(2 * a + p)
                cols.append(2 * b + q)
                vals.append(sign * blocks[:, p, q])
    n = 2 * s.shape[0]
    return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(n, n))


def stiffness_lu(net: Network, regularisation: float = 1e-10):
    """Sparse LU factorisation (SciPy ``splu``) of the stress-free stiffness matrix plus
    ``regularisation`` times its mean diagonal, which lifts the zero modes (translations,
    rattlers, padding). Right-hand sides orthogonal to them (dipoles on well-connected nodes,
    affine forces) change by about ``regularisation``. One factorisation serves every solve
    with the same network (:func:`removal_propagators_direct`, the strain response).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> lu = stiffness_lu(ring)              # SciPy SuperLU of K + 1e-10 <diag K> I
        >>> lu.shape
        (6, 6)
    """
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    K = stiffness_matrix(net)
    shift = regularisation * float(K.diagonal().mean())
    return splu((K + shift * sp.identity(K.shape[0], format="csc")).tocsc())


def removal_propagators_direct(net: Network, origins, lu=None):
    """:func:`removal_propagators` by one sparse LU factorisation (:func:`stiffness_lu`, or
    ``lu`` if given) instead of CG. Host-side and not differentiable; the CG version is the one
    to jit, vmap and differentiate. Returns the change of every bond's tension per unit
    ``T0``, shape ``(o, b)``, as a NumPy array.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> (np.asarray(removal_propagators_direct(ring, np.array([0]))) + 0.0).round(9).tolist()
        [[-1.0, -1.0, -1.0]]
    """
    import numpy as np

    origins = np.asarray(origins)
    lu = stiffness_lu(net) if lu is None else lu
    e, _, k, i, j = (np.asarray(x) for x in _bond_frame(net, net.positions, net.box))
    n = net.positions.shape[0]
    Q = np.zeros((n, 2, origins.size))
    cols = np.arange(origins.size)
    Q[i[origins], :, cols] -= e[origins]
    Q[j[origins], :, cols] += e[origins]
    X = lu.solve(Q.reshape(2 * n, -1)).reshape(n, 2, -1)
    qx = np.einsum("nco,nco->o", Q, X)
    du = X / (1.0 - k[origins] * qx)[None, None, :]
    dt = k[:, None] * np.einsum("bc,bco->bo", e, du[j] - du[i])
    dt[origins, cols] = -1.0
    return dt.T
