"""biax: DEM simulation of the biaxial compression test with flexible lateral boundaries."""

import os
import sys

from threadpoolctl import threadpool_limits

#: spins (libgomp's GOMP_SPINCOUNT) an idle OpenMP worker waits actively before it sleeps
OMP_SPINS = 30000


def _bounded_spin() -> None:
    """numba's OpenMP threading layer (GNU libgomp) reads its wait settings once, when it is loaded
    at the first parallel call.  Its default lets an idle worker spin ~300,000 times before it
    sleeps; on shared cores that spin takes the core from the thread that has work, and a second
    thread then costs more than it gives.  A worker that sleeps at once (OMP_WAIT_POLICY=PASSIVE)
    must be woken for every parallel region, which costs tens of microseconds on a virtual machine:
    a step has two regions, a 10-step engine call twenty.  So the worker spins OMP_SPINS times
    (about a millisecond, long enough to bridge a step's serial parts and a stage's Python between
    two engine calls) and then sleeps (docs/engine.md, "Shared cores and the thread count").  A
    value the user set for either variable is kept."""
    if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
        os.environ["GOMP_SPINCOUNT"] = str(OMP_SPINS)


_bounded_spin()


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
