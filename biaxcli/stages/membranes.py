"""What the membrane stages (membrane-init, homogenize, load in ``stress`` mode) share: the
lateral walls' contacts, the probe membranes between the platens, and their forces.

The geometry (which particles a pressure acts on, their tributary heights and normals) is
:mod:`biaxcli.engine.membrane`; this module ties it to a simulation and the config.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..engine import Simulation
from ..engine.membrane import membrane, membrane_forces
from .base import SIDES, platens  # noqa: F401  (re-exported for the membrane stages)


def wall_contacts(sim: Simulation, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Particles touching wall ``name`` and the horizontal force (N) the wall pushes each with:
    (index [b] int64 sorted by height, fx [b] float64).  Only the normal (horizontal) part of
    the wall force is kept: a membrane carries no friction."""
    c, w = sim.contacts, sim.walls
    k = w.index(name)
    on = (c.wall_w == k) & (c.wall_fn > 0)
    idx = c.wall_p[on]
    fx = c.wall_fn[on] * w.normal[k, 0]
    order = np.argsort(sim.particles.positions[idx, 1], kind="stable")
    return idx[order].astype(np.int64), fx[order].astype(np.float64)


def radii(particles) -> tuple[float, float]:
    """(mean, smallest) radius of the particles, m: what the probe's size and slices scale with."""
    return float(np.mean(particles.radius)), float(particles.radius.min())


def probe(sim: Simulation, cfg, side: int, sizes: tuple[float, float] | None = None):
    """The membrane of one side now: (index [b], tributary height [b] m, normal [b, 2]).
    ``sizes``: :func:`radii` of the particles, when the caller keeps them."""
    y0, y1 = platens(sim)
    p = sim.particles
    r_mean, r_min = radii(p) if sizes is None else sizes
    rp = cfg.boundary.probe_radius_factor * r_mean
    return membrane(p.positions, p.radius, side, y0, y1, probe_radius=rp,
                    slice_height=cfg.boundary.slice_factor * r_min)


def apply_pressure(sim: Simulation, cfg, sigma: float, sizes: tuple[float, float] | None = None) -> dict:
    """Replace the particles' external forces by a pressure ``sigma`` (Pa) on both membranes
    (``sizes`` as :func:`probe`).

    Returns per side (``left``/``right``): the membrane (index, height, normal) and the total
    horizontal force on the specimen (N, inward positive)."""
    p = sim.particles
    p.external_force[:] = 0.0
    out = {}
    for name, side in SIDES:
        idx, h, nrm = probe(sim, cfg, side, sizes)
        membrane_forces(idx, h, nrm, sigma, sim.thickness, p.n, out=p.external_force)
        out[name] = (idx, h, nrm, float(np.sum(h)) * sigma * sim.thickness)
    return out


def membrane_width(sim: Simulation, sides: dict) -> float:
    """Specimen width from the membranes' particles, m: the tributary-height weighted mean of
    the outer edges x + r on the right minus that of x - r on the left (nan if a side is empty)."""
    p = sim.particles
    return _width(p.positions, p.radius, sides["left"][0], sides["left"][1], sides["right"][0], sides["right"][1])


@njit(cache=True)
def _edge(pos, radius, idx, h, sign):
    num = 0.0
    den = 0.0
    for k in range(idx.shape[0]):
        p = idx[k]
        num += h[k] * (pos[p, 0] + sign * radius[p])
        den += h[k]
    return num / den if den > 0.0 else math.nan


@njit(cache=True)
def _width(pos, radius, left_idx, left_h, right_idx, right_h):
    return _edge(pos, radius, right_idx, right_h, 1.0) - _edge(pos, radius, left_idx, left_h, -1.0)


@njit(cache=True)
def _max_displacement(pos, ref):
    """Largest |pos - ref| over the rows of two [n, 2] arrays, m."""
    worst = 0.0
    for p in range(pos.shape[0]):
        dx = pos[p, 0] - ref[p, 0]
        dy = pos[p, 1] - ref[p, 1]
        worst = max(worst, dx * dx + dy * dy)
    return math.sqrt(worst)


@njit(cache=True)
def position_scan(pos, ref, specimen):
    """What a control interval needs of the positions [n, 2] (m), in one pass: (all finite,
    largest |pos - ref| m as :func:`_max_displacement` (0 when ``ref`` is None), min x and max x,
    m, over the particles of ``specimen`` ([n] bool, or None for all)).  Right after the engine's
    steps the positions are out of cache, so each separate numpy pass paid ~20-80 us at 10k disks
    (docs/engine.md, "Where the load stage's interval goes")."""
    finite = True
    worst = 0.0
    lo, hi = math.inf, -math.inf
    for p in range(pos.shape[0]):
        x, y = pos[p, 0], pos[p, 1]
        finite = finite and math.isfinite(x) and math.isfinite(y)
        if ref is not None:
            dx = x - ref[p, 0]
            dy = y - ref[p, 1]
            worst = max(worst, dx * dx + dy * dy)
        if specimen is None or specimen[p]:
            lo = min(lo, x)
            hi = max(hi, x)
    return finite, math.sqrt(worst), lo, hi


class Membranes:
    """Both probe membranes and their pressure forces, detected again only when the boundary can
    have changed.

    The membrane is a function of the particle and platen positions; between two detections the
    particles keep the forces of the last one.  :meth:`update` detects again (and replaces the
    external forces, :func:`apply_pressure`) when some particle or a platen has moved more than
    ``boundary.redetect_fraction`` x the slice height since the last detection, when the pressure
    or the particle count changed, or on the first call; ``redetect_fraction = 0`` detects at
    every call (every control interval), the full computation the shortcut is tested against
    (tests/test_shortcuts.py).  The last detection lives in the stage's ``state`` (keys
    ``membrane_*``: the reference positions [n, 2] m, the platens [2] m, the pressure Pa and each
    side's index, height and normal), so a resumed stage goes on with the same membrane and the
    same decisions as an uninterrupted one.
    """

    def __init__(self, state: dict):
        self.state = state
        self._sides = None  # the last detection as sides() returns it (rebuilt only when the state's changed)
        self._sizes = None  # (the radius array, its radii()): the radii do not change in a stage

    def sides(self) -> dict | None:
        """The last detection: per side (index [b], height [b] m, normal [b, 2], force N)."""
        st = self.state
        if "membrane_sigma" not in st:
            return None
        # rebuilt only when the state holds other objects (a detection, a new pressure, a resume)
        key = tuple(st[f"membrane_{name}_{what}"] for name, _ in SIDES for what in ("index", "height", "normal", "force"))
        if self._sides is not None and len(key) == len(self._sides[0]) and all(
                a is b for a, b in zip(key, self._sides[0])):
            return self._sides[1]
        sides = {name: (np.asarray(st[f"membrane_{name}_index"], dtype=np.int64),
                        np.asarray(st[f"membrane_{name}_height"], dtype=np.float64),
                        np.asarray(st[f"membrane_{name}_normal"], dtype=np.float64).reshape(-1, 2),
                        float(st[f"membrane_{name}_force"])) for name, _ in SIDES}
        self._sides = (key, sides)
        return sides

    def reference(self) -> np.ndarray | None:
        """The positions [n, 2] (m) of the last detection, or None."""
        return self.state.get("membrane_ref_positions")

    def _radii(self, particles) -> tuple[float, float]:
        if self._sizes is None or self._sizes[0] is not particles.radius:
            self._sizes = (particles.radius, radii(particles))
        return self._sizes[1]

    def update(self, sim: Simulation, cfg, sigma: float, moved: float | None = None) -> dict:
        """The membranes now (as :func:`apply_pressure` returns them), detected again if needed.
        ``moved``: the largest particle displacement (m) since the last detection, when the caller
        has it (:func:`position_scan` against :meth:`reference`), else computed here."""
        st = self.state
        p = sim.particles
        y0, y1 = platens(sim)
        limit = cfg.boundary.redetect_fraction * cfg.boundary.slice_factor * self._radii(p)[1]
        cached = self.sides()
        if cached is not None and limit > 0.0 and st["membrane_ref_positions"].shape == p.positions.shape:
            ref_y = st["membrane_ref_platens"]
            if moved is None:
                moved = _max_displacement(p.positions, st["membrane_ref_positions"])
            moved = max(moved, abs(y0 - float(ref_y[0])), abs(y1 - float(ref_y[1])))
            if moved <= limit:
                if float(st["membrane_sigma"]) == sigma:
                    return cached
                return self._repressure(sim, sigma, cached)
        sides = apply_pressure(sim, cfg, sigma, self._radii(p))
        st["membrane_sigma"] = float(sigma)
        st["membrane_ref_positions"] = p.positions.copy()
        st["membrane_ref_platens"] = np.array([y0, y1])
        st["membrane_detections"] = int(st.get("membrane_detections", 0)) + 1
        for name, (idx, h, nrm, force) in sides.items():
            st[f"membrane_{name}_index"], st[f"membrane_{name}_height"] = idx, h
            st[f"membrane_{name}_normal"], st[f"membrane_{name}_force"] = nrm, force
        return sides

    def _repressure(self, sim: Simulation, sigma: float, cached: dict) -> dict:
        """The last detection's membranes at a new pressure ``sigma`` (Pa), without detecting again
        (a loading path changes the pressure every control interval): the forces
        :func:`apply_pressure` would give on the same membranes."""
        p = sim.particles
        p.external_force[:] = 0.0
        sides = {}
        for name, (idx, h, nrm, _) in cached.items():
            membrane_forces(idx, h, nrm, sigma, sim.thickness, p.n, out=p.external_force)
            sides[name] = (idx, h, nrm, float(np.sum(h)) * sigma * sim.thickness)
            self.state[f"membrane_{name}_force"] = sides[name][3]
        self.state["membrane_sigma"] = float(sigma)
        return sides

    def forget(self) -> None:
        """Drop the cached detection from the state (a stage that is done: the next stage
        detects its own)."""
        for key in [k for k in self.state if k.startswith("membrane_")]:
            del self.state[key]
