"""From the validated config to engine parameters: stiffnesses (Table 1) and engine options."""

from __future__ import annotations

import numpy as np

from .. import config as C


def ball_stiffness(cfg) -> tuple[float, float]:
    """(kn, ks) of every ball, N/m: kn = 2 t EC (PFC2D), ks = kn / (kn/ks)."""
    return C.ball_kn(cfg), C.ball_ks(cfg)


def wall_stiffness(cfg) -> tuple[float, float, float, float]:
    """(kn lateral, kn vertical, ks lateral, ks vertical) of the walls, N/m: the reduction factor
    (beta_x, beta_y of Table 1) times the mean ball stiffness (biaxcli.config.wall_kn)."""
    return C.wall_kn(cfg, "x"), C.wall_kn(cfg, "y"), C.wall_ks(cfg, "x"), C.wall_ks(cfg, "y")


def engine_options(cfg, radius: np.ndarray) -> dict:
    """Keyword arguments of :class:`biaxcli.engine.Simulation` from ``[engine]`` and ``[specimen]``."""
    e = cfg.engine
    return {"local_damping": e.local_damping, "viscous_damping": e.viscous_damping,
            "gravity": tuple(e.gravity), "timestep_factor": e.timestep_factor, "timestep": e.timestep,
            "skin": e.skin_factor * float(np.mean(radius)), "thickness": cfg.specimen.thickness,
            # rolling resistance starts off: generate assigns it with friction (assign_friction)
            "rolling_friction": 0.0, "rolling_stiffness": cfg.particles.rolling_stiffness}
