"""The dnet command line, run in-process."""

import json
import os
import shutil

import numpy as np
import pytest

from dnet_jax.cli import main

from conftest import DATA, NETWORK_FILES

GOLDEN = os.path.join(DATA, "golden")
WORK = {"fire_steps", "relaxations", "cg_iterations.full", "cg_iterations.S", "cg_iterations.M"}
RENAMED = {"all_converged": "converged"}


def _flat(row, pre=""):
    out = {}
    for k, v in row.items():
        out.update(_flat(v, f"{pre}{k}.") if isinstance(v, dict) else {pre + k: v})
    return out


def _close(name, got, want):
    if isinstance(want, (bool, str)) or want is None:
        assert got == want, name
    elif name in WORK:  # solver work: exact here, within 1 % where another CPU rounds
        assert abs(got - want) <= 0.01 * abs(want), (name, got, want)
    else:
        # the warm start's velocity is a difference quotient of positions over d_eps = 5e-3:
        # a round-off change of 1e-15 in a position (the analytic spring forces that replaced
        # jax.grad's for FIRE did that) moves it by 1e-13 absolute; every other float to 1e-12
        atol = 1e-12 if name.endswith("velocity") else 1e-300
        # a residual force at an equilibrium is round-off (~1e-16): absolute, 1e-14
        atol = 1e-14 if name.endswith("rms_force") else atol
        if name.endswith("positions"):
            # the golden files predate fixed bond images, and stored positions wrapped into
            # the cell: the same state, up to whole cells
            d = np.asarray(got, float) - np.asarray(want, float)
            got = np.asarray(want, float) + (d - np.round(d))
        np.testing.assert_allclose(np.asarray(got, float), np.asarray(want, float), rtol=1e-12,
                                   atol=atol, err_msg=name)
        if isinstance(want, int):
            assert got == want, name


def _matches_golden(command, row, h5=None):
    """``row`` (a command's --json output) and its output file ``h5`` equal the reference that
    tests/data/golden/make_golden.py recorded with the code before the layout's refactoring
    (bit for bit on the machine that made them): every recorded field (columns renamed since
    under their new names), floats to 1e-12 relative, integers and flags exactly, solver work
    counts to 1 % (another CPU rounds differently, which can move a stopping test by a step)."""
    with open(os.path.join(GOLDEN, "cli_outputs.json")) as f:
        want = _flat(json.load(f)[command])
    got = _flat(row)
    if "broken_at_end" in want:
        got["broken_at_end"] = [got["broken_sacrificial"], got["broken_matrix"]]
    for k, v in want.items():
        _close(k, got[RENAMED.get(k, k)], v)
    if h5 is not None:
        import h5py
        ref = _renumbered(np.load(os.path.join(GOLDEN, f"{command}.npz")))
        with h5py.File(h5, "r") as f:
            for k, v in ref.items():
                _close(k, f[k.replace(".", "/")][()].tolist(), v.tolist())
    return len(want)


def _renumbered(ref) -> dict:
    """A golden run file's datasets in the numbering the network is read in now: the golden
    files predate the Morton numbering (dnet_jax 0.3.0), which renumbers the stored network's
    nodes and bonds when it is read (`io.in_spatial_order`), so every node array is taken in
    the new node order, every bond array in the new bond order, and bond and node indices
    mapped. Nothing else changes: the comparison is that the renumbered network gives the
    same run, to the same 1e-12."""
    from types import SimpleNamespace

    from dnet_jax.topology import BOND_FIELDS, NODE_FIELDS, spatial_order

    out = {k: ref[k] for k in ref.files}
    if "network.positions" not in out:
        return out
    old = SimpleNamespace(**{k.split(".", 1)[1]: v for k, v in out.items()
                             if k.startswith("network.")})
    nodes, bonds = spatial_order(old)
    n, b = len(nodes), len(bonds)
    rank, bond_rank = np.empty_like(nodes), np.empty_like(bonds)
    rank[nodes], bond_rank[bonds] = np.arange(n), np.arange(b)
    for k, v in out.items():
        field = k.rsplit(".", 1)[-1]
        if k == "network.bonds":
            out[k] = rank[v[bonds]].astype(v.dtype)
        elif k == "breaks.bond":
            out[k] = bond_rank[v].astype(v.dtype)
        elif v.shape[:1] == (n,) and (field in NODE_FIELDS or field in ("velocity",)):
            out[k] = v[nodes]
        elif v.shape[:1] == (b,) and (field in BOND_FIELDS or field == "break_ratio"):
            out[k] = v[bonds]
    if "breaks.bond" in out:  # an event's breaks are listed by bond index (runfile.new_breaks)
        order = np.lexsort((out["breaks.bond"], out["breaks.event"]))
        for k in [k for k in out if k.startswith("breaks.")]:
            out[k] = out[k][order]
    return out


def _json(capsys):
    out = capsys.readouterr().out
    lines = [l for l in out.splitlines() if l.strip()]
    assert len(lines) == 1, out  # --json prints exactly one object on stdout
    return json.loads(lines[0])


@pytest.fixture(scope="module")
def net_file(tmp_path_factory):
    """The stored test network (what ``dnet generate --n-matrix 400 --M 3 --seed 11`` writes;
    test_determinism.py runs that command)."""
    p = tmp_path_factory.mktemp("cli") / "net.h5"
    shutil.copy(NETWORK_FILES["double"], p)
    return p


def test_info_and_modulus_json(net_file, capsys):
    capsys.readouterr()
    assert main(["info", str(net_file), "--json"]) == 0
    info = _json(capsys)
    assert info["nodes"] == 400 and info["n_nodes_s"] == 44
    for k in ("z_s", "z_m", "rattlers_s", "rattlers_m", "box", "M_effective"):
        assert k in info
    assert main(["modulus", str(net_file), "--json"]) == 0
    mod = _json(capsys)
    assert abs(mod["G_D"] - mod["G_S"] - mod["G_M"]) < 1e-12
    assert mod["G_D/G_S"] > 1 and mod["G_D/G_M"] > 1
    assert _matches_golden("modulus", mod) >= 14


def test_convert_round_trip_and_single_network_modulus(net_file, tmp_path, capsys):
    b = tmp_path / "net.bin"
    h = tmp_path / "back.h5"
    assert main(["convert", str(net_file), str(b)]) == 0
    assert main(["convert", str(b), str(h)]) == 0
    assert main(["convert", str(h), str(tmp_path / "net.data")]) == 0
    capsys.readouterr()
    assert main(["modulus", str(net_file), "--json"]) == 0
    a = _json(capsys)
    assert main(["modulus", str(h), "--json"]) == 0
    c = _json(capsys)
    assert abs(a["G_D"] - c["G_D"]) < 1e-10 * a["G_D"]
    capsys.readouterr()
    assert main(["modulus", NETWORK_FILES["single-s"], "--json"]) == 0
    single = _json(capsys)
    assert set(single) >= {"G"} and "G_D" not in single
    assert _matches_golden("modulus_single", single) >= 4


@pytest.mark.parametrize("args, word", [
    (["--M", "1"], "M must"), (["--M", "0.5"], "M must"), (["--mu-m", "-1"], "mu_m"),
    (["--lam-m", "0"], "lam_m"), (["--mu-s", "nan"], "--mu-s"), (["--n-matrix", "50"], "n_matrix"),
    (["--n-matrix", "abc"], "--n-matrix"), (["--phi-m", "0.5"], "phi_m"),
    # found only while generating (30 s): no half-written file either
    pytest.param(["--z-m", "9"], None, marks=pytest.mark.slow),
])
def test_bad_arguments_exit_2_without_output(tmp_path, capsys, args, word):
    out = tmp_path / "x.h5"
    rc = main(["generate", "--n-matrix", "400", *args, "-o", str(out)] if "--n-matrix" not in args
              else ["generate", *args, "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("dnet: error:")
    if word:
        assert word in err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_missing_or_foreign_input(tmp_path, capsys):
    assert main(["info", str(tmp_path / "nope.h5")]) == 2
    (tmp_path / "x.txt").write_text("x")
    assert main(["modulus", str(tmp_path / "x.txt")]) == 2
    assert main(["convert", str(tmp_path / "x.txt"), str(tmp_path / "y.h5")]) == 2
    assert not (tmp_path / "y.h5").exists()


def test_unwritable_output_and_unresumable_run_exit_2_before_any_work(net_file, tmp_path,
                                                                      capsys):
    """A missing or unwritable output directory, an output that is a directory, and a
    --resume file that is not a run file: one line naming the path, exit 2, no progress bar,
    nothing written."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    cases = [(["generate", "--n-matrix", "400", "-o", str(tmp_path / "nodir" / "n.h5")],
              "does not exist"),
             (["stretch", str(net_file), "-o", str(tmp_path / "nodir" / "r.h5")],
              "does not exist"),
             (["convert", str(net_file), str(tmp_path / "nodir" / "n.bin")], "does not exist"),
             (["plot", str(net_file), "-o", str(tmp_path)], "is a directory")]
    if os.geteuid() != 0:  # root writes anywhere
        cases.append((["generate", "--n-matrix", "400", "-o", str(ro / "n.h5")],
                      "not writable"))
    junk = tmp_path / "junk.h5"
    junk.write_text("not a run file")
    cases.append((["stretch", "--resume", str(junk), "--no-plots"], "not a readable run file"))
    for args, word in cases:
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and err.startswith("dnet: error:"), err
        assert word in err and "eps 0.000" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.h5", "ro"]
    ro.chmod(0o700)


def test_modulus_of_a_loaded_off_equilibrium_binv2(net_file, tmp_path, capsys):
    """A BinV2 network whose nodes are displaced from equilibrium is relaxed (FIRE + Newton)
    before the linear response; the modulus equals that of the original network."""

    from dnet_jax import io
    net, _ = io.load_network(str(net_file))
    rng = np.random.default_rng(0)
    moved = net.positions + 1e-3 * rng.standard_normal(net.positions.shape) / float(net.box[0, 0])
    import equinox as eqx
    p = tmp_path / "moved.bin"
    io.write_binv2(str(p), eqx.tree_at(lambda n: n.positions, net, moved))
    capsys.readouterr()
    assert main(["modulus", str(p), "--json"]) == 0
    a = _json(capsys)
    assert a["pre_relaxed"] and a["pre_relax_converged"] and a["rms_force"] < 1e-10
    assert main(["modulus", str(net_file), "--json"]) == 0
    b = _json(capsys)
    assert abs(a["G_D"] / b["G_D"] - 1) < 1e-8


def _ok_json(capsys, args):
    """Run ``dnet ARGS --json``, check the exit status, return the printed object."""
    capsys.readouterr()
    assert main(args + ["--json"]) == 0
    return _json(capsys)


def test_stretch_json_plots_and_resume(net_file, tmp_path, capsys):
    run = tmp_path / "run.h5"
    out = _ok_json(capsys, ["stretch", str(net_file), "--d-eps", "5e-3", "--max-strain", "0.5",
                            "-o", str(run)])
    for k in ("eps_star", "sigma_star", "G", "f", "first_break_strain", "percolates_peak",
              "broken_sacrificial", "broken_matrix", "wall_s", "relaxations", "fire_steps"):
        assert k in out
    assert out["converged"] and out["events"] >= 100
    assert out["d_eps"] == 5e-3 and out["max_strain"] == 0.5  # the protocol's columns
    # the network file's generation spec names the run (dnet info RUN showed network None)
    assert out["network"] == "double" and out["seed"] == 11 and out["n_matrix"] == 400
    assert _matches_golden("stretch", out, run) >= 15
    for p in out["plots"]:
        assert (tmp_path / p.split("/")[-1]).exists()
    # a finished run resumes to itself
    assert main(["stretch", "--resume", str(run), "--json", "--no-plots"]) == 0
    again = _json(capsys)
    assert again["events"] == out["events"] and again["eps_star"] == out["eps_star"]
    assert main(["stretch", "--d-eps", "-1", "-o", str(tmp_path / "bad.h5")]) == 2
    assert not (tmp_path / "bad.h5").exists()
    _stretch_on_a_full_disk(net_file, tmp_path, capsys)


def _stretch_on_a_full_disk(net_file, tmp_path, capsys):
    """No room for the run file to grow past its first event (a file-size limit, as on a
    full disk): one line naming the file, exit 2, and the file (if it was created) is a
    readable run file. (The resume from such a file: test_runfile.)"""
    import resource
    import signal

    from dnet_jax import io
    from dnet_jax.records import runfile
    from dnet_jax.scenes import StretchProtocol
    header = tmp_path / "header.h5"
    runfile.RunWriter(str(header), io.load_network(str(net_file))[0], StretchProtocol()).close()
    full = tmp_path / "full_disk.h5"
    limits = resource.getrlimit(resource.RLIMIT_FSIZE)
    handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    capsys.readouterr()
    try:
        resource.setrlimit(resource.RLIMIT_FSIZE,
                           (header.stat().st_size + runfile.ROOM - 1, limits[1]))
        rc = main(["stretch", str(net_file), "--d-eps", "5e-3", "--max-strain", "0.5",
                   "--no-plots", "-o", str(full)])
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, limits)
        signal.signal(signal.SIGXFSZ, handler)
    err = capsys.readouterr().err  # (the progress bar, then the error)
    assert rc == 2 and "Traceback" not in err and err.count("dnet: error") == 1, err
    assert err.strip().splitlines()[-1].startswith(f"dnet: error: {full}: "), err
    assert not full.exists() or runfile.run_status(str(full)) in ("todo", "partial")


def test_stretch_preset_options_and_snapshots(net_file, tmp_path, capsys):
    """A preset with an override, a requested snapshot; the file records the settings used.
    Bad combinations exit with status 2 and write nothing."""
    from dnet_jax.records import runfile
    run = tmp_path / "fast.h5"
    capsys.readouterr()
    assert main(["stretch", str(net_file), "--preset", "fast", "--d-eps", "5e-3",
                 "--max-strain", "0.3", "--snapshot-strain", "0.1", "-o", str(run),
                 "--json"]) == 0
    out = _json(capsys)
    assert out["converged"] and any(p.endswith("_eps_0.1.png") for p in out["plots"])
    r = runfile.read_run(str(run))
    assert r["protocol"]["max_skip"] == 50 and r["protocol"]["d_eps"] == 5e-3
    assert r["protocol"]["root_method"] == "secant" and r["dtype"] == "float64"
    assert r["snapshots"]["eps_0.1"]["eps"] >= 0.1
    bad = tmp_path / "bad.h5"
    for args in (["--dtype", "float32"],                       # root_tol 1e-8 below float32
                 ["--snapshot-strain", "5", "--max-strain", "1"],
                 ["--preset", "fastest"], ["--max-skip", "0"]):
        assert main(["stretch", str(net_file), "-o", str(bad)] + args) == 2, args
        assert not bad.exists()
    assert main(["stretch", "--resume", str(run), "--preset", "fast"]) == 2
    err = capsys.readouterr().err
    assert "root_tol" in err and "--resume" in err


@pytest.mark.slow
def test_stretch_on_the_newton_engine(net_file, tmp_path, capsys):
    """--minimiser newton --locate every (the acceptance check's combination): the settings
    are saved, the summary counts the sparse work; newton with float32 exits 2, writing
    nothing."""
    from dnet_jax.records import runfile
    run = tmp_path / "newton.h5"
    capsys.readouterr()
    assert main(["stretch", str(net_file), "--minimiser", "newton", "--locate", "every",
                 "--d-eps", "5e-3", "--max-strain", "0.3", "--no-plots", "-o", str(run),
                 "--json"]) == 0
    out = _json(capsys)
    assert out["converged"] and out["solves"] > 0 and out["factorizations"] > 0
    r = runfile.read_run(str(run))
    assert r["protocol"]["minimiser"] == "newton" and r["protocol"]["locate"] == "every"
    assert r["events"]["solves"].sum() == out["solves"]
    bad = tmp_path / "bad.h5"
    assert main(["stretch", str(net_file), "--preset", "newton", "--dtype", "float32",
                 "--force-tol", "1e-5", "--root-tol", "1e-5", "-o", str(bad)]) == 2
    assert not bad.exists() and "float64" in capsys.readouterr().err


def test_propagator_command(net_file, tmp_path, capsys):
    import h5py
    out = tmp_path / "prop.h5"
    res = _ok_json(capsys, ["propagator", str(net_file), "--n-origins", "5", "--half-width", "3",
                            "-o", str(out)])
    assert res["x"] == [-3, -2, -1, 0, 1, 2, 3] and res["n_origins"] == 5 and res["converged"]
    for k in ("dsigma_sb", "dsigma_yy", "dsigma_sb_sem", "dsigma_yy_sem"):
        assert len(res[k]) == 7
    with h5py.File(out, "r") as f:
        assert f.attrs["schema"] == "dnet_jax.propagator/1"
        assert f["dsigma_sb"].shape == (7, 7) and f["origins"].shape == (5,)
        np.testing.assert_allclose(f["dsigma_sb_profile"][()], res["dsigma_sb"])
    assert _matches_golden("propagator", res, out) >= 7
    bad = tmp_path / "bad.h5"
    assert main(["propagator", str(net_file), "--eps0", "1", "-o", str(bad)]) == 2
    assert not bad.exists()


def test_every_option_says_what_it_is_and_a_missing_sweep_file_is_one_line(tmp_path, capsys):
    """``dnet generate --help`` and ``dnet stretch --help``: every option has a help text (the
    network parameters, seed, dtype, plots and output among them); a sweep file that does not
    exist is one line naming it, exit 2."""
    from dnet_jax.cli import build_parser

    parser = build_parser()
    subs = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name in ("generate", "stretch"):
        bare = [a.option_strings for a in subs.choices[name]._actions
                if a.option_strings and not a.help and "-h" not in a.option_strings]
        assert bare == [], (name, bare)
    capsys.readouterr()
    assert main(["sweep", str(tmp_path / "missing.toml"), "-o", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.toml: no such sweep file" in err[0]
    binary = tmp_path / "image.png"           # (the fuzz found a binary file given as one)
    binary.write_bytes(b"\x89PNG\r\n\x1a\n")
    assert main(["sweep", str(binary), "-o", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a TOML sweep file" in err[0]


def test_stretch_refuses_to_overwrite_a_run_file_unless_asked(tmp_path, capsys):
    """``-o`` on an existing file is refused (exit 2, one line, the file untouched) unless
    ``--overwrite``; ``--resume`` is the way to continue it."""
    from dnet_jax import io, toy

    net = tmp_path / "ring.h5"
    io.save_network(str(net), toy.ring())
    run = tmp_path / "run.h5"
    args = ["stretch", str(net), "-o", str(run), "--d-eps", "0.05", "--max-strain", "0.5",
            "--no-plots"]
    assert main(args) == 0
    before = run.read_bytes()
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists; give --overwrite" in err[0]
    assert run.read_bytes() == before
    assert main(args + ["--overwrite"]) == 0
    # every command that writes a file: generate, convert, plot, propagator
    existing = tmp_path / "existing"
    for cmd, out in ((["generate", "--n-matrix", "400"], "x.h5"), (["convert", str(net)], "x.bin"),
                     (["plot", str(net)], "x.png"), (["propagator", str(net)], "x.h5")):
        target = existing.with_name(out)
        target.write_bytes(b"keep")
        argv = cmd + ([str(target)] if cmd[0] == "convert" else ["-o", str(target)])
        capsys.readouterr()
        assert main(argv) == 2, cmd
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "exists; give --overwrite" in err[0], (cmd, err)
        assert target.read_bytes() == b"keep"
    assert main(["convert", str(net), str(existing.with_name("x.bin")), "--overwrite"]) == 0


def test_help_and_info_import_no_jax(net_file, tmp_path):
    """``dnet --help``, ``dnet info NET.h5`` and ``dnet info SWEEP`` import neither JAX nor
    jax-md (``jax_md._nn`` pulls in e3nn-jax: 5 s of every command's start before); each runs
    in a fresh interpreter, where nothing else has imported them."""
    import subprocess
    import sys

    from dnet_jax.sweep import grid_points, open_sweep

    sweep = tmp_path / "sweep"
    open_sweep(str(sweep), {"d_eps": 1e-3}, grid_points({"mu_m": [0.2]}, [0],
                                                        base={"n_matrix": 400}))
    probe = ("import sys, runpy; sys.argv = ['dnet'] + sys.argv[1:]\n"
             "try:\n    runpy.run_module('dnet_jax.cli', run_name='__main__')\n"
             "except SystemExit as e:\n    code = e.code\n"
             "heavy = sorted(m for m in ('jax', 'jax_md', 'jax_md._nn', 'equinox') "
             "if m in sys.modules)\n"
             "print('HEAVY', heavy, code)")
    for args in (["--help"], ["info", str(net_file)], ["info", str(sweep)]):
        out = subprocess.run([sys.executable, "-c", probe, *args], capture_output=True,
                             text=True, check=True).stdout
        assert out.strip().splitlines()[-1] == "HEAVY [] 0", (args, out[-300:])


def test_plot_of_a_run_writes_the_one_file_named(tmp_path, capsys):
    """``dnet plot RUN -o x.png`` writes x.png (one sheet: curve, cascades, snapshots) and no
    other file; a snapshot figure's reference-box panel is as wide as it is high even where the
    strained box is a sliver (`plot.snapshot`)."""
    import matplotlib

    matplotlib.use("Agg")
    from dnet_jax import io, plot, toy
    from dnet_jax.loading import loading_of
    from dnet_jax.records.run import load_run

    net = tmp_path / "ring.h5"
    io.save_network(str(net), toy.ring())
    run = tmp_path / "run.h5"
    assert main(["stretch", str(net), "-o", str(run), "--d-eps", "0.05", "--max-strain", "0.5",
                 "--no-plots"]) == 0
    before = set(os.listdir(tmp_path))
    assert main(["plot", str(run), "-o", str(tmp_path / "x.png")]) == 0
    assert set(os.listdir(tmp_path)) - before == {"x.png"}
    r = load_run(str(run))
    snap = dict(r.snapshots["end"], eps=1.8)    # drawn as if at eps = 1.8: box 0.37 x 2.8
    strained, reference = plot.snapshot(r.network, snap, loading_of(r.protocol))
    reference.figure.canvas.draw()
    w, h = reference.get_window_extent().width, reference.get_window_extent().height
    assert 0.8 < w / h < 1.25, (w, h)
    assert strained.get_window_extent().width > 0.1 * w


def test_every_module_is_an_attribute_after_import_dnet_jax():
    """The packages load lazily (`dnet_jax._lazy`) but every module stays reachable by
    attribute from ``import dnet_jax`` alone (``dn.analysis.damage``, as when the packages
    imported everything), and a name never turns into the module that shares it
    (``runfile.resume`` is the function, also after its module was imported). Two functions
    are named as their modules on purpose: ``scenes.stretch`` and ``scenes.advance``."""
    import subprocess
    import sys

    probe = (
        "import importlib, pkgutil, dnet_jax as dn, types\n"
        "names = [m.name for m in pkgutil.walk_packages(dn.__path__, 'dnet_jax.')\n"
        "         if not m.name.endswith('__main__')]\n"
        "missing = []\n"
        "for name in names:\n"
        "    obj = dn\n"
        "    for part in name.split('.')[1:]:\n"
        "        obj = getattr(obj, part, None)\n"
        "    if name in ('dnet_jax.scenes.stretch', 'dnet_jax.scenes.advance'):\n"
        "        ok = callable(obj)\n"
        "    else:\n"
        "        ok = isinstance(obj, types.ModuleType) and obj.__name__ == name\n"
        "    if not ok:\n"
        "        missing.append(name)\n"
        "from dnet_jax.records import runfile\n"
        "import dnet_jax.records.runfile.resuming\n"
        "print(len(names), missing, callable(runfile.resume) and runfile.resume.__name__)")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True).stdout.strip().splitlines()[-1]
    count, rest = out.split(" ", 1)
    assert int(count) > 60 and rest == "[] resume", out


def test_propagator_is_the_same_on_the_renumbered_network():
    """The propagator golden was recorded again with the Morton numbering (its seeded origin
    draw goes by index, so it draws other origins). The one recorded before it, on the file's
    numbering (tests/data/golden/propagator_file_order.npz, from commit 30030bb), is given back
    by the renumbered network from the same origins, mapped: to 1e-12 (measured 1.7e-16)."""
    from types import SimpleNamespace

    from dnet_jax.io import load_network
    from dnet_jax.response.propagator import PropagatorSettings, propagator
    from dnet_jax.topology import spatial_order

    old = np.load(os.path.join(GOLDEN, "propagator_file_order.npz"))
    ref = np.load(os.path.join(GOLDEN, "stretch.npz"))   # holds the file-order network
    net0 = SimpleNamespace(**{k.split(".", 1)[1]: ref[k] for k in ref.files
                              if k.startswith("network.")})
    bond_rank = np.empty(len(ref["network.l0"]), int)
    bond_rank[spatial_order(net0)[1]] = np.arange(len(bond_rank))
    net, _ = load_network(NETWORK_FILES["double"])
    out = propagator(net, PropagatorSettings(n_origins=5, half_width=3),
                     origins=bond_rank[old["origins"]])
    for k in ("dsigma_sb", "dsigma_yy", "dsigma_sb_sem", "dsigma_yy_sem"):
        np.testing.assert_allclose(out[k], old[k], rtol=0, atol=1e-12, err_msg=k)
