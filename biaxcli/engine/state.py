"""The engine's data model: particles, walls and contacts as structs of plain arrays.

Every array is float64 (or int64 / uint8 for indices and flags) so that the numba
kernels in :mod:`biaxcli.engine.kernels` take them directly.  Units are SI throughout;
the model is two-dimensional with an out-of-plane thickness ``t`` (m), so that a disk
of radius ``r`` has mass ``rho * pi * r**2 * t`` and a force is a force in N over the
whole thickness.

Sign conventions
----------------
* ``positions`` and ``velocities`` are in the global x (horizontal) / y (vertical) frame.
* A contact normal ``n`` points from particle *i* to particle *j* (Eq. 1); a wall normal
  points from the wall into the specimen.
* The shear force of a contact is stored as one scalar ``fs`` along the tangent
  ``t = (-n_y, n_x)``: the force on *j* is ``fn n + fs t`` and the force on *i* the
  opposite.  In 2-D a scalar along the current tangent is exactly the shear-force vector
  rotated with the contact normal, so a rigid rotation of a pair creates no force.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass, field, fields

import numpy as np

#: Bits of :attr:`Particles.fixed`: the velocity component is held at its current value.
FIX_VX = np.uint8(1)
FIX_VY = np.uint8(2)
FIX_ROT = np.uint8(4)


#: Particles fields a stored state may lack (written by biax versions before they existed): zeros
PARTICLE_OPTIONAL_FIELDS = ("acceleration",)


@dataclass
class Particles:
    """Disks, one row per particle.

    Attributes
    ----------
    positions : [n, 2] float64, m
    velocities : [n, 2] float64, m/s (stored at the half step t - dt/2, Eq. 7)
    omega : [n] float64, rad/s, angular velocity (counter-clockwise positive)
    theta : [n] float64, rad, accumulated rotation since creation
    radius : [n] float64, m
    mass : [n] float64, kg (rho * pi * r^2 * t)
    inertia : [n] float64, kg m^2 (I = m r^2 / 2 for a disk)
    kn, ks : [n] float64, N/m, the particle's normal and shear stiffness (Eqs. 12-13 combine them)
    mu : [n] float64, friction coefficient
    force : [n, 2] float64, N, resultant force of the last step (contacts + external + gravity)
    acceleration : [n, 2] float64, m/s^2, the acceleration the last step applied (after local
        damping; zero for held components); the contact-onset correction reads it
    moment : [n] float64, N m, resultant moment of the last step
    external_force : [n, 2] float64, N, applied force (the flexible membrane uses it)
    fixed : [n] uint8, bit flags FIX_VX | FIX_VY | FIX_ROT
    """

    positions: np.ndarray
    velocities: np.ndarray
    omega: np.ndarray
    theta: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    kn: np.ndarray
    ks: np.ndarray
    mu: np.ndarray
    force: np.ndarray
    acceleration: np.ndarray
    moment: np.ndarray
    external_force: np.ndarray
    fixed: np.ndarray

    @property
    def n(self) -> int:
        return int(self.radius.shape[0])

    @classmethod
    def from_arrays(
        cls,
        positions,
        radius,
        *,
        density: float,
        kn,
        ks,
        mu,
        thickness: float = 1.0,
        velocities=None,
        omega=None,
    ) -> "Particles":
        """Build disks from positions [n, 2] (m) and radii [n] (m).

        ``density`` is in kg/m^3; ``kn``, ``ks`` (N/m) and ``mu`` are scalars or [n] arrays.
        Mass is ``density * pi * r^2 * thickness`` and inertia ``m r^2 / 2``.
        """
        positions = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 2).copy()
        radius = np.ascontiguousarray(radius, dtype=np.float64).reshape(-1).copy()
        n = radius.shape[0]
        if positions.shape[0] != n:
            raise ValueError(f"positions has {positions.shape[0]} rows but radius has {n}")
        if n and not np.all(radius > 0):
            raise ValueError("every radius must be > 0")
        if not (density > 0):
            raise ValueError(f"density must be > 0, got {density}")
        mass = density * np.pi * radius**2 * thickness
        full = lambda v: np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=np.float64), (n,))).copy()
        return cls(
            positions=positions,
            velocities=np.zeros((n, 2)) if velocities is None else np.array(velocities, dtype=np.float64).reshape(n, 2),
            omega=np.zeros(n) if omega is None else full(omega),
            theta=np.zeros(n),
            radius=radius,
            mass=mass,
            inertia=0.5 * mass * radius**2,
            kn=full(kn),
            ks=full(ks),
            mu=full(mu),
            force=np.zeros((n, 2)),
            acceleration=np.zeros((n, 2)),
            moment=np.zeros(n),
            external_force=np.zeros((n, 2)),
            fixed=np.zeros(n, dtype=np.uint8),
        )

    def arrays(self) -> "ParticleArrays":
        """Every field as one named tuple (same names), the form the kernels take (kernels.run_steps)."""
        return ParticleArrays(*(getattr(self, name) for name in ParticleArrays._fields))

    def subset(self, keep: np.ndarray) -> "Particles":
        """A copy holding only the rows ``keep`` (an index or boolean array)."""
        return Particles(**{f.name: getattr(self, f.name)[keep].copy() for f in fields(self)})

    def copy(self) -> "Particles":
        return Particles(**{f.name: getattr(self, f.name).copy() for f in fields(self)})


@dataclass
class Walls:
    """Straight, infinite walls (half-planes); the specimen lies on the side the normal points to.

    Attributes
    ----------
    point : [w, 2] float64, m, a point on the wall line
    normal : [w, 2] float64, unit normal into the specimen
    velocity : [w, 2] float64, m/s, translation velocity (walls do not rotate)
    kn, ks : [w] float64, N/m, the wall's own stiffnesses (combined in series with the ball's)
    mu : [w] float64, wall friction coefficient
    force : [w, 2] float64, N, total force the particles exert on each wall in the last step
    active : [w] uint8, 1 when the wall takes part in contact detection
    names : list of str, one per wall
    """

    point: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    normal: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    kn: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ks: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mu: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    active: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.uint8))
    names: list = field(default_factory=list)

    @property
    def count(self) -> int:
        return int(self.kn.shape[0])

    def add(self, name: str, point, normal, *, kn: float, ks: float = 0.0, mu: float = 0.0, velocity=(0.0, 0.0)) -> int:
        """Append a wall and return its index; ``normal`` is normalised here."""
        nrm = np.asarray(normal, dtype=np.float64)
        length = float(np.hypot(nrm[0], nrm[1]))
        if length == 0.0:
            raise ValueError("a wall normal must not be zero")
        if name in self.names:
            raise ValueError(f"a wall named {name!r} exists already")
        self.point = np.vstack([self.point, np.asarray(point, dtype=np.float64).reshape(1, 2)])
        self.normal = np.vstack([self.normal, (nrm / length).reshape(1, 2)])
        self.velocity = np.vstack([self.velocity, np.asarray(velocity, dtype=np.float64).reshape(1, 2)])
        self.kn = np.append(self.kn, float(kn))
        self.ks = np.append(self.ks, float(ks))
        self.mu = np.append(self.mu, float(mu))
        self.force = np.vstack([self.force, np.zeros((1, 2))])
        self.active = np.append(self.active, np.uint8(1))
        self.names.append(name)
        return self.count - 1

    def index(self, name: str) -> int:
        return self.names.index(name)

    def arrays(self) -> "WallArrays":
        """Every array field (not ``names``) as one named tuple, the form the kernels take."""
        return WallArrays(*(getattr(self, name) for name in WallArrays._fields))

    def copy(self) -> "Walls":
        return Walls(**{f.name: (list(getattr(self, f.name)) if f.name == "names" else getattr(self, f.name).copy()) for f in fields(self)})


@dataclass
class Contacts:
    """Candidate contacts (the Verlet neighbour list) with their shear-spring history.

    Ball-ball pairs are a half list in CSR order: pairs of particle *i* are
    ``row_ptr[i]:row_ptr[i+1]``, with ``j > i`` increasing.  ``col_ptr``/``col_pair`` index the
    same pairs by their *j* particle, so each particle gathers its forces without races.
    Ball-wall candidates are ordered by particle: ``wall_ptr[p]:wall_ptr[p+1]``.

    A candidate is in contact when its (effective) overlap is positive; ``fs`` is then the shear
    force (N) along the tangent, and it is reset to zero when the contact opens.  Per-candidate
    parameters and outputs are packed row-wise so a kernel touches one cache line per pair; the
    named properties (``fn``, ``fx``, ``pair_kn`` ...) are views of those columns.

    Attributes
    ----------
    pair_i, pair_j : [m] int32 (int64 beyond 2^31 entries; see neighbors.INDEX)
    row_ptr, col_ptr : [n+1] int32
    col_pair : [m] int32
    pair_par : [m, 3] float64, (Kn of Eq. 12 N/m, ks of Eq. 13 N/m, min(mu_i, mu_j))
    fs : [m] float64, N, shear-spring history
    pair_out : [m, 4] float64, last step's (force on j x, y N; moment on i, on j N m)
    pair_fn : [m] float64, last step's normal force, N (apart from pair_out: the gather never reads it)
    wall_p, wall_w : [k] int32, particle and wall of each ball-wall candidate
    wall_ptr : [n+1] int32
    wall_par : [k, 3] float64, (Kn, ks, mu) of ball-wall candidates
    wall_fs : [k] float64, N, shear history of ball-wall contacts
    wall_out : [k, 4] float64, last step's (force on the particle x, y N; moment N m; normal force N)
    pair_mr, wall_mr : [m], [k] float64, N m, rolling-spring history (moment on j / on the
        particle; zero unless rolling resistance is on, kernels.ball_ball_rolling)
    ref_positions : [n, 2] float64, m, positions at the last rebuild
    ref_wall_points : [w, 2] float64, m, wall points at the last rebuild
    pair_par_uniform : [3] float64, the row every row of ``pair_par`` equals, or [0] when they
        differ; set with ``pair_par`` by neighbors.pair_parameters.  Given as ``par_uniform``
        (a tuple or None), the pair kernel is compiled without the per-pair parameter loads
        (24 bytes a candidate; docs/engine.md, "Cost")
    """

    pair_i: np.ndarray
    pair_j: np.ndarray
    row_ptr: np.ndarray
    col_ptr: np.ndarray
    col_pair: np.ndarray
    pair_par: np.ndarray
    fs: np.ndarray
    pair_out: np.ndarray
    pair_fn: np.ndarray
    wall_p: np.ndarray
    wall_w: np.ndarray
    wall_ptr: np.ndarray
    wall_par: np.ndarray
    wall_fs: np.ndarray
    wall_out: np.ndarray
    ref_positions: np.ndarray
    ref_wall_points: np.ndarray
    pair_mr: np.ndarray = None
    wall_mr: np.ndarray = None
    pair_par_uniform: np.ndarray = None

    def __post_init__(self):
        if self.pair_mr is None:
            self.pair_mr = np.zeros(self.pair_j.shape[0])
        if self.wall_mr is None:
            self.wall_mr = np.zeros(self.wall_p.shape[0])
        if self.pair_par_uniform is None:
            self.pair_par_uniform = np.zeros(0)

    @property
    def par_uniform(self) -> tuple | None:
        """(Kn, ks, mu) shared by every candidate pair, or None (kernels.ball_ball_forces)."""
        return tuple(float(v) for v in self.pair_par_uniform) if self.pair_par_uniform.size else None

    @property
    def n_pairs(self) -> int:
        return int(self.pair_j.shape[0])

    @property
    def n_wall(self) -> int:
        return int(self.wall_p.shape[0])

    # column views (N, N m, N/m)
    fx = property(lambda self: self.pair_out[:, 0])
    fy = property(lambda self: self.pair_out[:, 1])
    tq_i = property(lambda self: self.pair_out[:, 2])
    tq_j = property(lambda self: self.pair_out[:, 3])
    fn = property(lambda self: self.pair_fn)
    pair_kn = property(lambda self: self.pair_par[:, 0])
    pair_ks = property(lambda self: self.pair_par[:, 1])
    pair_mu = property(lambda self: self.pair_par[:, 2])
    wall_fx = property(lambda self: self.wall_out[:, 0])
    wall_fy = property(lambda self: self.wall_out[:, 1])
    wall_tq = property(lambda self: self.wall_out[:, 2])
    wall_fn = property(lambda self: self.wall_out[:, 3])
    wall_kn = property(lambda self: self.wall_par[:, 0])
    wall_ks = property(lambda self: self.wall_par[:, 1])
    wall_mu = property(lambda self: self.wall_par[:, 2])

    def arrays(self) -> "ContactArrays":
        """Every field as one named tuple (same names), the form the kernels take."""
        return ContactArrays(*(getattr(self, name) for name in ContactArrays._fields))

    def copy(self) -> "Contacts":
        return Contacts(**{f.name: getattr(self, f.name).copy() for f in fields(self)})


# The kernels' view of the state: one named tuple per dataclass, built from its fields, so that a new
# field reaches kernels.run_steps without touching its signature or Simulation.run.
ParticleArrays = namedtuple("ParticleArrays", [f.name for f in fields(Particles)])
WallArrays = namedtuple("WallArrays", [f.name for f in fields(Walls) if f.name != "names"])
ContactArrays = namedtuple("ContactArrays", [f.name for f in fields(Contacts)])
