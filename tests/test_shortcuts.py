"""Work a scene does not need is skipped, with the same result as the full computation
(issue: model only what a scene needs).

* frictionless scenes (ks = 0 or mu = 0 everywhere, no spin): no tangential law, no rotation
  (Simulation.shear_active -> kernels' ``shear``/``rotation`` flags);
* rolling resistance off: its kernels are not called (tests/test_rolling.py checks that the
  rolling stiffness then changes nothing);
* membranes detected again only when the boundary can have changed (stages.membranes.Membranes):
  against detection at every control interval;
* no applied force and no damping: the gather keeps no damping or work accounts (they are zero).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from biaxcli.engine import Simulation
from test_engine import KN, hex_box, shake, state_arrays


def _frictionless(ks: float, mu: float, force_full: bool) -> Simulation:
    p, w, _ = hex_box(spread=0.02, seed=7, ks=ks, mu=mu, wall_mu=mu)
    shake(p, seed=17)
    p.omega[:] = 0.0
    w.velocity[w.index("top")] = (0.0, -0.05)
    sim = Simulation(p, w, local_damping=0.3, viscous_damping=0.05)
    if force_full:
        sim.shear_active = lambda: True
    sim.run(2000)
    return sim


@pytest.mark.parametrize("ks, mu", [(0.0, 0.5), (KN, 0.0), (0.0, 0.0)])
def test_frictionless_shortcut_equals_full_computation(ks, mu):
    fast = _frictionless(ks, mu, force_full=False)
    assert not fast.shear_active()
    full = _frictionless(ks, mu, force_full=True)
    a, b = state_arrays(fast), state_arrays(full)
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert np.array_equal(fast.energy, full.energy)
    assert fast.rebuilds == full.rebuilds > 1


def test_friction_or_spin_uses_the_full_law():
    p, w, _ = hex_box(spread=0.02, seed=7, ks=KN, mu=0.5, wall_mu=0.0)
    assert Simulation(p, w).shear_active()
    p, w, _ = hex_box(spread=0.02, seed=7, ks=0.0, mu=0.0, wall_mu=0.0)
    p.omega[3] = 1.0
    assert Simulation(p, w).shear_active()  # a spinning disk keeps turning: rotation integrated


# ------------------------------------------------------------------------------------------------
# membrane detection only when the boundary can have changed (stages.membranes.Membranes)


def _load_records(d: Path):
    """(config, load history, load's stage record) of the run in ``d``."""
    from biaxcli import checkpoint as ck
    from biaxcli import pipeline

    f = pipeline.run_file(d)
    return pipeline.load_config(d), ck.read_history(f, "load"), ck.read_stages(f)["load"]


def _quick_run(tmp_path, fraction: float):
    """quick.toml with ``fraction``, loaded at the engine's factor 0.3 (the figures below were
    measured there: detections follow the motion, intervals 1/f, so their ratio depends on f)."""
    from biaxcli import config as C
    from biaxcli import pipeline

    root = Path(__file__).resolve().parents[1]
    cfg = C.config_with_overrides(C.load_config(root / "configs" / "quick.toml"),
                                  [f"boundary.redetect_fraction={fraction}", "loading.timestep_factor=0.3",
                                   # the trajectory the figures below were measured on (placement order;
                                   # with the cell order, fraction 0's homogenize ends at a ratio of 1.5e-3
                                   # after its 50,000 settle cycles, against 1e-3 asked)
                                   "generate.spatial_order=false"])
    d = tmp_path / f"redetect{fraction}"
    pipeline.create(d, cfg)
    assert pipeline.execute(d)
    return _load_records(d)


def test_membrane_redetection_shortcut_against_detection_every_interval(tmp_path):
    """quick.toml through load, membranes detected at every control interval (fraction 0) and
    only after a particle or platen moved a quarter slice (the default).  Measured: 483 against
    17 detections; platen stress within 0.5 % row by row (the specimen's own sensitivity: runs
    that differ in any detail drift apart by that much), peak deviator 0.624 and 0.630 MPa;
    applied confining stress off by at most 7.4e-4, the bound being the platens' travel between
    detections over the height, 2 x 0.25 dy / H = 7.8e-4."""
    from biaxcli import config as C

    cfg, full, full_rec = _quick_run(tmp_path, 0.0)
    fast_cfg, fast, fast_rec = _quick_run(tmp_path, 0.25)
    assert fast_cfg.boundary.redetect_fraction == 0.25
    assert fast_cfg == C.config_with_overrides(cfg, ["boundary.redetect_fraction=0.25"])
    intervals = full_rec["load_cycles"] // 10
    assert intervals <= full_rec["membrane_detections"] <= intervals + 1  # + the reference width
    assert fast_rec["membrane_detections"] < intervals / 10
    target = cfg.servo.confining_stress
    dy = cfg.boundary.slice_factor * cfg.particles.r_min
    bound = 2 * 0.25 * dy / cfg.specimen.height
    assert np.abs(full["sigma_x_applied"] / target - 1).max() < 1e-4
    assert np.abs(fast["sigma_x_applied"] / target - 1).max() <= bound * 1.05  # H shrinks ~1 % meanwhile
    assert np.allclose(fast["force_left"], fast["force_right"], rtol=1e-12)
    n = min(full["eps_y"].size, fast["eps_y"].size)
    assert n >= 40
    assert np.allclose(fast["sigma_y_platen"][:n], full["sigma_y_platen"][:n], rtol=1e-2)
    q = lambda h: float(np.max(h["sigma_y_platen"] - h["sigma_x_applied"]))
    assert abs(q(fast) / q(full) - 1) < 2e-2


def test_membranes_detect_again_only_after_enough_motion():
    from biaxcli import config as C
    from biaxcli.engine import Walls
    from biaxcli.stages import membranes

    root = Path(__file__).resolve().parents[1]
    cfg = C.load_config(root / "configs" / "quick.toml")
    p, _, (x0, x1, y0, y1) = hex_box(spread=0.02, seed=7)
    w = Walls()
    w.add("bottom", (0.0, y0), (0.0, 1.0), kn=KN)
    w.add("top", (0.0, y1), (0.0, -1.0), kn=KN)
    sim = Simulation(p, w)
    state: dict = {}
    mem = membranes.Membranes(state)
    sigma = 1e6
    first = mem.update(sim, cfg, sigma)
    forces = p.external_force.copy()
    assert state["membrane_detections"] == 1 and forces[:, 0].any()
    limit = cfg.boundary.redetect_fraction * cfg.boundary.slice_factor * float(p.radius.min())
    # a buried particle moves a little less than the limit: no new detection, forces kept
    inner = int(np.argmin(np.abs(p.positions[:, 0] - 0.5 * (x0 + x1)) + np.abs(p.positions[:, 1] - 0.5 * (y0 + y1))))
    p.positions[inner, 0] += 0.99 * limit
    again = mem.update(sim, cfg, sigma)
    assert state["membrane_detections"] == 1 and np.array_equal(p.external_force, forces)
    assert all(np.array_equal(again[k][0], first[k][0]) for k in first)
    # a boundary particle moves past it: detected again, the same as a fresh detection
    edge = int(first["left"][0][0])
    p.positions[edge, 0] -= 1.5 * limit
    now = mem.update(sim, cfg, sigma)
    assert state["membrane_detections"] == 2
    fresh = p.external_force.copy()
    ref = membranes.apply_pressure(sim, cfg, sigma)
    assert np.array_equal(fresh, p.external_force)
    assert all(np.array_equal(now[k][1], ref[k][1]) for k in ref)
    # a platen moves past it: detected again
    w.point[w.index("top"), 1] -= 1.5 * limit
    mem.update(sim, cfg, sigma)
    assert state["membrane_detections"] == 3
    # a new pressure on the unmoved membrane (a loading path's every interval): the same
    # membrane, its forces at the new pressure, no new detection (Membranes._repressure)
    at_sigma = p.external_force.copy()
    mem.update(sim, cfg, 2 * sigma)
    assert state["membrane_detections"] == 3
    assert np.allclose(p.external_force, 2.0 * at_sigma, rtol=1e-12, atol=0.0)
    # a stage that resumes from the state finds the same membrane
    assert all(np.array_equal(membranes.Membranes(dict(state)).sides()[k][0], mem.sides()[k][0]) for k in ref)
    # fraction 0: every call detects
    cfg0 = C.config_with_overrides(cfg, ["boundary.redetect_fraction=0"])
    mem.update(sim, cfg0, 2 * sigma)
    mem.update(sim, cfg0, 2 * sigma)
    assert state["membrane_detections"] == 5


def test_position_scan_equals_the_separate_passes():
    """The load stage's one pass per control interval (membranes.position_scan) gives what the
    numpy passes it replaced gave: the blow-up check, the re-detection test's displacement and the
    specimen's x-range, bit for bit."""
    from biaxcli.stages import membranes

    rng = np.random.default_rng(3)
    pos = rng.uniform(-1.0, 1.0, (1001, 2))
    ref = pos + rng.normal(0.0, 1e-3, pos.shape)
    mask = rng.random(1001) < 0.7
    finite, moved, lo, hi = membranes.position_scan(pos, ref, mask)
    assert finite
    assert moved == membranes._max_displacement(pos, ref) == float(np.sqrt(np.max(np.sum((pos - ref) ** 2, axis=1))))
    assert (lo, hi) == (float(pos[mask, 0].min()), float(pos[mask, 0].max()))
    assert membranes.position_scan(pos, None, None)[1:] == (0.0, float(pos[:, 0].min()), float(pos[:, 0].max()))
    for bad_value in (np.nan, np.inf, -np.inf):
        for col in (0, 1):
            bad = pos.copy()
            bad[500, col] = bad_value
            assert not membranes.position_scan(bad, None, None)[0]
            assert not membranes.position_scan(bad, ref, mask)[0]


# ------------------------------------------------------------------------------------------------
# no damping or work accounts where alpha = 0 and nothing is applied (kernels.gather_and_integrate)


def test_unloaded_undamped_gather_shortcut_equals_full_accounts():
    from biaxcli.engine import kernels

    p, w, _ = hex_box(spread=0.02, seed=7, mu=0.5, wall_mu=0.5)
    shake(p, seed=17)
    sim = Simulation(p, w, local_damping=0.0)
    sim.run(500)  # contacts loaded, particles moving
    c = sim.contacts
    out = {}
    for loaded in (True, False):
        q = {k: getattr(p, k).copy() for k in ("positions", "velocities", "omega", "theta", "force",
                                                "acceleration", "moment")}
        res = kernels.gather_and_integrate(q["positions"], q["velocities"], q["omega"], q["theta"], p.mass, p.inertia,
                                           q["force"], q["acceleration"], q["moment"], p.external_force, p.fixed,
                                           c.row_ptr, c.col_ptr, c.col_pair, c.pair_out, c.wall_ptr, c.wall_out,
                                           0.0, 0.0, 0.0, sim.dt, c.ref_positions, sim.damping_frame, True, loaded)
        out[loaded] = (q, res)
    (full, res_full), (fast, res_fast) = out[True], out[False]
    assert res_full == res_fast and res_fast[0] == 0.0 and res_fast[1] == 0.0
    assert np.abs(full["velocities"] - p.velocities).max() > 0.0  # the step did something
    for k in full:
        assert np.array_equal(full[k], fast[k]), k


# ------------------------------------------------------------------------------------------------
# compiled specializations of the pair kernel: no dashpots (visc_ratio None) and one parameter row
# shared by every pair (par_uniform) against the general kernel


def test_pair_kernel_specializations_equal_the_general_kernel():
    from biaxcli.engine import kernels

    p, w, _ = hex_box(spread=0.02, seed=7, mu=0.5, wall_mu=0.5)
    shake(p, seed=17)
    sim = Simulation(p, w, local_damping=0.0)
    sim.run(500)
    c = sim.contacts
    assert c.par_uniform is not None and c.par_uniform == tuple(c.pair_par[0])
    on = c.fn > 0
    assert on.any() and (~on).any() and (c.fs != 0).any()  # touching, apart and loaded shear springs
    out = []
    for visc, uniform in ((0.0, None), (None, None), (None, c.par_uniform)):
        fs, pair_out, pair_fn = c.fs.copy(), c.pair_out.copy(), c.pair_fn.copy()
        sums = kernels.ball_ball_forces(p.positions, p.velocities, p.omega, p.radius, p.mass, p.acceleration,
                                        c.pair_i, c.pair_j, c.pair_par, fs, pair_out, pair_fn, sim.dt, visc, 1e3,
                                        True, uniform)
        out.append((fs, pair_out, pair_fn, sums))
    for fs, pair_out, pair_fn, sums in out[1:]:
        assert np.array_equal(fs, out[0][0]) and np.array_equal(pair_out, out[0][1])
        assert np.array_equal(pair_fn, out[0][2]) and sums[0] == out[0][3][0]
    assert sums[0] > 0.0  # some contact slid this step


def test_differing_pair_parameters_use_the_general_kernel():
    p, w, _ = hex_box(spread=0.02, seed=7, mu=0.5, wall_mu=0.5)
    sim = Simulation(p, w)
    assert sim.contacts.par_uniform is not None
    p.mu[0] = 0.1  # one weak disk
    sim.properties_changed()
    assert sim.contacts.par_uniform is None
