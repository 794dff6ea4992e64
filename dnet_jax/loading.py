"""Loading paths: how one scalar control parameter sets the boundary condition of a network, and
which stress a scene reports against it.

A scene drives a network along a *loading*: the control parameter ``eps`` (the applied strain;
it may go up and down, as in cyclic loading) fixes the boundary condition, the network relaxes
under it, and the loading names the stress component that the scene records as "the stress".
Every scene, analysis and plot goes through a loading for both, so that the event kernel
(`dnet_jax.scenes.advance`) is written once for all of them.

The loading of the paper is :class:`UniaxialStretch`: the periodic cell is stretched along y
at constant area,

    L_y = L_y0 (1 + eps),   L_x = L_x0 / (1 + eps),

an affine change of box only (positions are fractional, ``r = box @ s``, so the nodes follow
the box and relax non-affinely from there), and the reported stress is ``Sigma_yy``, the yy
component of the virial stress (`dnet_jax.energy.stress`, tension positive).

A loading is an immutable settings object (``eqx.Module``) with

* ``box(box0, eps) -> box``: the cell at control parameter ``eps`` from the reference cell
  ``box0`` (shape ``(2, 2)``, columns the cell vectors);
* ``reported(stress) -> scalar``: the component of a stress tensor (shape ``(..., 2, 2)``)
  that the scene records;
* ``conjugate(stress, eps) -> scalar``: the stress work-conjugate to ``eps``, ``dW/deps`` per
  unit reference area at an equilibrium (the work a scene integrates; zero where the loading
  device carries no force);
* ``name``: its name in saved protocols (:func:`loading_named` reads it back).

The other loading is :class:`ClampedStrip`: a strip periodic along x only (`strip_network`
cuts the bonds across the cell's y boundary), held by clamps at its top and bottom that move
apart as the cell's height grows; its held nodes are fixed for the minimisers
(``constrained``). Run files written before loadings were named carry none; they are uniaxial
stretches (:func:`loading_of`).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float


def strained_box(box0: Float[Array, "2 2"], eps) -> Float[Array, "2 2"]:
    """Box after a constant-area uniaxial stretch ``eps`` along y (affine map of box0):
    ``diag(1 / (1 + eps), 1 + eps) @ box0``.

    Examples:
        >>> import numpy as np
        >>> np.asarray(strained_box(2.0 * np.eye(2), 0.25)).round(3).tolist()
        [[1.6, 0.0], [0.0, 2.5]]
    """
    one = jnp.ones_like(eps)
    stretch = jnp.diag(jnp.stack([one / (1.0 + eps), one * (1.0 + eps)]))
    return stretch @ box0


class Loading(eqx.Module):
    """A loading path (module docstring): ``box(box0, eps)``, ``reported(stress)``, ``name``.

    Examples:
        >>> UNIAXIAL.name, isinstance(UNIAXIAL, Loading)
        ('uniaxial', True)
    """

    name: ClassVar[str] = ""

    def box(self, box0, eps) -> Float[Array, "2 2"]:
        raise NotImplementedError

    def reported(self, stress) -> Array:
        raise NotImplementedError

    def conjugate(self, stress, eps) -> Array:
        raise NotImplementedError

    clamps = False
    """Whether the loading holds some nodes in place (`constrained`); minimisers that cannot
    hold nodes (Newton projects out a free translation) refuse such a loading."""

    def constrained(self, net):
        """The network the minimisers relax: ``net`` itself, or with the held nodes marked as
        not free (``node_valid`` False: no force moves them; their bonds still act)."""
        return net

    def saved(self):
        """What a saved protocol stores: the name, with the fields if there are any.

        Examples:
            >>> UNIAXIAL.saved(), ClampedStrip(clamp=0.1).saved()
            ('uniaxial', {'name': 'clamped_strip', 'clamp': 0.1})
        """
        import dataclasses

        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {"name": self.name, **fields} if fields else self.name


class UniaxialStretch(Loading):
    """The constant-area uniaxial stretch along y of the paper; reports ``Sigma_yy``.

    Examples:
        >>> import numpy as np
        >>> box = UNIAXIAL.box(3.0 * np.eye(2), 0.5)         # L_y x 1.5, L_x / 1.5
        >>> np.asarray(box).round(6).tolist()
        [[2.0, 0.0], [0.0, 4.5]]
        >>> sigma = np.array([[[1.0, 0.2], [0.2, 3.0]], [[0.5, 0.0], [0.0, 2.0]]])
        >>> np.asarray(UNIAXIAL.reported(sigma)).tolist()    # yy of each tensor
        [3.0, 2.0]
    """

    name: ClassVar[str] = "uniaxial"

    def box(self, box0, eps) -> Float[Array, "2 2"]:
        return strained_box(box0, eps)

    def reported(self, stress) -> Array:
        return stress[..., 1, 1]

    def conjugate(self, stress, eps) -> Array:
        """``(Sigma_yy - Sigma_xx) / (1 + eps)``: at constant area ``A`` the cell's lengths
        change by ``d ln L_y = -d ln L_x = d eps / (1 + eps)``, so an affine change does work
        ``dW = A (Sigma_yy - Sigma_xx) d eps / (1 + eps)`` on the springs (virial stress,
        tension positive), and at an equilibrium that is the energy's change.

        Examples:
            >>> import numpy as np
            >>> sigma = np.array([[0.5, 0.0], [0.0, 2.0]])
            >>> float(UNIAXIAL.conjugate(sigma, 0.5))          # (2 - 0.5) / 1.5
            1.0
        """
        return (stress[..., 1, 1] - stress[..., 0, 0]) / (1.0 + eps)


UNIAXIAL = UniaxialStretch()
"""The paper's loading, the default of every scene."""


class ClampedStrip(Loading):
    """A strip held by clamps at its top and bottom, stretched along y, periodic along x only
    (what a notched sample needs).

    The strip is a network with no bond across the cell's y boundary (`strip_network` cuts
    them), so top and bottom are free surfaces; the nodes within ``clamp`` (a fraction of the
    cell height) of the bottom and of the top edge of the strip are held at their fractional
    positions, and the cell's height grows as ``L_y = L_y0 (1 + eps)`` while its width stays:
    the clamps move apart affinely and the strip relaxes between them. The reported stress is
    ``Sigma_yy`` of the cell, the clamps' force per unit width over the cell height.

    Examples:
        >>> import numpy as np
        >>> strip = ClampedStrip(clamp=0.05)
        >>> np.asarray(strip.box(2.0 * np.eye(2), 0.5)).tolist()     # width kept
        [[2.0, 0.0], [0.0, 3.0]]
    """

    name: ClassVar[str] = "clamped_strip"
    clamps = True
    clamp: float = eqx.field(static=True, default=0.05)

    def __check_init__(self):
        if not 0 < self.clamp < 0.5:
            raise ValueError(f"clamp must lie in (0, 0.5) of the cell height, got {self.clamp}")

    def box(self, box0, eps) -> Float[Array, "2 2"]:
        one = jnp.ones_like(eps)
        return jnp.diag(jnp.stack([one, one * (1.0 + eps)])) @ box0

    def reported(self, stress) -> Array:
        return stress[..., 1, 1]

    def conjugate(self, stress, eps) -> Array:
        """``Sigma_yy``: the width is fixed and the area ``A = A0 (1 + eps)``, so ``dW = A
        Sigma_yy d eps / (1 + eps) = A0 Sigma_yy d eps``.

        Examples:
            >>> import numpy as np
            >>> float(ClampedStrip().conjugate(np.array([[0.5, 0.0], [0.0, 2.0]]), 0.5))
            2.0
        """
        return jnp.broadcast_to(stress[..., 1, 1], jnp.broadcast_shapes(
            jnp.shape(stress)[:-2], jnp.shape(eps)))

    def held(self, net) -> Array:
        """The clamped nodes, ``(n,)``: within ``clamp`` of the strip's lowest and highest
        node (reference fractional y)."""
        y = net.positions[:, 1]
        lo = jnp.min(jnp.where(net.node_valid, y, jnp.inf))
        hi = jnp.max(jnp.where(net.node_valid, y, -jnp.inf))
        return net.node_valid & ((y <= lo + self.clamp) | (y >= hi - self.clamp))

    def constrained(self, net):
        return eqx.tree_at(lambda n: n.node_valid, net, net.node_valid & ~self.held(net))


def strip_network(net):
    """``net`` made a strip for `ClampedStrip`: every bond across the cell's y boundary (its
    fixed image has a y component, `network.bond_images`) cut, so the strip's top and bottom
    are free; periodic along x as before. Place the strip inside the cell first (a cell taller
    than the strip leaves room for it to stretch into).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()                   # three bonds along y, one across the boundary
        >>> np.asarray(strip_network(ring).bond_valid).tolist()
        [True, True, False]
    """
    from .network import bond_images

    across = bond_images(net)[:, 1] != 0
    return eqx.tree_at(lambda n: n.bond_valid, net, net.bond_valid & ~across)


LOADINGS = {UniaxialStretch.name: UniaxialStretch, ClampedStrip.name: ClampedStrip}
"""Loadings by name, as saved protocols store them."""


def loading_named(name: str) -> Loading:
    """The loading of a saved name (``LOADINGS``).

    Examples:
        >>> loading_named("uniaxial") == UNIAXIAL
        True
        >>> loading_named("shear")
        Traceback (most recent call last):
        ...
        ValueError: loading must be one of ['clamped_strip', 'uniaxial'], got 'shear'
    """
    if name not in LOADINGS:
        raise ValueError(f"loading must be one of {sorted(LOADINGS)}, got {name!r}")
    return LOADINGS[name]()


def as_loading(value) -> Loading:
    """A loading, or one named by a string or a saved dict (what a protocol field accepts).

    Examples:
        >>> as_loading("uniaxial") == as_loading(UNIAXIAL) == as_loading({"name": "uniaxial"})
        True
    """
    if isinstance(value, Loading):
        return value
    if isinstance(value, dict):
        fields = {k: v for k, v in value.items() if k != "name"}
        return LOADINGS[loading_named(value["name"]).name](**fields)
    return loading_named(value)


def loading_of(protocol: dict | None) -> Loading:
    """The loading of a saved protocol (a run file's or a sweep manifest's dict); protocols
    saved before loadings were named are uniaxial stretches.

    Examples:
        >>> loading_of({"d_eps": 1e-3}) == UNIAXIAL, loading_of(None) == UNIAXIAL
        (True, True)
    """
    return as_loading((protocol or {}).get("loading", UniaxialStretch.name))

