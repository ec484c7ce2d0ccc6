"""The ``velocity`` mode's lateral boundary: columns of velocity-controlled boundary balls (the
paper's VELOCITY-CONTROLLED BOUNDARY, its first approximation of a soft boundary).

"After initial stress application with walls, behind of each wall a column was constructed with
mono-sized particles.  Particles in these columns were controlled with velocities of a similar
procedure of wall servo-control."  The paper gives the radius (Table 2: R_b = 2.5e-4 m) and the
count (260 for its 64.01 mm specimen); the rest is chosen here, with the reasons:

* **Count and spacing.**  n = floor(H (1 + eps_lim) / (2 R_b)) balls per column, centres evenly
  spaced between y0 + R_b and y1 - R_b (the end balls are tangent to the platens).  The columns
  follow the platens (below), so the spacing shrinks with the specimen's height; with this count
  neighbours are 2 R_b apart (touching) when the platens reach the strain limit
  ``loading.strain_limit`` and a few micrometres apart before (Table 2: 8 um, 1.6 % of a ball
  diameter, far below any particle's size, so nothing passes between them).  Touching from the
  start (floor(H / 2 R_b)) would make neighbours overlap more and more during loading: large
  forces between held balls that do nothing but pollute the contact-force measurements.
  Table 2: 126 per column, 252 in all (the paper: 260).
* **Horizontal position: in contact with the specimen.**  Each ball sits at the x where a disk of
  radius R_b coming in horizontally at its height first touches a specimen particle (zero
  overlap).  That is where the servo would bring each ball of a straight column built at the wall
  line, x = wall -/+ R_b: a ball with no contact advances at the servo's speed for N_c = 1 until it
  touches (Table 2: ~3.6 cm/s, so a ball in front of a 0.5 mm surface pocket would need ~2e6
  cycles).
  A straight column at the wall line itself is not usable: particles overlap the soft lateral
  wall (beta_x = 0.01) by ~F / (0.01 k), and a ball meeting such a particle takes that overlap
  with the ~50x stiffer ball-ball contact (k / 2), a force ~50x the particle's wall force.
* **Material**: the particles' (``particles.density``, Table 1 kn, ks, ``particles.friction``).
* **Kinematics: every degree of freedom held** (FIX_VX | FIX_VY | FIX_ROT), the paper's
  "particles in these columns were controlled with velocities".  vx: the servo below.  vy: the
  column is stretched affinely between the platens, vy = v_b + (v_t - v_b)(y - y0 - R_b) /
  (H - 2 R_b), so the end balls stay tangent to the platens and the column never touches them (a
  held ball that a platen pressed into would add an undetermined force to the platen stress;
  with vy free the column would be a strut between the platens).  omega = 0.
* **Per-ball servo (a flexible boundary), not one common vx per column.**  With one vx the
  column is a rigid rough wall: the specimen cannot bulge, which is what a soft boundary is
  for, and the paper's Fig. 3 shows balls that moved individually (indentation).  Each ball i
  has the wall servo of :func:`base.servo_velocities` over its own tributary height h = H / n:
  v_i = gain (sigma_t h t - P_i) / (k_i N_i dt interval), capped at ``servo.max_velocity``,
  along the inward normal; P_i is the horizontal force ball i exerts on the specimen (from its
  ball-specimen contacts only), N_i their count (at least 1), k_i their mean normal stiffness.
  A column then carries sigma_t H t when every ball carries its share.

The paper's difficulties follow from this and are measured, not hidden:

* indentation: balls in front of surface pockets sit in them, touching two particles
  (:meth:`Columns.indentation`; Table 2: mean 0.16 mm = 0.63 R_b, max 0.86 mm after
  membrane-init, max 1.29 mm at the end of loading);
* undetermined force: a held ball applies whatever force its prescribed motion needs; the
  stress on the specimen is only known afterwards, from the contact forces, and a ball moving
  out with a dilating specimen at speed v over-pushes by v k N dt interval / gain, k being the
  stiff ball-ball contact (K^n = kn / 2, ~50x the beta_x = 0.01 lateral wall's).  Table 2, v ~
  0.04 m/s per side: ~540 N per contact against a share of 508 N, and the columns confined the
  specimen at ~2.1 MPa instead of 1 MPa (the rigid walls: 1.01 MPa; with servo.gain = 1 instead
  of 0.5, 1.53 MPa: the excess halves, as the lag says);
* cost: the small balls shorten the time step of Eq. 9 (Table 2: 2.13e-8 s -> 8.1e-9 s) and add
  45 % more disks (815 instead of 563): ~4x the computing time per simulated second.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import ball_stiffness
from ..engine import FIX_ROT, FIX_VX, FIX_VY, Simulation, add_particles
from ..engine.membrane import probe_stops
from . import base

from .base import SIDES, platens

HELD = FIX_VX | FIX_VY | FIX_ROT


def column_count(height: float, radius: float, strain_limit: float) -> int:
    """Balls per column: neighbours 2 R_b apart when the height reaches H (1 + eps_lim)."""
    return max(2, int(math.floor(height * (1.0 + min(strain_limit, 0.0)) / (2.0 * radius))))


def build(sim: Simulation, cfg) -> dict:
    """Build both columns against the seated specimen (lateral walls still in place), switch the
    lateral walls off, and return the state entries: ``left_index``/``right_index`` (the balls,
    bottom to top), the wall lines ``left_wall_x``/``right_wall_x`` (m), ``balls_per_column``,
    ``column_spacing`` (m)."""
    rb = cfg.boundary.boundary_radius
    y0, y1 = platens(sim)
    n_col = column_count(y1 - y0, rb, cfg.loading.strain_limit)
    spacing = (y1 - y0 - 2.0 * rb) / (n_col - 1)
    # the heights exactly as the probe search takes its slice centres (engine.membrane)
    y = (y0 + rb - 0.5 * spacing) + (np.arange(n_col) + 0.5) * spacing
    p, w = sim.particles, sim.walls
    kn, ks = ball_stiffness(cfg)
    out = {"balls_per_column": n_col, "column_spacing": float(y[1] - y[0])}
    placed = {}
    for name, side in SIDES:
        k = w.index(name)
        wall_x = float(w.point[k, 0])
        # the first touch of a ball coming in horizontally at each height (zero overlap); a
        # height no particle reaches keeps the ball just outside the wall line
        x = probe_stops(p.positions, p.radius, side, y[0], spacing, n_col, rb)
        x = np.where(np.isnan(x), wall_x + side * rb, x)
        placed[name] = np.column_stack([x, y])
        out[f"{name}_wall_x"] = wall_x
    for name, _ in SIDES:
        idx = add_particles(sim, placed[name], rb, density=cfg.particles.density, kn=kn, ks=ks,
                            mu=cfg.particles.friction, fixed=HELD)
        out[f"{name}_index"] = idx
    base.remove_lateral_walls(sim)
    return out


class Columns:
    """The two columns of a simulation, from the state of :func:`build`: measurement and servo."""

    def __init__(self, sim: Simulation, left_index: np.ndarray, right_index: np.ndarray):
        self.index = {"left": np.asarray(left_index, dtype=np.int64), "right": np.asarray(right_index, dtype=np.int64)}
        n = sim.particles.n
        self.side_of = np.zeros(n, dtype=np.int8)  # 0 specimen, -1 left ball, +1 right ball
        self.local = np.full(n, -1, dtype=np.int64)
        for name, side in SIDES:
            self.side_of[self.index[name]] = side
            self.local[self.index[name]] = np.arange(self.index[name].size)
        self.specimen = self.side_of == 0
        self.radius = float(sim.particles.radius[self.index["left"][0]])

    def pairs(self, sim: Simulation) -> dict:
        """Per side, the touching ball-specimen contacts: (ball [c], its index within the column;
        particle [c], the specimen particle; fx [c] N, the horizontal force on the ball; kn [c]
        N/m, the contact's normal stiffness)."""
        c = sim.contacts
        on = c.fn > 0
        i, j = c.pair_i[on], c.pair_j[on]
        fx = c.fx[on]  # force on j
        kn = c.pair_kn[on]
        si, sj = self.side_of[i], self.side_of[j]
        out = {}
        for name, side in SIDES:
            # ball j, specimen i: the ball receives +fx; ball i, specimen j: it receives -fx
            as_j = (sj == side) & (si == 0)
            as_i = (si == side) & (sj == 0)
            out[name] = (np.concatenate([self.local[j[as_j]], self.local[i[as_i]]]),
                         np.concatenate([i[as_j], j[as_i]]),
                         np.concatenate([fx[as_j], -fx[as_i]]),
                         np.concatenate([kn[as_j], kn[as_i]]))
        return out

    def contacts(self, sim: Simulation) -> dict:
        """Per side: (P [b] N, the horizontal force each ball exerts on the specimen, inwards
        positive; N_c [b], its ball-specimen contacts; k [b] N/m, their mean normal stiffness,
        nan without contact)."""
        out = {}
        pr = self.pairs(sim)
        for name, side in SIDES:
            nb = self.index[name].size
            ball, _, on_ball, kk = pr[name]
            # the ball pushes the specimen with -on_ball; inward is -side along x
            push = np.bincount(ball, weights=-on_ball * -side, minlength=nb)
            count = np.bincount(ball, minlength=nb)
            ksum = np.bincount(ball, weights=kk, minlength=nb)
            with np.errstate(invalid="ignore", divide="ignore"):
                out[name] = (push, count, np.where(count > 0, ksum / np.maximum(count, 1), np.nan))
        return out

    def forces(self, sim: Simulation) -> tuple[float, float]:
        """Total horizontal force (N) of the left and right column on the specimen, inwards."""
        f = self.contacts(sim)
        return float(f["left"][0].sum()), float(f["right"][0].sum())

    def stress(self, sim: Simulation) -> tuple[float, float]:
        """(left, right) column force over the platen distance and thickness, Pa."""
        y0, y1 = platens(sim)
        fl, fr = self.forces(sim)
        a = (y1 - y0) * sim.thickness
        return fl / a, fr / a

    def inner_edges(self, sim: Simulation) -> dict:
        """Per side, the inner edge of every ball, x -/+ R_b, m."""
        x = sim.particles.positions[:, 0]
        return {name: x[self.index[name]] - side * self.radius for name, side in SIDES}

    def width(self, sim: Simulation) -> float:
        """Specimen width between the columns: the mean inner edge on the right minus that on the
        left, m."""
        e = self.inner_edges(sim)
        return float(e["right"].mean() - e["left"].mean())

    def indentation(self, sim: Simulation) -> dict:
        """How deep the balls reach into the specimen, m, per side (mean, max) over the balls that
        touch it: for each ball, the distance (inwards) from the outer edge of the outermost
        specimen particle it touches (x - r on the left, x + r on the right) to the ball's own
        inner edge.  A ball pressed head-on against a particle's outermost point has ~0 (its
        contact overlap); one sitting in a surface pocket between two particles has up to ~2 R_b
        or more.  Without any touching ball, (0, 0)."""
        p = sim.particles
        x, r = p.positions[:, 0], p.radius
        e = self.inner_edges(sim)
        pr = self.pairs(sim)
        out = {}
        for name, side in SIDES:
            ball, part, _, _ = pr[name]
            if ball.size == 0:
                out[name] = (0.0, 0.0)
                continue
            d = (e[name][ball] - (x[part] + side * r[part])) * -side
            depth = np.full(self.index[name].size, -np.inf)
            np.maximum.at(depth, ball, d)
            depth = depth[np.isfinite(depth)]
            out[name] = (float(depth.mean()), float(depth.max()))
        return out

    def indentation_summary(self, sim: Simulation) -> dict:
        """``indentation_mean`` (mean of the two sides' means) and ``indentation_max``, m."""
        ind = self.indentation(sim)
        return {"indentation_mean": 0.5 * (ind["left"][0] + ind["right"][0]),
                "indentation_max": max(ind["left"][1], ind["right"][1])}

    def servo(self, sim: Simulation, sigma: float, gain: float, max_velocity: float,
              interval: int = base.CONTROL_INTERVAL) -> dict:
        """Set every ball's velocity for the next ``interval`` steps: vx from its own servo (module
        docstring), vy stretching the column affinely between the platens, omega = 0.  Returns
        the contacts used (:meth:`contacts`)."""
        p, w = sim.particles, sim.walls
        y0, y1 = platens(sim)
        vb, vt = float(w.velocity[w.index("bottom"), 1]), float(w.velocity[w.index("top"), 1])
        lo, span = y0 + self.radius, (y1 - y0) - 2.0 * self.radius
        f = self.contacts(sim)
        kdefault = 0.5 * float(np.mean(p.kn[self.index["left"]]))  # ball-ball series stiffness
        for name, side in SIDES:
            idx = self.index[name]
            push, count, k = f[name]
            target = sigma * (y1 - y0) / idx.size * sim.thickness
            k = np.where(np.isfinite(k), k, kdefault)
            v = gain * (target - push) / (k * np.maximum(count, 1) * sim.dt * interval)
            v = np.clip(v, -max_velocity, max_velocity)
            p.velocities[idx, 0] = -side * v
            p.velocities[idx, 1] = vb + (vt - vb) * (p.positions[idx, 1] - lo) / span
            p.omega[idx] = 0.0
        return f
