"""biax: DEM simulation of the biaxial compression test with flexible lateral boundaries."""

import os
import sys

from threadpoolctl import threadpool_limits

# numba's OpenMP threading layer (GNU libgomp) reads OMP_WAIT_POLICY once, when it is loaded at the
# first parallel call.  With the default (active) policy an idle worker spins for a while between
# parallel regions; on shared cores that spin takes the core from the thread that has work, and a
# second thread then costs more than it gives.  Passive workers sleep at once.  A bounded spin
# (GOMP_SPINCOUNT) saves their wake-ups but cost more than it saved, on idle and on shared cores
# (docs/engine.md, "Shared cores and the thread count").  A value the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def _one_blas_thread() -> None:
    """OpenBLAS (numpy's BLAS) runs a dot product of more than 10,000 elements on every core, and
    its idle workers then spin ~0.1 s: after each history sample of a 10k-disk specimen they took
    the core of numba's second thread (docs/engine.md, "Where the load stage's interval goes").
    biax's BLAS calls are small, so one BLAS thread; this also makes such a dot's rounding the same
    whatever the core count.  The environment variable counts when numpy loads its BLAS; if numpy
    was imported before biaxcli, threadpoolctl tells the loaded library at run time.  A value the
    user set is kept."""
    if "OPENBLAS_NUM_THREADS" in os.environ:
        return
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    if "numpy" in sys.modules:
        threadpool_limits(limits=1, user_api="blas")


_one_blas_thread()

__version__ = "0.1.0"
