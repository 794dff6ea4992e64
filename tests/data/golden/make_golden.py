"""Write the reference outputs of ``dnet modulus``, ``dnet stretch`` and ``dnet propagator`` on
the stored test networks that tests/test_cli.py compares against (issue 11: the layout's
refactoring changes no output).

The stored files were written by the code as it stood before the refactoring (commit 87f67ce),
with the suite's XLA flag, on a 2-core AMD EPYC; the code after it (commit 4294dc5 and later)
gives the same outputs bit for bit there (every field but wall times, output paths and the
summary's renamed and added columns). Run from a checkout of the commit to record:

    export XLA_FLAGS=--xla_cpu_use_fusion_emitters=false
    PYTHONPATH=. python tests/data/golden/make_golden.py [command ...]

Since dnet_jax 0.3.0 the stored networks are numbered along a Morton curve; tests/test_cli.py
maps the older stretch golden into that numbering (the same run, to 1e-12). The propagator's
golden was recorded again then (``make_golden.py propagator``, commit after 1d54079): its
seeded draw of origin bonds picks by index, so the new numbering draws other origins; with the
old origins mapped, the new code gives the old maps to 1.7e-16.
"""

import contextlib
import io
import json
import os
import sys
import tempfile

import h5py
import jax
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
NET = os.path.join(HERE, "..", "..", "..", "dnet_jax", "data", "double_400_seed11.h5")
SINGLE = os.path.join(HERE, "..", "..", "..", "dnet_jax", "data", "single-s_400_seed11.h5")
COMMANDS = {  # the arguments test_cli.py uses
    "modulus": ["modulus", NET],
    "modulus_single": ["modulus", SINGLE],
    "stretch": ["stretch", NET, "--d-eps", "5e-3", "--max-strain", "0.5", "--no-plots"],
    "propagator": ["propagator", NET, "--n-origins", "5", "--half-width", "3"],
}
DROP = {"wall_s", "command_wall_s", "output", "plots"}


def datasets(path, skip=("wall_s",)):
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda n, o: out.__setitem__(n, o[()])
                     if isinstance(o, h5py.Dataset) and n.split("/")[-1] not in skip else None)
    return out


def main():
    jax.config.update("jax_enable_x64", True)
    from dnet_jax.cli import main as dnet
    only = sys.argv[1:] or list(COMMANDS)
    path = os.path.join(HERE, "cli_outputs.json")
    rows = {}
    if os.path.exists(path) and only != list(COMMANDS):
        with open(path) as f:
            rows = json.load(f)
    with tempfile.TemporaryDirectory() as tmp:
        for name, args in COMMANDS.items():
            if name not in only:
                continue
            out = os.path.join(tmp, f"{name}.h5")
            extra = ["-o", out] if name in ("stretch", "propagator") else []
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                assert dnet(args + extra + ["--json"]) == 0, name
            rows[name] = {k: v for k, v in json.loads(buf.getvalue()).items() if k not in DROP}
            if extra:
                np.savez_compressed(os.path.join(HERE, f"{name}.npz"), **{
                    k.replace("/", "."): v for k, v in datasets(out).items()})
    with open(path, "w") as f:
        json.dump(rows, f, indent=1, sort_keys=True)


if __name__ == "__main__":
    sys.exit(main())
