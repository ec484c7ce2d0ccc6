"""biax: DEM simulation of the biaxial compression test with flexible lateral boundaries."""

import os

# numba's OpenMP threading layer (GNU libgomp) reads OMP_WAIT_POLICY once, when it is loaded at the
# first parallel call.  With the default (active) policy an idle worker spins for a while between
# parallel regions; on shared cores that spin takes the core from the thread that has work, and a
# second thread then costs more than it gives (docs/engine.md, "Shared cores").  Passive workers
# sleep at once.  A value the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
