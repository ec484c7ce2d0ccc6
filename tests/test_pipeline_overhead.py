"""scripts/pipeline_overhead.py: its thread-count comparison (``--threads 1,2``) alternates the
counts within each repeat on copies of one checkpointed state and reports each repeat's ratio to
the first count with the steal of each stretch.  No time is asserted: the ratios' arithmetic is
checked on injected times, and a tiny real run checks the order of the stretches and the lines."""

from __future__ import annotations

import numba
import pytest

from biaxcli import cpustat


@pytest.fixture(scope="module")
def po(script):
    return script("pipeline_overhead")


def test_ratios_within_each_repeat(po, capsys):
    """Each repeat's k/first ratio is taken inside that repeat (wall and CPU), the median over
    repeats printed; the steal is printed in the run order of the repeat, "n/a" where unknown."""
    times = {(po.LOOP, 1): [(100.0, 100.0), (200.0, 200.0), (150.0, 150.0)],
             (po.LOOP, 2): [(60.0, 110.0), (140.0, 260.0), (90.0, 170.0)],
             (po.ENGINE, 1): [(80.0, 80.0), (160.0, 160.0), (100.0, 100.0)],
             (po.ENGINE, 2): [(40.0, 76.0), (120.0, 240.0), (55.0, 105.0)]}
    steal = {(po.LOOP, 1): [0.0, 0.1, None], (po.LOOP, 2): [0.2, 0.3, None],
             (po.ENGINE, 1): [0.0, 0.0, 0.0], (po.ENGINE, 2): [0.5, 0.0, 0.0]}
    rat = po._ratios(times, po.LOOP, [1, 2])
    assert rat[1] == [(1.0, 1.0)] * 3
    assert rat[2] == [pytest.approx((0.6, 1.1)), pytest.approx((0.7, 1.3)), pytest.approx((0.6, 170 / 150))]
    po._print_alternating(times, steal, [1, 2], 3, 123, 300, None)
    out = capsys.readouterr().out
    assert "pipeline stretch: skipped" in out
    assert "repeat 1 (order 1,2): stage loop 2/1 0.60 (CPU 1.10); engine 2/1 0.50 (CPU 0.95); " \
           "steal s in run order: stage loop 0.00, 0.20; engine 0.00, 0.50" in out
    assert "repeat 2 (order 2,1): stage loop 2/1 0.70 (CPU 1.30); engine 2/1 0.75 (CPU 1.50); " \
           "steal s in run order: stage loop 0.30, 0.10; engine 0.00, 0.00" in out
    assert "repeat 3 (order 1,2):" in out and "stage loop n/a, n/a" in out
    assert "median over 3 repeats, stage loop: 2/1 wall 0.60 (CPU 1.13)" in out
    assert "median over 3 repeats, engine: 2/1 wall 0.55 (CPU 1.05)" in out


def test_alternating_run(po, quick_run, monkeypatch, capsys):
    """A real run of the comparison on the quick specimen: the counts set in the order 1, 2 then
    2, 1 for the stage loop, the engine and the parts of each repeat, and every line printed.  The
    thread setting is recorded, not applied (the tests' one thread)."""
    calls = []
    monkeypatch.setattr(numba, "set_num_threads", calls.append)
    monkeypatch.setattr(numba.config, "NUMBA_NUM_THREADS", 2)
    monkeypatch.setattr(cpustat, "read", lambda *a: None)
    po.main([str(quick_run), "--cycles", "20", "--repeats", "2", "--threads", "1,2", "--no-pipeline", "--parts"])
    out = capsys.readouterr().out
    # the ceiling first; after the warm-up's pipeline stretch each count's warm-up, then per
    # repeat the stage loop, the engine and the parts, each on 1, 2 and then on 2, 1
    assert calls[0] == 2
    assert calls[-14:] == [1, 2] + [1, 2, 1, 2, 1, 2] + [2, 1, 2, 1, 2, 1]
    assert "repeat 1 (order 1,2):" in out and "repeat 2 (order 2,1):" in out
    assert "median over 2 repeats, engine: 2/1 wall" in out and "steal s in run order: stage loop n/a, n/a" in out
    assert "engine alone in one call" in out and "wall us 2" in out
