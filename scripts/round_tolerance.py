"""What a cascade round's force tolerance buys: FIRE steps and ``strain / lam`` against tolerance.

From a run file's newest checkpoint (a relaxed state; the file is only read), breaks the most
strained bond, relaxes to each tolerance in ``--tols`` from the same start, prints the steps
and the three largest ``strain / lam`` at each, and goes on from the tightest but one: what the
coarse first pass of `breaking.quasistatic_cascade` (``coarse_tol``) saves and how far its
``strain / lam`` lies from the fully relaxed one (the margin it needs).

    python scripts/round_tolerance.py out/paper_size/d320_seed0.h5 [--rounds 3]
        [--tols 1e-4 1e-5 1e-6 1e-7]
"""

from __future__ import annotations

import argparse

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", help="run file (.h5)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--tols", type=float, nargs="+", default=[1e-4, 1e-5, 1e-6, 1e-7])
    args = ap.parse_args(argv)
    import dataclasses

    from dnet_jax.breaking.rules import load_ratio
    from dnet_jax.minimise.fire import relax
    from dnet_jax.records.runfile import read_run
    from dnet_jax.records.runfile.resuming import protocol_of
    from dnet_jax.scenes import StretchProtocol

    run = read_run(args.run)
    protocol = protocol_of(run, StretchProtocol)
    cp = run["checkpoint"]
    net = run["network"].with_intact(jnp.asarray(cp["intact"]))
    s = jnp.asarray(cp["positions"])
    box = protocol.loading.box(net.box, float(np.ravel(cp["eps"])[0]))
    fire = protocol.fire          # the run's FIRE settings, each tolerance in turn
    tols = sorted(args.tols, reverse=True)
    fns = {t: jax.jit(lambda n, b, x, t=t: relax(n, b, x, dataclasses.replace(fire, force_tol=t)))
           for t in tols}
    for _ in range(args.rounds):
        q = load_ratio(net, s, box)
        b = int(jnp.argmax(q))
        print(f"break bond {b} at strain/lam {float(q[b]):.8f}"
              + ("" if float(q[b]) > 1 else " (below its threshold: a round as if it had "
                 "crossed; the checkpoint's state has none over)"))
        net = net.with_intact(net.intact.at[b].set(False))
        out = {}
        for t in tols:
            r = fns[t](net, box, s)
            top = np.sort(np.asarray(load_ratio(net, r.positions, box)))[-3:][::-1]
            out[t] = r
            print(f"  force_tol {t:g}: {int(r.steps)} FIRE steps, largest strain/lam "
                  f"{np.array2string(top, precision=8)}")
        s = out[tols[-2] if len(tols) > 1 else tols[-1]].positions
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
