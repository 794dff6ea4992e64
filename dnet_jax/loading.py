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
* ``name``: its name in saved protocols (:func:`loading_named` reads it back).

Run files written before loadings were named carry none; they are uniaxial stretches
(:func:`loading_of`).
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

    def to_dict(self) -> dict:
        """What a saved protocol stores of this loading (its name and fields)."""
        return {"name": self.name}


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


UNIAXIAL = UniaxialStretch()
"""The paper's loading, the default of every scene."""

LOADINGS = {UniaxialStretch.name: UniaxialStretch}
"""Loadings by name, as saved protocols store them."""


def loading_named(name: str) -> Loading:
    """The loading of a saved name (``LOADINGS``).

    Examples:
        >>> loading_named("uniaxial") == UNIAXIAL
        True
        >>> loading_named("shear")
        Traceback (most recent call last):
        ...
        ValueError: loading must be one of ['uniaxial'], got 'shear'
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
    return loading_named(value["name"] if isinstance(value, dict) else value)


def loading_of(protocol: dict | None) -> Loading:
    """The loading of a saved protocol (a run file's or a sweep manifest's dict); protocols
    saved before loadings were named are uniaxial stretches.

    Examples:
        >>> loading_of({"d_eps": 1e-3}) == UNIAXIAL, loading_of(None) == UNIAXIAL
        (True, True)
    """
    return as_loading((protocol or {}).get("loading", UniaxialStretch.name))

