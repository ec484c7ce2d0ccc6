"""biaxcli.cpustat: the one reader of /proc/stat (busy and steal seconds), on fixed texts."""

from __future__ import annotations

import pytest

from biaxcli import cpustat

#: /proc/stat of a 2-core VM (the aggregate line, two cores, then other counters), at USER_HZ 100;
#: fields: user nice system idle iowait irq softirq steal guest guest_nice
STAT = """\
cpu  4107645 2473363 263253 1268366 12645 0 1616 122137 0 0
cpu0 1916690 1204366 127849 807639 4430 0 420 62478 0 0
cpu1 2190954 1268997 135404 460727 8215 0 1196 59658 0 0
intr 28405665 0 0 0 0 0 3 3 1
ctxt 1000
btime 1766000000
processes 5000
softirq 100 1 2 3
"""


def test_parse_sums_busy_and_steal_of_the_cores():
    """busy = user + nice + system + irq + softirq + steal (idle, iowait not), per core, summed."""
    busy0 = 1916690 + 1204366 + 127849 + 0 + 420 + 62478
    busy1 = 2190954 + 1268997 + 135404 + 0 + 1196 + 59658
    both = cpustat.parse(STAT, None, 100)
    assert both == cpustat.CpuTimes(busy=(busy0 + busy1) / 100, steal=(62478 + 59658) / 100, cores=2)
    assert cpustat.parse(STAT, {1}, 100) == cpustat.CpuTimes(busy1 / 100, 59658 / 100, 1)
    # the tick rate scales the seconds; a core outside the set (or absent) is not counted
    assert cpustat.parse(STAT, {0, 7}, 250) == cpustat.CpuTimes(busy0 / 250, 62478 / 250, 1)
    assert cpustat.parse(STAT, {5}, 100) is None
    # "softirq" and the aggregate "cpu" line are not cores
    assert cpustat.parse("cpu  1 2 3 4 5 6 7 8\nsoftirq 9 9 9\n", None, 100) is None


def test_parse_short_lines_and_differences():
    """An old kernel's line without steal counts it 0; two readings subtract field by field."""
    old = cpustat.parse("cpu0 10 20 30 40 50 60 70\n", None, 10)
    assert old == cpustat.CpuTimes((10 + 20 + 30 + 60 + 70) / 10, 0.0, 1)
    a = cpustat.parse("cpu0 100 0 0 50 0 0 0 10\ncpu1 100 0 0 50 0 0 0 0\n", None, 100)
    b = cpustat.parse("cpu0 300 0 0 60 0 0 0 35\ncpu1 150 0 0 90 0 0 0 5\n", None, 100)
    assert b - a == cpustat.CpuTimes(busy=pytest.approx(2.8), steal=pytest.approx(0.3), cores=2)
    assert cpustat.steal_between(a, b) == pytest.approx(0.3)
    assert cpustat.steal_between(None, b) is None and cpustat.steal_between(a, None) is None
    assert cpustat.fmt(None) == "n/a" and cpustat.fmt(0.304) == "0.30"


def test_read_file_and_missing(tmp_path, monkeypatch):
    """read(): the file at the given path for the given cores; None without it."""
    stat = tmp_path / "stat"
    stat.write_text(STAT)
    monkeypatch.setattr(cpustat, "tick", lambda: 100.0)
    assert cpustat.read({0}, str(stat)) == cpustat.parse(STAT, {0}, 100)
    monkeypatch.setattr(cpustat, "affinity", lambda: {1})
    assert cpustat.read(None, str(stat)).cores == 1  # default: this process's affinity set
    assert cpustat.read({0}, str(tmp_path / "missing")) is None
