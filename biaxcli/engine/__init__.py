"""The DEM engine: 2-D disks, linear contact model (Eqs. 1-13), central-difference motion.

Public API: :class:`Particles`, :class:`Walls`, :class:`Simulation`, and the measurement
functions of :mod:`biaxcli.engine.measure`.
"""

from .simulation import Simulation, add_particles, critical_timestep
from .state import FIX_ROT, FIX_VX, FIX_VY, Contacts, Particles, Walls

__all__ = ["Simulation", "add_particles", "critical_timestep", "Particles", "Walls", "Contacts", "FIX_VX", "FIX_VY", "FIX_ROT"]
