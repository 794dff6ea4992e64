"""Two tiny networks whose every number can be worked out by hand; the docstring examples
across the package use them.

* :func:`one_bond`: one sacrificial bond along y, rest length 0.6, in a 2 x 2 box, at rest.
  At strain ``eps`` its length is ``0.6 (1 + eps)``; its tension ``k (l - l0)`` with
  ``k = mu / l0``; ``Sigma_yy = T l / A`` with ``A = 4``.
* :func:`ring`: three sacrificial springs of rest length 1 along y, closing through the
  periodic 3 x 3 box, the middle one weak (threshold 0.2). Stretched, every bond strains by
  ``eps`` exactly (an affine equilibrium): ``Sigma_yy = 3 T l / A``, ``G = mu / L = 1 / 3``;
  the weak bond breaks first, after which nothing carries load.

Examples:
    >>> from dnet_jax.toy import one_bond, ring
    >>> one_bond().n_bonds, ring().n_bonds
    (1, 3)
"""

from __future__ import annotations

import numpy as np

from .network import Network, make_network


def one_bond(dtype=None) -> Network:
    """One bond along y (nodes at fractional y = 0.1 and 0.4 of a 2 x 2 box), ``l0 = 0.6``,
    ``mu = 1``, ``lam = 0.5``, sacrificial, at rest.

    Examples:
        >>> import numpy as np
        >>> net = one_bond()
        >>> np.asarray(net.l0).tolist(), np.asarray(net.box).tolist()
        ([0.6], [[2.0, 0.0], [0.0, 2.0]])
    """
    return make_network([[0.5, 0.1], [0.5, 0.4]], 2.0 * np.eye(2), [[0, 1]], l0=0.6, mu=1.0,
                        lam=0.5, kind=0, dtype=dtype)


def ring(weak: float = 0.2, dtype=None) -> Network:
    """A ring of three springs along y (rest length 1, ``mu = 1``) through the periodic
    3 x 3 box; bond 1 has threshold ``weak``, the others 0.5; all sacrificial.

    Examples:
        >>> import numpy as np
        >>> np.asarray(ring().lam).tolist(), np.asarray(ring().bonds).tolist()
        ([0.5, 0.2, 0.5], [[0, 1], [1, 2], [2, 0]])
    """
    return make_network([[0.5, 1 / 6], [0.5, 0.5], [0.5, 5 / 6]], 3.0 * np.eye(2),
                        [[0, 1], [1, 2], [2, 0]], l0=1.0, mu=1.0, lam=[0.5, weak, 0.5],
                        kind=0, dtype=dtype)
