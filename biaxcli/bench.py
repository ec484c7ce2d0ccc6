"""Engine benchmark: nanoseconds per particle-step on a dense assembly (``biax bench``).

The scene is either synthetic (a hexagonal lattice of disks whose radii are drawn so that about
four of the six lattice neighbours overlap) or a packing file (CSV with columns x, y, r), with
four walls on the bounding box.  The same scene and parameters can be run in another DEM code.

Beside each timing the host's steal on this process's cores (:mod:`biaxcli.cpustat`): on a VM
the hypervisor's other guests slow a run without any process here being the cause.  Thread
counts are compared on one scene per count, alternating run by run in this one process
(:func:`alternating_runs`; docs/engine.md, "Measuring what a second thread gives").
"""

from __future__ import annotations

import csv
import json
import resource
import time
from pathlib import Path

import numba
import numpy as np

from . import cpustat
from .config import MAX_OVERLAP_FRACTION
from .engine import Particles, Simulation, Walls
from .engine.neighbors import build_contacts
from .guard import deepest_overlap


def synthetic_packing(n: int, radius: float = 1e-3, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """About ``n`` disks on a hexagonal lattice of spacing 2*radius, radii U[0.982, 1.026]*radius,
    so that about 4 of the 6 lattice neighbours of a disk overlap it (4 contacts per disk).

    Returns positions [n, 2] (m) and radii [n] (m), in row order (spatially coherent).
    """
    rng = np.random.default_rng(seed)
    a = 2.0 * radius
    cols = max(int(round(np.sqrt(n * np.sqrt(3) / 2))), 1)
    rows = int(np.ceil(n / cols))
    jj, ii = np.divmod(np.arange(rows * cols), cols)
    x = ii * a + 0.5 * a * (jj % 2) + radius
    y = jj * a * np.sqrt(3) / 2 + radius
    pos = np.column_stack([x, y])[:n]
    r = radius * rng.uniform(0.982, 1.026, size=pos.shape[0])
    return pos, r


def read_packing(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a CSV with a header naming columns x, y, r (m).

    Refused with a ValueError naming the file and line: rows that do not parse or have more
    fields than the header, non-finite values, radii <= 0, and disks that overlap by more than
    :data:`biaxcli.config.MAX_OVERLAP_FRACTION` of the smaller radius (what the blow-up check
    of a run would stop at; duplicated rows overlap fully).
    """
    rows = []
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            missing = {"x", "y", "r"} - set(reader.fieldnames or [])
            if missing:
                raise ValueError(f"{path}: missing column(s) {sorted(missing)}; the header must name x, y, r")
            for lineno, row in enumerate(reader, start=2):
                if None in row:
                    raise ValueError(f"{path}:{reader.line_num}: more fields than the header names: {row[None]}")
                try:
                    rows.append((float(row["x"]), float(row["y"]), float(row["r"])))
                except (TypeError, ValueError):
                    raise ValueError(f"{path}:{reader.line_num}: cannot read x, y, r from {row}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except csv.Error as exc:
        raise ValueError(f"{path}: malformed CSV: {exc}") from None
    arr = np.array(rows, dtype=np.float64).reshape(-1, 3)
    if arr.shape[0] == 0:
        raise ValueError(f"{path}: no particles")
    bad = ~np.isfinite(arr).all(axis=1) | ~(arr[:, 2] > 0)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"{path}: particle {k + 1} (data row {k + 1}): every x, y must be finite and every r > 0, "
                         f"got x, y, r = {arr[k].tolist()}")
    pos, r = arr[:, :2].copy(), arr[:, 2].copy()
    _refuse_overlaps(path, pos, r)
    return pos, r


def _refuse_overlaps(path, pos: np.ndarray, r: np.ndarray) -> None:
    """ValueError when two disks overlap beyond the blow-up limit (biaxcli.guard's test)."""
    p = Particles.from_arrays(pos, r, density=1.0, kn=1.0, ks=1.0, mu=0.0)
    c = build_contacts(p, Walls(), 0.0)
    deepest = deepest_overlap(pos, r, c.pair_i, c.pair_j, MAX_OVERLAP_FRACTION)
    if deepest is not None:
        i, j, frac = deepest
        raise ValueError(f"{path}: particles {i + 1} and {j + 1} (data rows {i + 1} and {j + 1}) overlap by "
                         f"{frac:.3g} of the smaller radius, more than {MAX_OVERLAP_FRACTION}; the packing is not "
                         f"a valid assembly")


def write_packing(path: str | Path, positions: np.ndarray, radius: np.ndarray) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["x", "y", "r"])
        for (x, y), r in zip(positions, radius):
            w.writerow([repr(float(x)), repr(float(y)), repr(float(r))])


def box_walls(positions: np.ndarray, radius: np.ndarray, kn: float, ks: float, mu: float) -> Walls:
    """Four walls on the bounding box of the disks (normals pointing inwards)."""
    x0 = float((positions[:, 0] - radius).min())
    x1 = float((positions[:, 0] + radius).max())
    y0 = float((positions[:, 1] - radius).min())
    y1 = float((positions[:, 1] + radius).max())
    w = Walls()
    w.add("bottom", (0.0, y0), (0.0, 1.0), kn=kn, ks=ks, mu=mu)
    w.add("top", (0.0, y1), (0.0, -1.0), kn=kn, ks=ks, mu=mu)
    w.add("left", (x0, 0.0), (1.0, 0.0), kn=kn, ks=ks, mu=mu)
    w.add("right", (x1, 0.0), (-1.0, 0.0), kn=kn, ks=ks, mu=mu)
    return w


def scene(pos: np.ndarray, r: np.ndarray, *, kn: float, ks: float, mu: float, density: float = 2630.0,
          damping: float = 0.0, dt: float | None = 2e-6, **sim_kw) -> Simulation:
    """The benchmark's simulation of disks at ``pos`` [n, 2] (m) with radii ``r`` [n] (m) in four
    walls on their bounding box, every contact with kn, ks (N/m) and mu; ``sim_kw`` go to
    :class:`Simulation` (rolling resistance, gravity ...)."""
    p = Particles.from_arrays(pos, r, density=density, kn=kn, ks=ks, mu=mu)
    return Simulation(p, box_walls(pos, r, kn, ks, mu), local_damping=damping, timestep=dt, **sim_kw)


def timed_run(sim: Simulation, steps: int) -> tuple[float, float | None]:
    """Seconds of one run of ``steps`` steps, and the host's steal on this process's cores during
    it (s of CPU; None without /proc/stat, :mod:`biaxcli.cpustat`)."""
    s0 = cpustat.read()
    t0 = time.perf_counter()
    sim.run(steps)
    t1 = time.perf_counter()
    return t1 - t0, cpustat.steal_between(s0, cpustat.read())


def timed_runs(sim: Simulation, steps: int, repeats: int, steal: list | None = None) -> list[float]:
    """Seconds of each of ``repeats`` runs of ``steps`` steps, after 20 untimed steps (JIT
    compilation, the first contacts); each run's steal (s, or None) is appended to ``steal``."""
    sim.run(20)
    times = []
    for _ in range(repeats):
        t, st = timed_run(sim, steps)
        times.append(t)
        if steal is not None:
            steal.append(st)
    return times


def alternating_runs(sims: dict[int, Simulation], steps: int, repeats: int, set_threads=None
                     ) -> tuple[dict[int, list[float]], dict[int, list[float | None]], list[list[int]]]:
    """Time the thread counts of ``sims`` (count -> a simulation of the same scene) against each
    other: after 20 untimed steps on each, ``repeats`` times every count runs ``steps`` steps once,
    in the given order on even repeats and reversed on odd ones, so that neighbouring runs share
    the host's pace and a drift of it (or of the scenes' work per step, the same for all counts)
    weighs on each count alike.  Returns per count the seconds and the steal (s, or None) of each
    repeat, and each repeat's order.  ``set_threads``: numba's ``set_num_threads`` unless given."""
    set_threads = set_threads or numba.set_num_threads
    counts = list(sims)
    for k in counts:
        set_threads(k)
        sims[k].run(20)
    times: dict[int, list[float]] = {k: [] for k in counts}
    steal: dict[int, list[float | None]] = {k: [] for k in counts}
    orders = []
    for r in range(repeats):
        order = counts if r % 2 == 0 else counts[::-1]
        for k in order:
            set_threads(k)
            t, st = timed_run(sims[k], steps)
            times[k].append(t)
            steal[k].append(st)
        orders.append(list(order))
    return times, steal, orders


def _total(values: list[float | None]) -> float | None:
    """The sum of steal figures, None if any is missing."""
    return None if any(v is None for v in values) else float(sum(values))


def parse_threads(text: str) -> int | list[int]:
    """``--threads``' value: one count (``"2"``) or a comma list of distinct counts (``"1,2"``),
    each in [1, NUMBA_NUM_THREADS].  ValueError with a message naming the value otherwise."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        counts = [int(p) for p in parts]
    except ValueError:
        counts = []
    if not counts or any(k < 1 for k in counts) or len(set(counts)) != len(counts):
        raise ValueError(f"--threads = {text!r}: must be a thread count >= 1 or a comma list of distinct "
                         f"counts such as 1,2")
    limit = numba.config.NUMBA_NUM_THREADS
    if max(counts) > limit:
        raise ValueError(f"--threads = {text!r}: {max(counts)} is more than NUMBA_NUM_THREADS = {limit}, the "
                         f"most threads numba has")
    return counts[0] if len(counts) == 1 else counts


def run_bench(*, particles: int = 20_000, packing: str | None = None, steps: int = 3000, repeats: int = 5,
              kn: float = 1e6, ks: float = 1e6, mu: float = 0.5, density: float = 2630.0,
              dt: float | None = 2e-6, damping: float = 0.0, threads: int | list[int] | None = None, seed: int = 0,
              skin: float | None = None) -> dict:
    """Time ``repeats`` runs of ``steps`` steps after a JIT warm-up; returns the figures as a dict,
    with ``steal_s`` the host's steal over the timed runs (s; None without /proc/stat).

    ``threads``: None (numba's count) or one count: one scene.  A list of counts: one scene per
    count, timed alternating (:func:`alternating_runs`); the dict then gives, under ``by_threads``
    and per count, the median time per particle and step (ns), ``ratio_to_first`` (the median over repeats of
    that repeat's time on this count over its time on the first count) and each repeat's steal.
    ``skin`` (m): the Verlet skin; None, the engine's default (:class:`Simulation`'s ``skin``)."""
    counts = [int(k) for k in threads] if isinstance(threads, (list, tuple)) else None
    if counts is None and threads is not None:
        numba.set_num_threads(int(threads))
    if packing:
        pos, r = read_packing(packing)
    else:
        pos, r = synthetic_packing(particles, seed=seed)

    def build() -> Simulation:
        return scene(pos, r, kn=kn, ks=ks, mu=mu, density=density, damping=damping, dt=dt, skin=skin)

    if counts is None:
        sim, steal = build(), []
        times = timed_runs(sim, steps, repeats, steal)
    else:
        sims = {k: build() for k in counts}
        times_k, steal_k, orders = alternating_runs(sims, steps, repeats)
        sim = sims[counts[0]]  # the scenes' counts and list agree: results do not depend on the thread count
        steal = [s for k in counts for s in steal_k[k]]
    n = sim.particles.n

    def ns(seconds: list[float]) -> list[float]:
        return [t / (steps * n) * 1e9 for t in seconds]

    def median_ns(seconds: list[float]) -> float:
        return float(np.median(seconds)) / (steps * n) * 1e9

    out = {
        "particles": n,
        "steps": steps,
        "repeats": repeats,
        "threads": numba.get_num_threads() if counts is None else counts,
        "contacts_per_particle": sim.coordination(),
        "candidates_per_particle": sim.contacts.n_pairs / n,
        "rebuilds": sim.rebuilds,
    }
    if counts is None:
        out["ns_per_particle_step"] = median_ns(times)
        out["ns_per_particle_step_all"] = ns(times)
    out["dt"], out["skin"] = sim.dt, sim.skin
    out["peak_memory_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    if counts is not None:
        out["order"] = orders
        out["by_threads"] = {}
        for k in counts:
            ratios = [t / t0 for t, t0 in zip(times_k[k], times_k[counts[0]])]
            out["by_threads"][str(k)] = {
                "ns_per_particle_step": median_ns(times_k[k]),
                "ns_per_particle_step_all": ns(times_k[k]),
                "ratio_to_first": float(np.median(ratios)),
                "ratio_to_first_all": ratios,
                "steal_s_all": steal_k[k],
            }
        out["steal_s_repeats"] = [_total([steal_k[k][i] for k in counts]) for i in range(repeats)]
    out["steal_s"] = _total(steal)
    return out


def main_json(**kw) -> str:
    return json.dumps(run_bench(**kw))
