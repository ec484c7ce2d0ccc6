"""biax against LAMMPS on the same scene (issue 20); docs/validation.md quotes its table.

    PYTHONPATH=. python3 scripts/compare_lammps.py [--out DIR] [--particles N] [--steps 1000]
        [--compress-steps 4000] [--replicas 4] [--lmp lmp] [--no-lammps]

1. A frictional box: N disks (default 1,400, radii U[0.8, 1.2] mm) placed at random at 0.7 of
   their size, grown to a gross solid fraction of 0.85 with local damping and no friction, then
   frictional (mu 0.5) and damped to rest (biax does this; both codes then start from the
   result, at rest).  Four walls on the box.
2. The same scene is written for both codes: a LAMMPS data file and input deck
   (gran/hooke/history, fix wall/gran/region hooke/history with store of the contacts, fix
   nve/sphere disc, fix enforce2d), and the biax Simulation built here.
3. (a) Trajectories, walls fixed, no damping: the largest and mean position difference (in mean
   radii) at steps 1, 10, 100, 1000 and the largest relative difference of the four wall
   forces, for biax with the LAMMPS conventions (onset_correction=False, lever_arm="radius"),
   with them and LAMMPS's shear-history projection (done here, :func:`project_shear_springs`),
   and with biax's defaults for contrast; and the rounding floor, biax against itself with the
   positions one ulp apart.  (b) A compression: the top wall moves in at constant speed
   (``--strain`` in ``--compress-steps`` steps); the platen stress at four strains for each code
   (and biax variant): the base run and ``--replicas`` copies with positions perturbed by 1e-9
   mean radii, whose spread is the floor the difference of the codes is compared with.

Conventions matched (docs/validation.md explains each): contact stiffness = biax's particle
stiffnesses in series (particle 2e6 N/m is contact 1e6), masses rho pi r^2 t with t = 1
(LAMMPS `set density/disc`), I = m r^2 / 2 (`fix nve/sphere disc`), the same dt, no damping,
no gravity, the neighbour skin 0.2 mean radii in both.  The integrators: LAMMPS's velocity
Verlet and biax's leapfrog give the same positions when LAMMPS starts with v(0) = v(-dt/2) +
a(0) dt/2; biax starts at rest, so LAMMPS is given v(0) = a(0) dt/2 from biax's forces at the
start (the shear springs are empty then, so a(0) is the normal forces' and the spins are 0).
The tangential increment in both codes uses the velocity of the step just made.  Without
``lmp`` on the PATH (or with --no-lammps) only the biax half runs and writes its files.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from biaxcli.engine import Particles, Simulation, Walls
from biaxcli.stages import base
from biaxcli.stages.generate import _random_placement, scale_radii

RHO = 2630.0  # kg/m^3
R_MEAN = 1.0e-3  # m
K_PARTICLE = 2.0e6  # N/m, biax's particle stiffness (kn = ks); a contact is two in series
K_CONTACT = 0.5 * K_PARTICLE  # N/m, LAMMPS's kn = kt
MU = 0.5
SOLID_FRACTION = 0.85
DT = 5.0e-6  # s
REPORT_STEPS = (1, 10, 100, 1000)
WALLS = ("bottom", "top", "left", "right")
LAMMPS_CONVENTIONS = {"onset_correction": False, "lever_arm": "radius"}
BIAX_DEFAULTS = {"onset_correction": True, "lever_arm": "contact_point"}


# ------------------------------------------------------------------------------------------------
# the scene


def box_walls(box, mu: float) -> Walls:
    """Four walls on ``box`` = (0, side, 0, side) m (stages.base.box_walls, WALLS' names), at
    particle-level stiffness K_PARTICLE, so a ball-wall contact is K_CONTACT, LAMMPS's wall kn."""
    return base.box_walls(box[1], box[3], K_PARTICLE, K_PARTICLE, K_PARTICLE, K_PARTICLE, mu)


def make_packing(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, tuple]:
    """A jammed frictional packing of ``n`` disks at rest in a square box (biax, damped):
    positions [n, 2] m, radii [n] m, box (x0, x1, y0, y1) m."""
    rng = np.random.default_rng(seed)
    radius = rng.uniform(0.8, 1.2, size=n) * R_MEAN
    side = math.sqrt(float(np.sum(np.pi * radius**2)) / SOLID_FRACTION)
    box = (0.0, side, 0.0, side)
    start = 0.7
    pos, placed = _random_placement(radius * start, side, side, int(seed), 5000)
    if placed < n:
        raise RuntimeError(f"only {placed} of {n} disks placed")
    p = Particles.from_arrays(pos, radius * start, density=RHO, kn=K_PARTICLE, ks=K_PARTICLE, mu=0.0)
    sim = Simulation(p, box_walls(box, 0.0), local_damping=0.7)
    size = start
    for target in np.linspace(start, 1.0, 7)[1:]:  # grow in six steps, frictionless
        scale_radii(sim, target / size)
        size = target
        sim.run(1500)
    p.radius[:] = radius  # exactly the drawn radii (the products above differ in the last bits)
    p.mass[:] = RHO * np.pi * radius**2
    p.inertia[:] = 0.5 * p.mass * radius**2
    p.mu[:] = MU
    sim.walls.mu[:] = MU
    sim.rebuild()
    sim.properties_changed()
    sim.run(4000)
    return p.positions.copy(), radius.copy(), box


def biax_simulation(pos, radius, box, options: dict, top_speed: float = 0.0) -> Simulation:
    """The comparison's biax side: disks at rest, fixed dt, no damping, no gravity, the top wall
    moving down at ``top_speed`` m/s; ``options`` the two contact conventions."""
    p = Particles.from_arrays(pos, radius, density=RHO, kn=K_PARTICLE, ks=K_PARTICLE, mu=MU)
    w = box_walls(box, MU)
    w.velocity[w.index("top")] = (0.0, -top_speed)
    return Simulation(p, w, local_damping=0.0, timestep=DT, **options)


def initial_accelerations(pos, radius, box) -> np.ndarray:
    """a(0) [n, 2] m/s^2 of the scene at rest: the forces of biax's first step (normal forces
    only: the shear springs are empty and the disks at rest) over the masses."""
    sim = biax_simulation(pos, radius, box, LAMMPS_CONVENTIONS)
    sim.run(1)
    return sim.particles.force / sim.particles.mass[:, None]


def ulp_perturbed(pos, seed: int = 7) -> np.ndarray:
    """``pos`` with every coordinate moved by one unit in the last place, up or down at random:
    the rounding floor a trajectory comparison can reach."""
    sign = np.random.default_rng(seed).choice([-1.0, 1.0], size=pos.shape)
    return pos + sign * np.spacing(pos)


def perturbed(pos, seed: int, scale: float = 1e-9) -> np.ndarray:
    """``pos`` moved by N(0, scale mean radii) in each coordinate (replica ``seed``; 0 is the base)."""
    if seed == 0:
        return pos.copy()
    return pos + np.random.default_rng(1000 + seed).normal(scale=scale * R_MEAN, size=pos.shape)


# ------------------------------------------------------------------------------------------------
# LAMMPS files


DECK = """\
# written by scripts/compare_lammps.py: the biax comparison scene (docs/validation.md)
# vars: DATA (data file), STEPS, VTOP (top wall speed, m/s, downwards), OUT (folder for output)
dimension 2
units si
atom_style sphere
boundary f f p
newton off
comm_modify vel yes
atom_modify map array sort 0 0.0
read_data ${{DATA}}
# mass rho pi r^2 t with t = 1, as biax; nve/sphere disc: I = m r^2 / 2
set group all density/disc {rho!r}
pair_style gran/hooke/history {kn!r} {kn!r} 0.0 0.0 {mu!r} 0
pair_coeff * *
neighbor {skin!r} bin
neigh_modify delay 0 every 1 check yes
fix integrate all nve/sphere disc
fix plane all enforce2d
# the wall at the force evaluation of step n has moved by VTOP n dt, as biax's
variable dtop equal -${{VTOP}}*elapsed*dt
region bottom plane 0.0 {y0!r} 0.0 0.0 1.0 0.0 side in
region top plane 0.0 {y1!r} 0.0 0.0 -1.0 0.0 side in move NULL v_dtop NULL
region left plane {x0!r} 0.0 0.0 1.0 0.0 0.0 side in
region right plane {x1!r} 0.0 0.0 -1.0 0.0 0.0 side in
fix wb all wall/gran/region hooke/history {kn!r} {kn!r} 0.0 0.0 {mu!r} 0 region bottom contacts
fix wt all wall/gran/region hooke/history {kn!r} {kn!r} 0.0 0.0 {mu!r} 0 region top contacts
fix wl all wall/gran/region hooke/history {kn!r} {kn!r} 0.0 0.0 {mu!r} 0 region left contacts
fix wr all wall/gran/region hooke/history {kn!r} {kn!r} 0.0 0.0 {mu!r} 0 region right contacts
# the force on the particles from each wall: its stored contacts, masked to the disks within a
# radius of it (a stored contact is not cleared when it opens)
compute rad all property/atom radius
variable tb atom (y-({y0!r}))<c_rad
variable tt atom (({y1!r}+v_dtop)-y)<c_rad
variable tl atom (x-({x0!r}))<c_rad
variable tr atom ({x1!r}-x)<c_rad
variable bx atom f_wb[2]*v_tb
variable by atom f_wb[3]*v_tb
variable tx atom f_wt[2]*v_tt
variable ty atom f_wt[3]*v_tt
variable lx atom f_wl[2]*v_tl
variable ly atom f_wl[3]*v_tl
variable rx atom f_wr[2]*v_tr
variable ry atom f_wr[3]*v_tr
compute wf all reduce sum v_bx v_by v_tx v_ty v_lx v_ly v_rx v_ry
fix walls all ave/time 1 1 1 c_wf[*] file ${{OUT}}/walls.txt format " %.17g"
variable s equal logfreq(1,1,10)
dump pos all custom 1 ${{OUT}}/positions.txt id x y
dump_modify pos sort id format float %.17g every v_s first yes
thermo 0
timestep {dt!r}
run ${{STEPS}}
"""


def write_lammps(folder: Path, pos, radius, box, velocities) -> tuple[Path, Path]:
    """The data file (atom_style sphere: id type diameter density x y z; velocities vx vy vz
    wx wy wz) and the deck; every number with 17 significant digits (exact round trip)."""
    folder.mkdir(parents=True, exist_ok=True)
    x0, x1, y0, y1 = (float(v) for v in box)
    pos, radius, velocities = np.asarray(pos).tolist(), np.asarray(radius).tolist(), np.asarray(velocities).tolist()
    data = folder / "scene.data"
    lines = ["biax comparison scene (scripts/compare_lammps.py)", "", f"{len(radius)} atoms", "1 atom types", "",
             f"{x0!r} {x1!r} xlo xhi", f"{y0!r} {y1!r} ylo yhi", "-0.0005 0.0005 zlo zhi", "", "Atoms # sphere", ""]
    lines += [f"{k + 1} 1 {2.0 * r!r} {RHO!r} {x!r} {y!r} 0.0" for k, ((x, y), r) in enumerate(zip(pos, radius))]
    lines += ["", "Velocities", ""]
    lines += [f"{k + 1} {vx!r} {vy!r} 0.0 0.0 0.0 0.0" for k, (vx, vy) in enumerate(velocities)]
    data.write_text("\n".join(lines) + "\n")
    deck = folder / "in.compare"
    deck.write_text(DECK.format(rho=RHO, kn=K_CONTACT, mu=MU, skin=0.2 * float(np.mean(radius)), dt=DT,
                                x0=x0, x1=x1, y0=y0, y1=y1))
    return data, deck


def run_lammps(lmp: str, folder: Path, steps: int, top_speed: float) -> float:
    """Run the deck in ``folder``; returns the wall-clock seconds.  Raises with LAMMPS's output."""
    t0 = time.perf_counter()
    cmd = [lmp, "-in", "in.compare", "-log", "none", "-var", "DATA", "scene.data", "-var", "STEPS", str(steps),
           "-var", "VTOP", repr(float(top_speed)), "-var", "OUT", "."]
    res = subprocess.run(cmd, cwd=folder, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"LAMMPS failed in {folder}:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
    return time.perf_counter() - t0


def read_dump(path: Path) -> dict:
    """{step: positions [n, 2]} of a dump sorted by id."""
    out, lines, k = {}, path.read_text().splitlines(), 0
    while k < len(lines):
        step = int(lines[k + 1])
        n = int(lines[k + 3])
        rows = np.array([ln.split() for ln in lines[k + 9:k + 9 + n]], dtype=np.float64)
        out[step] = rows[np.argsort(rows[:, 0]), 1:3]
        k += 9 + n
    return out


def read_walls(path: Path, steps: int) -> np.ndarray:
    """[steps + 1, 4, 2]: the force the particles exert on each wall (biax's sign: minus LAMMPS's
    force of the wall on the particles) at the positions of step k = 0 .. steps (nan where LAMMPS
    wrote none); WALLS order."""
    rows = np.loadtxt(path, comments="#", ndmin=2)
    out = np.full((steps + 1, 4, 2), np.nan)
    out[rows[:, 0].astype(int)] = -rows[:, 1:9].reshape(-1, 4, 2)
    return out


# ------------------------------------------------------------------------------------------------
# runs


def project_shear_springs(sim: Simulation, previous: np.ndarray) -> float:
    """LAMMPS's shear-history projection, done here on biax's contacts before a step (the engine
    has no switch for it): gran/hooke/history stores the shear displacement as a vector and, each
    step, removes its component along the new normal, so the spring keeps cos(dtheta) of its
    length, dtheta the rotation of the normal since the last step; biax keeps the length (its
    scalar turns with the tangent).  ``previous`` [n, 2] are the positions of the last force
    evaluation.  Scales ``sim.contacts.fs`` in place; returns the largest 1 - cos(dtheta)."""
    c, p = sim.contacts, sim.particles
    on = c.fs != 0.0
    if not np.any(on):
        return 0.0
    i, j = c.pair_i[on], c.pair_j[on]
    a = previous[j] - previous[i]
    b = p.positions[j] - p.positions[i]
    cos = np.minimum(np.sum(a * b, axis=1) / np.sqrt(np.sum(a * a, axis=1) * np.sum(b * b, axis=1)), 1.0)
    c.fs[on] *= cos
    return float(np.max(1.0 - cos))


def biax_trajectory(pos, radius, box, options, steps: int, top_speed: float = 0.0, report=REPORT_STEPS,
                    project: bool = False):
    """({step: positions}, wall forces [steps + 1, 4, 2], largest per-step 1 - cos(dtheta) of a
    shear spring) of biax, step by step; ``project`` applies LAMMPS's shear projection
    (:func:`project_shear_springs`) before every step.  A biax step computes the forces at the
    current positions and then moves, so the forces at the positions of step k are those of step
    k + 1: the run makes steps + 1 steps."""
    sim = biax_simulation(pos, radius, box, options, top_speed)
    w = sim.walls
    order = [w.index(name) for name in WALLS]
    snaps, forces = {}, np.zeros((steps + 1, 4, 2))
    previous = sim.particles.positions.copy()
    worst = 0.0
    for k in range(steps + 1):
        if k in report:
            snaps[k] = sim.particles.positions.copy()
        if project:
            worst = max(worst, project_shear_springs(sim, previous))
            previous = sim.particles.positions.copy()
        sim.run(1)
        forces[k] = w.force[order]
    return snaps, forces, worst


def lammps_trajectory(lmp, folder: Path, pos, radius, box, steps: int, top_speed: float = 0.0):
    """({step: positions}, wall forces [steps + 1, 4, 2], seconds) of LAMMPS on the same scene."""
    vel = 0.5 * DT * initial_accelerations(pos, radius, box)  # v(0) = v(-dt/2) + a(0) dt/2, v(-dt/2) = 0
    write_lammps(folder, pos, radius, box, vel)
    seconds = run_lammps(lmp, folder, steps, top_speed)
    return read_dump(folder / "positions.txt"), read_walls(folder / "walls.txt", steps), seconds


def position_rows(snaps_a, snaps_b, forces_a, forces_b, label: str) -> list[list[str]]:
    """Table rows: steps, largest and mean |dx| / r_mean, largest relative wall-force difference."""
    rows = []
    for s in sorted(set(snaps_a) & set(snaps_b)):
        d = np.linalg.norm(snaps_a[s] - snaps_b[s], axis=1) / R_MEAN
        fa, fb = forces_a[s], forces_b[s]
        rel = np.linalg.norm(fa - fb, axis=1) / np.maximum(np.linalg.norm(fa, axis=1), 1e-300)
        rows.append([label, str(s), f"{d.max():.2e}", f"{d.mean():.2e}", f"{rel.max():.2e}"])
    return rows


def platen_stress(forces: np.ndarray, box) -> np.ndarray:
    """Vertical stress on the platens [steps], Pa, compression positive: the mean of the top and
    bottom walls' vertical forces over the box width (unit thickness)."""
    width = box[1] - box[0]
    return 0.5 * (forces[:, 1, 1] - forces[:, 0, 1]) / width


def window_means(series: np.ndarray, fractions, window: int) -> np.ndarray:
    """Means of ``series`` over the ``window`` steps ending at each fraction of its length."""
    n = len(series) - 1
    return np.array([np.nanmean(series[max(int(f * n) - window, 0) + 1:int(f * n) + 1]) for f in fractions])


def table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="compare-lammps", help="folder for the files of both codes")
    ap.add_argument("--particles", type=int, default=1400)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--steps", type=int, default=1000, help="steps of the trajectory comparison")
    ap.add_argument("--compress-steps", type=int, default=4000)
    ap.add_argument("--strain", type=float, default=0.01, help="axial strain of the compression")
    ap.add_argument("--replicas", type=int, default=4, help="perturbed replicas per code (besides the base run)")
    ap.add_argument("--lmp", default="lmp", help="LAMMPS executable")
    ap.add_argument("--no-lammps", action="store_true", help="run only the biax half")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lmp = None if args.no_lammps else shutil.which(args.lmp)
    if lmp is None:
        print(f"LAMMPS ({args.lmp}) not found or --no-lammps: only the biax half runs; LAMMPS files are "
              f"written to {out} for running elsewhere", flush=True)

    t0 = time.perf_counter()
    pos, radius, box = make_packing(args.particles, args.seed)
    np.savetxt(out / "scene.csv", np.column_stack([pos, radius]), delimiter=",", header="x,y,r", comments="",
               fmt="%.17g")
    print(f"scene: {len(radius)} disks, box {box[1] * 1e3:.3f} x {box[3] * 1e3:.3f} mm, dt {DT:g} s "
          f"({time.perf_counter() - t0:.1f} s)", flush=True)
    report = tuple(s for s in REPORT_STEPS if s <= args.steps)

    # (a) trajectories
    rows_a = []
    biax = {name: biax_trajectory(pos, radius, box, opts, args.steps, report=report, project=project)
            for name, opts, project in (("lammps", LAMMPS_CONVENTIONS, False), ("defaults", BIAX_DEFAULTS, False),
                                        ("projected", LAMMPS_CONVENTIONS, True))}
    np.save(out / "biax_walls.npy", biax["lammps"][1])
    vel = 0.5 * DT * initial_accelerations(pos, radius, box)
    write_lammps(out / "trajectory", pos, radius, box, vel)
    if lmp:
        snaps, forces, sec = lammps_trajectory(lmp, out / "trajectory", pos, radius, box, args.steps)
        rows_a += position_rows(biax["projected"][0], snaps, biax["projected"][1], forces,
                                "LAMMPS conventions + shear projection (script)")
        rows_a += position_rows(biax["lammps"][0], snaps, biax["lammps"][1], forces, "LAMMPS conventions")
        rows_a += position_rows(biax["defaults"][0], snaps, biax["defaults"][1], forces, "biax defaults")
    # the rounding floor: biax against itself with every coordinate moved by one ulp
    floor = biax_trajectory(ulp_perturbed(pos), radius, box, LAMMPS_CONVENTIONS, args.steps, report=report)
    rows_a += position_rows(biax["lammps"][0], floor[0], biax["lammps"][1], floor[1],
                            "biax vs biax with positions 1 ulp off (rounding floor)")
    # the two biax settings against each other: what the conventions change, without LAMMPS
    rows_a += position_rows(biax["lammps"][0], biax["defaults"][0], biax["lammps"][1], biax["defaults"][1],
                            "biax: defaults vs LAMMPS conventions")
    print("\n(a) trajectories, walls fixed, undamped, mu 0.5: position difference in mean radii\n")
    print(table(["biax with", "step", "largest |dx| / r", "mean |dx| / r", "largest wall-force rel. diff."],
                rows_a), flush=True)
    print(f"\nshear projection: the largest per-step loss 1 - cos(dtheta) of a shear spring in {args.steps} steps: "
          f"{biax['projected'][2]:.2e}", flush=True)

    # (b) compression against the replicas' scatter
    height = box[3] - box[2]
    speed = args.strain * height / (args.compress_steps * DT)
    fractions = (0.25, 0.5, 0.75, 1.0)
    window = max(args.compress_steps // 20, 1)
    variants = (("biax (LAMMPS conventions + projection)", LAMMPS_CONVENTIONS, True),
                ("biax (LAMMPS conventions)", LAMMPS_CONVENTIONS, False), ("biax (defaults)", BIAX_DEFAULTS, False))
    curves = {name: [] for name, _, _ in variants}
    curves["LAMMPS"] = []
    for rep in range(args.replicas + 1):
        x = perturbed(pos, rep)
        for name, opts, project in variants:
            f = biax_trajectory(x, radius, box, opts, args.compress_steps, speed, report=(), project=project)[1]
            curves[name].append(window_means(platen_stress(f, box), fractions, window))
        folder = out / f"compression-{rep}"
        if lmp:
            f = lammps_trajectory(lmp, folder, x, radius, box, args.compress_steps, speed)[1]
            curves["LAMMPS"].append(window_means(platen_stress(f, box), fractions, window))
        else:
            write_lammps(folder, x, radius, box, 0.5 * DT * initial_accelerations(x, radius, box))
    rows_b = []
    for name, c in curves.items():
        if not c:
            continue
        c = np.array(c)
        rows_b.append([name] + [f"{m:.5g} ± {s:.2g}" for m, s in zip(c.mean(axis=0), c.std(axis=0, ddof=1)
                                                                      if len(c) > 1 else np.zeros(len(fractions)))])
    print(f"\n(b) compression: top wall at {speed:.4g} m/s, strain {args.strain:g} in {args.compress_steps} steps; "
          f"platen stress, Pa (mean ± standard deviation of {args.replicas + 1} runs: the base and "
          f"{args.replicas} replicas perturbed by 1e-9 r; window {window} steps)\n")
    print(table(["run"] + [f"strain {f * args.strain:.4g}" for f in fractions], rows_b))
    if curves["LAMMPS"] and args.replicas > 0:
        b = np.array(curves["LAMMPS"])
        rows_z, rows_rel = [], []
        for name, _, _ in variants:
            a = np.array(curves[name])
            se = np.sqrt(a.var(axis=0, ddof=1) / len(a) + b.var(axis=0, ddof=1) / len(b))
            rows_z.append([f"{name} - LAMMPS"] + [f"{v:+.2f}" for v in (a.mean(0) - b.mean(0)) / se])
            rows_rel.append([f"{name} - LAMMPS"] + [f"{v:+.1e}" for v in (a.mean(0) - b.mean(0)) / b.mean(0)]
                            + [f"{v:.1e}" for v in np.abs(a[0] - b[0]) / np.abs(b[0])])
        strains = [f"strain {f * args.strain:.4g}" for f in fractions]
        print("\n" + table(["difference of the means / combined standard error"] + strains, rows_z))
        print("\n" + table(["relative difference"] + [f"means, {s}" for s in strains]
                           + [f"base runs, {s}" for s in strains], rows_rel))
        print("\nscatter floor (standard deviation / mean): "
              + "; ".join(f"{name} " + ", ".join(f"{v:.1e}" for v in np.std(c, axis=0, ddof=1) / np.mean(c, axis=0))
                          for name, c in curves.items()))
    print(f"\nfiles in {out}; {time.perf_counter() - t0:.0f} s in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
