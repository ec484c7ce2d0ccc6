"""The machine's CPU accounting (Linux ``/proc/stat``): busy and steal seconds of a set of cores.

One reader for every user: the pipeline's thread choice (``pipeline.CpuProbe``: other processes'
CPU on our cores) and the benchmarks (``biax bench``, ``scripts/pipeline_overhead.py``,
``scripts/bench_lammps.sh``: the host's steal beside each timed stretch).  Each per-core line of
/proc/stat counts, since boot, in USER_HZ ticks: user nice system idle iowait irq softirq steal
guest guest_nice (proc(5); guest time is already inside user).  *Steal* is time the hypervisor ran
something else while this virtual core wanted to run: on a VM it slows a timed stretch without
any process here being the cause, so a timing is read beside it.

Where /proc/stat cannot be read (another platform) :func:`read` returns None, and callers print
"n/a".  ``python3 -m biaxcli.cpustat`` prints the steal and busy seconds of this process's cores
since boot (or ``n/a n/a``), for shell scripts to difference around a run.
"""

from __future__ import annotations

import os
from typing import NamedTuple

STAT = "/proc/stat"

#: indices in a cpu line's fields (after the name) of the ticks counted as busy: user, nice,
#: system, irq, softirq, steal (idle and iowait are not busy)
BUSY_FIELDS = (0, 1, 2, 5, 6, 7)
STEAL_FIELD = 7


class CpuTimes(NamedTuple):
    """Seconds since boot, summed over the cores read."""

    busy: float  #: s of CPU: user + nice + system + irq + softirq + steal
    steal: float  #: s of CPU the host took from these virtual cores
    cores: int  #: how many per-core lines were summed

    def __sub__(self, earlier: "CpuTimes") -> "CpuTimes":  # type: ignore[override]
        """The seconds between two readings (``later - earlier``), same cores."""
        return CpuTimes(self.busy - earlier.busy, self.steal - earlier.steal, self.cores)


def parse(text: str, cpus: set[int] | None = None, tick: float = 100.0) -> CpuTimes | None:
    """Busy and steal seconds of the cores ``cpus`` (numbers, as in ``cpu3``; None: every core) from
    the text of /proc/stat, whose counts are ``tick`` per second (``SC_CLK_TCK``).  The aggregate
    ``cpu`` line is not used (it covers cores outside an affinity set).  Short lines (old kernels
    without steal) count their missing fields as 0.  None when no line of those cores is there."""
    busy = steal = seen = 0
    for line in text.splitlines():
        name, *fields = line.split() or [""]
        if not name.startswith("cpu") or not name[3:].isdigit():
            continue
        if cpus is not None and int(name[3:]) not in cpus:
            continue
        v = [int(x) for x in fields[:8]] + [0] * (8 - len(fields[:8]))
        busy += sum(v[i] for i in BUSY_FIELDS)
        steal += v[STEAL_FIELD]
        seen += 1
    return CpuTimes(busy / tick, steal / tick, seen) if seen else None


def affinity() -> set[int] | None:
    """The cores this process may run on (None where the platform cannot say)."""
    try:
        return set(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return None


def tick() -> float:
    """/proc/stat's ticks per second (USER_HZ)."""
    return float(os.sysconf("SC_CLK_TCK")) if hasattr(os, "sysconf") else 100.0


def read(cpus: set[int] | None = None, path: str = STAT) -> CpuTimes | None:
    """:func:`parse` of ``path`` now for the cores ``cpus`` (default: this process's affinity set);
    None where the file cannot be read or names none of them."""
    try:
        with open(path) as f:
            text = f.read()
    except OSError:
        return None
    return parse(text, affinity() if cpus is None else cpus, tick())


def steal_between(start: CpuTimes | None, end: CpuTimes | None) -> float | None:
    """Steal seconds between two readings of :func:`read`; None when either is missing."""
    return None if start is None or end is None else (end - start).steal


def fmt(seconds: float | None, digits: int = 2) -> str:
    """``seconds`` as text for a report line, "n/a" for None."""
    return "n/a" if seconds is None else f"{seconds:.{digits}f}"


if __name__ == "__main__":
    now = read()
    print("n/a n/a" if now is None else f"{now.steal!r} {now.busy!r}")
