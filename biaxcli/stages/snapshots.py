"""Particle snapshots the load stage takes for the report's local-field history.

``loading.snapshots`` = N (default 20, 0 = none) snapshots are taken
while loading, the k-th when the vertical strain first passes k / N of ``loading.strain_limit``
(k = 1..N; the N-th is the end of the test).  Spacing them in strain rather than in cycles gives
the same sampling of the stress-strain curve whatever the time step; the count is kept in the
stage state (``snapshot_next``), so a resumed run takes the same snapshots.  The state before
loading (the end checkpoint of the stage before) is the reference for displacements.

A snapshot holds what the local fields need (about 60 kB for Table 2's 563 disks): positions,
velocities, rotations and the membrane's external forces of every particle, the touching
ball-ball and ball-wall contacts with their forces, and the walls.  The pipeline
writes it to ``/snapshots/<stage>/`` (:func:`biaxcli.checkpoint.append_snapshots`); the report
reads it back with :func:`biaxcli.checkpoint.read_snapshots` (a stage writes, the report only reads).
"""

from __future__ import annotations

import numpy as np


def take(sim) -> dict:
    """The snapshot of ``sim`` now: a flat dict of scalars and arrays (schema in
    ``docs/checkpoint-schema.md``, ``/snapshots``)."""
    p, c, w = sim.particles, sim.contacts, sim.walls
    on = c.pair_fn > 0
    won = c.wall_out[:, 3] > 0
    return {"step_count": int(sim.step_count), "time": float(sim.time),
            "positions": p.positions.copy(), "velocities": p.velocities.copy(), "theta": p.theta.copy(),
            "omega": p.omega.copy(), "external_force": p.external_force.copy(),
            "pair_i": c.pair_i[on].astype(np.int32), "pair_j": c.pair_j[on].astype(np.int32),
            "pair_force": c.pair_out[on, :2].copy(), "pair_fn": c.pair_fn[on].copy(),
            "pair_fs": c.fs[on].copy(),
            "wall_p": c.wall_p[won].astype(np.int32), "wall_w": c.wall_w[won].astype(np.int32),
            "wall_force": c.wall_out[won, :2].copy(), "wall_fn": c.wall_out[won, 3].copy(),
            "wall_point": w.point.copy(), "wall_normal": w.normal.copy()}


def take_if_due(sim, cfg, state: dict, eps_y: float) -> dict | None:
    """The snapshot due at vertical strain ``eps_y`` (and the eps_y it was taken at, under
    ``eps_y``), or None; advances ``state["snapshot_next"]`` past every threshold passed."""
    n = int(cfg.loading.snapshots)
    k = int(state.get("snapshot_next", 1))
    if n <= 0 or k > n or not eps_y <= cfg.loading.strain_limit * k / n:
        return None
    while k <= n and eps_y <= cfg.loading.strain_limit * k / n:
        k += 1
    state["snapshot_next"] = k
    snap = take(sim)
    snap["eps_y"] = float(eps_y)
    return snap
