"""The HDF5 run file: round trip, bit-identical continuation, corruption and format errors."""

from __future__ import annotations

import dataclasses

import h5py
import numpy as np
import pytest

from biaxcli import checkpoint as ck
from biaxcli.bench import box_walls, synthetic_packing
from biaxcli.checkpoint import CheckpointError
from biaxcli.engine import Particles, Simulation
from biaxcli.engine.neighbors import PRIMARY_FIELDS
from biaxcli.engine.simulation import STATE_COUNTERS, STATE_PARAMETERS

CONFIG = '[run]\nname = "test"\n\n[specimen]\nparticles = 50\n'


def make_sim(timestep=None, steps=100, **options) -> Simulation:
    pos, r = synthetic_packing(50)
    rng = np.random.default_rng(1)
    vel = rng.normal(scale=0.05, size=pos.shape)
    p = Particles.from_arrays(pos, r, density=2630.0, kn=1e6, ks=1e6, mu=0.5, velocities=vel)
    w = box_walls(pos, r, 1e6, 1e6, 0.3)
    w.velocity[w.index("top")] = (0.0, -0.02)
    w.velocity[w.index("right")] = (-0.01, 0.0)
    sim = Simulation(p, w, local_damping=0.1, viscous_damping=0.05, gravity=(0.0, -9.81), timestep=timestep,
                     **options)
    sim.run(steps)
    return sim


@pytest.fixture(scope="module")
def sim():
    return make_sim()


@pytest.fixture
def run(tmp_path):
    path = tmp_path / "run.h5"
    ck.create_run(path, CONFIG)
    return path


def assert_same_state(a: Simulation, b: Simulation):
    for f in dataclasses.fields(a.particles):
        x, y = getattr(a.particles, f.name), getattr(b.particles, f.name)
        assert x.dtype == y.dtype and np.array_equal(x, y), f.name
    for f in dataclasses.fields(a.walls):
        x, y = getattr(a.walls, f.name), getattr(b.walls, f.name)
        if f.name == "names":
            assert x == y
        else:
            assert x.dtype == y.dtype and np.array_equal(x, y), f.name
    for f in dataclasses.fields(a.contacts):  # primary and derived fields
        x, y = getattr(a.contacts, f.name), getattr(b.contacts, f.name)
        assert x.dtype == y.dtype and np.array_equal(x, y), f.name
    assert np.array_equal(a.energy, b.energy)
    for attr in STATE_COUNTERS + STATE_PARAMETERS:
        assert getattr(a, attr) == getattr(b, attr), attr


# -- round trip and continuation ----------------------------------------------------------------
@pytest.mark.parametrize("timestep", [None, 2e-6])
def test_round_trip_and_bit_identical_continuation(tmp_path, timestep):
    path = tmp_path / "run.h5"
    ck.create_run(path, CONFIG)
    original = make_sim(timestep)
    assert original.contacts.fs.any() and original.contacts.wall_fs.any()  # history to carry
    name = ck.save_checkpoint(path, original, "isotropic", "partial", {"servo_gain": 0.5})
    loaded, state, rng_state, info = ck.load_checkpoint(path)
    assert info["name"] == name and info["step_count"] == 100 and info["label"] == "partial"
    assert state == {"servo_gain": 0.5} and rng_state is None
    assert_same_state(original, loaded)

    rebuilds = original.rebuilds
    original.run(200)
    loaded.run(200)
    assert original.rebuilds > rebuilds  # the continuation crosses neighbour-list rebuilds
    for attr in ("positions", "velocities", "omega", "force"):
        assert np.array_equal(getattr(original.particles, attr), getattr(loaded.particles, attr)), attr
    assert np.array_equal(original.contacts.fs, loaded.contacts.fs)
    assert_same_state(original, loaded)


def test_contact_conventions_stored_only_when_not_default(tmp_path):
    """onset_correction and lever_arm (issue 20): optional attrs, absent at their defaults (so a
    default run writes what earlier versions wrote), restored and continued bit for bit."""
    path = tmp_path / "run.h5"
    ck.create_run(path, CONFIG)
    default = ck.save_checkpoint(path, make_sim(steps=20), "a", "end")
    lammps = make_sim(steps=20, onset_correction=False, lever_arm="radius")
    other = ck.save_checkpoint(path, lammps, "b", "end")
    with h5py.File(path, "r") as f:
        assert "onset_correction" not in f["checkpoints"][default].attrs
        assert "lever_arm" not in f["checkpoints"][default].attrs
        assert f["checkpoints"][other].attrs["lever_arm"] == "radius"
        assert not f["checkpoints"][other].attrs["onset_correction"]
    loaded = ck.load_checkpoint(path, name=default)[0]
    assert loaded.onset_correction is True and loaded.lever_arm == "contact_point"
    loaded = ck.load_checkpoint(path, name=other)[0]
    assert loaded.onset_correction is False and loaded.lever_arm == "radius"
    assert_same_state(lammps, loaded)
    lammps.run(100)
    loaded.run(100)
    assert_same_state(lammps, loaded)


def test_stage_state_and_rng_round_trip(run, sim):
    rng = np.random.default_rng(42)
    rng.random(3)
    state = {"count": 7, "gain": 1.25, "done": True, "mode": "servo", "target": None,
             "history": np.arange(6, dtype=np.int64).reshape(2, 3), "flags": np.array([True, False]),
             "scalar": np.array(3.5), "pair": [1.0, 2.0]}
    ck.save_checkpoint(run, sim, "shear", "end", state, rng.bit_generator.state)
    _, got, rng_state, info = ck.load_checkpoint(run, stage="shear")
    assert info["label"] == "end"
    assert got.keys() == state.keys()
    assert got["count"] == 7 and type(got["count"]) is int
    assert got["gain"] == 1.25 and got["done"] is True and got["mode"] == "servo" and got["target"] is None
    assert np.array_equal(got["history"], state["history"]) and got["history"].dtype == np.int64
    assert np.array_equal(got["flags"], state["flags"]) and got["flags"].dtype == bool
    assert got["scalar"].shape == () and got["scalar"] == 3.5
    assert np.array_equal(got["pair"], [1.0, 2.0])
    restored = np.random.default_rng()
    restored.bit_generator.state = rng_state
    assert np.array_equal(restored.random(5), rng.random(5))


def test_bad_stage_state_raises_before_writing(run, sim):
    before = run.read_bytes()
    with pytest.raises(TypeError):
        ck.save_checkpoint(run, sim, "shear", "end", {"nested": {"a": 1}})
    with pytest.raises(ValueError):
        ck.save_checkpoint(run, sim, "shear", "bad/label", {})
    with pytest.raises(ValueError):
        ck.save_checkpoint(run, sim, "a/b", "end", {})
    assert run.read_bytes() == before


def test_select_checkpoints(run, sim):
    a = ck.save_checkpoint(run, sim, "isotropic", "end", {"k": 1})
    b = ck.save_checkpoint(run, sim, "shear", "partial", {"k": 2})
    listing = ck.list_checkpoints(run)
    assert [c["name"] for c in listing] == [a, b]
    assert listing[0] == {"name": a, "stage": "isotropic", "label": "end", "step_count": sim.step_count,
                          "time": sim.time}
    assert a == "0000_isotropic_end" and b == f"0001_shear_{ck.step_tag(sim.step_count)}"
    assert ck.load_checkpoint(run)[1] == {"k": 2}
    assert ck.load_checkpoint(run, name=a)[1] == {"k": 1}
    assert ck.load_checkpoint(run, stage="isotropic")[3]["name"] == a
    with pytest.raises(CheckpointError, match="no 'end' checkpoint for stage 'shear'"):
        ck.load_checkpoint(run, stage="shear")
    with pytest.raises(CheckpointError, match="no checkpoint named"):
        ck.load_checkpoint(run, name="9999_x_end")
    assert ck.verify_run(run) == [a, b]


def test_custom_partial_labels(run, sim):
    a = ck.save_checkpoint(run, sim, "shear", f"step{sim.step_count:012d}", {})
    assert a == f"0000_shear_step{sim.step_count:012d}"
    b = ck.save_checkpoint(run, sim, "shear", "step999999999999", {})
    listing = ck.list_checkpoints(run)
    assert [(c["name"], c["label"]) for c in listing] == [(b, "partial")]  # a custom label is a partial
    assert ck.load_checkpoint(run, name=b)[3]["label"] == "partial"


def test_copy_checkpoints_for_a_branch(tmp_path, sim):
    src, dst = tmp_path / "a" / "run.h5", tmp_path / "b" / "run.h5"
    src.parent.mkdir(), dst.parent.mkdir()
    ck.create_run(src, CONFIG)
    ck.create_run(dst, "changed = true\n")
    ck.save_checkpoint(src, sim, "generate", "end", {"n": 50})
    ck.append_history(src, "generate", {"t": [0.0, 1.0]})
    ck.mark_stage(src, "generate", True, 100, 1.0, porosity=0.2)
    ck.save_checkpoint(src, sim, "isotropic", "partial", {"n": 1})
    ck.save_checkpoint(src, sim, "isotropic", "end", {"n": 2})
    ck.mark_stage(src, "isotropic", True, 100, 1.0)
    ck.save_checkpoint(src, sim, "shear", "end", {"n": 3})
    ck.save_checkpoint(dst, sim, "other", "partial", {})
    names = ck.copy_checkpoints(src, dst, ["generate", "isotropic"])
    assert names == ["0001_generate_end", "0002_isotropic_end"]
    assert [c["name"] for c in ck.list_checkpoints(dst)][1:] == names
    copy, state, _, info = ck.load_checkpoint(dst, stage="isotropic")
    assert state == {"n": 2} and info["name"] == names[1]
    assert_same_state(sim, copy)
    assert ck.read_stages(dst) == {"generate": {"completed": True, "steps": 100, "wall_time": 1.0, "porosity": 0.2},
                                   "isotropic": {"completed": True, "steps": 100, "wall_time": 1.0}}
    assert np.array_equal(ck.read_history(dst, "generate")["t"], [0.0, 1.0])
    assert ck.read_config_toml(dst) == "changed = true\n"
    ck.verify_run(dst)
    with pytest.raises(CheckpointError, match="no 'end' checkpoint for stage 'missing'"):
        ck.copy_checkpoints(src, dst, ["missing"])
    assert sorted(p.name for p in dst.parent.iterdir()) == ["run.h5"]


def test_no_checkpoints(run):
    assert ck.list_checkpoints(run) == []
    with pytest.raises(CheckpointError, match="no checkpoints"):
        ck.load_checkpoint(run)


# -- pruning and atomic writes ------------------------------------------------------------------
def test_partial_pruning_keeps_latest_partial_and_all_ends(run, sim):
    names = [ck.save_checkpoint(run, sim, "isotropic", "end", {})]
    for _ in range(2):
        names.append(ck.save_checkpoint(run, sim, "shear", "partial", {}))
    names.append(ck.save_checkpoint(run, sim, "other", "partial", {}))
    size = run.stat().st_size
    for _ in range(6):
        names.append(ck.save_checkpoint(run, sim, "shear", "partial", {}))
    listing = [c["name"] for c in ck.list_checkpoints(run)]
    assert listing == [names[0], names[3], names[-1]]
    assert [int(n[:4]) for n in names] == list(range(len(names)))  # the counter never repeats
    assert run.stat().st_size <= size * 1.1  # pruned checkpoints do not accumulate in the file
    names.append(ck.save_checkpoint(run, sim, "shear", "end", {}))
    names.append(ck.save_checkpoint(run, sim, "shear", "end", {}))
    kept = [c["name"] for c in ck.list_checkpoints(run)]
    assert kept == [names[0], names[3], names[9], names[10], names[11]]
    ck.save_checkpoint(run, sim, "shear", "partial", {}, prune=False)
    assert len(ck.list_checkpoints(run)) == 6
    assert ck.read_config_toml(run) == CONFIG
    ck.verify_run(run)


def test_writes_leave_no_tmp_file(run, sim):
    tmp = run.with_name("run.h5.tmp")
    assert not tmp.exists()
    ck.save_checkpoint(run, sim, "s", "partial", {})
    ck.save_checkpoint(run, sim, "s", "partial", {})
    ck.append_history(run, "s", {"t": [0.0]})
    ck.mark_stage(run, "s", True, 10, 1.0)
    assert not tmp.exists()
    assert sorted(p.name for p in run.parent.iterdir()) == ["run.h5"]


def test_failed_write_leaves_the_file_untouched(run, sim, monkeypatch):
    ck.save_checkpoint(run, sim, "s", "end", {})
    before = run.read_bytes()

    def boom(group):
        raise RuntimeError("simulated crash in the middle of a write")

    monkeypatch.setattr(ck, "checkpoint_digest", boom)
    with pytest.raises(CheckpointError, match="write failed"):
        ck.save_checkpoint(run, sim, "s", "partial", {})
    assert run.read_bytes() == before
    assert not run.with_name("run.h5.tmp").exists()
    with pytest.raises(ValueError):
        ck.append_history(run, "s", {"a": [1.0], "b": [1.0, 2.0]})
    ck.append_history(run, "s", {"a": [1.0]})
    before = run.read_bytes()
    with pytest.raises(ValueError, match="missing"):
        ck.append_history(run, "s", {"b": [1.0]})
    assert run.read_bytes() == before and not run.with_name("run.h5.tmp").exists()


def test_create_run_refuses_overwrite(run):
    with pytest.raises(CheckpointError, match="exists"):
        ck.create_run(run, "x = 1\n")
    ck.create_run(run, "x = 1\n", overwrite=True)
    assert ck.read_config_toml(run) == "x = 1\n"
    with h5py.File(run, "r") as f:
        assert f.attrs["format"] == "biax-run" and f.attrs["schema_version"] == ck.SCHEMA_VERSION
        assert f.attrs["biax_version"] == __import__("biaxcli").__version__
        assert "T" in f.attrs["created"]


# -- history and stages -------------------------------------------------------------------------
def test_history_append_and_read(run):
    assert ck.append_history(run, "shear", {"time": [0.0, 1.0], "q": np.array([5.0, 6.0])}) == 2
    assert ck.append_history(run, "shear", {"time": np.array([2.0]), "q": 7.0}) == 3
    ck.append_history(run, "isotropic", {"p": np.linspace(0, 1, 5)})
    h = ck.read_history(run, "shear")
    assert set(h) == {"time", "q"}
    assert np.array_equal(h["time"], [0.0, 1.0, 2.0]) and np.array_equal(h["q"], [5.0, 6.0, 7.0])
    assert h["q"].dtype == np.float64
    everything = ck.read_history(run)
    assert set(everything) == {"shear", "isotropic"} and everything["isotropic"]["p"].shape == (5,)
    with h5py.File(run, "r") as f:
        ds = f["history/shear/q"]
        assert ds.maxshape == (None,) and ds.chunks is not None
    with pytest.raises(ValueError, match="equal lengths"):
        ck.append_history(run, "shear", {"time": [3.0, 4.0], "q": [8.0]})
    with pytest.raises(ValueError, match="unknown"):
        ck.append_history(run, "shear", {"time": [3.0], "q": [8.0], "extra": [1.0]})
    with pytest.raises(CheckpointError, match="no history for stage 'none'"):
        ck.read_history(run, "none")
    assert len(ck.read_history(run, "shear")["q"]) == 3


def test_mark_and_read_stages(run):
    assert ck.read_stages(run) == {}
    ck.mark_stage(run, "isotropic", False, 100, 1.5)
    ck.mark_stage(run, "shear", False, 10, 0.5)
    ck.mark_stage(run, "isotropic", True, 2000, 12.5, porosity=0.18, converged_at=1900, note="ok")
    stages = ck.read_stages(run)
    assert list(stages) == ["isotropic", "shear"]
    assert stages["isotropic"] == {"completed": True, "steps": 2000, "wall_time": 12.5, "porosity": 0.18,
                                   "converged_at": 1900, "note": "ok"}
    assert stages["isotropic"]["completed"] is True
    assert stages["shear"] == {"completed": False, "steps": 10, "wall_time": 0.5}


# -- damaged and foreign files ------------------------------------------------------------------
def one_line(excinfo) -> str:
    msg = str(excinfo.value)
    assert "\n" not in msg
    return msg


def test_checksum_mismatch(run, sim):
    name = ck.save_checkpoint(run, sim, "isotropic", "end", {"gain": 1.0})
    with h5py.File(run, "r+") as f:
        ds = f[f"checkpoints/{name}/particles/positions"]
        raw = ds[()]
        raw.view(np.uint8)[3] ^= 0xFF
        ds[...] = raw
    with pytest.raises(CheckpointError, match="checksum mismatch") as e:
        ck.load_checkpoint(run)
    assert name in one_line(e)
    with pytest.raises(CheckpointError, match="checksum mismatch"):
        ck.verify_run(run)


def test_checksum_covers_attrs_and_stage_state(run, sim):
    name = ck.save_checkpoint(run, sim, "isotropic", "end", {"gain": 1.0})
    with h5py.File(run, "r+") as f:
        f[f"checkpoints/{name}/stage_state"].attrs["gain"] = 2.0
    with pytest.raises(CheckpointError, match="checksum mismatch"):
        ck.load_checkpoint(run)
    name = ck.save_checkpoint(run, sim, "isotropic", "end", {})
    with h5py.File(run, "r+") as f:
        f[f"checkpoints/{name}"].attrs["dt"] = 1.0
    with pytest.raises(CheckpointError, match=f"{name}: checksum mismatch"):
        ck.load_checkpoint(run)
    name = ck.save_checkpoint(run, sim, "isotropic", "end", {})
    with h5py.File(run, "r+") as f:
        names = f[f"checkpoints/{name}/walls/names"]
        names[0] = "floor"
    with pytest.raises(CheckpointError, match="checksum mismatch"):
        ck.load_checkpoint(run)


def test_truncated_file(run, sim):
    ck.save_checkpoint(run, sim, "isotropic", "end", {})
    data = run.read_bytes()
    run.write_bytes(data[: len(data) // 2])
    for call in (ck.load_checkpoint, ck.list_checkpoints, ck.read_config_toml, ck.read_stages):
        with pytest.raises(CheckpointError) as e:
            call(run)
        assert str(run) in one_line(e)
    with pytest.raises(CheckpointError):
        ck.save_checkpoint(run, sim, "isotropic", "end", {})
    assert not run.with_name("run.h5.tmp").exists()


def test_not_hdf5_and_missing(tmp_path):
    junk = tmp_path / "run.h5"
    junk.write_text("this is not an HDF5 file\n" * 100)
    with pytest.raises(CheckpointError, match="cannot open as HDF5") as e:
        ck.load_checkpoint(junk)
    one_line(e)
    with pytest.raises(CheckpointError, match="no such run file"):
        ck.load_checkpoint(tmp_path / "missing.h5")
    with pytest.raises(CheckpointError, match="no such run file"):
        ck.append_history(tmp_path / "missing.h5", "s", {"a": [1.0]})


def test_foreign_hdf5_file(tmp_path, sim):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("data", data=np.arange(10))
    with pytest.raises(CheckpointError, match="not a biax run file") as e:
        ck.list_checkpoints(path)
    one_line(e)
    with pytest.raises(CheckpointError, match="not a biax run file"):
        ck.save_checkpoint(path, sim, "s", "end", {})
    with h5py.File(path, "a") as f:
        f.attrs["format"] = "some-other-program"
    with pytest.raises(CheckpointError, match="some-other-program"):
        ck.load_checkpoint(path)


def test_newer_schema(run, sim):
    ck.save_checkpoint(run, sim, "s", "end", {})
    with h5py.File(run, "r+") as f:
        f.attrs["schema_version"] = ck.SCHEMA_VERSION + 1
    with pytest.raises(CheckpointError, match=rf"written by a newer biax: schema {ck.SCHEMA_VERSION + 1} > "
                                              rf"{ck.SCHEMA_VERSION}; upgrade biax") as e:
        ck.load_checkpoint(run)
    one_line(e)
    with pytest.raises(CheckpointError, match="newer biax"):
        ck.append_history(run, "s", {"a": [1.0]})


def test_missing_field_is_a_checkpoint_error(run, sim):
    name = ck.save_checkpoint(run, sim, "s", "end", {})
    with h5py.File(run, "r+") as f:
        g = f[f"checkpoints/{name}"]
        del g["contacts/fs"]
        g.attrs["sha256"] = ck.checkpoint_digest(g)
    with pytest.raises(CheckpointError, match="contacts/ lacks fs"):
        ck.load_checkpoint(run)


def test_layout_readable_with_h5py(run, sim):
    name = ck.save_checkpoint(run, sim, "isotropic", "end", {"gain": 0.5})
    with h5py.File(run, "r") as f:
        g = f["checkpoints"][name]
        assert set(g) == {"energy", "particles", "walls", "contacts", "stage_state"}
        assert set(g["contacts"]) == set(PRIMARY_FIELDS)
        assert g["particles/positions"].shape == (sim.particles.n, 2)
        assert list(g["walls/names"].asstr()[()]) == ["bottom", "top", "left", "right"]
        assert np.isnan(g.attrs["fixed_timestep"]) and g.attrs["step_count"] == sim.step_count
        assert np.array_equal(g.attrs["gravity"], [0.0, -9.81])
        assert g.attrs["sha256"] == ck.checkpoint_digest(g)
