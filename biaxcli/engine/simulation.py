"""The scriptable engine: a :class:`Simulation` owns particles, walls and contacts and steps them.

Example::

    from biaxcli.engine import Particles, Walls, Simulation
    p = Particles.from_arrays(xy, r, density=2630.0, kn=1e8, ks=1e8, mu=0.5)
    w = Walls(); w.add("bottom", (0, 0), (0, 1), kn=1e8)
    sim = Simulation(p, w, local_damping=0.7, gravity=(0.0, -9.81))
    sim.run(10_000)
    sim.particles.force, sim.stress((0, 1, 0, 1)), sim.unbalanced_ratio()
"""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
from numba import njit, prange

from ..config import contact_law
from . import kernels, measure
from .neighbors import OPTIONAL_FIELDS, PRIMARY_FIELDS, build_contacts, contacts_from_arrays, pair_parameters
from .state import PARTICLE_OPTIONAL_FIELDS, Contacts, Particles, Walls

# the per-particle arrays of Particles, in its field order
_PARTICLE_FIELDS = ("positions", "velocities", "omega", "theta", "radius", "mass", "inertia", "kn", "ks", "mu",
                    "force", "acceleration", "moment", "external_force", "fixed")


@njit(cache=True, inline="always")
def _pair_stiffness(k, p, other, radius, pair_par, kr_factor):
    """Pair k's share (Kn + ks, rolling) of particle p's stiffnesses (its partner is ``other``)."""
    rp = radius[p]
    ro = radius[other]
    rr2 = kr_factor * (rp * ro / (rp + ro)) ** 2  # rolling spring, k_r = beta_r ks R_r^2
    return pair_par[k, 0] + pair_par[k, 1], pair_par[k, 1] * (1.0 + rr2 / rp**2)


@njit(parallel=True, cache=True)
def _critical_timestep(mass, inertia, radius, kn, ks, pair_i, pair_j, row_ptr, col_ptr, col_pair, pair_par,
                       wall_ptr, wall_par, kr_factor):
    # per particle, its pairs as j (in pair order), then as i, then its walls: the order of a
    # serial pass over the pairs, so the sums (and dt) do not depend on the thread count
    n = mass.shape[0]
    best = np.empty(n)
    for p in prange(n):
        t = 0.0
        r = 0.0
        # unsigned indices: numba compiles a signed one with a wrap-around test for negative values
        for a in range(col_ptr[p], col_ptr[p + 1]):
            k = np.uint64(col_pair[np.uint64(a)])
            dt_, dr = _pair_stiffness(k, p, np.uint64(pair_i[k]), radius, pair_par, kr_factor)
            t += dt_
            r += dr
        for q in range(row_ptr[p], row_ptr[p + 1]):
            k = np.uint64(q)
            dt_, dr = _pair_stiffness(k, p, np.uint64(pair_j[k]), radius, pair_par, kr_factor)
            t += dt_
            r += dr
        for c in range(wall_ptr[p], wall_ptr[p + 1]):
            t += wall_par[c, 0] + wall_par[c, 1]
            r += wall_par[c, 1] * (1.0 + kr_factor)
        if t == 0.0:
            t = kn[p] + ks[p]
            r = ks[p]
        b = math.sqrt(mass[p] / t)
        if r > 0.0:
            b = min(b, math.sqrt(inertia[p] / (r * radius[p] ** 2)))
        best[p] = b
    return best.min()


def critical_timestep(particles: Particles, contacts: Contacts, rolling_stiffness: float = 0.0) -> float:
    """Critical time step of Eq. (9), s: min over particles of sqrt(m / k_t) and sqrt(I / k_r).

    ``k_t`` sums ``Kn + ks`` over the particle's candidate contacts (ball-ball and ball-wall),
    so that a contact which forms before the next rebuild is already covered; ``k_r`` sums
    ``ks r^2`` (plus the rolling springs ``rolling_stiffness ks R_r^2`` when rolling resistance is
    on).  A particle without candidates uses its own ``kn + ks`` (the series stiffness of
    any future contact is below it).
    """
    p, c = particles, contacts
    if p.n == 0:
        return math.inf
    return float(_critical_timestep(p.mass, p.inertia, p.radius, p.kn, p.ks, c.pair_i, c.pair_j, c.row_ptr,
                                    c.col_ptr, c.col_pair, c.pair_par, c.wall_ptr, c.wall_par,
                                    float(rolling_stiffness)))


#: the scalars of Simulation.state_dict(), in the order they are stored: counters, then the
#: parameters (attribute names; ``fixed_timestep`` is the ``timestep`` keyword, nan = none)
STATE_COUNTERS = ("step_count", "time", "dt", "rebuilds")
STATE_PARAMETERS = ("local_damping", "viscous_damping", "gravity", "timestep_factor", "fixed_timestep", "skin",
                    "thickness", "rolling_friction", "rolling_stiffness", "onset_correction", "lever_arm",
                    "contact_model", "shear_modulus", "poisson_ratio")
#: parameters a stored state may lack (written by biax versions before they existed): the
#: constructor's defaults then hold
STATE_OPTIONAL_PARAMETERS = ("rolling_friction", "rolling_stiffness", "onset_correction", "lever_arm",
                             "contact_model", "shear_modulus", "poisson_ratio")
#: parameters that state_dict() leaves out while they hold these defaults, so that a state with
#: the defaults is the one earlier versions wrote
STATE_OMITTED_DEFAULTS = {"onset_correction": True, "lever_arm": "contact_point", "contact_model": "linear",
                          "shear_modulus": 0.0, "poisson_ratio": 0.0}
#: the values of ``Simulation.lever_arm``: the contact point of Eq. 3 (PFC) or the radius (LAMMPS)
LEVER_ARMS = ("contact_point", "radius")
#: the values of ``Simulation.contact_model``: Eqs. 10-13, or Hertz-Mindlin (config.contact_law)
CONTACT_MODELS = ("linear", "hertz_mindlin")


class Simulation:
    """Steps an assembly of disks with walls (Eqs. 1-13).

    Parameters
    ----------
    particles, walls : the state; the simulation works on them in place.
    local_damping : PFC local damping coefficient alpha (0 conserves energy), default 0.7.
    viscous_damping : contact dashpots as a fraction of critical damping, default 0.
    gravity : (gx, gy), m/s^2.
    timestep_factor : safety factor on the critical step of Eq. (9).
    timestep : a fixed step in s; overrides the factor when given.
    skin : Verlet skin in m; default 0.2 x mean radius.
    thickness : out-of-plane thickness t (m), used by the stress measurements.
    rolling_friction : rolling resistance coefficient mu_r (limit moment mu_r R_r Fn); 0 (the
        default) switches rolling resistance off and its kernels are not run.
    rolling_stiffness : beta_r in the rolling stiffness k_r = beta_r ks R_r^2 (Iwashita & Oda 1998).
    onset_correction : True (the default) corrects the normal force of a contact that opens or
        closes within the step (kernels.onset_overlap); False gives plain central differences,
        Fn = Kn max(U, 0), as PFC and LAMMPS do, and the kernels are compiled without it.
    lever_arm : where the shear force acts: "contact_point" (the default; r - U/2 from the
        centre, Eq. 3, as in PFC) or "radius" (r, as LAMMPS's gran/hooke/history).
    contact_model : "linear" (the default: Eqs. 10-13 with the particles' kn, ks) or
        "hertz_mindlin": the ball-ball contacts follow the plane-strain Hertz law and Mindlin's
        no-slip shear stiffness of ``shear_modulus`` G (Pa) and ``poisson_ratio`` nu
        (:mod:`biaxcli.config.contact_law`); the particles' kn, ks then only serve as the
        reference stiffnesses of the time step (Eq. 9) and the onset correction, and walls stay
        linear.
    """

    def __init__(self, particles: Particles, walls: Walls | None = None, *, local_damping: float = 0.7,
                 viscous_damping: float = 0.0, gravity=(0.0, 0.0), timestep_factor: float = 0.3,
                 timestep: float | None = None, skin: float | None = None, thickness: float = 1.0,
                 rolling_friction: float = 0.0, rolling_stiffness: float = 1.0, onset_correction: bool = True,
                 lever_arm: str = "contact_point", contact_model: str = "linear", shear_modulus: float = 0.0,
                 poisson_ratio: float = 0.0):
        self.particles = particles
        self.walls = walls if walls is not None else Walls()
        self.local_damping = float(local_damping)
        #: affine velocity field local damping is measured against: (L_xx, L_xy, L_yx, L_yy, x_c, y_c)
        #: in 1/s and m; zeros = plain PFC local damping (see kernels.gather_and_integrate)
        self.damping_frame = np.zeros(6)
        self.viscous_damping = float(viscous_damping)
        self.gravity = (float(gravity[0]), float(gravity[1]))
        self.timestep_factor = float(timestep_factor)
        self.fixed_timestep = None if timestep is None else float(timestep)
        mean_r = float(particles.radius.mean()) if particles.n else 1.0
        self.skin = float(skin) if skin is not None else 0.2 * mean_r
        self.thickness = float(thickness)
        self.rolling_friction = float(rolling_friction)
        self.rolling_stiffness = float(rolling_stiffness)
        self.onset_correction = bool(onset_correction)
        if lever_arm not in LEVER_ARMS:
            raise ValueError(f"lever_arm must be one of {', '.join(LEVER_ARMS)}, got {lever_arm!r}")
        self.lever_arm = str(lever_arm)
        if contact_model not in CONTACT_MODELS:
            raise ValueError(f"contact_model must be one of {', '.join(CONTACT_MODELS)}, got {contact_model!r}")
        if contact_model == "hertz_mindlin" and not (shear_modulus > 0.0 and -1.0 < poisson_ratio < 0.5):
            raise ValueError(f"hertz_mindlin needs shear_modulus > 0 and poisson_ratio in (-1, 0.5), got "
                             f"{shear_modulus!r}, {poisson_ratio!r}")
        self.contact_model = str(contact_model)
        self.shear_modulus = float(shear_modulus)
        self.poisson_ratio = float(poisson_ratio)
        self.step_count = 0
        self.time = 0.0
        self.rebuilds = 0
        #: [friction slip, local damping, viscous damping, boundary work], J, accumulated
        self.energy = np.zeros(4)
        self.contacts: Contacts | None = None
        #: (pair_par, wall_par, whether they carry shear) of the last shear_active() call
        self._shear_contacts = None
        self.dt = math.nan
        self.rebuild()

    # -- state -----------------------------------------------------------------------------
    @staticmethod
    def state_layout() -> dict:
        """The array groups of :meth:`state_dict`: group -> (its fields, those a stored state may lack)."""
        return {"particles": (tuple(f.name for f in fields(Particles)), PARTICLE_OPTIONAL_FIELDS),
                "walls": (tuple(f.name for f in fields(Walls)), ()),
                "contacts": (PRIMARY_FIELDS, OPTIONAL_FIELDS)}

    def state_dict(self) -> dict:
        """Everything needed to continue this simulation bit for bit (the checkpoint's content).

        ``{"scalars": {name: numpy scalar or [2] array}, "energy": [4], "particles": {field: array},
        "walls": {field: array, "names": list of str}, "contacts": {field: array}}`` with the
        scalars of ``STATE_COUNTERS + STATE_PARAMETERS`` (int64 / float64 / bool / str; ``fixed_timestep``
        nan for none, ``gravity`` [2]; those of ``STATE_OMITTED_DEFAULTS`` only when not at the default) and the groups of :meth:`state_layout`.  The arrays are the
        simulation's own (not copies).  The damping frame is not part of it: stages set it.
        """
        scalars = {}
        for name in STATE_COUNTERS + STATE_PARAMETERS:
            value = getattr(self, name)
            if name in STATE_OMITTED_DEFAULTS and value == STATE_OMITTED_DEFAULTS[name]:
                continue
            if name == "gravity":
                value = np.asarray(value, dtype=np.float64).reshape(2)
            elif name == "fixed_timestep":
                value = np.float64(math.nan if value is None else value)
            elif isinstance(value, (bool, str)):
                value = np.bool_(value) if isinstance(value, bool) else value
            else:
                value = np.int64(value) if isinstance(value, (int, np.integer)) else np.float64(value)
            scalars[name] = value
        state = {"scalars": scalars, "energy": np.asarray(self.energy, dtype=np.float64)}
        owners = {"particles": self.particles, "walls": self.walls, "contacts": self.contacts}
        for group, (names, _) in self.state_layout().items():
            state[group] = {name: (list(getattr(owners[group], name)) if name == "names"
                                   else np.ascontiguousarray(getattr(owners[group], name))) for name in names}
        return state

    @classmethod
    def from_state_dict(cls, state: dict) -> "Simulation":
        """The simulation :meth:`state_dict` describes; continuing it gives bit-identical results.

        Accepts a state that lacks ``STATE_OPTIONAL_PARAMETERS`` (constructor defaults) or the
        optional fields of :meth:`state_layout` (zeros).  Raises ``KeyError`` naming what else is missing.
        """
        sc = state["scalars"]
        missing = [n for n in STATE_COUNTERS + STATE_PARAMETERS if n not in sc and n not in STATE_OPTIONAL_PARAMETERS]
        if missing:
            raise KeyError(f"the state lacks {', '.join(missing)}")
        pdata = dict(state["particles"])
        for name in PARTICLE_OPTIONAL_FIELDS:
            if name not in pdata:  # for the accelerations: the first step's onset correction then
                pdata[name] = np.zeros_like(pdata["force"])  # works from the half-step velocity alone
        particles = Particles(**pdata)
        walls = Walls(**{**state["walls"], "names": [str(s) for s in state["walls"]["names"]]})
        fixed = float(sc["fixed_timestep"])
        keywords = {n: sc[n] for n in STATE_PARAMETERS if n in sc and n != "fixed_timestep"}
        sim = cls(particles, walls, timestep=None if math.isnan(fixed) else fixed, **keywords)
        # the constructor rebuilt the neighbour list: restore the stored one and the counters
        sim.contacts = contacts_from_arrays(particles, walls, state["contacts"])
        sim.dt = float(sc["dt"])
        sim.step_count = int(sc["step_count"])
        sim.time = float(sc["time"])
        sim.rebuilds = int(sc["rebuilds"])
        sim.energy = np.array(state["energy"], dtype=np.float64)
        return sim

    # -- neighbour list and time step -------------------------------------------------------
    def rebuild(self) -> None:
        """Rebuild the candidate list (keeping contact history) and refresh the time step."""
        self.contacts = build_contacts(self.particles, self.walls, self.skin, self.contacts)
        self.rebuilds += 1
        self._refresh_timestep()

    def _refresh_timestep(self) -> None:
        if self.fixed_timestep is not None:
            self.dt = self.fixed_timestep
        else:
            self.dt = self.timestep_factor * critical_timestep(self.particles, self.contacts,
                                                               self.rolling_stiffness_in_use)

    def properties_changed(self) -> None:
        """Call after changing kn, ks, mu of particles or walls: refreshes Eqs. 12-13 and dt."""
        pair_parameters(self.particles, self.walls, self.contacts)
        self._refresh_timestep()

    def walls_changed(self) -> None:
        """Call after adding walls or switching ``walls.active``: rebuilds the wall candidates."""
        self.rebuild()

    # -- stepping ---------------------------------------------------------------------------
    def shear_active(self) -> bool:
        """False when no contact can carry a shear force or moment (every candidate has ks = 0 or
        mu = 0, rolling resistance off) and no disk spins: the step then skips the tangential
        law and the rotation, with the same result (kernels.ball_ball_forces).  O(1) once a contact
        carries shear; the contacts are scanned (O(m)) only after their parameters changed."""
        c = self.contacts
        # the contacts' part is found again only when their parameter arrays were replaced (each
        # rebuild and properties_changed fills new ones): O(n + m) at every run() call was ~5 %
        # of generate's time
        cached = self._shear_contacts
        if cached is None or cached[0] is not c.pair_par or cached[1] is not c.wall_par:
            carries = bool(np.any((c.pair_par[:, 1] > 0) & (c.pair_par[:, 2] > 0))
                           or np.any((c.wall_par[:, 1] > 0) & (c.wall_par[:, 2] > 0)))
            self._shear_contacts = cached = (c.pair_par, c.wall_par, carries)
        return cached[2] or bool(np.any(self.particles.omega != 0.0))

    def run(self, nsteps: int) -> None:
        """Advance ``nsteps`` steps of size ``dt``, rebuilding the neighbour list when needed."""
        p, w = self.particles, self.walls
        left = int(nsteps)
        shear = self.shear_active()
        while left > 0:
            c = self.contacts
            par = kernels.StepParameters(self.gravity[0], self.gravity[1], self.local_damping, self.dt, self.skin,
                                         self.rolling_friction, self.rolling_stiffness)
            done, stale = kernels.run_steps(left, p.arrays(), c.arrays(), w.arrays(), par, self.energy,
                                            self.damping_frame, self.viscous_damping or None, shear, c.par_uniform,
                                            True if self.onset_correction else None,
                                            True if self.lever_arm == "radius" else None, self.hertz)
            self.step_count += done
            self.time += done * self.dt
            left -= done
            if stale:
                self.rebuild()
                shear = self.shear_active()  # new candidates may carry friction

    @property
    def hertz(self) -> np.ndarray | None:
        """The kernels' Hertz-Mindlin parameters [3] = (kappa = (1 - nu^2) / E 1/Pa, thickness m,
        Mindlin's k_t / k_n), or None for the linear law (compiled without it)."""
        if self.contact_model != "hertz_mindlin":
            return None
        return np.array([contact_law.line_compliance(self.shear_modulus, self.poisson_ratio), self.thickness,
                         contact_law.mindlin_ratio(self.poisson_ratio)])

    # -- measurements -----------------------------------------------------------------------
    @property
    def rolling_stiffness_in_use(self) -> float:
        """beta_r while rolling resistance is on (mu_r > 0), else 0 (no rolling springs)."""
        return self.rolling_stiffness if self.rolling_friction > 0.0 else 0.0

    def stress(self, region=None, solid_fraction: float | None = None) -> np.ndarray:
        """Love-Weber average stress [2, 2] (Pa, compression positive) of a rectangle
        ``(x0, x1, y0, y1)`` (m); default: the bounding box of the particles' extent.  With
        ``solid_fraction`` (a number, or "local" for the rectangle's own) the area is that of the
        particles inside over it (:func:`measure.love_weber_stress`)."""
        return measure.love_weber_stress(self.particles, self.walls, self.contacts, self.thickness, region,
                                         solid_fraction)

    def stresses(self, regions, solid_fraction: float | str | None = None) -> list[np.ndarray]:
        """:meth:`stress` of several regions, the contact sums computed once."""
        return measure.love_weber_stresses(self.particles, self.walls, self.contacts, self.thickness, regions,
                                           solid_fraction)

    def branch_stresses(self, regions) -> list[np.ndarray]:
        """Coarse-grained contact stress [2, 2] (Pa, compression positive) of each rectangle
        ``(x0, x1, y0, y1)`` (m): every contact weighted by the part of its branch inside
        (:func:`measure.branch_stresses`), no edge error from straddling particles."""
        return measure.branch_stresses(self.particles, self.walls, self.contacts, self.thickness, regions)

    def strip_force_balance(self, strip) -> tuple[float, float, float]:
        """(boundary, damping, inertia) parts, Pa, of the sigma_xx of a full-height vertical strip
        ``(x0, x1, y0, y1)`` (:func:`measure.strip_force_balance`); they sum to
        ``branch_stresses([strip])[0][0, 0]``."""
        return measure.strip_force_balance(self.particles, self.walls, self.contacts, self.thickness, self.gravity,
                                           strip)

    def unbalanced_ratio(self, subset=None) -> float:
        """PFC's equilibrium measure, of the particles of ``subset`` ([n] bool) or all."""
        return measure.unbalanced_ratio(self.particles, self.contacts, subset=subset)

    def coordination(self, subset=None) -> float:
        return measure.coordination_number(self.particles, self.contacts, subset=subset)

    def kinetic_energy(self, subset=None) -> float:
        return measure.kinetic_energy(self.particles, subset)

    def elastic_energy(self) -> float:
        return measure.elastic_energy(self.particles, self.walls, self.contacts, self.rolling_stiffness_in_use,
                                      self.hertz)

    def energy_balance(self) -> dict:
        """Energy accounts in J.  ``total`` = kinetic + elastic + dissipated - boundary work is
        constant in exact arithmetic; its drift measures the integration error."""
        kin = self.kinetic_energy()
        el = self.elastic_energy()
        fr, ld, vd, bw = (float(x) for x in self.energy)
        return {"kinetic": kin, "elastic": el, "friction": fr, "local_damping": ld, "viscous_damping": vd,
                "boundary_work": bw, "total": kin + el + fr + ld + vd - bw}

    def contact_forces(self) -> dict:
        """Active ball-ball contacts: i, j [c] int64, normal force fn [c] (N), force on j [c, 2] (N)."""
        c = self.contacts
        on = c.fn > 0
        return {"i": c.pair_i[on], "j": c.pair_j[on], "fn": c.fn[on], "force": np.column_stack([c.fx[on], c.fy[on]])}


def add_particles(sim: Simulation, positions, radius, *, density: float, kn, ks, mu, fixed=0) -> np.ndarray:
    """Append disks to a running simulation and return their indices ([k] int64).

    ``positions`` [k, 2] m and ``radius`` [k] (or a scalar) m; ``density`` kg/m^3 and the
    simulation's thickness give mass rho pi r^2 t and inertia m r^2 / 2; ``kn``, ``ks`` (N/m) and
    ``mu`` are scalars or [k] arrays; ``fixed`` the FIX_* bits (scalar or [k]).  The new disks
    start at rest with zero force and no external force.  The arrays of ``sim.particles`` grow in
    place (the same Particles object, so references to it stay valid; references to its old
    arrays do not), existing particles keep their indices, and the neighbour list is rebuilt with
    the existing contacts' shear history and last forces carried over; the time step (Eq. 9) is
    refreshed, so small or stiff new disks shorten it.
    """
    radius = np.asarray(radius, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    k = positions.shape[0]
    radius = np.broadcast_to(radius, (k,))
    new = Particles.from_arrays(positions, radius, density=density, kn=kn, ks=ks, mu=mu, thickness=sim.thickness)
    new.fixed[:] = np.broadcast_to(np.asarray(fixed, dtype=np.uint8), (k,))
    p = sim.particles
    n0 = p.n
    for name in _PARTICLE_FIELDS:
        setattr(p, name, np.ascontiguousarray(np.concatenate([getattr(p, name), getattr(new, name)])))
    c = sim.contacts
    if c is not None and c.row_ptr.shape[0] == n0 + 1:
        # the old list, read as one over the grown particle set (the new rows are empty), so that
        # the rebuild's merge carries its history over
        pad = lambda ptr: np.concatenate([ptr, np.full(k, ptr[-1], dtype=ptr.dtype)])
        c.row_ptr, c.wall_ptr = pad(c.row_ptr), pad(c.wall_ptr)
        c.ref_positions = np.concatenate([c.ref_positions, positions])
    sim.rebuild()
    return np.arange(n0, n0 + k, dtype=np.int64)
