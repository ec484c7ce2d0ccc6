"""The ``velocity`` mode's lateral boundary: columns of velocity-controlled boundary balls (the
paper's VELOCITY-CONTROLLED BOUNDARY, its first approximation of a soft boundary).

"After initial stress application with walls, behind of each wall a column was constructed with
mono-sized particles.  Particles in these columns were controlled with velocities of a similar
procedure of wall servo-control."  The paper gives the radius (Table 2: R_b = 2.5e-4 m) and the
count (260 for its 64.01 mm specimen); the rest is chosen here, with the reasons (the figures
measured on configs/table2.toml are in docs/velocity-mode.md):

* **Count and spacing.**  n = floor(H (1 + eps_lim) / (2 R_b)) balls per column, centres evenly
  spaced between y0 + R_b and y1 - R_b (the end balls are tangent to the platens).  The columns
  follow the platens (below), so the spacing shrinks with the specimen's height; with this count
  neighbours are 2 R_b apart (touching) when the platens reach the strain limit
  ``loading.strain_limit`` and a small fraction of a ball diameter apart before, far below any
  particle's size, so nothing passes between them.  Touching from the start (floor(H / 2 R_b))
  would make neighbours overlap more and more during loading: large forces between held balls
  that do nothing but pollute the contact-force measurements.
* **Horizontal position: in contact with the specimen.**  Each ball sits at the x where a disk of
  radius R_b coming in horizontally at its height first touches a specimen particle (zero
  overlap).  That is where the servo would bring each ball of a straight column built at the wall
  line, x = wall -/+ R_b, but a ball without contact advances only at the servo's speed for
  N_c = 1, so a ball in front of a surface pocket would need millions of cycles to get there.
  A straight column at the wall line itself is not usable: particles overlap the soft lateral
  wall (beta_x = 0.01) by ~F / (0.01 k), and a ball meeting such a particle takes that overlap
  with the ~50x stiffer ball-ball contact (k / 2), a force ~50x the particle's wall force.
* **Material**: the particles' (``particles.density``, Table 1 kn, ks, ``particles.friction``);
  ``boundary.ball_stiffness_factor`` beta_b scales the balls' kn and ks (default 1, the
  particles'), as Table 1's beta_x does the lateral walls': the servo lag Lambda of
  :func:`biaxcli.config.velocity_servo_lag` falls with it (docs/velocity-mode.md, "Fast loading").
* **Kinematics: every degree of freedom held** (FIX_VX | FIX_VY | FIX_ROT), the paper's
  "particles in these columns were controlled with velocities".  vx: the servo below.  vy: the
  column is stretched affinely between the platens, vy = v_b + (v_t - v_b)(y - y0 - R_b) /
  (H - 2 R_b), so the end balls stay tangent to the platens and the column never touches them (a
  held ball that a platen pressed into would add an undetermined force to the platen stress;
  with vy free the column would be a strut between the platens).  omega = 0.
* **Per-ball servo (a flexible boundary), not one common vx per column.**  With one vx the
  column is a rigid rough wall: the specimen cannot bulge, which is what a soft boundary is
  for, and the paper's Fig. 3 shows balls that moved individually (indentation).  Each ball i
  has the wall servo of :func:`base.servo_velocities` over its own tributary height h = H / n,
  v_i = gain (sigma_t h t - P_i) / (k_i N_i dt interval), along the inward normal; P_i is the
  horizontal force ball i exerts on the specimen (from its ball-specimen contacts only), N_i
  their count (at least 1), k_i their mean normal stiffness.  A column then carries sigma_t H t
  when every ball carries its share.
* **Feed-forward of the surface's speed** (``servo.velocity_feedforward``).  The paper's servo is
  the error term alone, and the seed reports that it could not hold the confinement.  The cause:
  a ball moving out with a dilating specimen at speed u needs an error u k N dt interval / gain
  to produce that speed, and k is the stiff ball-ball contact (K^n = kn / 2, ~50x the
  beta_x = 0.01 lateral wall's), so the excess force is of the order of the ball's whole share
  at Table 2's platen speed.  The force rate of ball i is dP_i/dt = sum_j k_j (v_i - u_j) over
  the particles j it touches, so adding u_i = sum_j k_j u_j / sum_j k_j to the error term (the
  ball moves with the surface it touches, :meth:`Columns.surface_velocity`) leaves the error
  term only the error to correct.  The force on each held ball is not undetermined here: the
  engine knows every ball-specimen contact force, and :meth:`Columns.contacts` reads it.
* **Integral term** (``servo.velocity_integral_intervals``, membrane-init and load).  What the
  feed-forward leaves (its speeds are one interval old, a ball that loses contact has none) is a
  small bias of each column's total; :func:`integrate` adds the column's mean shortfall,
  accumulated slowly against the error term's own rate, to every ball's share, so the column's
  mean force comes to the target while each ball keeps its own servo (the boundary stays
  flexible).  In membrane-init it is what lets the columns settle: a ball that lost its contact
  (the specimen moved away from where it was built) comes back only at the servo's speed for
  N_c = 1, a few um per 10,000 cycles on Table 2, so without it the columns stay short by the
  share of those balls (on Table 2, 7 and 13 of 126: 0.92 MPa after 50,000 cycles).  Load goes on
  with membrane-init's bias.

What is left of the paper's difficulties is measured, not hidden:

* indentation: balls in front of surface pockets sit in them, touching two particles
  (:meth:`Columns.indentation`, reported at the end of membrane-init and of load);
* undetermined force: a held ball applies whatever force its prescribed motion needs; the stress
  on the specimen is known only afterwards, from the contact forces (``sigma_x_applied`` of the
  load series);
* cost: the small balls shorten the time step of Eq. 9 and add disks, so a simulated second
  costs several times what it costs in the other modes.
"""

from __future__ import annotations

import numpy as np

from ..config import boundary_ball_stiffness, column_count
from ..engine import FIX_ROT, FIX_VX, FIX_VY, Simulation, add_particles
from ..engine.membrane import probe_stops
from . import base

from .base import SIDES, platens

HELD = FIX_VX | FIX_VY | FIX_ROT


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
    kn, ks = boundary_ball_stiffness(cfg)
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

    def contacts(self, sim: Simulation, pairs: dict | None = None) -> dict:
        """Per side: (P [b] N, the horizontal force each ball exerts on the specimen, inwards
        positive; N_c [b], its ball-specimen contacts; k [b] N/m, their mean normal stiffness,
        nan without contact).  ``pairs``: :meth:`pairs` when already taken."""
        out = {}
        pr = self.pairs(sim) if pairs is None else pairs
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

    def strip_part(self, sim: Simulation, strip) -> float:
        """The held balls' share, Pa, of the strip's force balance
        (:func:`biaxcli.engine.measure.strip_force_balance`, strip ``(x0, x1, y0, y1)`` m): the
        engine books the force that holds a prescribed velocity, m a - F, as damping; for the
        columns that force is the boundary's, so the load stage moves it to the boundary part."""
        p = sim.particles
        idx = np.concatenate([self.index[name] for name, _ in SIDES])
        x0, x1 = strip[0], strip[1]
        w = (x1 - np.clip(p.positions[idx, 0], x0, x1)) / (x1 - x0)
        held = p.mass[idx] * p.acceleration[idx, 0] - p.force[idx, 0]
        return float(w @ held) / ((strip[3] - strip[2]) * sim.thickness)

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

    def surface_velocity(self, sim: Simulation, pairs: dict | None = None) -> dict:
        """Per side, the inward x-velocity of the specimen surface each ball touches, [b] m/s
        (inwards positive): the stiffness-weighted mean of its touched particles' x-velocities,
        sum_j k_j v_j / sum_j k_j, 0 for a ball without contact.  With the ball moving at this
        speed its contact forces stay constant (dF/dt = sum_j k_j (v_ball - v_j)), so it is the
        feed-forward that lets the error term correct only the error (:meth:`servo`)."""
        pr = self.pairs(sim) if pairs is None else pairs
        vx = sim.particles.velocities[:, 0]
        out = {}
        for name, side in SIDES:
            nb = self.index[name].size
            ball, part, _, kk = pr[name]
            num = np.bincount(ball, weights=kk * (-side * vx[part]), minlength=nb)
            den = np.bincount(ball, weights=kk, minlength=nb)
            out[name] = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
        return out

    def servo(self, sim: Simulation, sigma: float, gain: float, max_velocity: float,
              interval: int = base.CONTROL_INTERVAL, feedforward: float = 0.0,
              bias: dict | None = None) -> dict:
        """Set every ball's velocity for the next ``interval`` steps: vx from its own servo, vy
        stretching the column affinely between the platens, omega = 0.  Returns the contacts used
        (:meth:`contacts`).

        The inward speed of ball i is

            v_i = feedforward * u_i + gain (sigma h t - P_i) / (k_i N_i dt interval),

        capped at ``max_velocity``: the wall servo of :func:`base.servo_velocities` (PFC's G =
        alpha A / (k_n N_c dt), with k_i the stiffness ball i's own contacts have) plus, weighted
        by ``feedforward`` in [0, 1], the speed u_i of the specimen surface it touches
        (:meth:`surface_velocity`).  The error-only servo (feedforward 0) assumes the touched
        particles fixed: against a surface moving at u it settles where the error term supplies
        u, an excess force u k N dt interval / gain per ball.  With feedforward 1 the error term
        only corrects the force (a first-order relaxation of rate gain / (dt interval)), and the
        excess is left to the velocity change within one interval.  ``bias`` (per side, N) is added
        to every ball's share sigma h t: the integral term of the load stage
        (:func:`integrate`)."""
        p, w = sim.particles, sim.walls
        y0, y1 = platens(sim)
        vb, vt = float(w.velocity[w.index("bottom"), 1]), float(w.velocity[w.index("top"), 1])
        lo, span = y0 + self.radius, (y1 - y0) - 2.0 * self.radius
        pr = self.pairs(sim)
        f = self.contacts(sim, pr)
        u = self.surface_velocity(sim, pr) if feedforward else None
        kdefault = 0.5 * float(np.mean(p.kn[self.index["left"]]))  # ball-ball series stiffness
        for name, side in SIDES:
            idx = self.index[name]
            push, count, k = f[name]
            target = sigma * (y1 - y0) / idx.size * sim.thickness + (bias[name] if bias else 0.0)
            k = np.where(np.isfinite(k), k, kdefault)
            v = gain * (target - push) / (k * np.maximum(count, 1) * sim.dt * interval)
            if feedforward:
                v = v + feedforward * u[name]
            v = np.clip(v, -max_velocity, max_velocity)
            p.velocities[idx, 0] = -side * v
            p.velocities[idx, 1] = vb + (vt - vb) * (p.positions[idx, 1] - lo) / span
            p.omega[idx] = 0.0
        return f


def integrate(bias: dict, contacts: dict, share: float, intervals: int, limit: float) -> dict:
    """One control interval of the columns' integral term: per side, the extra force per ball
    (N) grows by the column's mean shortfall (share - mean P_i) / ``intervals``, clipped to
    +-``limit``.  ``share``: sigma h t, N; ``contacts``: :meth:`Columns.contacts`.  The error
    term relaxes a ball's force error at the rate gain per interval, so ``intervals`` well above
    1 / gain leaves that loop alone and removes only what stays: a column whose total is off the
    target on average (a lag the feed-forward does not cover, balls that lost their contact)."""
    out = {}
    for name, _ in SIDES:
        push = contacts[name][0]
        b = bias.get(name, 0.0) + (share - float(np.mean(push))) / intervals
        out[name] = float(np.clip(b, -limit, limit))
    return out


#: the state keys of the integral term (N per ball, per side), checkpointed with the stage's state
BIAS_KEYS = {name: f"column_bias_{name}" for name, _ in SIDES}


def control(col: Columns, sim: Simulation, servo, state: dict, start: dict | None = None) -> dict:
    """One control interval of the columns (membrane-init and load): every ball's servo
    (:meth:`Columns.servo`, config section ``servo``) with the integral term when
    ``servo.velocity_integral_intervals`` > 0, its per-side bias kept in ``state``
    (:data:`BIAS_KEYS`; a stage that starts without one takes ``start``'s, N, else 0).
    Returns the contacts used (:meth:`Columns.contacts`)."""
    n_i = servo.velocity_integral_intervals
    bias = None
    if n_i:
        bias = {name: float(state.get(key, (start or {}).get(name, 0.0))) for name, key in BIAS_KEYS.items()}
    f = col.servo(sim, servo.confining_stress, servo.gain, servo.max_velocity, base.CONTROL_INTERVAL,
                  servo.velocity_feedforward, bias)
    if n_i:
        y0, y1 = platens(sim)
        share = servo.confining_stress * (y1 - y0) / col.index["left"].size * sim.thickness
        for name, b in integrate(bias, f, share, n_i, share).items():
            state[BIAS_KEYS[name]] = b
    return f
