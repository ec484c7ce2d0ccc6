"""numba kernels of one DEM step: contact forces, wall forces, motion.

Order of events in one step (time t -> t + dt), see ARCHITECTURE.md:

1. ``ball_ball_forces``: for every candidate pair (parallel over pairs), overlap (Eq. 2),
   normal (Eq. 1), contact point (Eq. 3), normal force from the secant stiffness (Eq. 10, Eq. 12), incremental shear
   force (Eq. 11, Eq. 13) from the relative velocity at t - dt/2, Coulomb limit, optional
   viscous dashpots, and the rolling springs when rolling resistance is on (in the same pass:
   each parallel region costs a start and a stop of the threads).  Each pair writes only its
   own slots.
2. ``ball_wall_forces``: the same law between particles and walls (wall stiffness in series
   with the ball's); serial, since the candidates are few, and it sums the force on each wall.
3. ``gather_and_integrate``: each particle sums its pair and wall forces (in a fixed order, so
   results do not depend on the thread count), adds external force and gravity, applies PFC
   local damping, and advances velocity (Eq. 7) and position (Eq. 8).  Parallel over particles.
4. walls translate by ``velocity * dt``.

All arrays are those of :mod:`biaxcli.engine.state`.  ``energy`` is a [4] float64 accumulator:
``[friction slip, local damping, viscous damping, boundary work]`` in J.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange

from ..config import contact_law

#: the scalars of one :func:`run_steps` call: gravity (m/s^2), local damping alpha, time step (s),
#: Verlet skin (m), rolling friction mu_r and rolling stiffness factor beta_r
StepParameters = namedtuple("StepParameters", ["gx", "gy", "alpha", "dt", "skin", "mu_r", "kr_factor"])

#: fastmath flags that keep NaN/inf semantics (blow-up detection relies on them)
FAST = {"contract", "arcp", "nsz"}

#: columns of the per-pair output buffer ``pair_out [m, 4]`` (the normal force goes to ``pair_fn
#: [m]``, which the gather does not read) and of ``wall_out [k, 4]``
OUT_FX, OUT_FY, OUT_TQI, OUT_TQJ = 0, 1, 2, 3
WOUT_FX, WOUT_FY, WOUT_TQ, WOUT_FN = 0, 1, 2, 3
#: columns of the per-pair parameter buffer ``pair_par [m, 3]``
PAR_KN, PAR_KS, PAR_MU = 0, 1, 2

#: pairs of a particle's row (and of its column) that the gather sums in a fixed-trip loop before
#: a loop over the rest; a row of a dense 2-D packing's half list holds 1-4 candidates (mostly 2-3)
GATHER_SLOTS = 3

E_FRICTION = 0
E_LOCAL_DAMPING = 1
E_VISCOUS = 2
E_BOUNDARY_WORK = 3


@njit(cache=True, inline="always")
def onset_overlap(overlap, vn, a_other, k_per_m, dt):
    """Overlap that makes the step's impulse exact across contact onset and release.

    Central differences apply F(t) over the window (t - dt/2, t + dt/2).  Where the contact opens
    or closes inside that window the integrand has a kink and the midpoint value is wrong by
    O(dt); assuming the overlap changes linearly over the window at the rate -v_c, the exact mean
    of max(U, 0) is (U + h)^2 / (4 h) with h = |v_c| dt / 2, for |U| < h (elsewhere max(U, 0)).

    v_c must be the normal relative velocity at the window's centre t, not the half-step velocity
    vn = v(t - dt/2) that leapfrog holds: with vn the correction lags by half a step, which acts
    as a negative damping wherever other contacts press a barely touching pair together, and a
    dense undamped packing gained energy steadily (docs/engine.md).  So v_c = vn + a_n dt / 2,
    with the relative normal acceleration a_n = ``a_other`` (the two particles' accelerations
    of the last step without this contact's share, m/s^2) + ``k_per_m`` (Kn / m_eff, 1/s^2)
    times this contact's own new overlap, solved by three fixed-point sweeps (the own term makes
    it implicit).  The accelerations are those the step applied (after local damping, zero for
    held components): estimated from the undamped resultants instead, homogenize on Table 2
    took over 50,000 cycles to settle instead of ~33,000.  Shapes: scalars; m, m/s, 1/s^2, s.
    """
    u = max(overlap, 0.0)
    for _ in range(3):
        h = 0.5 * abs(vn + 0.5 * dt * (a_other + k_per_m * u)) * dt
        u = (overlap + h) * (overlap + h) / (4.0 * h) if abs(overlap) < h else max(overlap, 0.0)
    return u


@njit(cache=True, inline="always")
def onset_window(vn, dt, a_bound):
    """Half-width (m) of the overlaps that may need :func:`onset_overlap`: |U| below it is
    checked exactly, above it the plain max(U, 0) holds.  ``a_bound`` (m/s^2) bounds the
    relative acceleration |a_n| (four times the largest |acceleration| of the last step, see
    ``run_steps``).  The test is cheap and rarely true, so the common path reads no
    accelerations."""
    return 0.5 * dt * (abs(vn) + 0.5 * dt * a_bound)


#: the plane-strain Hertz law of two disks (biaxcli.config.contact_law), compiled: (F N, dF/dU N/m)
_line_contact = njit(cache=True, inline="always")(contact_law.line_contact)


@njit(cache=True, inline="always")
def hertz_law(u, rsum, hertz):
    """Hertz-Mindlin forces of a ball-ball contact at the effective overlap ``u`` (m), radii
    summing to ``rsum`` (m), ``hertz`` [3] = (kappa = (1 - nu^2) / E 1/Pa, thickness m, Mindlin's
    ratio k_t / k_n): (normal force N, tangent normal stiffness N/m, Mindlin tangential stiffness
    N/m), zeros for u <= 0 (docs/engine.md, "Hertz-Mindlin contacts")."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    fn, kt = _line_contact(u, rsum, hertz[0], hertz[1])
    return fn, kt, hertz[2] * kt


@njit(cache=True, inline="always")
def normal_law(overlap, vn, v_bound, kn, ks, mass, acc, i, j, nx, ny, fn_last, dt, a_bound, visc_ratio, onset,
               wall=None, hertz=None, rsum=0.0):
    """The normal contact law shared by ball-ball pairs and ball-wall contacts (one law for both,
    as LAMMPS's GranularModel serves pair and wall contacts).

    ``overlap`` U (Eq. 2, m) and ``vn`` (normal relative velocity of j to i at t - dt/2, m/s) of a
    contact of particle ``j`` with particle ``i``, or, with ``wall`` not None (decided when
    compiled, so that each kernel's arithmetic is its own), with a wall (infinite mass, zero
    acceleration; ``i`` unused); ``v_bound`` >= |vn| (m/s) lets the onset test skip the normal; ``nx, ny``
    the unit normal; ``fn_last`` the contact's normal force of the last step (N).  ``mass`` [n],
    ``acc`` [n, 2] and ``a_bound`` as in :func:`onset_window`.  ``visc_ratio`` None compiles no
    dashpots; ``onset`` None compiles it without the onset correction (:func:`onset_overlap`):
    plain central differences, Fn = Kn max(U, 0), as in PFC and LAMMPS.  ``hertz`` not None
    (decided when compiled; ball-ball only, ``rsum`` = r_i + r_j m) replaces Eq. 10 by the
    plane-strain Hertz law and ks by Mindlin's tangent stiffness (:func:`hertz_law`); ``kn`` is
    then the contact's reference stiffness, which the onset correction's own term uses.  Returns
    (effective overlap u m, normal force Kn u N (Eq. 10), normal dashpot force N, tangential
    dashpot coefficient N s/m, shear stiffness N/m); u <= 0 means the contact is open (zero force).
    Inlined: it takes its caller's fastmath flags, so each kernel keeps its own arithmetic.
    """
    u = max(overlap, 0.0)
    # rare: contact onset or release.  The first test bounds |vn| by v_bound so that it need not
    # wait for the normal (docs/engine.md, "Cost")
    if onset is not None and abs(overlap) < onset_window(v_bound, dt, a_bound) and \
            abs(overlap) < onset_window(vn, dt, a_bound):
        if wall is None:
            inv_m = 1.0 / mass[i] + 1.0 / mass[j]
            a_other = (acc[j, 0] - acc[i, 0]) * nx + (acc[j, 1] - acc[i, 1]) * ny - fn_last * inv_m
        else:
            inv_m = 1.0 / mass[j]
            a_other = acc[j, 0] * nx + acc[j, 1] * ny - fn_last * inv_m
        u = onset_overlap(overlap, vn, a_other, kn * inv_m, dt)
    if hertz is None:  # decided when compiled
        fn = kn * u  # Eq. 10
    else:
        fn, kn_t, ks_t = hertz_law(u, rsum, hertz)
        if fn > 0.0:  # open, it keeps the reference ks: the spring's release counts as slip
            kn = kn_t
            ks = ks_t
    fnd = 0.0
    cs = 0.0
    if visc_ratio is not None:  # decided when compiled: None compiles the law without dashpots
        meff = mass[i] * mass[j] / (mass[i] + mass[j]) if wall is None else mass[j]
        fnd = -2.0 * visc_ratio * math.sqrt(meff * kn) * vn
        fnd = max(fnd, -fn) if fn > 0.0 else 0.0  # a dashpot never pulls the bodies together
        cs = 2.0 * visc_ratio * math.sqrt(meff * ks) if fn > 0.0 else 0.0
    return u, fn, fnd, cs, ks


@njit(cache=True, inline="always")
def lever_arm(r, overlap, arm_radius):
    """Distance (m) from a particle's centre to where its contact's shear force acts: the contact
    point of Eq. 3, r - U/2 (PFC's), or with ``arm_radius`` not None (decided when compiled) the
    radius r (LAMMPS's gran/hooke/history)."""
    if arm_radius is not None:
        return r
    return r - 0.5 * overlap


@njit(cache=True, inline="always")
def _shear_update(fs_old, ks, mu, fn, du, cs, vt):
    """Incremental shear force (Eq. 11) with the Coulomb limit |Fs| <= mu Fn.

    Returns (spring shear force to store, total shear force, slip dissipation, dashpot power).
    ``du`` is the tangential displacement increment of j relative to i (m); the dashpot
    ``cs`` (N s/m) acts only while the contact sticks, as in PFC.  Called with a zero limit for
    a contact that opens, it releases the spring and returns what it held as slip dissipation.
    """
    trial = fs_old - ks * du
    limit = mu * fn
    fs_new = min(max(trial, -limit), limit)
    # slip: the work put in by the tangential motion minus the change of stored shear energy,
    # -(fs_old + fs_new) du / 2 - (fs_new^2 - fs_old^2) / (2 ks), written with du = (fs_old - trial) / ks.
    # It is exactly zero while the contact sticks (the clamp returns trial itself), so no test of
    # sliding is needed: whether a contact slides is unpredictable, and a select on it was compiled
    # into a branch (docs/engine.md, "Cost")
    if ks > 0.0:
        slip = (fs_old + fs_new) * (trial - fs_new) * (0.5 / ks)
    else:
        slip = -0.5 * (fs_old + fs_new) * du if abs(trial) > limit else 0.0
    # the dashpot acts only while the contact sticks, as in PFC (zero without dashpots)
    fd = 0.0
    if cs > 0.0:
        fd = 0.0 if abs(trial) > limit else -cs * vt
    return fs_new, fs_new + fd, slip, fd * vt


@njit(cache=True, inline="always")
def rolling_radius(ri, rj):
    """Rolling radius R_r = r_i r_j / (r_i + r_j) of a ball-ball contact (r_j = inf: a wall, R_r = r_i)."""
    return ri * rj / (ri + rj)


@njit(cache=True, inline="always")
def _rolling_update(m_old, kr, limit_per_fn, fn, du):
    """One step of a rolling spring: (new moment N m, slip dissipation J).  The elastic-plastic
    law of the shear spring (:func:`_shear_update`) with k_r, the relative rotation ``du`` (rad)
    and the limit ``limit_per_fn`` x Fn; an open contact (Fn <= 0) releases the spring."""
    if fn <= 0.0:
        return 0.0, _shear_update(m_old, kr, 0.0, 0.0, du, 0.0, 0.0)[2] if m_old != 0.0 else 0.0
    m_new, _, slip, _ = _shear_update(m_old, kr, limit_per_fn, fn, du, 0.0, 0.0)
    return m_new, slip


@njit(cache=True, inline="always")
def ball_ball_rolling(k, i, j, omega, radius, ks, fn, mr, dt, mu_r, kr_factor):
    """Rolling resistance of candidate pair k (i, j), run inside :func:`ball_ball_forces` when
    ``mu_r > 0``: (moment on j N m, rolling slip dissipation J); updates the history ``mr[k]``.

    Elastic-plastic rolling spring after Iwashita & Oda (1998, J. Eng. Mech. 124(3)) in the form
    of Ai et al. (2011, Powder Technol. 206, "EPSD" model): the moment on j grows with the relative
    rotation of j to i, M <- M - k_r (omega_j - omega_i) dt, with k_r = ``kr_factor`` ks R_r^2
    (R_r the rolling radius), limited to |M| <= ``mu_r`` R_r Fn (the limit moment, ``fn`` this
    step's normal force); the moment on i is -M.  The spring is released when the contact opens.
    """
    if fn == 0.0 and mr[k] == 0.0:
        return 0.0, 0.0  # apart, no spring: nothing to add (most non-touching candidates)
    rr = rolling_radius(radius[i], radius[j])
    m_new, slip = _rolling_update(mr[k], kr_factor * ks * rr * rr, mu_r * rr, fn, (omega[j] - omega[i]) * dt)
    mr[k] = m_new
    return m_new, slip


@njit(parallel=True, cache=True, fastmath=FAST)
def ball_ball_forces(pos, vel, omega, radius, mass, acc, pair_i, pair_j, pair_par, fs, pair_out, pair_fn, dt,
                     visc_ratio, a_bound, shear=True, par_uniform=None, onset=True, arm_radius=None, mr=None,
                     mu_r=0.0, kr_factor=0.0, hertz=None):
    """Forces of every candidate pair at time t; parallel over the pairs.

    Shapes: pos, vel, acc [n, 2] (acc: the accelerations of the last step, m/s^2, read only near
    contact onset, :func:`onset_overlap`; ``a_bound`` m/s^2 see :func:`onset_window`); omega, radius,
    mass [n]; pair_i, pair_j, fs [m];
    pair_par [m, 3] = (Kn Eq. 12, ks Eq. 13, mu); writes fs (history), pair_out [m, 4] =
    (force on j x, y in N; moment on i, on j in N m) and pair_fn [m] (normal force, N).
    Rolling resistance (``mr`` [m] the rolling-spring history, not None when ``mu_r > 0``) is
    applied in the same pass (:func:`ball_ball_rolling`): one parallel region a step, not two.
    Returns (slip, viscous, rolling slip dissipation) of this step in J.  ``shear = False`` (a scene
    where every pair has ks = 0 or mu = 0, e.g. frictionless generation) skips the tangential
    law: the same forces, without its arithmetic (Simulation decides, see ``shear_active``).
    Compiled cases (numba prunes an ``is None`` test on an argument when it compiles):
    ``visc_ratio`` None, no dashpots (their arithmetic costs even when never taken);
    ``par_uniform`` = (Kn, ks, mu) shared by every pair instead of the rows of ``pair_par``;
    ``onset`` None, no onset correction (:func:`normal_law`); ``arm_radius`` not None, the shear
    force acts at the radius instead of the contact point (:func:`lever_arm`); ``hertz`` [3]
    not None, the Hertz-Mindlin law (:func:`hertz_law`) instead of Eqs. 10-13.

    One flat loop over the pairs rather than rows of the half list: rows hold 2-4 pairs, and the
    exit of such a short inner loop is mispredicted about once a row (docs/engine.md, "Cost").  Past the early exit for
    pairs apart there is no branch on touching or sliding (docs/engine.md, "Cost").  Every pair
    writes only its own slots, so the results do not depend on the thread count.
    """
    m = pair_j.shape[0]
    slip_total = 0.0
    visc_total = 0.0
    roll_total = 0.0
    for k in prange(m):
        # unsigned: numba compiles an array index of a signed type with a test for negative
        # (wrap-around) indices, ~4 instructions at each of the eight particle reads
        i = np.uint64(pair_i[k])
        j = np.uint64(pair_j[k])
        ri = radius[i]
        rj = radius[j]
        dx = pos[j, 0] - pos[i, 0]
        dy = pos[j, 1] - pos[i, 1]
        dvx = vel[j, 0] - vel[i, 0]
        dvy = vel[j, 1] - vel[i, 1]
        d2 = dx * dx + dy * dy
        if fs[k] == 0.0 and pair_fn[k] == 0.0 and (mr is None or mr[k] == 0.0):
            # apart at the last step (its outputs are zero, no history): it stays so unless the
            # gap is within the onset window (|vn| <= |dvx| + |dvy|); about a third of the
            # candidates of a dense packing take this exit, without a square root or a write
            reach = ri + rj + onset_window(abs(dvx) + abs(dvy), dt, a_bound)
            if d2 >= reach * reach:
                continue
        d = math.sqrt(d2)
        overlap = ri + rj - d  # Eq. 2
        apart = d > 0.0  # coincident centres (d = 0) are pushed apart along x
        inv = 1.0 / d if apart else 0.0
        nx = dx * inv if apart else 1.0  # Eq. 1
        ny = dy * inv
        vn = dvx * nx + dvy * ny
        if par_uniform is None:  # decided when compiled
            kn = pair_par[k, PAR_KN]
            ks = pair_par[k, PAR_KS]
            mu = pair_par[k, PAR_MU]
        else:
            kn = par_uniform[PAR_KN]
            ks = par_uniform[PAR_KS]
            mu = par_uniform[PAR_MU]
        u, fn, fnd, cs, ks = normal_law(overlap, vn, abs(dvx) + abs(dvy), kn, ks, mass, acc, i, j, nx, ny,
                                        pair_fn[k], dt, a_bound, visc_ratio, onset, None, hertz, ri + rj)
        if visc_ratio is not None:
            visc_total += -fnd * vn * dt
        arm_i = lever_arm(ri, overlap, arm_radius)  # Eq. 3: contact point at x_i + arm_i n
        arm_j = lever_arm(rj, overlap, arm_radius)
        tx = -ny
        ty = nx
        vt = dvx * tx + dvy * ty - omega[j] * arm_j - omega[i] * arm_i
        # no branch on whether the pair touches (u > 0): for a pair apart, fn = 0 makes the Coulomb
        # limit zero, which releases the shear spring (what it held counts as slip dissipation)
        # and zeroes every output.  Whether a candidate touches is unpredictable, so a branch on it
        # is mispredicted (docs/engine.md, "Cost")
        fnt = fn + fnd
        pair_fn[k] = fn
        m_r = 0.0
        if mr is not None:  # decided when compiled
            m_r, roll = ball_ball_rolling(k, i, j, omega, radius, ks, fn, mr, dt, mu_r, kr_factor)
            roll_total += roll
        if not shear:  # the same for every pair: predicted
            fs[k] = fs[k] if u > 0.0 else 0.0  # history is dropped on separation
            pair_out[k, OUT_FX] = fnt * nx
            pair_out[k, OUT_FY] = fnt * ny
            pair_out[k, OUT_TQI] = -m_r if mr is not None else 0.0  # (no signed zero without rolling)
            pair_out[k, OUT_TQJ] = m_r
            continue
        fs_store, fs_tot, slip, pd = _shear_update(fs[k], ks, mu, fn, vt * dt, cs, vt)
        fs[k] = fs_store
        slip_total += slip
        if visc_ratio is not None:
            visc_total += -pd * dt
        pair_out[k, OUT_FX] = fnt * nx + fs_tot * tx
        pair_out[k, OUT_FY] = fnt * ny + fs_tot * ty
        tqi = -arm_i * fs_tot
        tqj = -arm_j * fs_tot
        if mr is not None:  # decided when compiled; without rolling the outputs keep their zeros' signs
            tqi -= m_r
            tqj += m_r
        pair_out[k, OUT_TQI] = tqi
        pair_out[k, OUT_TQJ] = tqj
    return slip_total, visc_total, roll_total


@njit(cache=True)
def ball_wall_forces(pos, vel, omega, radius, mass, acc, wall_p, wall_w, wall_par, wall_fs, wall_out,
                     w_point, w_normal, w_vel, w_force, dt, visc_ratio, energy, a_bound, shear=True, onset=True,
                     arm_radius=None):
    """Forces between particles and walls at time t (Eqs. 1-3 and 10-13, ball-wall case).

    The overlap is ``r - d`` with d the signed distance of the centre from the wall line.
    ``wall_par [k, 3]`` = (Kn, ks, mu); ``acc`` and ``a_bound`` as in :func:`ball_ball_forces`
    (a wall's own acceleration is taken as zero in the onset correction); the normal law is
    :func:`normal_law`, the pairs' own, with ``visc_ratio`` None compiling it without dashpots.  Writes ``wall_out [k, 4]`` = (force on the particle x, y
    in N, its moment in N m, normal force in N), the shear history, and sums the force on each wall into ``w_force`` [w, 2].  Adds slip, viscous and wall work
    to ``energy``.
    """
    w_force[:, :] = 0.0
    for c in range(wall_p.shape[0]):
        p = wall_p[c]
        w = wall_w[c]
        nx = w_normal[w, 0]
        ny = w_normal[w, 1]
        d = (pos[p, 0] - w_point[w, 0]) * nx + (pos[p, 1] - w_point[w, 1]) * ny
        overlap = radius[p] - d
        dvx = vel[p, 0] - w_vel[w, 0]
        dvy = vel[p, 1] - w_vel[w, 1]
        vn = dvx * nx + dvy * ny
        kn = wall_par[c, PAR_KN]
        ks = wall_par[c, PAR_KS]
        u, fn, fnd, cs, ks = normal_law(overlap, vn, vn, kn, ks, mass, acc, -1, p, nx, ny, wall_out[c, WOUT_FN],
                                        dt, a_bound, visc_ratio, onset, True)
        if u <= 0.0:
            if wall_fs[c] != 0.0:
                # the contact opens: as for ball-ball pairs (zero Coulomb limit in _shear_update),
                # what the shear spring still held counts as slip dissipation
                vt = dvx * -ny + dvy * nx - omega[p] * lever_arm(radius[p], overlap, arm_radius)
                slip = _shear_update(wall_fs[c], ks, 0.0, 0.0, vt * dt, 0.0, vt)[2]
                energy[E_FRICTION] += slip
            # a branch, unlike the pairs: it stores exact +0.0 outputs and history (the branch-free
            # form can leave -0.0, which the checkpoints would keep), and walls have few candidates
            wall_fs[c] = 0.0
            for q in range(4):
                wall_out[c, q] = 0.0
            continue
        if visc_ratio is not None:
            energy[E_VISCOUS] += -fnd * vn * dt
        arm = lever_arm(radius[p], overlap, arm_radius)
        tx = -ny
        ty = nx
        vt = dvx * tx + dvy * ty - omega[p] * arm
        fs_tot = 0.0
        if shear:
            fs_store, fs_tot, slip, pd = _shear_update(wall_fs[c], ks, wall_par[c, PAR_MU], fn, vt * dt, cs, vt)
            wall_fs[c] = fs_store
            energy[E_FRICTION] += slip
            if visc_ratio is not None:
                energy[E_VISCOUS] += -pd * dt
        fnt = fn + fnd
        fx = fnt * nx + fs_tot * tx
        fy = fnt * ny + fs_tot * ty
        wall_out[c, WOUT_FX] = fx
        wall_out[c, WOUT_FY] = fy
        wall_out[c, WOUT_TQ] = -arm * fs_tot
        wall_out[c, WOUT_FN] = fn
        w_force[w, 0] -= fx
        w_force[w, 1] -= fy
        energy[E_BOUNDARY_WORK] += (fx * w_vel[w, 0] + fy * w_vel[w, 1]) * dt


@njit(cache=True)
def ball_wall_rolling(omega, radius, wall_p, wall_par, wall_mr, wall_out, dt, mu_r, kr_factor):
    """Rolling resistance of ball-wall contacts (a wall does not rotate; R_r = r), as
    :func:`ball_ball_rolling`; ``wall_mr [k]`` is the moment on the particle.  Returns the
    rolling slip dissipation, J."""
    slip_total = 0.0
    for c in range(wall_p.shape[0]):
        p = wall_p[c]
        rr = radius[p]
        m_new, slip = _rolling_update(wall_mr[c], kr_factor * wall_par[c, PAR_KS] * rr * rr, mu_r * rr,
                                      wall_out[c, WOUT_FN], omega[p] * dt)
        wall_mr[c] = m_new
        slip_total += slip
        wall_out[c, WOUT_TQ] += m_new
    return slip_total


@njit(parallel=True, cache=True, fastmath=FAST)
def gather_and_integrate(pos, vel, omega, theta, mass, inertia, force, acc, moment, ext_force, fixed,
                         row_ptr, col_ptr, col_pair, pair_out, wall_ptr, wall_out, gx, gy, alpha, dt, ref_pos,
                         damp_frame, rotation=True, loaded=True):
    """Sum forces per particle, damp, and advance by one central-difference step (Eqs. 4-8).

    Local damping (PFC): each degree of freedom's force F becomes F - alpha |F| sign(v), with v
    the velocity relative to the affine field ``damp_frame`` [6] = (L_xx, L_xy, L_yx, L_yy, x_c,
    y_c): v - L (x - x_c) (all zero: plain PFC; the load stage sets the imposed strain rate, so
    that damping acts on the deviation from the imposed motion, not on the motion itself).
    Fixed components (``fixed`` bits 1, 2, 4) keep their velocity.  ``rotation = False`` (no
    moment anywhere and every omega zero: frictionless scenes) skips the moment sums and the
    rotation update, which would leave omega and theta at zero.  ``loaded = False`` (no external
    force on any particle and no gravity) and ``alpha = 0`` skip the damping and work accounts of
    the free components, which would add exact zeros (docs/engine.md, "Cost").  Returns
    (local damping dissipation J, boundary work J, largest displacement since ``ref_pos`` m,
    largest |acceleration| m/s^2, for the next step's :func:`onset_window`).  Writes the resultant
    ``force`` [n, 2] (N, before damping), ``moment`` and the applied ``acc`` [n, 2] (m/s^2, after
    damping; zero for held components).
    """
    n = pos.shape[0]
    damp_total = 0.0
    work_total = 0.0
    max_disp2 = 0.0
    max_acc2 = 0.0
    for p in prange(n):
        fxp = 0.0
        fyp = 0.0
        if loaded:  # the same for every particle: predicted; unloaded, the zeros are not read
            fxp = ext_force[p, 0] + mass[p] * gx
            fyp = ext_force[p, 1] + mass[p] * gy
        mp = 0.0
        # the first GATHER_SLOTS pairs of the row and of the column in fixed-trip loops: a slot
        # past the end re-reads the last pair (always in range, never another particle's NaN)
        # times 0, so no loop exit depends on the row's length, which varies unpredictably
        # from one particle to the next (docs/engine.md, "Cost"); longer rows finish in a loop
        lo = row_ptr[p]
        hi = row_ptr[p + 1]
        if hi > lo:  # predicted: nearly every particle has candidates
            k = np.uint64(lo)  # unsigned indices: no wrap-around test (see ball_ball_forces)
            fxp -= pair_out[k, OUT_FX]
            fyp -= pair_out[k, OUT_FY]
            if rotation:
                mp += pair_out[k, OUT_TQI]
            for s in range(1, GATHER_SLOTS):
                k = np.uint64(min(lo + s, hi - 1))
                w = 1.0 if lo + s < hi else 0.0  # a select of constants, not a branch
                fxp -= pair_out[k, OUT_FX] * w
                fyp -= pair_out[k, OUT_FY] * w
                if rotation:
                    mp += pair_out[k, OUT_TQI] * w
            for q in range(lo + GATHER_SLOTS, hi):
                k = np.uint64(q)
                fxp -= pair_out[k, OUT_FX]
                fyp -= pair_out[k, OUT_FY]
                if rotation:
                    mp += pair_out[k, OUT_TQI]
        lo = col_ptr[p]
        hi = col_ptr[p + 1]
        if hi > lo:
            k = np.uint64(col_pair[np.uint64(lo)])
            fxp += pair_out[k, OUT_FX]
            fyp += pair_out[k, OUT_FY]
            if rotation:
                mp += pair_out[k, OUT_TQJ]
            for s in range(1, GATHER_SLOTS):
                k = np.uint64(col_pair[np.uint64(min(lo + s, hi - 1))])
                w = 1.0 if lo + s < hi else 0.0
                fxp += pair_out[k, OUT_FX] * w
                fyp += pair_out[k, OUT_FY] * w
                if rotation:
                    mp += pair_out[k, OUT_TQJ] * w
            for c in range(lo + GATHER_SLOTS, hi):
                k = np.uint64(col_pair[np.uint64(c)])
                fxp += pair_out[k, OUT_FX]
                fyp += pair_out[k, OUT_FY]
                if rotation:
                    mp += pair_out[k, OUT_TQJ]
        for c in range(wall_ptr[p], wall_ptr[p + 1]):
            fxp += wall_out[c, WOUT_FX]
            fyp += wall_out[c, WOUT_FY]
            if rotation:
                mp += wall_out[c, WOUT_TQ]
        force[p, 0] = fxp
        force[p, 1] = fyp
        moment[p] = mp
        fl = fixed[p]
        rx = pos[p, 0] - damp_frame[4]
        ry = pos[p, 1] - damp_frame[5]
        ax = damp_frame[0] * rx + damp_frame[1] * ry
        ay = damp_frame[2] * rx + damp_frame[3] * ry
        # x
        v0 = vel[p, 0]
        a0 = 0.0
        if fl & 1:
            work_total += -(fxp - ext_force[p, 0] - mass[p] * gx) * v0 * dt
        else:
            fd = fxp - alpha * abs(fxp) * np.sign(v0 - ax) if alpha > 0.0 else fxp
            a0 = fd / mass[p]
            v1 = v0 + a0 * dt  # Eq. 7
            if alpha > 0.0 or loaded:  # the same for every particle: predicted
                vm = 0.5 * (v0 + v1)
                damp_total += (fd - fxp) * -vm * dt
                work_total += (ext_force[p, 0] + mass[p] * gx) * vm * dt
            vel[p, 0] = v1
        # y
        v0 = vel[p, 1]
        a1 = 0.0
        if fl & 2:
            work_total += -(fyp - ext_force[p, 1] - mass[p] * gy) * v0 * dt
        else:
            fd = fyp - alpha * abs(fyp) * np.sign(v0 - ay) if alpha > 0.0 else fyp
            a1 = fd / mass[p]
            v1 = v0 + a1 * dt
            if alpha > 0.0 or loaded:
                vm = 0.5 * (v0 + v1)
                damp_total += (fd - fyp) * -vm * dt
                work_total += (ext_force[p, 1] + mass[p] * gy) * vm * dt
            vel[p, 1] = v1
        acc[p, 0] = a0
        acc[p, 1] = a1
        max_acc2 = max(max_acc2, a0 * a0 + a1 * a1)
        # rotation
        if rotation:
            w0 = omega[p]
            if fl & 4:
                work_total += -mp * w0 * dt
            else:
                md = mp - alpha * abs(mp) * np.sign(w0) if alpha > 0.0 else mp
                w1 = w0 + md / inertia[p] * dt
                if alpha > 0.0:
                    damp_total += (md - mp) * -0.5 * (w0 + w1) * dt
                omega[p] = w1
            theta[p] += omega[p] * dt
        pos[p, 0] += vel[p, 0] * dt  # Eq. 8
        pos[p, 1] += vel[p, 1] * dt
        ddx = pos[p, 0] - ref_pos[p, 0]
        ddy = pos[p, 1] - ref_pos[p, 1]
        max_disp2 = max(max_disp2, ddx * ddx + ddy * ddy)
    return damp_total, work_total, math.sqrt(max_disp2), math.sqrt(max_acc2)


@njit(cache=True)
def run_steps(nsteps, particles, contacts, walls, par, energy, damp_frame, visc_ratio=None, shear=True,
              par_uniform=None, onset=True, arm_radius=None, hertz=None):
    """Advance up to ``nsteps`` steps; stop early when the neighbour list must be rebuilt.

    ``particles``, ``contacts``, ``walls``: the arrays of :class:`~biaxcli.engine.state.Particles`,
    ``Contacts`` and ``Walls`` grouped as the named tuples of their ``arrays()`` (one field per
    dataclass field, same names and shapes); ``par``: :class:`StepParameters`; ``energy`` [4] J
    accumulators; ``damp_frame`` [6] (:func:`gather_and_integrate`).  Compile-time switches:
    ``visc_ratio`` (None: no dashpots, else the fraction of critical damping), ``shear`` and
    ``par_uniform``, ``onset`` (True, or None: no onset correction) and ``arm_radius`` (None:
    the contact point of Eq. 3, True: the radius) and ``hertz`` (None: the linear law; [3]: the
    Hertz-Mindlin law of the ball-ball contacts, walls stay linear), see :func:`ball_ball_forces`.

    The list stays valid while no particle has moved more than skin/2 and no particle plus wall
    displacement exceeds the skin since the last rebuild.  Rolling resistance (``pair_mr``,
    ``wall_mr`` histories) runs only when ``mu_r > 0``; ``shear = False`` skips the tangential
    law and the rotation (``Simulation.shear_active``).  Returns (steps done, whether the list
    must be rebuilt before the next step).
    """
    P, C, W = particles, contacts, walls
    pos, vel, omega, acc, ext_force = P.positions, P.velocities, P.omega, P.acceleration, P.external_force
    radius, mass = P.radius, P.mass
    w_point, w_vel, ref_wall = W.point, W.velocity, C.ref_wall_points
    gx, gy, dt, mu_r, kr_factor = par.gx, par.gy, par.dt, par.mu_r, par.kr_factor
    nw = w_point.shape[0]
    # one pass: any applied force (the membrane's, gravity)? the largest |acceleration| of the last step
    loaded = gx != 0.0 or gy != 0.0
    a_max2 = 0.0
    for p in range(pos.shape[0]):
        loaded = loaded or ext_force[p, 0] != 0.0 or ext_force[p, 1] != 0.0
        a_max2 = max(a_max2, acc[p, 0] * acc[p, 0] + acc[p, 1] * acc[p, 1])
    a_max = math.sqrt(a_max2)
    for s in range(nsteps):
        # |a_n| <= 2 max|a| this step; the last step's maximum, doubled, stands in for it
        a_bound = 4.0 * a_max
        if mu_r > 0.0:  # two compiled cases: with the rolling springs in the pair pass, and without
            slip, visc, roll = ball_ball_forces(pos, vel, omega, radius, mass, acc, C.pair_i, C.pair_j, C.pair_par,
                                                C.fs, C.pair_out, C.pair_fn, dt, visc_ratio, a_bound, shear,
                                                par_uniform, onset, arm_radius, C.pair_mr, mu_r, kr_factor, hertz)
        else:
            slip, visc, roll = ball_ball_forces(pos, vel, omega, radius, mass, acc, C.pair_i, C.pair_j, C.pair_par,
                                                C.fs, C.pair_out, C.pair_fn, dt, visc_ratio, a_bound, shear,
                                                par_uniform, onset, arm_radius, None, 0.0, 0.0, hertz)
        energy[E_FRICTION] += slip
        energy[E_VISCOUS] += visc
        ball_wall_forces(pos, vel, omega, radius, mass, acc, C.wall_p, C.wall_w, C.wall_par, C.wall_fs, C.wall_out,
                         w_point, W.normal, w_vel, W.force, dt, visc_ratio, energy, a_bound, shear, onset,
                         arm_radius)
        if mu_r > 0.0:
            energy[E_FRICTION] += roll
            energy[E_FRICTION] += ball_wall_rolling(omega, radius, C.wall_p, C.wall_par, C.wall_mr, C.wall_out, dt,
                                                    mu_r, kr_factor)
        damp, work, max_p, a_max = gather_and_integrate(pos, vel, omega, P.theta, mass, P.inertia, P.force, acc,
                                                        P.moment, ext_force, P.fixed, C.row_ptr, C.col_ptr,
                                                        C.col_pair, C.pair_out, C.wall_ptr, C.wall_out, gx, gy,
                                                        par.alpha, dt, C.ref_positions, damp_frame,
                                                        shear or mu_r > 0.0, loaded)
        energy[E_LOCAL_DAMPING] += damp
        energy[E_BOUNDARY_WORK] += work
        max_w = 0.0
        for w in range(nw):
            w_point[w, 0] += w_vel[w, 0] * dt
            w_point[w, 1] += w_vel[w, 1] * dt
            ddx = w_point[w, 0] - ref_wall[w, 0]
            ddy = w_point[w, 1] - ref_wall[w, 1]
            max_w = max(max_w, math.sqrt(ddx * ddx + ddy * ddy))
        if 2.0 * max_p > par.skin or max_p + max_w > par.skin:
            return s + 1, True
    return nsteps, False
