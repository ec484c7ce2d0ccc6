"""Shared test set-up.

Every test runs with one numba thread unless it sets another count itself: results do not
depend on the thread count (tests/test_engine.py checks that), and on a shared 2-core machine
one thread per process avoids the busy-waiting of oversubscribed worker threads (a quick run
took 40 s with 2 threads and 1 s with one under load).
"""

from __future__ import annotations

import numba
import pytest


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)
