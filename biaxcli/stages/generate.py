"""Stage ``generate``: the radius-expansion method of PFC's fishtank, as the paper describes it.

1. Radii uniform in [Rmin, Rmax]; their number from the box area and the target porosity with
   the mean radius, N = A (1 - n) / (pi r_mean^2) (this gives Table 2's 563 balls).  With another
   ``particles.size_distribution`` the diameters are drawn so that their grading *by mass* is the
   requested one, and N = A (1 - n) / (pi E_N[d^2] / 4) (:mod:`biaxcli.config.grading`); the Eq. 14
   expansion below then meets the porosity exactly, scaling every diameter by one factor.
2. Random placement without overlap at ``initial_size_factor`` of the final size inside four
   walls (the paper's Fig. 1a: half size).
3. Radii multiplied by Eq. (14), m = sqrt((1 - n_desired) / (1 - n_measured)); the box is fixed,
   so one multiplication meets the target areal porosity exactly.  "Fixed" is meant literally:
   during generation every wall is at least as stiff as the balls (wall kn = max(beta, 1) x ball
   kn); with soft lateral walls (Table 2's beta_x = 0.01) the expanded disks would sink about
   half a radius into them instead of filling the box.  With ``generate.spatial_order`` the
   disks are then numbered along the neighbour grid's cells (the placement's order is random
   in space; docs/engine.md, "Memory order of the particles").
4. Equilibrate with zero friction and zero shear stiffness (phase ``frictionless``).
5. Install the isotropic seating stress (phase ``isotropic``, PFC's material-genesis step
   "install isotropic stress", Potyondy & Cundall 2004): all radii are multiplied by one factor,
   the assembly re-equilibrated (still frictionless, rigid box), until the mean wall stress is
   within :data:`ISOTROPIC_TOLERANCE` of sigma_0 = the mean of the servo targets.  Each
   multiplication aims at most a factor :data:`MAX_STRESS_CHANGE` below (or above) the current
   stress; the factor comes from the mean relative contact overlap (stress is proportional to overlap for linear
   contacts) and, after the first, from the measured response (secant).  At most
   ``generate.max_expansions`` multiplications (Eq. 14's counts as the first).
6. Give the walls their Table 1 stiffness (beta_x, beta_y), the balls and walls their shear
   stiffness and friction, and re-equilibrate (phase ``frictional``; equilibrium: unbalanced-force
   ratio below ``generate.equilibrium_ratio``).

Why step 5: Eq. (14) at the paper's porosities leaves a stress orders of magnitude above the
seating stress in the box.  Letting the seat servo remove it by moving walls, with friction already
on, unloads the packing to a marginal state (near-isostatic coordination, many rattlers) that
creeps under the platens for far longer than any servo setting can cure.  Reducing the stress with
the friction off, by shrinking every radius by the same factor, keeps the jammed frictionless
structure, and seat then only trims.  The price is the porosity: the seated specimen's gross
porosity is what the seating stress allows (reported as ``porosity_final``; ``porosity`` stays the
paper's n of step 3).  The measurements behind this: docs/config.md, ``[servo]`` ("Why gain = 0.5
...") and ``[generate]``.

sigma_0 comes from ``[servo]``, so the generated specimen depends on the servo targets: a
``biax branch --from generate`` to other targets seats the same specimen (installed at the
original run's sigma_0) at the new stresses, which is what a study over confining stresses wants,
but is not bit-identical to a fresh run at those stresses.

An imported packing (``generate.from``, :mod:`biaxcli.config.files`) replaces steps 1-5: the disks
are placed as the file gives them (no expansion, no radius change; ``particles.porosity``,
``r_min``, ``r_ratio`` and ``size_distribution`` are not used), in the box [0, w] x [0, H], the walls
at their Table 1 stiffness, the friction assigned at once (the file's ``friction`` column where it
has one), and the packing equilibrated (phase ``frictional``); seat then servoes it to the
targets.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import config as C
from ..config import ball_stiffness, engine_options, wall_stiffness
from ..config import files as config_files
from ..config.grading import grading_of, sample_diameters, sample_grading
from ..engine import Particles, Simulation
from ..engine.neighbors import spatial_order
from . import base, registry

#: this stage's name, modes and the config keys it reads (:mod:`biaxcli.stages.registry`)
STAGE = registry.GENERATE

#: porosity below which disks cannot be packed without overlaps everywhere: the hexagonal
#: packing's 1 - pi / (2 sqrt 3) = 0.0931
HEXAGONAL_POROSITY = 1.0 - math.pi / (2.0 * math.sqrt(3.0))

#: the isotropic stress of step 5 is installed when the mean wall stress is within this fraction
#: of sigma_0 (the seat servo then trims every wall to ``servo.tolerance``)
ISOTROPIC_TOLERANCE = 0.05
#: one radius multiplication of step 5 aims at most this factor below (or above) the current
#: stress, so that no multiplication removes all the overlap at once and unjams the packing
MAX_STRESS_CHANGE = 10.0
#: the history's ``phase`` series: 0 frictionless (after Eq. 14), 0.5 isotropic-stress
#: installation, 1 frictional
PHASE_CODE = {"frictionless": 0.0, "isotropic": 0.5, "frictional": 1.0, "done": 1.0}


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
    packing = getattr(cfg.generate, "from")
    if packing is not None:
        return start_imported(cfg, packing)
    r_min, r_max = pa.r_min, pa.r_min * pa.r_ratio
    if pa.porosity <= HEXAGONAL_POROSITY:
        raise base.StageError(
            f"particles.porosity = {pa.porosity}: disks cannot reach a gross porosity at or below the hexagonal "
            f"packing's {HEXAGONAL_POROSITY:.4f} without overlapping everywhere; choose a larger porosity")
    n = C.fishtank_particle_count(cfg)  # N = A (1 - n) / (pi r_mean^2): Table 2's 563
    kind = pa.size_distribution.kind
    if kind == "uniform":
        radius = rng.uniform(r_min, r_max, size=n)
    else:  # by mass, as a laboratory grading (config.grading)
        radius = 0.5 * sample_diameters(grading_of(pa), n, rng)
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
    if cfg.generate.spatial_order:
        # renumbered once, before the first step, so that every later stage (and its particle
        # indices) sees this order: the partners of a contact are then near in memory
        order = spatial_order(pos, radius, engine_options(cfg, radius)["skin"])
        pos, radius = pos[order], radius[order]
    kn, ks = ball_stiffness(cfg)
    particles = Particles.from_arrays(pos, radius, density=pa.density, kn=kn, ks=0.0, mu=0.0, thickness=sp.thickness)
    kn_lat, kn_ver, _, _ = wall_stiffness(cfg)
    # a rigid box while generating (step 3): walls at least as stiff as the balls
    walls = base.box_walls(width, height, max(kn_lat, kn), max(kn_ver, kn), 0.0, 0.0, 0.0)
    sim = Simulation(particles, walls, **engine_options(cfg, radius))
    base.set_timestep_factor(sim, cfg.generate.timestep_factor)
    state = {"phase": "frictionless", "phase_cycles": 0, "expansion_factor": factor,
             "porosity_target": pa.porosity, "porosity_reached": areal_porosity(radius, width, height),
             "particles": n, "expansions": 1, "isotropic_target": isotropic_target(cfg),
             "radius_factor": 1.0, "last_shrink": 0.0, "last_stress": 0.0, "isotropic_stress": 0.0}
    return sim, state


def start_imported(cfg, path: str):
    """The simulation of an imported packing (module docstring): the file read and checked
    (:func:`biaxcli.config.files.read_packing`; its content must still have the config's
    SHA-256), the walls at Table 1 stiffness, friction assigned; phase ``frictional``."""
    sp, pa = cfg.specimen, cfg.particles
    try:
        pk = config_files.read_packing(path, cfg.generate.from_sha256, sp.width, sp.height)
    except config_files.PackingError as exc:
        raise base.StageError("generate: " + "; ".join(exc.problems)) from None
    pos = np.column_stack([pk["x"], pk["y"]])
    kn, _ = ball_stiffness(cfg)
    particles = Particles.from_arrays(pos, pk["r"], density=pa.density, kn=kn, ks=0.0, mu=0.0, thickness=sp.thickness)
    if "density" in pk:  # the file's own densities: m = rho pi r^2 t, I = m r^2 / 2
        particles.mass[:] = pk["density"] * np.pi * particles.radius**2 * sp.thickness
        particles.inertia[:] = 0.5 * particles.mass * particles.radius**2
    kn_lat, kn_ver, _, _ = wall_stiffness(cfg)
    walls = base.box_walls(sp.width, sp.height, kn_lat, kn_ver, 0.0, 0.0, 0.0)
    sim = Simulation(particles, walls, **engine_options(cfg, particles.radius))
    base.set_timestep_factor(sim, cfg.generate.timestep_factor)
    assign_friction(sim, cfg, pk.get("friction"))
    n = particles.n
    porosity = areal_porosity(particles.radius, sp.width, sp.height)
    state = {"phase": "frictional", "phase_cycles": 0, "expansion_factor": 1.0, "porosity_target": porosity,
             "porosity_reached": porosity, "particles": n, "expansions": 0, "isotropic_target": 0.0,
             "radius_factor": 1.0, "last_shrink": 0.0, "last_stress": 0.0, "isotropic_stress": 0.0,
             "imported": path}
    return sim, state


def isotropic_target(cfg) -> float:
    """sigma_0 of step 5, Pa: ``generate.seating_stress``, or else the mean of the seat stage's
    target stresses (then the generated specimen depends on ``[servo]``, and a branch from
    generate may not change those stresses: see biaxcli.pipeline.first_use)."""
    if cfg.generate.seating_stress is not None:
        return float(cfg.generate.seating_stress)
    return 0.5 * (cfg.servo.confining_stress + cfg.servo.vertical_stress)


def mean_wall_stress(sim: Simulation) -> float:
    """Mean normal stress on the four box walls, Pa (compression positive)."""
    return float(np.mean(list(base.wall_stresses(sim.walls, sim.thickness).values())))


def mean_relative_overlap(sim: Simulation) -> float:
    """Mean over touching ball-ball pairs of overlap / (r_i + r_j) (0 when none touch)."""
    c, p = sim.contacts, sim.particles
    on = c.fn > 0
    if not np.any(on):
        return 0.0
    overlap = c.fn[on] / c.pair_kn[on]  # linear contact: fn = Kn overlap
    return float(np.mean(overlap / (p.radius[c.pair_i[on]] + p.radius[c.pair_j[on]])))


def scale_radii(sim: Simulation, factor: float) -> None:
    """Multiply every radius by ``factor`` (mass by factor^2, inertia by factor^4) in place,
    and rebuild the neighbour list and the time step."""
    p = sim.particles
    p.radius *= factor
    p.mass *= factor * factor
    p.inertia *= factor**4
    sim.rebuild()


def isotropic_installed(sim: Simulation, state: dict) -> bool:
    """True when step 5 has nothing (more) to do: the mean wall stress is within
    :data:`ISOTROPIC_TOLERANCE` of sigma_0, or the packing carries no stress to scale (a loose
    target porosity: seat then does the compression)."""
    sigma = mean_wall_stress(sim)
    goal = state["isotropic_target"]
    return abs(sigma - goal) <= ISOTROPIC_TOLERANCE * goal or sigma <= 0.0 or mean_relative_overlap(sim) <= 0.0


def isotropic_step(sim: Simulation, state: dict) -> None:
    """One radius multiplication of step 5 towards sigma_0 (call when not
    :func:`isotropic_installed`)."""
    sigma = mean_wall_stress(sim)
    goal = state["isotropic_target"]
    rel = mean_relative_overlap(sim)
    aim = max(goal, sigma / MAX_STRESS_CHANGE) if sigma > goal else min(goal, sigma * MAX_STRESS_CHANGE)
    # d sigma / d shrink: first the affine estimate for linear contacts, sigma / mean relative
    # overlap (too stiff -- the packing relaxes non-affinely -- so it undershoots, the safe side);
    # then the secant of the last multiplication (sigma is close to linear in the shrink above
    # jamming: docs/config.md, [generate])
    sens = sigma / rel
    last, before = state["last_shrink"], state["last_stress"]
    if last != 0.0 and (before - sigma) / last > 0.0:
        sens = (before - sigma) / last
    shrink = (sigma - aim) / sens
    state["last_shrink"], state["last_stress"] = shrink, sigma
    scale_radii(sim, 1.0 - shrink)
    state["radius_factor"] *= 1.0 - shrink
    state["expansions"] += 1


def assign_friction(sim: Simulation, cfg, friction: np.ndarray | None = None) -> None:
    """Step 6: give the walls their Table 1 normal stiffness (beta_x, beta_y), and the particles
    and walls their shear stiffness and friction (Table 1; the platens ``walls.platen_friction``
    where set; ``friction`` [n], an imported packing's own, for the particles where given), and
    switch on rolling resistance when ``particles.rolling_friction`` > 0."""
    kn, ks = ball_stiffness(cfg)
    sim.particles.ks[:] = ks
    sim.particles.mu[:] = cfg.particles.friction if friction is None else friction
    sim.rolling_friction = cfg.particles.rolling_friction
    kn_lat, kn_ver, ks_lat, ks_ver = wall_stiffness(cfg)
    platen_mu = cfg.walls.platen_friction
    for name in base.BOX_WALLS:
        k = sim.walls.index(name)
        vertical = name in ("bottom", "top")
        sim.walls.kn[k] = kn_ver if vertical else kn_lat
        sim.walls.ks[k] = ks_ver if vertical else ks_lat
        sim.walls.mu[k] = platen_mu if vertical and platen_mu is not None else cfg.walls.friction
    sim.properties_changed()


SERIES = ("cycle", "unbalanced_ratio", "kinetic_energy", "phase")


def advance(sim: Simulation, cfg, state: dict, cycles: int) -> base.StepReport:
    """Equilibrate the current phase for up to ``cycles`` cycles."""
    g = cfg.generate
    now = {"ratio": sim.unbalanced_ratio()}

    def observe(sim):
        state["phase_cycles"] += base.CONTROL_INTERVAL
        now["ratio"] = sim.unbalanced_ratio()
        return False

    def sample(sim):
        return sim.step_count, now["ratio"], sim.kinetic_energy(), PHASE_CODE[state["phase"]]

    def after(sim, ending):
        """The phase change once the current phase is in equilibrium (True: generation is done)."""
        ratio = now["ratio"]
        if ratio < g.equilibrium_ratio:
            if state["phase"] in ("frictionless", "isotropic"):
                if not isotropic_installed(sim, state):
                    if state["expansions"] >= g.max_expansions:
                        raise base.StageError(
                            f"generate: the mean wall stress {mean_wall_stress(sim):.4g} Pa is not within "
                            f"{ISOTROPIC_TOLERANCE:.0%} of the seating stress {state['isotropic_target']:.4g} Pa "
                            f"after generate.max_expansions = {g.max_expansions} radius multiplications")
                    isotropic_step(sim, state)
                    state["phase"] = "isotropic"
                else:
                    state["isotropic_stress"] = mean_wall_stress(sim)
                    assign_friction(sim, cfg)
                    state["phase"] = "frictional"
                state["phase_cycles"] = 0
                return False
            state["phase"] = "done"
            # the later stages step at engine.timestep_factor (generate's own ends here)
            base.set_timestep_factor(sim, cfg.engine.timestep_factor)
            return True
        if state["phase_cycles"] > g.max_cycles:
            raise base.StageError(
                f"generate ({state['phase']}): no equilibrium after {g.max_cycles} cycles (generate.max_cycles); "
                f"unbalanced ratio {ratio:.3g} > generate.equilibrium_ratio = {g.equilibrium_ratio}")
        return False

    done_cycles, rows, _ = base.drive(sim, cfg, cycles, SERIES, sample, observe=observe, after=after)
    ratio = now["ratio"]
    done = state["phase"] == "done"
    frac = 0.0 if ratio <= 0 else min(1.0, max(0.0, math.log10(max(ratio, 1e-12)) / math.log10(g.equilibrium_ratio)))
    frac = 0.5 * frac + (0.5 if state["phase"] == "frictional" else 0.0)
    summary = {}
    if done:
        sp = cfg.specimen
        summary = {"particles": state["particles"], "porosity": state["porosity_reached"],
                   "expansion_factor": state["expansion_factor"],
                   "porosity_final": areal_porosity(sim.particles.radius, sp.width, sp.height),
                   "radius_factor": state["radius_factor"], "expansions": state["expansions"],
                   "isotropic_stress": state["isotropic_stress"],
                   "mean_wall_stress": mean_wall_stress(sim),
                   # the generated grading by mass (config.grading): d10, d50, d60 (m), Cu
                   **{f"grading_{k}": v for k, v in sample_grading(2.0 * sim.particles.radius).items()}}
    return base.StepReport(done_cycles, done, "unbalanced ratio", ratio, 1.0 if done else frac, rows, summary)
