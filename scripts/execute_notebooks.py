"""Execute the notebooks headless in a Jupyter kernel (no ``jupyter nbconvert`` needed: the test
extra's nbclient runs them) and keep the executed copies, outputs and figures included, under
``out/notebooks/`` (``--docs``: refresh the committed copies in ``docs/notebooks/`` that the
docs show; ``tests/test_notebooks.py`` runs the same notebooks at N_M = 400 without keeping
them).

    pip install -e ".[test]"      # nbclient, nbformat, ipykernel
    python scripts/execute_notebooks.py                      # every notebook -> out/notebooks
    python scripts/execute_notebooks.py quickstart --env DNET_N_MATRIX=400
    python scripts/execute_notebooks.py --docs               # refresh docs/notebooks/

Each notebook runs in a fresh temporary directory (the sweep notebook writes its sweep there);
``--env NAME=VALUE`` sets the environment variables the notebooks read (``DNET_N_MATRIX``,
``DNET_SEEDS``, ``DNET_WORKERS``, ``DNET_SWEEP_DIR``). The executed copy is written
atomically; a cell that raises stops the script with exit status 1 and writes nothing.
"""

import argparse
import os
import pathlib
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    import nbformat
    from nbclient import NotebookClient

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("names", nargs="*", help="notebook names (default: all)")
    ap.add_argument("--env", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("-o", "--output", default=str(ROOT / "out" / "notebooks"),
                    help="where the executed copies go (default out/notebooks)")
    ap.add_argument("--docs", action="store_true",
                    help="write them to docs/notebooks/, the committed copies the docs show")
    args = ap.parse_args(argv)
    if args.docs:
        args.output = str(ROOT / "docs" / "notebooks")
    paths = sorted((ROOT / "notebooks").glob("*.ipynb"))
    if args.names:
        paths = [p for p in paths if p.stem in args.names]
        missing = set(args.names) - {p.stem for p in paths}
        if missing:
            print(f"error: no notebook named {sorted(missing)} in notebooks/", file=sys.stderr)
            return 2
    for item in args.env:
        name, sep, value = item.partition("=")
        if not sep or not name:
            print(f"error: --env takes NAME=VALUE, got {item!r}", file=sys.stderr)
            return 2
        os.environ[name] = value
    # figures as image outputs of their cells, as in Jupyter (not a window, not nothing)
    os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    out = pathlib.Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    sweep_dir = os.environ.get("DNET_SWEEP_DIR")  # given by the user, or one per notebook
    for path in paths:
        nb = nbformat.read(str(path), as_version=4)
        t = time.perf_counter()
        with tempfile.TemporaryDirectory() as cwd:
            os.environ["DNET_SWEEP_DIR"] = sweep_dir or os.path.join(cwd, "sweep")
            NotebookClient(nb, timeout=3600, kernel_name="python3",
                           resources={"metadata": {"path": cwd}}).execute()
        target = out / path.name
        tmp = target.with_suffix(".ipynb.tmp")
        nbformat.write(nb, str(tmp))
        os.replace(tmp, target)
        print(f"{target} ({time.perf_counter() - t:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
