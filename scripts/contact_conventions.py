"""The effect of the engine's two contact conventions (engine.onset_correction, engine.lever_arm)
on the closed-form scenes of biaxcli/scenes.py; docs/engine.md quotes its output.

    PYTHONPATH=. python3 scripts/contact_conventions.py [--steps N]

For each of the four settings it prints: the head-on collision's duration over pi sqrt(m_eff/Kn)
and its restitution (ball-ball, and a disk dropped normally on a wall), the rolling speed a
sliding disk ends at over 2/3 v0, the energy an oblique frictional impact does not account for,
and the largest drift of the total energy of an undamped 144-disk packing (frictionless and
frictional), relative to its mechanical energy, over N steps (default 50,000).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from biaxcli.engine import Particles, Simulation, Walls
from biaxcli.scenes import KN, MASS, RHO, R, head_on_pair, hex_box, series, shake, sliding_disk

SETTINGS = [(True, "contact_point"), (False, "contact_point"), (True, "radius"), (False, "radius")]


def collision(options: dict, wall: bool) -> tuple[float, float]:
    """(duration / pi sqrt(m_eff / Kn), restitution) of a normal impact at 0.1 m/s, timed from the
    free-flight lines before and after (as tests/test_engine.py does)."""
    gap, v_in = 1.3e-5, 0.1
    if wall:
        p = Particles.from_arrays([[0.0, R + gap]], [R], density=RHO, kn=KN, ks=KN, mu=0.5, velocities=[[0.0, -v_in]])
        w = Walls()
        w.add("bottom", (0.0, 0.0), (0.0, 1.0), kn=KN, ks=KN, mu=0.5)
        expected = math.pi * math.sqrt(MASS / series(KN, KN))
        gap_of = lambda: p.positions[0, 1] - R
        speed_of = lambda: p.velocities[0, 1]
    else:
        p, w = head_on_pair(KN, gap, v_in), None
        expected = math.pi * math.sqrt(0.5 * MASS / series(KN, KN))
        gap_of = lambda: p.positions[1, 0] - p.positions[0, 0] - 2 * R
        speed_of = lambda: p.velocities[1, 0] - p.velocities[0, 0]
    sim = Simulation(p, w, local_damping=0.0, **options)
    times, gaps = [], []
    for _ in range(400):
        times.append(sim.time)
        gaps.append(gap_of())
        sim.run(1)
    v_out = speed_of()
    t_off = times[-1] - gaps[-1] / v_out
    t_on = times[0] + gaps[0] / v_in
    return (t_off - t_on) / expected, v_out / v_in


def sliding(options: dict) -> float:
    """Final rolling speed of the sliding disk over 2/3 v0 (scenes.sliding_disk)."""
    g, v0 = 9.81, 0.1
    p, w = sliding_disk(v0, g, 3.0 * KN, mu=0.3)
    sim = Simulation(p, w, local_damping=0.0, gravity=(0.0, -g), **options)
    sim.run(int(1.5 * (v0 / 3.0) / (0.3 * g) / sim.dt))
    vx = []
    for _ in range(1000):
        sim.run(10)
        vx.append(p.velocities[0, 0])
    return float(np.mean(vx)) / (2.0 / 3.0 * v0)


def oblique(options: dict) -> float:
    """Energy error (total after / before - 1) of an oblique frictional ball-ball impact."""
    p = Particles.from_arrays([[0.0, 0.0], [2 * R + 1e-5, 0.0]], [R, R], density=RHO, kn=KN, ks=KN, mu=0.3,
                              velocities=[[0.0, 0.0], [-0.1, 0.1]])
    sim = Simulation(p, local_damping=0.0, **options)
    e0 = sim.energy_balance()["total"]
    sim.run(200)
    return sim.energy_balance()["total"] / e0 - 1.0


def packing_drift(options: dict, mu: float, steps: int) -> float:
    """Largest |total energy - initial| / initial mechanical energy of an undamped hex_box."""
    p, w, _ = hex_box(spread=0.02, seed=1, mu=mu, wall_mu=mu)
    shake(p, seed=3 if mu == 0.0 else 11, speed=0.2 if mu == 0.0 else 0.5)
    if mu == 0.0:
        p.omega[:] = 0.0
    sim = Simulation(p, w, local_damping=0.0, **options)
    e0 = sim.energy_balance()
    mech0 = e0["kinetic"] + e0["elastic"]
    worst = 0.0
    for _ in range(10):
        sim.run(steps // 10)
        worst = max(worst, abs(sim.energy_balance()["total"] - e0["total"]) / mech0)
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=50_000, help="steps of the packing runs")
    args = ap.parse_args()
    print("| onset_correction | lever_arm | pair duration | pair restitution | wall duration | wall restitution "
          "| sliding v / (2/3 v0) | oblique energy error | drift, frictionless | drift, mu 0.5 |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for onset, arm in SETTINGS:
        options = {"onset_correction": onset, "lever_arm": arm}
        pd, pe = collision(options, wall=False)
        wd, we = collision(options, wall=True)
        row = [str(onset).lower(), arm, f"{pd:.5f}", f"{pe:.6f}", f"{wd:.5f}", f"{we:.6f}", f"{sliding(options):.5f}",
               f"{oblique(options):+.2e}", f"{packing_drift(options, 0.0, args.steps):.2e}",
               f"{packing_drift(options, 0.5, args.steps):.2e}"]
        print("| " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
