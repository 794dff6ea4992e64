"""Small networks for examples and first steps: two tiny ones whose every number can be worked
out by hand, and two generated ones shipped with the package.

* :func:`one_bond`: one sacrificial bond along y, rest length 0.6, in a 2 x 2 box, at rest.
  At strain ``eps`` its length is ``0.6 (1 + eps)``; its tension ``k (l - l0)`` with
  ``k = mu / l0``; ``Sigma_yy = T l / A`` with ``A = 4``.
* :func:`ring`: three sacrificial springs of rest length 1 along y, closing through the
  periodic 3 x 3 box, the middle one weak (threshold 0.2). Stretched, every bond strains by
  ``eps`` exactly (an affine equilibrium): ``Sigma_yy = 3 T l / A``, ``G = mu / L = 1 / 3``;
  the weak bond breaks first, after which nothing carries load.
* :func:`double_network` and :func:`sacrificial_network`: the double network and the single
  sacrificial network that `generate.build` makes from ``N_M = 400``, ``M = 3``,
  ``mu_m = 0.2``, ``lam_m = 3`` and seed 11 (``N_S = 44``, box side 6.6), stored in
  ``dnet_jax/data`` because generating them compiles for about 20 s. They are the test
  suite's networks too; ``tests/test_generate.py`` checks that generation still makes them.
* :func:`ring_run`: the ring stretched in steps of 0.05, recorded (a `run.Run`): its weak
  bond is found over threshold at eps = 0.25, the fifth event, after which the open chain
  carries nothing and the run stops (stress drop).
* :func:`small_sweep`: a two-point sweep directory (two matrix thresholds of one generated
  ``N_M = 144`` network, a coarse protocol to eps = 0.3), opened and not yet run.

Examples:
    >>> from dnet_jax.toy import one_bond, ring, double_network
    >>> one_bond().n_bonds, ring().n_bonds
    (1, 3)
    >>> double_network().n_nodes        # N_M = 400 matrix nodes, 44 of them sacrificial too
    400
"""

from __future__ import annotations

import os

import numpy as np

from .network import Network, make_network

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
NETWORK_FILES = {"double": os.path.join(DATA, "double_400_seed11.h5"),
                 "single-s": os.path.join(DATA, "single-s_400_seed11.h5")}
"""The stored networks' files, by `generate.NetworkSpec.network` type."""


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


def double_network() -> Network:
    """The stored double network: ``N_M = 400``, ``M = 3`` (``N_S = 44``), ``mu_s = 1``,
    ``lam_s = 0.5``, ``mu_m = 0.2``, ``lam_m = 3``, seed 11, box side 6.6; as
    ``generate.double_network(seed=11, n_matrix=400)`` makes it (float64).

    Examples:
        >>> import numpy as np
        >>> net = double_network()
        >>> n_s, n_m = (int(((net.kind == k) & net.active).sum()) for k in (0, 1))
        >>> n_s, n_m, float(net.box[0, 0])       # sacrificial and matrix bonds; box side
        (118, 1039, 6.6332495807108)
    """
    from .io import load_network

    return load_network(NETWORK_FILES["double"])[0]


def sacrificial_network() -> Network:
    """The stored single sacrificial network (the paper's M = 0) of the same box and seed as
    :func:`double_network`: its 44 sacrificial nodes and their bonds.

    Examples:
        >>> net = sacrificial_network()
        >>> net.n_nodes, net.n_bonds
        (44, 118)
    """
    from .io import load_network

    return load_network(NETWORK_FILES["single-s"])[0]


def small_sweep(out_dir: str) -> dict:
    """Open (`sweep.open_sweep`) a two-point sweep in ``out_dir``: ``lam_m = 2`` and ``3`` on
    one generated double network (``N_M = 144``, ``M = 3``: ``N_S = 16``; seed 0; both points
    share its packing), stretched in steps of 0.05 to eps = 0.3. Returns the manifest (its
    ``protocol`` and ``points``); nothing is run or generated yet.

    Examples:
        >>> import os, tempfile
        >>> manifest = small_sweep(os.path.join(tempfile.mkdtemp(), "sweep"))
        >>> [spec["lam_m"] for spec in manifest["points"].values()], manifest["protocol"]["d_eps"]
        ([2.0, 3.0], 0.05)
    """
    from .io import spec_dict
    from .scenes import StretchProtocol
    from .sweep.grid import grid_points, open_sweep

    points = grid_points({"lam_m": [2.0, 3.0]}, [0], base={"n_matrix": 144})
    return open_sweep(out_dir, spec_dict(StretchProtocol(d_eps=0.05, max_strain=0.3)), points)


def ring_run():
    """:func:`ring` stretched by the strict protocol in steps of 0.05 (to at most eps = 0.5),
    recorded in memory (`run.Recorder`): a `run.Run` whose stress peaks at eps = 0.2 and
    whose one break (the weak bond, found over threshold at 0.25, event 4) ends the load and
    the run.

    Examples:
        >>> run = ring_run()
        >>> run.n_events, run.breaks["bond"].tolist(), run.breaks["event"].tolist()
        (5, [1], [4])
    """
    from .records.run import Recorder
    from .scenes import StretchProtocol, stretch

    net, protocol = ring(), StretchProtocol(d_eps=0.05, max_strain=0.5)
    recorder = Recorder(net, protocol)
    stretch(net, protocol, callback=recorder)
    return recorder.run()
