"""``boundary.mode = "velocity"``: the engine's add-particles helper, the boundary-ball columns of
membrane-init, a quick.toml test loaded with velocity-controlled columns, and the columns' servo
against a dilating specimen (feed-forward against the error-only servo).

The bound of the loading test (confinement within 5 % of the target) was set before the run, as
"holds it roughly"; the servo tests use the issue's bound on the mean (docs/velocity-mode.md).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from biaxcli import checkpoint as ck
from biaxcli import config as C
from biaxcli import pipeline
from biaxcli.engine import FIX_ROT, FIX_VX, FIX_VY, Particles, Simulation, Walls, add_particles
from biaxcli.stages import columns

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "configs" / "quick.toml"
HELD = FIX_VX | FIX_VY | FIX_ROT


def quick_cfg(*overrides: str):
    return C.config_with_overrides(C.load_config(QUICK), ['boundary.mode="velocity"', *overrides])


# -- the engine helper ---------------------------------------------------------------------------
def test_add_particles_grows_the_arrays_and_keeps_the_history():
    rho, kn, t = 2630.0, 1e8, 0.5
    r = 1e-3
    xy = np.array([[0.0, 0.99 * r], [1.98 * r, 0.99 * r], [3.96 * r, 0.99 * r]])  # 10 um overlaps
    p = Particles.from_arrays(xy, np.full(3, r), density=rho, kn=kn, ks=kn, mu=0.5, thickness=t)
    w = Walls()
    w.add("bottom", (0.0, 0.0), (0.0, 1.0), kn=kn, ks=kn, mu=0.5)
    sim = Simulation(p, w, gravity=(0.0, -9.81), thickness=t)
    p.velocities[:, 0] = (0.01, 0.0, -0.01)  # sheared contacts: shear history to carry over
    sim.run(20)
    c0 = sim.contacts
    touching0 = {(int(i), int(j)): float(fs) for i, j, fs, fn in zip(c0.pair_i, c0.pair_j, c0.fs, c0.fn) if fn > 0}
    assert touching0 and any(abs(v) > 0 for v in touching0.values())
    walls0 = {int(q): float(fs) for q, fs, fn in zip(c0.wall_p, c0.wall_fs, c0.wall_fn) if fn > 0}
    before = p.positions.copy()
    dt0 = sim.dt
    same = p

    # a small held disk on top of particle 1, overlapping it by 1 um, and a free one apart
    rb = 2.5e-4
    new_xy = np.array([[p.positions[1, 0], p.positions[1, 1] + r + rb - 1e-6], [10 * r, 5 * r]])
    idx = add_particles(sim, new_xy, rb, density=rho, kn=kn, ks=kn, mu=0.3, fixed=np.array([HELD, 0]))

    assert sim.particles is same and p.n == 5
    assert idx.tolist() == [3, 4]
    np.testing.assert_array_equal(p.positions[:3], before)
    np.testing.assert_allclose(p.positions[3:], new_xy)
    m = rho * math.pi * rb**2 * t
    np.testing.assert_allclose(p.mass[3:], m, rtol=1e-15)
    np.testing.assert_allclose(p.inertia[3:], 0.5 * m * rb**2, rtol=1e-15)
    np.testing.assert_allclose(p.mass[:3], rho * math.pi * r**2 * t, rtol=1e-15)
    assert p.radius[3:].tolist() == [rb, rb]
    assert p.kn[3:].tolist() == [kn, kn] and p.mu[3:].tolist() == [0.3, 0.3]
    assert p.fixed[3:].tolist() == [HELD, 0] and p.fixed[:3].tolist() == [0, 0, 0]
    assert np.all(p.velocities[3:] == 0) and np.all(p.omega[3:] == 0) and np.all(p.external_force[3:] == 0)
    for name in ("positions", "velocities", "force", "external_force"):
        assert getattr(p, name).shape == (5, 2)
    for name in ("omega", "theta", "radius", "mass", "inertia", "kn", "ks", "mu", "moment", "fixed"):
        assert getattr(p, name).shape == (5,)
    c = sim.contacts
    assert c.row_ptr.shape == (6,) and c.ref_positions.shape == (5, 2)
    # the old contacts keep their shear history across the rebuild
    carried = {(int(i), int(j)): float(fs) for i, j, fs in zip(c.pair_i, c.pair_j, c.fs)}
    for key, fs in touching0.items():
        assert carried[key] == fs
    carried_w = {int(q): float(fs) for q, fs in zip(c.wall_p, c.wall_fs)}
    for q, fs in walls0.items():
        assert carried_w[q] == fs
    # the new small disk is a candidate of particle 1, and the time step shrank for it
    assert (1, 3) in carried
    assert sim.dt < dt0

    sim.run(50)
    assert np.all(np.isfinite(p.positions)) and np.all(np.isfinite(p.force))
    on = sim.contacts.fn > 0
    pairs = set(zip(sim.contacts.pair_i[on].tolist(), sim.contacts.pair_j[on].tolist()))
    assert (1, 3) in pairs
    # the held disk did not move; it takes particle 1's push (Kn = kn / 2 on 1 um, and the weight)
    np.testing.assert_allclose(p.positions[3], new_xy[0], rtol=0, atol=1e-15)
    assert p.force[3, 1] > 0.4 * kn / 2 * 1e-6
    # the free one falls under gravity
    assert p.positions[4, 1] < new_xy[1, 1]


# -- membrane-init in velocity mode --------------------------------------------------------------
@pytest.fixture(scope="module")
def velocity_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("velocity") / "run"
    cfg = quick_cfg()
    assert tuple(cfg.stages) == ("generate", "seat", "membrane-init", "load")
    pipeline.create(d, cfg)
    assert pipeline.execute(d)
    return d, cfg


def test_membrane_init_builds_the_columns_and_removes_the_walls(velocity_run):
    d, cfg = velocity_run
    path = pipeline.run_file(d)
    seated, _, _, _ = ck.load_checkpoint(path, stage="seat")
    sim, state, _, _ = ck.load_checkpoint(path, stage="membrane-init")
    rb = cfg.boundary.boundary_radius
    n0 = seated.particles.n
    y0, y1 = columns.platens(sim)
    n_col = math.floor((y1 - y0) * (1 + cfg.loading.strain_limit) / (2 * rb))
    p = sim.particles
    assert p.n == n0 + 2 * n_col
    left = np.asarray(state["left_index"])
    right = np.asarray(state["right_index"])
    assert left.tolist() == list(range(n0, n0 + n_col)) and right.tolist() == list(range(n0 + n_col, n0 + 2 * n_col))
    assert int(state["balls_per_column"]) == n_col
    balls = np.concatenate([left, right])
    assert np.all(p.radius[balls] == rb)
    assert np.all(p.fixed[balls] == HELD) and np.all(p.fixed[:n0] == 0)
    kn, ks = C.ball_kn(cfg), C.ball_ks(cfg)
    assert np.all(p.kn[balls] == kn) and np.all(p.ks[balls] == ks) and np.all(p.mu[balls] == cfg.particles.friction)
    np.testing.assert_allclose(p.mass[balls], cfg.particles.density * math.pi * rb**2 * cfg.specimen.thickness)
    for idx, side in ((left, -1), (right, 1)):
        y = p.positions[idx, 1]
        # bottom to top, spanning the platen distance: end balls tangent to the platens
        assert np.all(np.diff(y) > 0)
        np.testing.assert_allclose([y[0] - rb, y[-1] + rb], [y0, y1], rtol=0, atol=1e-12)
        # neighbours never overlap before the strain limit, and leave no gap a particle could pass
        gaps = np.hypot(np.diff(p.positions[idx, 0]), np.diff(y)) - 2 * rb
        assert gaps.min() >= 0 and np.diff(y).max() - 2 * rb < 0.1 * p.radius[:n0].min()
        # the column is on its side of the specimen
        xs = p.positions[:n0, 0]
        assert np.all(side * (p.positions[idx, 0] - np.median(xs)) > 0)
    # the lateral walls are off, the platens on
    w = sim.walls
    assert w.active[w.index("left")] == 0 and w.active[w.index("right")] == 0
    assert w.active[w.index("bottom")] == 1 and w.active[w.index("top")] == 1
    assert not np.any(np.isin(sim.contacts.wall_w, [w.index("left"), w.index("right")]))
    # both columns took over the confinement
    rec = ck.read_stages(path)["membrane-init"]
    col = columns.Columns(sim, state["left_index"], state["right_index"])
    sl, sr = col.stress(sim)
    target = cfg.servo.confining_stress
    print(f"membrane-init: {2 * n_col} balls, settled {rec['settled']} after {rec['settle_cycles']} cycles, "
          f"sigma left {sl:.4g} right {sr:.4g} Pa, indentation mean {rec['indentation_mean'] / rb:.2f} R_b "
          f"max {rec['indentation_max'] / rb:.2f} R_b, dt {sim.dt:.3g} s (seated {seated.dt:.3g} s)")
    assert rec["settled"] == 1
    assert abs(sl - target) <= cfg.servo.tolerance * target and abs(sr - target) <= cfg.servo.tolerance * target
    assert np.all(np.isfinite(p.positions))


def test_load_with_velocity_columns_reaches_the_strain_limit(velocity_run):
    d, cfg = velocity_run
    path = pipeline.run_file(d)
    rows = {r["stage"]: r for r in pipeline.status(d)}
    assert all(r["completed"] for r in rows.values())
    h = ck.read_history(path, "load")
    assert h["eps_y"][-1] <= cfg.loading.strain_limit
    assert ck.undescribed(path) == []  # the columns' state and membrane-init's history are in the schema
    for k in ("sigma_x_applied", "sigma_x_measured", "sigma_y_platen", "width", "coordination", "unbalanced_ratio"):
        assert np.all(np.isfinite(h[k])), k
    target = cfg.servo.confining_stress
    applied = h["sigma_x_applied"]
    inside = h["sigma_x_measured"]
    print(f"load: sigma_x applied {applied.min():.4g}..{applied.max():.4g} Pa, inside {inside.min():.4g}.."
          f"{inside.max():.4g} Pa, sigma_y platen at the end {h['sigma_y_platen'][-1]:.4g} Pa, eps_x at the end "
          f"{h['eps_x'][-1]:.3g}, coordination {h['coordination'][-1]:.3g}")
    # the columns hold the confinement roughly (5 %, set before the run)
    assert np.all(np.abs(applied - target) <= 0.05 * target)
    # both sides push about equally, and what they push with is the applied stress
    y = h["height"]
    np.testing.assert_allclose(0.5 * (h["force_left"] + h["force_right"]) / (y * cfg.specimen.thickness), applied,
                               rtol=1e-12)
    assert np.all(np.abs(h["force_left"] - h["force_right"]) <= 0.05 * np.abs(h["force_left"]))
    # the strip's force balance books the held balls' force as the boundary's: the left column's
    # push (the strip's weights are 1 left of it and 0 right of it)
    np.testing.assert_allclose(h["sigma_x_boundary"], h["force_left"] / (y * cfg.specimen.thickness), rtol=1e-9)
    # the specimen was loaded: deviator grows
    assert h["deviatoric"][-1] > 0.3 * target
    sim, state, _, _ = ck.load_checkpoint(path, stage="load")
    left = np.asarray(state["membrane-init.left_index"])
    right = np.asarray(state["membrane-init.right_index"])
    p = sim.particles
    y0, y1 = columns.platens(sim)
    rb = cfg.boundary.boundary_radius
    for idx in (left, right):
        # the columns followed the platens: end balls still tangent to them, nothing pressed
        np.testing.assert_allclose([p.positions[idx[0], 1] - rb, p.positions[idx[-1], 1] + rb], [y0, y1],
                                   rtol=0, atol=1e-9)
    assert np.all(p.fixed[np.concatenate([left, right])] == HELD)


def test_velocity_mode_resumes_identically(tmp_path, velocity_run):
    """A run cut inside membrane-init and inside load ends with the same arrays as the whole run."""
    full, cfg = velocity_run
    d = tmp_path / "cut"
    pipeline.create(d, cfg)
    steps = {r["stage"]: r["steps"] for r in pipeline.status(full)}
    first = steps["generate"] + steps["seat"] + steps["membrane-init"] // 2
    assert not pipeline.execute(d, max_cycles=first)
    assert not pipeline.execute(d, max_cycles=steps["membrane-init"] + steps["load"] // 2)
    assert pipeline.execute(d)
    a, sa, _, _ = ck.load_checkpoint(pipeline.run_file(full), stage="load")
    b, sb, _, _ = ck.load_checkpoint(pipeline.run_file(d), stage="load")
    assert a.step_count == b.step_count
    for name in ("positions", "velocities", "omega", "force"):
        assert getattr(a.particles, name).tobytes() == getattr(b.particles, name).tobytes(), name
    ha, hb = ck.read_history(pipeline.run_file(full), "load"), ck.read_history(pipeline.run_file(d), "load")
    for k in ha:
        assert ha[k].tobytes() == hb[k].tobytes(), k


def test_membrane_init_ends_unsettled_at_the_cycle_cap(tmp_path):
    """With too few settle cycles the stage still ends (the mode is kept to show its problems),
    and its record says it did not settle."""
    d = tmp_path / "capped"
    pipeline.create(d, quick_cfg('stages=["generate","seat","membrane-init"]', "boundary.settle_cycles=50"))
    assert pipeline.execute(d)
    rec = ck.read_stages(pipeline.run_file(d))["membrane-init"]
    assert rec["settled"] == 0 and rec["settle_cycles"] == 50 and rec["steps"] == 50
    assert "settled" in (d / "log.txt").read_text()


# -- the columns' servo holds the confinement against a dilating specimen ------------------------
# A stiffer, faster quick specimen: the error-only servo's lag, an excess force v k N dt interval /
# gain per ball, grows with v sqrt(k) (dt ~ sqrt(m / k)), so this set-up makes it large enough to
# see while staying small enough for a test.
HARD = ("particles.contact_modulus=1e9", "loading.platen_velocity=0.15")
#: the issue's bound on the mean confinement over the load (configs/table2.toml: 2 %, 3 % at 2 v_p)
MEAN_BOUND = 0.02
#: the paper's servo: the error term alone (feed-forward and integral term off)
ERROR_ONLY = ("servo.velocity_feedforward=0", "servo.velocity_integral_intervals=0")


def _mean_confinement_error(tmp_path, *overrides: str) -> float:
    d = tmp_path / "run"
    pipeline.create(d, quick_cfg(*HARD, *overrides))
    assert pipeline.execute(d)
    h = ck.read_history(pipeline.run_file(d), "load")
    target = C.load_config(QUICK).servo.confining_stress
    return float(np.mean(h["sigma_x_measured"]) / target - 1.0)


def test_servo_holds_the_mean_confinement(tmp_path):
    """The defaults (feed-forward and integral term): the mean of the strip's sigma_x over the
    load within the issue's 2 %."""
    err = _mean_confinement_error(tmp_path)
    print(f"feed-forward and integral: mean sigma_x inside / target - 1 = {err:+.4f}")
    assert abs(err) <= MEAN_BOUND


def test_error_only_servo_misses_the_mean_confinement(tmp_path):
    """The servo of the paper (error term only) lags the dilating specimen and over-confines it:
    the same run as the test above with both terms off fails its bound."""
    err = _mean_confinement_error(tmp_path, *ERROR_ONLY)
    print(f"error-only servo: mean sigma_x inside / target - 1 = {err:+.4f}")
    assert err > MEAN_BOUND


# -- fast loading: the servo lag Lambda, and the refusal of a load the columns cannot follow -----
TABLE2 = ROOT / "configs" / "table2.toml"


def table2_velocity(*overrides: str):
    return C.config_with_overrides(C.load_config(TABLE2), ['boundary.mode="velocity"', *overrides])


def test_servo_lag_of_table2_by_hand():
    """Lambda = K^n v_p dt N / (sigma_3 h t) with Table 2's numbers: K^n = E_c t, the ball's
    Eq. 9 step over four candidates (K^n + K^s each; kn / ks = 1), h = H / 126."""
    cfg = table2_velocity("loading.timestep_factor=0.3")
    rb, rho, ec = 2.5e-4, 2630.0, 88e9
    dt = 0.3 * math.sqrt(rho * math.pi * rb**2 / (4 * (ec + ec)))
    assert C.column_count(64.01e-3, rb, -0.015) == 126
    assert C.boundary_ball_timestep(cfg) == pytest.approx(dt, rel=1e-12)
    assert C.velocity_servo_lag(cfg) == pytest.approx(ec * 0.05 * dt * 10 / (1e6 * 64.01e-3 / 126), rel=1e-12)
    # the load's own factor (default 1) lengthens the interval and the lag with it
    assert C.velocity_servo_lag(table2_velocity()) == pytest.approx(C.velocity_servo_lag(cfg) / 0.3, rel=1e-12)


def test_servo_lag_time_step_is_the_engines(velocity_run):
    """The balls' time step of the config (four candidates each) is the one the engine computed
    at the end of membrane-init, and bounds the load's from above."""
    d, cfg = velocity_run
    path = pipeline.run_file(d)
    mi, _, _, _ = ck.load_checkpoint(path, stage="membrane-init")
    at_mi = C.config_with_overrides(cfg, [f"loading.timestep_factor={mi.timestep_factor!r}"])
    assert mi.dt == pytest.approx(C.boundary_ball_timestep(at_mi), rel=1e-9)
    end, _, _, _ = ck.load_checkpoint(path, stage="load")
    assert end.timestep_factor == cfg.loading.timestep_factor
    assert end.dt <= C.boundary_ball_timestep(cfg) * (1 + 1e-12)


def test_fast_velocity_load_is_refused():
    """Lambda above MAX_VELOCITY_LAG is refused, naming the speed, the lag and the speed and time
    step allowed; the time step or the speed it offers is accepted, as is the same load in the
    other modes.  Table 2's own cases: v_p accepted, 2 v_p refused at the load's default time-step
    factor 1 (Lambda 4.7) and accepted at 0.8 (docs/velocity-mode.md, the closing table)."""
    lag = C.velocity_servo_lag(table2_velocity())
    allowed = 0.05 * C.MAX_VELOCITY_LAG / lag
    fast = 1.02 * allowed
    stress = C.config_with_overrides(C.load_config(TABLE2), [f"loading.platen_velocity={fast!r}"])
    assert C.platen_impedance_ratio(stress) < C.MAX_VELOCITY_IMPEDANCE  # only the servo's problem
    with pytest.raises(C.ConfigError) as err:
        table2_velocity(f"loading.platen_velocity={fast!r}")
    msg = str(err.value)
    assert f"loading.platen_velocity = {fast!r}: too fast for the columns' servo of boundary.mode = 'velocity'" in msg
    assert f"{C.MAX_VELOCITY_LAG * 1.02:.3g} shares" in msg and "loading.timestep_factor = 1.0" in msg
    assert f"need loading.platen_velocity <= {allowed:.3g} m/s" in msg and "quasi-static" not in msg
    table2_velocity(f"loading.platen_velocity={0.98 * allowed!r}")
    table2_velocity(f"loading.platen_velocity={fast!r}", f"loading.timestep_factor={0.99 / 1.02!r}")
    for mode in ("stress", "rigid"):
        C.config_with_overrides(C.load_config(TABLE2), [f'boundary.mode="{mode}"', f"loading.platen_velocity={fast!r}"])
    table2_velocity()
    with pytest.raises(C.ConfigError, match="loading.platen_velocity = 0.1: too fast for the columns' servo"):
        table2_velocity("loading.platen_velocity=0.1")
    table2_velocity("loading.platen_velocity=0.1", "loading.timestep_factor=0.8")


def test_non_quasi_static_velocity_load_is_refused():
    """Z = rho c v_p / sigma_3 above MAX_VELOCITY_IMPEDANCE is refused even where softer balls keep
    the servo's lag small (Table 2 at 10 v_p: the membranes of stress mode miss too); the message
    names the key, Z and the speed allowed, which is accepted."""
    soft = "boundary.ball_stiffness_factor=0.01"
    z = C.platen_impedance_ratio(C.config_with_overrides(C.load_config(TABLE2), ["loading.platen_velocity=0.5"]))
    assert z == pytest.approx(0.5 * math.sqrt(2630.0 * 88e9) / 1e6, rel=1e-12)
    assert C.velocity_servo_lag(C.config_with_overrides(C.load_config(TABLE2), ["loading.platen_velocity=0.5", soft])) \
        < C.MAX_VELOCITY_LAG
    with pytest.raises(C.ConfigError) as err:
        table2_velocity("loading.platen_velocity=0.5", soft)
    msg = str(err.value)
    allowed = 0.5 * C.MAX_VELOCITY_IMPEDANCE / z
    assert "loading.platen_velocity = 0.5: too fast for a quasi-static load in boundary.mode = 'velocity'" in msg
    assert f"Z = rho c v_p / sigma_3 = {z:.3g}" in msg and f"need loading.platen_velocity <= {allowed:.3g} m/s" in msg
    assert "columns' servo" not in msg
    table2_velocity(f"loading.platen_velocity={0.99 * allowed!r}", soft)
    # both problems at once: two messages
    with pytest.raises(C.ConfigError) as err:
        table2_velocity("loading.platen_velocity=0.5")
    assert "columns' servo" in str(err.value) and "quasi-static" in str(err.value)


def test_softer_boundary_balls(velocity_run):
    """``boundary.ball_stiffness_factor`` scales the balls' kn and ks (not the particles'); their
    contacts with the specimen take the series stiffness of Eq. 12, the config's
    ball_contact_kn; the lag Lambda falls with it."""
    d, cfg = velocity_run
    soft = C.config_with_overrides(cfg, ["boundary.ball_stiffness_factor=0.01"])
    sim, _, _, _ = ck.load_checkpoint(pipeline.run_file(d), stage="seat")
    n0 = sim.particles.n
    kn, ks = C.ball_kn(cfg), C.ball_ks(cfg)
    state = columns.build(sim, soft)
    p = sim.particles
    balls = np.concatenate([state["left_index"], state["right_index"]])
    assert np.all(p.kn[balls] == 0.01 * kn) and np.all(p.ks[balls] == 0.01 * ks)
    assert np.all(p.kn[:n0] == kn) and np.all(p.ks[:n0] == ks)
    sim.rebuild()
    c = sim.contacts
    mixed = np.isin(c.pair_i, balls) != np.isin(c.pair_j, balls)
    assert mixed.any()
    np.testing.assert_allclose(c.pair_par[mixed, 0], C.ball_contact_kn(soft), rtol=1e-12)
    np.testing.assert_allclose(C.ball_contact_kn(soft), 0.01 * kn * kn / (1.01 * kn), rtol=1e-12)
    assert C.velocity_servo_lag(soft) < 0.2 * C.velocity_servo_lag(cfg)


def test_velocity_limits_off_accepts_the_refused_load():
    """``servo.velocity_limits = false`` (the measurements' runs) accepts what the check refuses,
    in velocity mode only: nothing else about the config changes."""
    on = C.config_with_overrides(C.load_config(TABLE2), ["loading.platen_velocity=0.5"])
    off = table2_velocity("loading.platen_velocity=0.5", "servo.velocity_limits=false")
    assert C.velocity_problems(off) == [] and C.velocity_problems(on) == []
    # the same config with the key on: both problems (checked on a copy, which validation refuses)
    assert len(C.velocity_problems(off.model_copy(update={"servo": off.servo.model_copy(
        update={"velocity_limits": True})}))) == 2


def test_stored_run_of_a_now_refused_load_still_reads(tmp_path):
    """A run stored before the refusal existed (its config now refused for a new run) still reads:
    the run file's config loads with ``stored``, and its report's data reader opens it; a new run
    of the same config, and a branch of it, are refused."""
    text = C.config_to_toml(table2_velocity("loading.platen_velocity=0.1", "servo.velocity_limits=false"))
    text = text.replace("velocity_limits = false", "velocity_limits = true")
    with pytest.raises(C.ConfigError, match="too fast for the columns' servo"):
        C.config_from_toml_text(text)
    cfg = C.config_from_toml_text(text, stored=True)
    assert cfg.servo.velocity_limits and cfg.loading.platen_velocity == 0.1
    d = tmp_path / "old"
    pipeline.create(d, cfg)
    assert pipeline.load_config(d) == cfg
    with pytest.raises(C.ConfigError, match="too fast for the columns' servo"):
        C.config_with_overrides(pipeline.load_config(d), ["name=\"branch\""])
