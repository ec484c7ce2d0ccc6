"""Measurements of an assembly: stress, equilibrium, coordination, energies.

These run every K steps (not in the per-step path) and are vectorised numpy over contacts.
Stresses are reported compression positive, as the paper's targets (sigma_x^t = 1e6 Pa);
strains elsewhere in biax follow the paper's (PFC's) convention, negative in compression.
Forces are those of the last step (evaluated at the positions before its move), as in PFC.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..config import contact_law

from .state import Contacts, Particles, Walls


def pair_geometry(particles: Particles, c: Contacts):
    """Unit normals [m, 2] (Eq. 1, from i to j) and overlaps [m] (Eq. 2, m) of all candidate pairs."""
    d = particles.positions[c.pair_j] - particles.positions[c.pair_i]
    dist = np.hypot(d[:, 0], d[:, 1])
    safe = np.where(dist > 0, dist, 1.0)
    return d / safe[:, None], particles.radius[c.pair_i] + particles.radius[c.pair_j] - dist


def wall_overlaps(particles: Particles, walls: Walls, c: Contacts) -> np.ndarray:
    """Overlap r - d (Eq. 2, ball-wall case), m, of every ball-wall candidate."""
    p, w = c.wall_p, c.wall_w
    d = np.einsum("ka,ka->k", particles.positions[p] - walls.point[w], walls.normal[w])
    return particles.radius[p] - d


def wall_arms(particles: Particles, walls: Walls, c: Contacts) -> np.ndarray:
    """[k, 2], m: from each ball-wall candidate's particle centre to its contact point (Eq. 3,
    ball-wall case: r - U/2 along the wall's inward normal, reversed)."""
    ov = wall_overlaps(particles, walls, c)
    return -(particles.radius[c.wall_p] - 0.5 * ov)[:, None] * walls.normal[c.wall_w]


def region_mask(particles: Particles, region) -> tuple[np.ndarray, float]:
    """Particles whose centres lie in ``region = (x0, x1, y0, y1)`` (m) and the region's area (m^2)."""
    x0, x1, y0, y1 = region
    pos = particles.positions
    inside = (pos[:, 0] >= x0) & (pos[:, 0] <= x1) & (pos[:, 1] >= y0) & (pos[:, 1] <= y1)
    return inside, (x1 - x0) * (y1 - y0)


def extent(particles: Particles):
    """Bounding box (x0, x1, y0, y1) of the disks, m."""
    pos, r = particles.positions, particles.radius
    return (float((pos[:, 0] - r).min()), float((pos[:, 0] + r).max()),
            float((pos[:, 1] - r).min()), float((pos[:, 1] + r).max()))


def contact_dyads(particles: Particles, walls: Walls, c: Contacts):
    """Per-particle sums of (x_c - x_p) (x) f_p over its contacts: [n, 2, 2], N m.

    ``x_c`` is the contact point of Eq. (3); ball-ball and ball-wall contacts both count.
    Summing these over a region and dividing by its volume gives the Love-Weber stress.
    """
    n = particles.n
    out = np.zeros((n, 2, 2))
    r = particles.radius
    nrm, overlap = pair_geometry(particles, c)
    f = np.column_stack([c.fx, c.fy])  # force on j
    arm_i = (r[c.pair_i] - 0.5 * overlap)[:, None] * nrm
    arm_j = -(r[c.pair_j] - 0.5 * overlap)[:, None] * nrm
    np.add.at(out, c.pair_i, arm_i[:, :, None] * -f[:, None, :])
    np.add.at(out, c.pair_j, arm_j[:, :, None] * f[:, None, :])
    if c.n_wall:
        fw = np.column_stack([c.wall_fx, c.wall_fy])
        np.add.at(out, c.wall_p, wall_arms(particles, walls, c)[:, :, None] * fw[:, None, :])
    return out


#: Gauss-Legendre nodes and weights on [-1, 1] for the area of a disk clipped by a rectangle
_GL_X, _GL_W = np.polynomial.legendre.leggauss(48)


def disk_area_in_rectangle(positions: np.ndarray, radius: np.ndarray, region) -> np.ndarray:
    """Area (m^2) of each disk inside the rectangle ``region = (x0, x1, y0, y1)``: [n].

    Disks wholly inside get pi r^2 exactly, disks wholly outside 0; a disk crossing an edge is
    integrated over x, the chord clipped to [y0, y1], with 48-point Gauss-Legendre quadrature on
    the part of its diameter inside [x0, x1] (relative error ~1e-4 of that disk's area).
    """
    x0, x1, y0, y1 = region
    cx, cy, r = positions[:, 0], positions[:, 1], radius
    out = np.zeros(radius.shape[0])
    inside = (cx - r >= x0) & (cx + r <= x1) & (cy - r >= y0) & (cy + r <= y1)
    out[inside] = np.pi * r[inside] ** 2
    cut = ~inside & (cx + r > x0) & (cx - r < x1) & (cy + r > y0) & (cy - r < y1)
    if np.any(cut):
        cxc, cyc, rc = cx[cut], cy[cut], r[cut]
        a, b = np.maximum(x0, cxc - rc), np.minimum(x1, cxc + rc)
        xs = 0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * _GL_X[None, :]
        h = np.sqrt(np.maximum(rc[:, None] ** 2 - (xs - cxc[:, None]) ** 2, 0.0))
        chord = np.clip(cyc[:, None] + h, y0, y1) - np.clip(cyc[:, None] - h, y0, y1)
        out[cut] = 0.5 * (b - a) * (chord * _GL_W[None, :]).sum(axis=1)
    return out


def local_solid_fraction(particles: Particles, region, subset=None) -> float:
    """Fraction of the rectangle ``region`` covered by the disks (of ``subset``, [n] bool), the
    local porosity's complement 1 - n, as PFC's measurement circles use it."""
    sub = _subset(particles, subset)
    x0, x1, y0, y1 = region
    area = disk_area_in_rectangle(particles.positions[sub], particles.radius[sub], region).sum()
    return float(area / ((x1 - x0) * (y1 - y0)))


def love_weber_stress(particles: Particles, walls: Walls, c: Contacts, thickness: float = 1.0,
                      region=None, solid_fraction: float | str | None = None) -> np.ndarray:
    """Average stress tensor [2, 2], Pa, compression positive, of the particles whose centres lie
    in ``region = (x0, x1, y0, y1)`` (m), default the disks' extent:

        sigma_ab = -1 / (A t) * sum_p sum_c (x_c - x_p)_a f_b   (Love-Weber; symmetrised)

    A is the region's area, or, with ``solid_fraction`` phi given, the area those particles
    stand for, sum_p pi r_p^2 / phi.  The second is the better estimate for a region inside a
    specimen: the particles whose centres fall in a rectangle do not tile it exactly (their
    cells straddle its edges), and dividing by the rectangle's area biases a small region by
    several per cent; with phi of the whole specimen the estimate over the whole specimen is
    unchanged.  ``solid_fraction = "local"`` takes phi of the region itself
    (:func:`local_solid_fraction`), as PFC's measurement circles correct with the porosity inside
    the circle: a specimen is looser next to its boundaries than inside, so the whole specimen's
    phi overstates the area of central particles.  The size of both errors: docs/engine.md,
    section "Stress inside the specimen".
    """
    return love_weber_stresses(particles, walls, c, thickness, [region], solid_fraction)[0]


def love_weber_stresses(particles: Particles, walls: Walls, c: Contacts, thickness: float, regions,
                        solid_fraction: float | str | None = None) -> list[np.ndarray]:
    """:func:`love_weber_stress` of several regions (None: the disks' extent), [2, 2] Pa each, with
    the contact dyads computed once."""
    dyads = contact_dyads(particles, walls, c)
    out = []
    for region in regions:
        region = extent(particles) if region is None else region
        inside, area = region_mask(particles, region)
        phi = solid_fraction
        if isinstance(phi, str):
            if phi != "local":
                raise ValueError(f"solid_fraction = {phi!r}: a number in (0, 1], 'local' or None")
            phi = local_solid_fraction(particles, region)
        if phi is not None:
            area = float(np.sum(np.pi * particles.radius[inside] ** 2)) / phi
        sigma = -dyads[inside].sum(axis=0) / (area * thickness)
        out.append(0.5 * (sigma + sigma.T))
    return out


def segment_fraction_in_rectangle(a: np.ndarray, b: np.ndarray, region) -> np.ndarray:
    """Fraction [m] of each segment a -> b (``a``, ``b`` [m, 2], m) that lies inside the rectangle
    ``region = (x0, x1, y0, y1)``: the clipped parameter interval of Liang & Barsky (1984)."""
    x0, x1, y0, y1 = region
    return _segment_fraction(np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64),
                             float(x0), float(x1), float(y0), float(y1))


@njit(cache=True)
def _np_max(a, b):
    """np.maximum of two floats: NaN wins, and of two equal ones (0 and -0) the second."""
    return a if (a > b or a != a) else b


@njit(cache=True)
def _np_min(a, b):
    """np.minimum of two floats, as :func:`_np_max`."""
    return a if (a < b or a != a) else b


@njit(cache=True)
def _segment_fraction(a, b, x0, x1, y0, y1):
    """:func:`segment_fraction_in_rectangle` in one pass, the same operations per segment as the
    numpy version it replaced (bit for bit; ~15x faster at 25k contacts, docs/engine.md, "Where
    the load stage's interval goes")."""
    m = a.shape[0]
    out = np.empty(m)
    for k in range(m):
        dx, dy = b[k, 0] - a[k, 0], b[k, 1] - a[k, 1]
        t0, t1 = 0.0, 1.0
        for e in range(4):
            if e == 0:
                p, q = -dx, a[k, 0] - x0
            elif e == 1:
                p, q = dx, x1 - a[k, 0]
            elif e == 2:
                p, q = -dy, a[k, 1] - y0
            else:
                p, q = dy, y1 - a[k, 1]
            if p == 0.0:
                if q < 0.0:  # parallel to this edge and outside it
                    t1 = 0.0
            else:
                t = q / p
                if p < 0.0:
                    t0 = _np_max(t0, t)
                else:
                    t1 = _np_min(t1, t)
        v = t1 - t0  # np.clip(v, 0, 1): a value equal to a bound (-0 at 0) is kept
        out[k] = 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)
    return out


def branch_stresses(particles: Particles, walls: Walls, c: Contacts, thickness: float, regions) -> list[np.ndarray]:
    """Coarse-grained contact stress [2, 2], Pa, compression positive, of each rectangle
    ``(x0, x1, y0, y1)`` (m) of ``regions``, with a top-hat kernel over the rectangle:

        sigma_ab = 1 / (A t) * sum_c w_c l_a f_b   (symmetrised)

    over every touching contact c, with ``l`` its branch vector (centre of i to centre of j for a
    pair, f the force on j; centre to contact point of Eq. 3 for a wall contact, f the force on the
    wall), ``w_c`` the fraction of the branch inside the rectangle
    (:func:`segment_fraction_in_rectangle`) and A the rectangle's area: the contact part of
    Goldhirsch's coarse-grained stress (Goldhirsch 2010, Granular Matter 12:239, Eq. 16 with a
    uniform kernel; Weinhart et al. 2012, Granular Matter 14:289).  Unlike :func:`love_weber_stress`
    (whole particles in, whole particles out) it has no error from the particles that straddle the
    rectangle's edges: for a vertical strip over the full height between frictionless platens,
    sigma_xx is the mean over the strip's width of the horizontal force transmitted across each
    vertical line, over H t, which statics makes equal to the lateral boundary's force over H t
    (what is left is inertia and damping).  The kinetic part (-sum m v' v') is left out: in a
    quasi-static test it is orders of magnitude below the contact part.  Membrane forces act at
    particle centres (a zero branch) and do not enter.  This estimate against the whole-particle
    one, and the size of the kinetic part: docs/engine.md, section "Stress inside the specimen".
    """
    pos = particles.positions
    on = c.fn > 0
    i, j = c.pair_i[on], c.pair_j[on]
    a, b = pos[i], pos[j]
    f = np.column_stack([c.fx[on], c.fy[on]])
    if c.n_wall:
        won = c.wall_fn > 0
        p = c.wall_p[won]
        tip = pos[p] + wall_arms(particles, walls, c)[won]
        a, b = np.concatenate([a, pos[p]]), np.concatenate([b, tip])
        f = np.concatenate([f, -np.column_stack([c.wall_fx[won], c.wall_fy[won]])])
    branch = b - a
    out = []
    for x0, x1, y0, y1 in regions:
        wgt = segment_fraction_in_rectangle(a, b, (x0, x1, y0, y1))
        sigma = np.einsum("k,ka,kb->ab", wgt, branch, f) / ((x1 - x0) * (y1 - y0) * thickness)
        out.append(0.5 * (sigma + sigma.T))
    return out


def strip_force_balance(particles: Particles, walls: Walls, c: Contacts, thickness: float, gravity,
                        strip) -> tuple[float, float, float]:
    """Horizontal force balance of a vertical strip ``(x0, x1, y0, y1)`` (m) spanning every
    particle's height: the strip's sigma_xx of :func:`branch_stresses` split exactly into what
    the boundary, the damping and the particles' inertia contribute, (boundary, damping,
    inertia) in Pa, compression positive, summing to that sigma_xx to rounding.

    Each vertical line x in [x0, x1] carries the horizontal force of the contacts it cuts; by
    Newton's second law for the particles to its left that force is their applied forces (the
    membranes' external forces, gravity, wall contacts) plus their damping forces minus m a_x.
    Averaged over the strip's lines, a particle's (or wall contact's) force counts with the
    fraction of the strip to the right of its point, (x1 - clip(x, x0, x1)) / (x1 - x0):

        sigma_xx H t = sum_p w_p (E_p + D_p - m_p a_p)_x + sum_c w_c W_c,x

    with E the external force and m g, D = m a - F the damping force (and the force holding a
    held velocity component), F the resultant of the last step (before damping), a its applied
    acceleration, W the wall contact forces on the particles (applied at the contact point).
    The boundary part is therefore the applied confining stress wherever the boundary's points
    lie outside the strip.  Shapes: the state's arrays; ``gravity`` (gx, gy) m/s^2.
    """
    x0, x1 = strip[0], strip[1]
    span, height = x1 - x0, strip[3] - strip[2]
    pos, m = particles.positions, particles.mass
    w_p = (x1 - np.clip(pos[:, 0], x0, x1)) / span
    applied = particles.external_force[:, 0] + m * float(gravity[0])
    inertia = m * particles.acceleration[:, 0]
    damping = inertia - particles.force[:, 0]
    boundary = float(w_p @ applied)
    if c.n_wall:
        won = c.wall_fn > 0
        tip_x = pos[c.wall_p[won], 0] + wall_arms(particles, walls, c)[won, 0]
        boundary += float(((x1 - np.clip(tip_x, x0, x1)) / span) @ c.wall_fx[won])
    scale = 1.0 / (height * thickness)
    return boundary * scale, float(w_p @ damping) * scale, -float(w_p @ inertia) * scale


def _subset(particles: Particles, subset) -> np.ndarray:
    """[n] bool: the particles a measurement is over (all of them when ``subset`` is None)."""
    return np.ones(particles.n, dtype=bool) if subset is None else np.asarray(subset, dtype=bool)


def unbalanced_ratio(particles: Particles, c: Contacts, subset=None) -> float:
    """Mean resultant force on the free particles over the mean normal contact force (PFC's
    measure of equilibrium); 0 when there is no contact force.  ``subset`` ([n] bool) restricts
    both means to those particles and their contacts (e.g. a specimen without held boundary
    balls, whose contacts with it count like wall contacts)."""
    if subset is None:  # every particle: the same selections without the subset's gathers (the
        # generate and seat stages measure this every control interval)
        free = (particles.fixed & 3) == 0
        f = particles.force if free.all() else particles.force[free]
        fnet = np.hypot(f[:, 0], f[:, 1])
        fn, wall_fn = c.fn, c.wall_fn
        fc = np.concatenate([fn[fn > 0], wall_fn[wall_fn > 0]])
    else:
        sub = _subset(particles, subset)
        free = sub & ((particles.fixed & 3) == 0)
        fnet = np.hypot(particles.force[free, 0], particles.force[free, 1])
        pairs = (c.fn > 0) & (sub[c.pair_i] | sub[c.pair_j])
        fc = np.concatenate([c.fn[pairs], c.wall_fn[(c.wall_fn > 0) & sub[c.wall_p]]])
    if fc.size == 0 or fnet.size == 0:
        return 0.0
    return float(fnet.mean() / fc.mean())


def coordination_number(particles: Particles, c: Contacts, with_walls: bool = True, subset=None) -> float:
    """Mean number of contacts per particle: (2 N_ball-ball + N_ball-wall) / n, over ``subset``
    ([n] bool; a contact counts once for each of its ends in the subset)."""
    sub = _subset(particles, subset)
    count = int(np.count_nonzero(sub))
    if count == 0:
        return 0.0
    on = c.fn > 0
    z = float(np.count_nonzero(sub[c.pair_i[on]]) + np.count_nonzero(sub[c.pair_j[on]]))
    if with_walls:
        z += np.count_nonzero(sub[c.wall_p[c.wall_fn > 0]])
    return float(z / count)


def kinetic_energy(particles: Particles, subset=None) -> float:
    """Translational plus rotational kinetic energy, J (half-step velocities), of ``subset``."""
    sub = _subset(particles, subset)
    v2 = (particles.velocities[sub] ** 2).sum(axis=1)
    return float(0.5 * (particles.mass[sub] * v2).sum() + 0.5 * (particles.inertia[sub] * particles.omega[sub] ** 2).sum())


_line_energy = njit(cache=True)(contact_law.line_energy)
_line_contact = njit(cache=True)(contact_law.line_contact)


@njit(cache=True)
def _hertz_pair_energy(overlap, rsum, fs, hertz):
    """Stored energy of Hertz-Mindlin ball-ball contacts, J: the normal law's work to each
    overlap [m] (m; radii sums ``rsum`` [m]) plus Fs^2 / (2 k_t) with Mindlin's k_t there
    (kernels.hertz_law; ``hertz`` [3])."""
    total = 0.0
    for k in range(overlap.shape[0]):
        u = overlap[k]
        if u > 0.0:
            f, kn_t = _line_contact(u, rsum[k], hertz[0], hertz[1])
            total += _line_energy(f, u, rsum[k], hertz[0], hertz[1])
            total += fs[k] * fs[k] / (2.0 * hertz[2] * kn_t)
    return total


def elastic_energy(particles: Particles, walls: Walls, c: Contacts, rolling_stiffness: float = 0.0,
                   hertz=None) -> float:
    """Energy stored in the contact springs, J: Kn U^2 / 2 + Fs^2 / (2 ks), U from the current
    positions and Fs the stored shear force, plus M_r^2 / (2 k_r) of the rolling springs
    (k_r = ``rolling_stiffness`` ks R_r^2, kernels.ball_ball_rolling) when that is > 0.  With
    ``hertz`` [3] (``Simulation.hertz``) the ball-ball contacts store the Hertz law's work and
    Fs^2 / (2 k_t) with Mindlin's k_t at their overlap."""
    _, overlap = pair_geometry(particles, c)
    if hertz is None:
        on = overlap > 0
        e = 0.5 * (c.pair_kn[on] * overlap[on] ** 2).sum()
        sh = c.pair_ks > 0
        e += (c.fs[sh] ** 2 / (2.0 * c.pair_ks[sh])).sum()
    else:
        rsum = particles.radius[c.pair_i] + particles.radius[c.pair_j]
        e = _hertz_pair_energy(overlap, rsum, c.fs, hertz)
    r = particles.radius
    if rolling_stiffness > 0.0:
        rr = r[c.pair_i] * r[c.pair_j] / (r[c.pair_i] + r[c.pair_j])
        kr = rolling_stiffness * c.pair_ks * rr**2
        on = kr > 0
        e += (c.pair_mr[on] ** 2 / (2.0 * kr[on])).sum()
        if c.n_wall:
            kw = rolling_stiffness * c.wall_ks * r[c.wall_p] ** 2
            on = kw > 0
            e += (c.wall_mr[on] ** 2 / (2.0 * kw[on])).sum()
    if c.n_wall:
        ov = wall_overlaps(particles, walls, c)
        on = ov > 0
        e += 0.5 * (c.wall_kn[on] * ov[on] ** 2).sum()
        sh = c.wall_ks > 0
        e += (c.wall_fs[sh] ** 2 / (2.0 * c.wall_ks[sh])).sum()
    return float(e)


def barrel_widths(particles: Particles, bottom: float, top: float, mid_fraction: float = 1.0 / 3.0, subset=None):
    """(width at mid-height, mean width at the platens), m, for the barrelling of a specimen
    between platens at y = ``bottom`` and ``top`` (m): the lateral extent max(x + r) - min(x - r)
    of the disks whose centres lie in the middle ``mid_fraction`` of the height, and the mean of
    that extent over the disks touching each platen (y - r within 0.1 r of it: the layer a
    platen's friction holds).  A specimen barrels when the first grows more than the second.
    ``subset``: the specimen's particles (index array or mask; None: all)."""
    k = _subset(particles, subset)
    x, y, r = particles.positions[k, 0], particles.positions[k, 1], particles.radius[k]

    def width(s):
        return float((x[s] + r[s]).max() - (x[s] - r[s]).min()) if np.any(s) else float("nan")

    mid = np.abs(y - 0.5 * (bottom + top)) <= 0.5 * mid_fraction * (top - bottom)
    ends = 0.5 * (width(y - r <= bottom + 0.1 * r) + width(y + r >= top - 0.1 * r))
    return width(mid), ends
