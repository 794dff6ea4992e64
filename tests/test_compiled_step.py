"""The compiled FIRE step (`dnet_jax.native`, ``FireSettings(step="compiled")``) against jax-md's
FIRE (the reference), and the spatial numbering (`network.spatially_ordered`).

The compiled loop runs jax-md's FIRE step for step on the same analytic forces; only the order
of the sums differs, so each step's positions differ by round-off (1e-16 relative) and FIRE,
which is not chaotic away from states with two equilibria, ends within a few ulps times the
steps: the positions agree to 1e-12 and the step counts exactly on these smooth cases.
"""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax import energy, native
from dnet_jax.minimise import fire
from dnet_jax.network import bond_images, pad, spatially_ordered, stack

TOL = fire.FireSettings(force_tol=1e-10, step="xla")
needs_compiler = pytest.mark.skipif(native._compiler() is None,
                                    reason="no C++ compiler here: the compiled step cannot build")
COMPILED = fire.FireSettings(force_tol=1e-10, step="compiled")


@pytest.fixture(scope="module")
def loaded(double_net):
    """The stored double network at eps = 0.3 with 5 bonds broken: a relaxation of ~400 steps."""
    net = double_net.with_intact(double_net.intact.at[::23].set(False))
    return net, energy.strained_box(net.box, 0.3)


@needs_compiler
def test_compiled_library_builds_here():
    """Where there is a C++ compiler (CI and the project's machines), the kernels must build; a
    machine without one gets `NativeUnavailable` with the reason (tested below), and the
    tests of the compiled step are skipped there."""
    assert native.available(), native.reason()


@needs_compiler
def test_compiled_relaxation_is_jax_md_fire_to_round_off(loaded):
    net, box = loaded
    ref = fire.relax_jit(net, box, net.positions, TOL)
    out = fire.relax_jit(net, box, net.positions, COMPILED)
    assert bool(ref.converged) and bool(out.converged) and int(ref.steps) > 100
    assert int(out.steps) == int(ref.steps)
    np.testing.assert_allclose(out.positions, ref.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.energy, ref.energy, rtol=1e-12)
    assert float(out.rms_force) < 1e-10
    # two threads split the bond sweep; their sums add in a fixed order: the same minimum
    two = fire.relax_jit(net, box, net.positions,
                         fire.FireSettings(force_tol=1e-10, step="compiled", threads=2))
    np.testing.assert_allclose(two.positions, ref.positions, rtol=0, atol=1e-12)


@needs_compiler
def test_compiled_step_reports_what_it_did_not_reach(loaded):
    net, box = loaded
    capped = fire.FireSettings(force_tol=1e-10, max_steps=20, step="compiled")
    out = fire.relax_jit(net, box, net.positions, capped)
    assert not bool(out.converged) and int(out.steps) == 20
    ref = fire.relax_jit(net, box, net.positions,
                         fire.FireSettings(force_tol=1e-10, max_steps=20, step="xla"))
    np.testing.assert_allclose(out.positions, ref.positions, rtol=0, atol=1e-13)


@needs_compiler
def test_compiled_step_under_vmap_over_padded_networks(double_net, sacrificial_net):
    """A padded batch (padding nodes and bonds must neither move nor pull) relaxes as each
    network does alone."""
    nets = [double_net, sacrificial_net]
    batch = stack(nets)
    box = jax.vmap(lambda b: energy.strained_box(b, 0.05))(batch.box)
    run = jax.jit(jax.vmap(lambda n, b: fire.relax(n, b, None, COMPILED)))
    out = run(batch, box)
    for i, net in enumerate(nets):
        alone = fire.relax_jit(net, energy.strained_box(net.box, 0.05), None, TOL)
        n = net.n_nodes
        np.testing.assert_allclose(out.positions[i, :n], alone.positions, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(out.positions[i, n:], batch.positions[i, n:])
    assert bool(jnp.all(out.converged))


@needs_compiler
def test_compiled_forces_equal_the_package_forces(loaded):
    net, box = loaded
    s = net.positions + 1e-3 * jax.random.normal(jax.random.PRNGKey(0), net.positions.shape)
    want = energy.spring_forces(net, s, box)[0]
    got = native.spring_forces(s, box, net.bonds, bond_images(net), energy.spring_constants(net),
                               net.l0, net.node_valid)
    # each node sums ~6 pulls of order 0.1: round-off 1e-16, absolute
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    padded = pad(net, net.n_nodes + 3, net.n_bonds + 5)
    got = native.spring_forces(jnp.concatenate([s, jnp.zeros((3, 2))]), box, padded.bonds,
                               bond_images(padded), energy.spring_constants(padded),
                               padded.l0, padded.node_valid)
    np.testing.assert_allclose(got[:net.n_nodes], want, rtol=0, atol=1e-15)
    assert float(jnp.abs(got[net.n_nodes:]).max()) == 0.0


@needs_compiler
@pytest.mark.parametrize("held", [False, True])
def test_the_relaxation_pass_is_the_plain_one_bit_for_bit(loaded, held):
    """The forces a relaxation starts from (``fire_relax`` with no step and no scaling) are
    the plain pass over every bond (`native.spring_forces`) bit for bit, with broken bonds
    and held nodes: the same terms add in the same order. Two threads split the bonds in two
    and add the halves after: round-off."""
    net, box = loaded
    net = net.with_intact(net.intact.at[::7].set(False))     # 1 bond in 7 broken
    valid = net.node_valid.at[::5].set(False) if held else net.node_valid
    s = net.positions + 1e-3 * jax.random.normal(jax.random.PRNGKey(1), net.positions.shape)
    args = (box, net.bonds, bond_images(net), energy.spring_constants(net), net.l0, valid)
    plain = native.spring_forces(s, *args)
    consts = dict(force_scale=1.0, dt_start=1e-4, dt_max=4e-4, n_min=5, f_inc=1.1, f_dec=0.5,
                  alpha_start=0.1, f_alpha=0.99, tol=1e-10, max_steps=0)
    for threads in (1, 2):
        s_out, f, steps = native.fire_relax(s, *args, 1.0, threads=threads, **consts)
        assert int(steps) == 0
        np.testing.assert_array_equal(s_out, s)
        if threads == 1:
            np.testing.assert_array_equal(f, plain)
        else:      # each node's ~6 pulls of order 0.1 in another order
            np.testing.assert_allclose(f, plain, rtol=0, atol=1e-15)
        assert float(jnp.abs(jnp.where(valid[:, None], 0.0, f)).max()) == 0.0


@needs_compiler
def test_the_relaxation_pass_with_fractional_images_and_more_threads_than_bonds():
    """Images that are not whole cells, and more threads than bonds (empty chunks): the same
    forces as the plain pass either way."""
    from dnet_jax import toy

    ring = toy.ring()      # 3 bonds
    box = energy.strained_box(ring.box, 0.1)
    s = ring.positions + 1e-2 * jax.random.normal(jax.random.PRNGKey(2), ring.positions.shape)
    consts = dict(force_scale=1.0, dt_start=1e-4, dt_max=4e-4, n_min=5, f_inc=1.1, f_dec=0.5,
                  alpha_start=0.1, f_alpha=0.99, tol=1e-10, max_steps=0)
    for images in (bond_images(ring), bond_images(ring) + 0.25):
        args = (box, ring.bonds, images, energy.spring_constants(ring), ring.l0,
                ring.node_valid)
        plain = native.spring_forces(s, *args)
        assert float(jnp.abs(plain).max()) > 0
        for threads in (1, 4):
            f = native.fire_relax(s, *args, 1.0, threads=threads, **consts)[1]
            np.testing.assert_allclose(f, plain, rtol=0, atol=1e-15)


@needs_compiler
def test_bad_settings_are_refused_before_running(double_net):
    with pytest.raises(ValueError, match="step must be one of"):
        fire.FireSettings(step="fast")
    with pytest.raises(ValueError, match="threads must be an integer in"):
        fire.FireSettings(step="compiled", threads=0)
    net32 = double_net.astype(jnp.float32)
    with pytest.raises(ValueError, match="float64 only"):
        fire.relax(net32, net32.box, None, COMPILED)
    # the backend is not a physics setting: the flat (saved) form is the same
    assert COMPILED.flat() == TOL.flat()


@needs_compiler
def test_no_compiler_is_reported_with_its_reason(monkeypatch, tmp_path, capsys):
    """Without a compiler the compiled step is unavailable and says why; the default then runs
    jax-md's step, and ``dnet stretch`` says so in one line; asking for it is refused."""
    from dnet_jax import io, toy
    from dnet_jax.cli import main

    native.library()
    saved_state = dict(native._state)      # the library as built here
    monkeypatch.setattr(native, "_state", {})
    monkeypatch.setattr(native, "_compiler", lambda: None)
    monkeypatch.setenv("DNET_JAX_CACHE", str(tmp_path))
    with pytest.raises(native.NativeUnavailable, match="no C.. compiler found"):
        native.library()
    assert not native.available()
    assert fire.resolved_step(fire.FireSettings(), jnp.float64) == "xla"
    net = str(tmp_path / "ring.h5")
    io.save_network(net, toy.ring())
    common = ["--d-eps", "0.05", "--max-strain", "0.5", "--json", "--no-plots"]
    assert main(["stretch", net, "-o", str(tmp_path / "r.h5"), *common]) == 0
    err = capsys.readouterr().err
    assert "note: FIRE runs by jax-md's step" in err and "no C++ compiler" in err
    assert main(["stretch", net, "-o", str(tmp_path / "c.h5"), "--fire-step", "compiled",
                 *common]) == 2
    assert not (tmp_path / "c.h5").exists()
    # a run that ran compiled (as the file says) is refused here before it starts, and goes
    # on with --fire-step xla
    ran = str(tmp_path / "ran.h5")
    monkeypatch.setattr(native, "_state", saved_state)
    assert main(["stretch", net, "-o", ran, "--fire-step", "compiled", *common]) == 0
    monkeypatch.setattr(native, "_state", {})
    capsys.readouterr()
    assert main(["stretch", "--resume", ran, "--json", "--no-plots"]) == 2
    assert "resume with --fire-step xla" in capsys.readouterr().err
    assert main(["stretch", "--resume", ran, "--fire-step", "xla", "--json", "--no-plots"]) == 0
    jax.clear_caches()  # the programs traced here chose XLA: later tests must trace afresh


def test_spatial_numbering_is_the_same_network(double_net, sacrificial_net, tmp_path):
    """The stored networks are numbered along a Morton curve. Shuffled (a file in another
    order), renumbering gives them back exactly; the shuffled network has the same energy,
    stress and relaxed state (to round-off of the reordered sums); reading a shuffled file
    renumbers it and says so; a double network's sacrificial part stays its seed's single
    network, node for node and bond for bond."""
    from dnet_jax import io
    from dnet_jax.network import Network
    from dnet_jax.topology import is_spatially_ordered, renumber_arrays

    net = double_net
    assert is_spatially_ordered(net) and spatially_ordered(net) is net
    rng = np.random.default_rng(0)
    arrays = {f: np.asarray(getattr(net, f)) for f in Network.__dataclass_fields__}
    shuffled = Network(**{k: jnp.asarray(v) for k, v in renumber_arrays(
        arrays, rng.permutation(net.n_nodes), rng.permutation(net.n_bonds)).items()})
    back = spatially_ordered(shuffled)
    for f in ("positions", "bonds", "l0", "kind", "in_sacrificial"):
        np.testing.assert_array_equal(getattr(back, f), getattr(net, f), err_msg=f)
    box = energy.strained_box(net.box, 0.2)
    np.testing.assert_allclose(energy.total_energy(shuffled, shuffled.positions, box),
                               energy.total_energy(net, net.positions, box), rtol=1e-13)
    np.testing.assert_allclose(energy.stress(shuffled, shuffled.positions, box)["total"],
                               energy.stress(net, net.positions, box)["total"], rtol=1e-12)
    a, b = fire.relax_jit(net, box, None, TOL), fire.relax_jit(shuffled, box, None, TOL)
    np.testing.assert_allclose(b.energy, a.energy, rtol=1e-10)
    path = str(tmp_path / "shuffled.h5")
    io.save_network(path, shuffled)
    read, meta = io.load_network(path)
    assert meta["node_order"] == "morton, renumbered on reading"
    np.testing.assert_array_equal(read.bonds, net.bonds)
    n_s = sacrificial_net.n_nodes
    np.testing.assert_array_equal(net.positions[:n_s], sacrificial_net.positions)
    sac = np.asarray(net.kind) == 0
    np.testing.assert_array_equal(np.asarray(net.bonds)[sac], np.asarray(sacrificial_net.bonds))


@needs_compiler
def test_stretch_command_runs_compiled_and_resumes_so(tmp_path):
    """``dnet stretch --fire-step compiled`` records its backend in the run file; the run's
    results equal the XLA run's (the ring's failure point to 1e-12), and resuming keeps the
    backend. Bad combinations are refused before anything runs (exit 2)."""
    import h5py

    from dnet_jax import io, toy
    from dnet_jax.cli import call
    from dnet_jax.records import runfile

    net = str(tmp_path / "ring.h5")
    io.save_network(net, toy.ring())
    common = ["--d-eps", "0.05", "--max-strain", "0.5", "--json", "--no-plots"]
    rc, xla = call(["stretch", net, "-o", str(tmp_path / "xla.h5"), "--fire-step", "xla",
                    *common])
    rc2, comp = call(["stretch", net, "-o", str(tmp_path / "c.h5"), "--fire-step", "compiled",
                      *common])
    assert rc == rc2 == 0
    for k in ("eps_star", "sigma_star", "broken_sacrificial"):
        np.testing.assert_allclose(comp[k], xla[k], rtol=1e-12)
    with h5py.File(tmp_path / "c.h5") as f:
        assert f["run"].attrs["backend"] == '{"fire_step": "compiled", "fire_threads": 1}'
    assert runfile.read_run(str(tmp_path / "c.h5"))["backend"]["fire_step"] == "compiled"
    assert xla["fire_step"] == "xla" and comp["fire_step"] == "compiled"
    rc, _ = call(["stretch", "--resume", str(tmp_path / "c.h5"), "--json", "--no-plots"])
    assert rc == 0
    with h5py.File(tmp_path / "c.h5") as f:   # a finished run resumed: its backend as it was
        assert f["run"].attrs["backend"] == '{"fire_step": "compiled", "fire_threads": 1}'
    rc, msg = call(["stretch", "--resume", str(tmp_path / "c.h5"), "--threads", "2",
                    "--fire-step", "xla"])
    assert rc == 2 and "--threads is for" in msg
    for bad in (["--fire-step", "compiled", "--dtype", "float32"], ["--threads", "0"],
                ["--fire-step", "xla", "--threads", "2"],
                ["--fire-step", "compiled", "--minimiser", "newton"]):
        out = str(tmp_path / "bad.h5")
        rc, msg = call(["stretch", net, "-o", out, *common, *bad])
        assert rc == 2 and not os.path.exists(out), (bad, msg)


@needs_compiler
def test_held_nodes_do_not_move_and_the_patch_sweep_is_the_full_one(loaded):
    """A patch relaxation (nodes outside a patch held: not valid; also how padding and clamped
    nodes are held) by the compiled step sweeps
    only the bonds that touch the patch; its forces on the patch are the full sweep's, so it
    is the XLA relaxation of the same patch (which sweeps every bond) to round-off, and the
    held nodes stay exactly where they were."""
    import equinox as eqx

    net, box = loaded
    u = net.positions - net.positions[0]
    d = (u - jnp.round(u)) @ box.T
    free = jnp.sum(d * d, axis=-1) < 2.0**2     # the nodes within 2 of node 0
    assert 5 < int(free.sum()) < net.n_nodes // 2
    held = eqx.tree_at(lambda m: m.node_valid, net, net.node_valid & free)
    ref = fire.relax_jit(held, box, net.positions, TOL)
    out = fire.relax_jit(held, box, net.positions, COMPILED)
    assert bool(out.converged) and int(out.steps) == int(ref.steps)
    np.testing.assert_allclose(out.positions, ref.positions, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out.positions[~free], net.positions[~free])
    # two threads over the listed bonds: their buffers add on the touched nodes only
    two = fire.relax_jit(held, box, net.positions,
                         fire.FireSettings(force_tol=1e-10, step="compiled", threads=2))
    assert int(two.steps) == int(ref.steps)
    np.testing.assert_allclose(two.positions, ref.positions, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(two.positions[~free], net.positions[~free])


@needs_compiler
def test_bad_arrays_are_refused_by_the_kernel_not_read_out_of_bounds(loaded):
    net, box = loaded
    args = (net.positions, box, net.bonds, bond_images(net), energy.spring_constants(net),
            net.l0, net.node_valid)
    bonds = net.bonds.at[3, 1].set(net.n_nodes)             # an index past the last node
    with pytest.raises(Exception, match="outside"):
        jax.block_until_ready(native.spring_forces(args[0], box, bonds, *args[3:]))
    with pytest.raises(Exception, match="l0"):
        jax.block_until_ready(native.spring_forces(*args[:5], net.l0[:-1], args[6]))


def test_every_network_field_is_renumbered():
    """`topology.renumber_arrays` permutes the fields it names: they must be all of them."""
    from dnet_jax.network import Network
    from dnet_jax.topology import BOND_FIELDS, NODE_FIELDS

    assert set(NODE_FIELDS) | set(BOND_FIELDS) | {"bonds", "box"} == set(
        Network.__dataclass_fields__)


@needs_compiler
def test_a_run_resumed_from_a_checkpoint_keeps_or_changes_its_fire_step(tmp_path, double_net):
    """Stopped mid-run (an exception in the callback after 12 events), the
    run resumes from its checkpoint by the FIRE step it recorded, to the uninterrupted run's
    events bit for bit; told otherwise, it goes on by XLA and says so in the file."""
    import h5py

    from dnet_jax.records import runfile
    from dnet_jax.scenes import StretchProtocol

    protocol = StretchProtocol(d_eps=0.02, max_strain=0.4).with_fire_step("compiled")
    full = str(tmp_path / "full.h5")
    runfile.stretch_to_file(double_net, protocol, full, checkpoint_every=5)
    ref = runfile.read_run(full)

    def killed(path):
        count = []

        def stop(state, ev, wall):
            count.append(1)
            if len(count) == 12:
                raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            runfile.stretch_to_file(double_net, protocol, path, checkpoint_every=5,
                                    callback=stop)

    same, other = str(tmp_path / "same.h5"), str(tmp_path / "xla.h5")
    for path in (same, other):
        killed(path)
        assert 0 < runfile.read_run(path)["checkpoint"]["n_events"] < len(ref["events"]["eps"])
    runfile.resume_file(same, checkpoint_every=5)
    runfile.resume_file(other, checkpoint_every=5, fire_step="xla")
    got = runfile.read_run(same)
    for k in ("eps", "stress", "fire_steps"):
        np.testing.assert_array_equal(got["events"][k], ref["events"][k], err_msg=k)
    np.testing.assert_array_equal(got["breaks"]["bond"], ref["breaks"]["bond"])
    with h5py.File(same) as f, h5py.File(other) as g:
        assert json.loads(f["run"].attrs["backend"])["fire_step"] == "compiled"
        assert json.loads(g["run"].attrs["backend"])["fire_step"] == "xla"
    np.testing.assert_allclose(runfile.read_run(other)["events"]["stress"],
                               ref["events"]["stress"], rtol=1e-9, atol=1e-12)
