"""The driver's thread choice (pipeline.ThreadChooser), on injected paces: no clock, no threads.

Each scenario gives the wall seconds per cycle of a chunk as a function of its thread count and
its index (a stage whose work drifts, a noisy chunk, a machine that becomes shared), and the CPU
of other processes (what pipeline.CpuProbe would measure).  The chooser only ever sees those."""

from __future__ import annotations

import numpy as np
import pytest

from biaxcli import pipeline as P


def run(pace, chunks, others=lambda i: 0.0, n=10_402, cpus=2, chooser=None):
    """Drive a chooser through ``chunks`` chunks; returns (chooser, counts [chunks], log lines)."""
    set_to = []
    ch = chooser or P.ThreadChooser(n, ceiling=2, cpus=cpus, set_threads=set_to.append)
    counts, lines = [], []
    for i in range(chunks):
        k = ch.before_chunk()
        counts.append(k)
        line = ch.after_chunk(pace(k, i), others(i))
        if line is not None:
            lines.append(line)
    if chooser is None:
        assert set_to == counts  # numba's count is set to the chunk's count, every chunk
    return ch, np.array(counts), lines


def test_one_count_below_two_thousand_particles():
    ch, counts, lines = run(lambda k, i: 1.0, 20, n=1_999)
    assert ch.counts == [1] and set(counts) == {1} and lines == []


def test_two_threads_kept_when_faster_despite_a_slow_chunk():
    """2 threads at 0.7x of 1 with +-5 % noise; two chunks on 2 threads after the choice are 3x
    slow (another process for a moment, invisible to the probe), the second next to a trial of
    1 thread: a single sample must not send the stage to 1 thread, as it did when the last pace
    of each count decided."""
    rng = np.random.default_rng(1)
    noise = rng.uniform(0.95, 1.05, 200)

    def pace(k, i):
        return (0.7 if k == 2 else 1.0) * noise[i] * (3.0 if i in (7, 15) else 1.0)

    ch, counts, lines = run(pace, 200)
    assert ch.best == 2
    # warm-up (on 1) and k, 1, k, 1, k; then 2 threads but for the trials of 1
    assert list(counts[:6]) == [1, 2, 1, 2, 1, 2]
    assert np.all(counts[6:14] == 2)
    # trials of 1 thread 8 chunks apart, then 8 again (the slow chunk 15 made the trial at 14
    # disagree, outvoted by the median), then 16, 32, 64
    assert list(np.flatnonzero(counts[6:] == 1) + 6) == [14, 23, 40, 73, 138]
    assert lines == ["threads 2: 2 threads take 0.75x the time of 1 (median of 3)"]  # 0.7 x the noise
    assert max(ch.ratios) < 0.75


def test_one_thread_when_two_are_slower_and_trials_back_off():
    """2 threads at 1.4x of 1 (the random-order 10k specimen): 1 thread, and the trials of 2
    thin out, so the slower count costs 2 % of the stage, not a ninth."""
    ch, counts, _ = run(lambda k, i: 1.4 if k == 2 else 1.0, 400)
    assert ch.best == 1 and ch.interval == P.MAX_RETRIAL_CHUNKS
    # exploration on chunks 1, 3, 5; chunk 6 completes a fourth ratio (chunks 4-6: 1, 2, 1) that
    # confirms the choice, so 16 chunks to the first trial, then 32, then 64 each
    assert list(np.flatnonzero(counts == 2)) == [1, 3, 5, 22, 55, 120, 185, 250, 315, 380]
    later = counts[6:]
    cost = np.mean(np.where(counts == 2, 1.4, 1.0))
    assert cost < 1.1  # the bound for shared cores, met by timing alone
    assert np.mean(np.where(later == 2, 1.4, 1.0)) < 1.02


def test_a_drifting_stage_compares_neighbours():
    """The stage's work per cycle doubles over 10 chunks (generate's expansions) while 2 threads
    take 0.9x of 1: comparing a pace with its two neighbours sees 0.9, not the drift (the last
    pace of each count, one chunk apart, would have seen 2 threads slower)."""
    ch, counts, lines = run(lambda k, i: (0.9 if k == 2 else 1.0) * 2.0 ** (i / 10.0), 30)
    assert ch.best == 2 and np.median(ch.ratios) == pytest.approx(0.9, abs=0.02)
    # the same drift with no gain: one thread (the margin: two threads must pay by 5 %)
    ch, _, _ = run(lambda k, i: 2.0 ** (i / 10.0), 30)
    assert ch.best == 1 and np.median(ch.ratios) == pytest.approx(1.0, abs=0.02)


def test_hysteresis_keeps_the_choice_near_parity():
    """Once chosen at 0.8, two threads stay while they are not slower (0.97), and are given up
    once they are (1.1); on 1 thread, 0.97 does not bring them back (below 0.95 would)."""
    phase = lambda i: 0.8 if i < 40 else 0.97  # noqa: E731
    ch, counts, _ = run(lambda k, i: phase(i) if k == 2 else 1.0, 400)
    assert ch.best == 2 and np.sum(counts[40:400] == 1) <= 6
    ch, counts, _ = run(lambda k, i: 1.1 if k == 2 else 1.0, 300, chooser=ch)
    assert ch.best == 1
    ch, counts, _ = run(lambda k, i: 0.97 if k == 2 else 1.0, 300, chooser=ch)
    assert ch.best == 1


def test_the_choice_follows_a_change_of_machine():
    """Two threads faster for 100 chunks, then 2x slower (a load the probe does not see): the
    trials find it, and the stage is on 1 thread within two trial intervals."""
    ch, counts, lines = run(lambda k, i: (0.6 if i < 100 else 2.0) if k == 2 else 1.0, 300)
    assert ch.best == 1
    first_one = 100 + int(np.argmax(np.convolve(counts[100:] == 1, np.ones(8), "valid") == 8))
    assert first_one - 100 <= 2 * P.MAX_RETRIAL_CHUNKS
    assert lines[-1].startswith("threads 1: 2 threads take 2.00x")


def test_shared_cores_mean_one_thread_untimed():
    """Other processes on one of the two cores (one CPU-bound neighbour): 1 thread from the next
    chunk on, no trial of 2 while it lasts, and the paces of those chunks (whatever they are) are
    not evidence; when the cores are free again the exploration goes on."""
    busy = lambda i: 1.0 if 10 <= i < 110 else 0.05  # noqa: E731
    pace = lambda k, i: (0.7 if k == 2 else 1.0) if not 10 <= i < 110 else (5.0 if k == 2 else 1.0)  # noqa: E731
    ch, counts, lines = run(pace, 200, others=busy)
    assert set(counts[11:111]) == {1}
    assert lines[1].startswith("cores shared (other processes used 1.0 of 2)")
    assert lines[2] == "cores free again"
    assert ch.best == 2 and max(ch.ratios) < 0.8
    # background noise of a tenth of a core is not sharing; on 4 cores one neighbour leaves room for 2
    ch, counts, _ = run(lambda k, i: 0.7 if k == 2 else 1.0, 50, others=lambda i: 1.0, cpus=4)
    assert ch.best == 2 and not ch.contended


def test_unknown_contention_relies_on_timing():
    ch, counts, _ = run(lambda k, i: 0.7 if k == 2 else 1.0, 30, others=lambda i: None)
    assert ch.best == 2 and not ch.contended


def test_evidence_carries_over_to_the_next_stage():
    """The next stage of the same particles starts on the count found faster, with an untimed
    first chunk (its kernels' first call) that cannot flip the choice, however slow."""
    ch, _, _ = run(lambda k, i: 0.7 if k == 2 else 1.0, 20)
    ch.new_stage()
    ch, counts, _ = run(lambda k, i: 50.0 if i == 0 else (0.7 if k == 2 else 1.0), 10, chooser=ch)
    assert set(counts) == {2} and ch.best == 2
    assert ch.summary() == "10 chunks on 2 threads, 0 chunks on 1 thread"


def test_probe_measures_other_processes(tmp_path, monkeypatch):
    """CpuProbe: busy ticks of this process's cores from /proc/stat minus this process's CPU."""
    stat = tmp_path / "stat"
    monkeypatch.setattr(P.CpuProbe, "STAT", str(stat))
    monkeypatch.setattr(P.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(P.os, "sysconf", lambda name: 100)
    clock = {"wall": 0.0, "cpu": 0.0}
    monkeypatch.setattr(P.time, "perf_counter", lambda: clock["wall"])
    monkeypatch.setattr(P.time, "process_time", lambda: clock["cpu"])

    def write(c0, c1, c2):  # user ticks per core; core 2 is outside the affinity set
        stat.write_text(f"cpu  0 0 0 0 0 0 0 0\ncpu0 {c0} 0 0 9 0 0 0 0\ncpu1 {c1} 0 0 9 0 0 0 0\n"
                        f"cpu2 {c2} 0 0 9 0 0 0 0\nintr 5\n")

    write(0, 0, 0)
    probe = P.CpuProbe()
    # 10 s: our process used 10 s of CPU, the two cores were busy 15 s, core 2 fully (not ours)
    clock.update(wall=10.0, cpu=10.0)
    write(1000, 500, 1000)
    assert probe.others() == pytest.approx(0.5)
    monkeypatch.setattr(P.CpuProbe, "STAT", str(tmp_path / "missing"))
    assert probe.others() is None


def _wait_settings(env_extra: dict) -> dict:
    """GOMP_SPINCOUNT / OMP_WAIT_POLICY as a fresh interpreter sees them after importing biaxcli."""
    import json
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")} | env_extra
    code = ("import json, os, biaxcli; print(json.dumps({k: os.environ.get(k) for k in "
            "('GOMP_SPINCOUNT', 'OMP_WAIT_POLICY')}))")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def test_passive_wait_is_the_default_and_a_users_wait_setting_is_kept():
    assert _wait_settings({}) == {"GOMP_SPINCOUNT": None, "OMP_WAIT_POLICY": "PASSIVE"}
    # the user's own policy wins; a spin count the user set stays (libgomp reads it over the policy)
    assert _wait_settings({"OMP_WAIT_POLICY": "ACTIVE"}) == {"GOMP_SPINCOUNT": None, "OMP_WAIT_POLICY": "ACTIVE"}
    assert _wait_settings({"GOMP_SPINCOUNT": "5"}) == {"GOMP_SPINCOUNT": "5", "OMP_WAIT_POLICY": "PASSIVE"}
