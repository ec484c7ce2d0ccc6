"""Stage ``generate``: the radius-expansion method of PFC's fishtank, as the paper describes it.

1. Radii uniform in [Rmin, Rmax]; their number from the box area and the target porosity with
   the mean radius, N = A (1 - n) / (pi r_mean^2) (this gives Table 2's 563 balls).
2. Random placement without overlap at ``initial_size_factor`` of the final size inside four
   walls (the paper's Fig. 1a: half size).
3. Radii multiplied by Eq. (14), m = sqrt((1 - n_desired) / (1 - n_measured)); the box is fixed,
   so one multiplication meets the target areal porosity exactly.
4. Equilibrate with zero friction and zero shear stiffness, then assign friction and shear
   stiffness and re-equilibrate (equilibrium: unbalanced-force ratio below
   ``generate.equilibrium_ratio``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import config as C
from ..engine import Particles, Simulation
from . import base
from .materials import ball_stiffness, engine_options, wall_stiffness

#: porosity below which disks cannot be packed without overlaps everywhere: the hexagonal
#: packing's 1 - pi / (2 sqrt 3) = 0.0931
HEXAGONAL_POROSITY = 1.0 - math.pi / (2.0 * math.sqrt(3.0))


@njit(cache=True)
def _random_placement(radius, width, height, seed_state, max_attempts):
    """Sequential random placement without overlap in [0, width] x [0, height].

    ``seed_state`` [2] uint64 seeds numba's generator.  Returns (positions [n, 2], placed count).
    """
    np.random.seed(seed_state)
    n = radius.shape[0]
    pos = np.zeros((n, 2))
    rmax = radius.max()
    size = 2.0 * rmax
    nx = max(int(width / size), 1)
    ny = max(int(height / size), 1)
    sx = width / nx
    sy = height / ny
    head = np.full(nx * ny, -1, dtype=np.int64)
    nxt = np.full(n, -1, dtype=np.int64)
    for p in range(n):
        r = radius[p]
        ok = False
        for _ in range(max_attempts):
            x = r + np.random.random() * (width - 2 * r)
            y = r + np.random.random() * (height - 2 * r)
            cx = min(int(x / sx), nx - 1)
            cy = min(int(y / sy), ny - 1)
            ok = True
            for oy in range(-1, 2):
                yy = cy + oy
                if yy < 0 or yy >= ny or not ok:
                    continue
                for ox in range(-1, 2):
                    xx = cx + ox
                    if xx < 0 or xx >= nx:
                        continue
                    q = head[yy * nx + xx]
                    while q >= 0:
                        dx = pos[q, 0] - x
                        dy = pos[q, 1] - y
                        if dx * dx + dy * dy < (r + radius[q]) ** 2:
                            ok = False
                            break
                        q = nxt[q]
                    if not ok:
                        break
            if ok:
                pos[p, 0] = x
                pos[p, 1] = y
                c = cy * nx + cx
                nxt[p] = head[c]
                head[c] = p
                break
        if not ok:
            return pos, p
    return pos, n


def areal_porosity(radius: np.ndarray, width: float, height: float) -> float:
    """Gross areal porosity 1 - sum(pi r^2) / (w H) (overlaps not subtracted, as in PFC)."""
    return 1.0 - float(np.sum(np.pi * radius**2)) / (width * height)


def start(sim, cfg, rng: np.random.Generator):
    """Place the disks at reduced size, expand them by Eq. (14), and set up a frictionless
    simulation inside four walls."""
    sp, pa = cfg.specimen, cfg.particles
    width, height = sp.width, sp.height
    r_min, r_max = pa.r_min, pa.r_min * pa.r_ratio
    if pa.porosity <= HEXAGONAL_POROSITY:
        raise base.StageError(
            f"particles.porosity = {pa.porosity}: disks cannot reach a gross porosity at or below the hexagonal "
            f"packing's {HEXAGONAL_POROSITY:.4f} without overlapping everywhere; choose a larger porosity")
    n = C.fishtank_particle_count(cfg)  # N = A (1 - n) / (pi r_mean^2): Table 2's 563
    radius = rng.uniform(r_min, r_max, size=n)
    small = radius * cfg.generate.initial_size_factor
    seed = rng.integers(0, 2**31 - 1)
    pos, placed = _random_placement(small, width, height, int(seed), 2000)
    if placed < n:
        raise base.StageError(
            f"generate: only {placed} of {n} disks fit at generate.initial_size_factor = "
            f"{cfg.generate.initial_size_factor}; lower that factor")
    n_measured = areal_porosity(small, width, height)
    factor = math.sqrt((1.0 - pa.porosity) / (1.0 - n_measured))  # Eq. (14)
    radius = small * factor
    kn, ks = ball_stiffness(cfg)
    particles = Particles.from_arrays(pos, radius, density=pa.density, kn=kn, ks=0.0, mu=0.0, thickness=sp.thickness)
    kn_lat, kn_ver, _, _ = wall_stiffness(cfg)
    walls = base.box_walls(width, height, kn_lat, kn_ver, 0.0, 0.0, 0.0)
    sim = Simulation(particles, walls, **engine_options(cfg, radius))
    state = {"phase": "frictionless", "phase_cycles": 0, "expansion_factor": factor,
             "porosity_target": pa.porosity, "porosity_reached": areal_porosity(radius, width, height),
             "particles": n}
    return sim, state


def assign_friction(sim: Simulation, cfg) -> None:
    """Give the particles and walls their shear stiffness and friction (Table 1)."""
    kn, ks = ball_stiffness(cfg)
    sim.particles.ks[:] = ks
    sim.particles.mu[:] = cfg.particles.friction
    _, _, ks_lat, ks_ver = wall_stiffness(cfg)
    for name in base.BOX_WALLS:
        k = sim.walls.index(name)
        sim.walls.ks[k] = ks_ver if name in ("bottom", "top") else ks_lat
        sim.walls.mu[k] = cfg.walls.friction
    sim.properties_changed()


def advance(sim: Simulation, cfg, state: dict, cycles: int) -> base.StepReport:
    """Equilibrate the current phase for up to ``cycles`` cycles."""
    g = cfg.generate
    done_cycles = 0
    ratio = sim.unbalanced_ratio()
    rows = {"cycle": [], "unbalanced_ratio": [], "kinetic_energy": [], "phase": []}
    while done_cycles < cycles:
        sim.run(base.CONTROL_INTERVAL)
        done_cycles += base.CONTROL_INTERVAL
        state["phase_cycles"] += base.CONTROL_INTERVAL
        ratio = sim.unbalanced_ratio()
        if sim.step_count % cfg.loading.history_interval < base.CONTROL_INTERVAL:
            rows["cycle"].append(sim.step_count)
            rows["unbalanced_ratio"].append(ratio)
            rows["kinetic_energy"].append(sim.kinetic_energy())
            rows["phase"].append(0.0 if state["phase"] == "frictionless" else 1.0)
        if ratio < g.equilibrium_ratio:
            if state["phase"] == "frictionless":
                assign_friction(sim, cfg)
                state["phase"] = "frictional"
                state["phase_cycles"] = 0
            else:
                state["phase"] = "done"
                break
        elif state["phase_cycles"] > g.max_cycles:
            raise base.StageError(
                f"generate ({state['phase']}): no equilibrium after {g.max_cycles} cycles (generate.max_cycles); "
                f"unbalanced ratio {ratio:.3g} > generate.equilibrium_ratio = {g.equilibrium_ratio}")
    done = state["phase"] == "done"
    frac = 0.0 if ratio <= 0 else min(1.0, max(0.0, math.log10(max(ratio, 1e-12)) / math.log10(g.equilibrium_ratio)))
    frac = 0.5 * frac + (0.5 if state["phase"] != "frictionless" else 0.0)
    return base.StepReport(done_cycles, done, "unbalanced ratio", ratio, 1.0 if done else frac,
                           {k: np.asarray(v, dtype=np.float64) for k, v in rows.items()},
                           {"particles": state["particles"], "porosity": state["porosity_reached"],
                            "expansion_factor": state["expansion_factor"]} if done else {})
