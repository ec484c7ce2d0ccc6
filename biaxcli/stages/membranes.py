"""What the membrane stages (membrane-init, homogenize, load in ``stress`` mode) share: the
lateral walls' contacts, the probe membranes between the platens, and their forces.

The geometry (which particles a pressure acts on, their tributary heights and normals) is
:mod:`biaxcli.engine.membrane`; this module ties it to a simulation and the config.
"""

from __future__ import annotations

import numpy as np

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


def probe(sim: Simulation, cfg, side: int):
    """The membrane of one side now: (index [b], tributary height [b] m, normal [b, 2])."""
    y0, y1 = platens(sim)
    p = sim.particles
    rp = cfg.boundary.probe_radius_factor * float(np.mean(p.radius))
    return membrane(p.positions, p.radius, side, y0, y1, probe_radius=rp,
                    slice_height=cfg.boundary.slice_factor * float(p.radius.min()))


def apply_pressure(sim: Simulation, cfg, sigma: float) -> dict:
    """Replace the particles' external forces by a pressure ``sigma`` (Pa) on both membranes.

    Returns per side (``left``/``right``): the membrane (index, height, normal) and the total
    horizontal force on the specimen (N, inward positive)."""
    p = sim.particles
    p.external_force[:] = 0.0
    out = {}
    for name, side in SIDES:
        idx, h, nrm = probe(sim, cfg, side)
        membrane_forces(idx, h, nrm, sigma, sim.thickness, p.n, out=p.external_force)
        out[name] = (idx, h, nrm, float(np.sum(h)) * sigma * sim.thickness)
    return out


def membrane_width(sim: Simulation, sides: dict) -> float:
    """Specimen width from the membranes' particles, m: the tributary-height weighted mean of
    the outer edges x + r on the right minus that of x - r on the left."""
    p = sim.particles
    edge = {}
    for name, sign in (("left", -1.0), ("right", 1.0)):
        idx, h = sides[name][0], sides[name][1]
        if idx.size == 0 or h.sum() <= 0:
            return float("nan")
        edge[name] = float(np.sum(h * (p.positions[idx, 0] + sign * p.radius[idx])) / np.sum(h))
    return edge["right"] - edge["left"]
