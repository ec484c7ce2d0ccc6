"""Verlet neighbour list built with a cell grid; contact history carried across rebuilds.

A pair (i, j), i < j, is a candidate when ``|x_j - x_i| < r_i + r_j + skin``; a particle and a
wall when the signed distance of the centre is below ``r + skin``.  Cells are squares of side
``2 r_max + skin`` so that all candidates of a particle lie in its own and the 8 neighbouring
cells.  Cost: O(n) per rebuild (counting sort into cells, then a fixed stencil), parallel over
particles, and the pair order (i, then increasing j) does not depend on the thread count.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .state import Contacts, Particles, Walls


@njit(cache=True)
def _buckets(keys, nbins):
    """Stable counting sort of the indices 0..len(keys)-1 by ``keys`` (ints in [0, nbins)):
    (ptr [nbins+1], items [len(keys)]), bucket b holding items[ptr[b]:ptr[b+1]] in increasing
    index order."""
    ptr = np.zeros(nbins + 1, dtype=np.int64)
    # unsigned indices: numba compiles a signed one with a wrap-around test (kernels.ball_ball_forces)
    for k in range(keys.shape[0]):
        ptr[np.uint64(keys[k] + 1)] += 1
    for b in range(nbins):
        ptr[b + 1] += ptr[b]
    fill = ptr[:-1].copy()
    items = np.empty(keys.shape[0], dtype=np.int64)
    for k in range(keys.shape[0]):
        b = np.uint64(keys[k])
        items[np.uint64(fill[b])] = k
        fill[b] += 1
    return ptr, items


@njit(cache=True)
def _cell_sort(pos, cell_size, max_cells):
    """Counting sort of particles into a grid of square cells.

    Returns (x0, y0, size, nx, ny, cell_start [nx*ny+1], cell_items [n]).  The cell side is
    enlarged when the bounding box would need more than ``max_cells`` cells (scattered particles).
    """
    n = pos.shape[0]
    x0 = pos[0, 0]
    x1 = x0
    y0 = pos[0, 1]
    y1 = y0
    for p in range(n):
        x0 = min(x0, pos[p, 0])
        x1 = max(x1, pos[p, 0])
        y0 = min(y0, pos[p, 1])
        y1 = max(y1, pos[p, 1])
    size = cell_size
    while True:
        nx = int((x1 - x0) / size) + 1
        ny = int((y1 - y0) / size) + 1
        if nx * ny <= max_cells:
            break
        size *= 1.5
    cell_of = np.empty(n, dtype=np.int64)
    for p in range(n):
        cx = min(int((pos[p, 0] - x0) / size), nx - 1)
        cy = min(int((pos[p, 1] - y0) / size), ny - 1)
        cell_of[p] = cy * nx + cx
    counts, items = _buckets(cell_of, nx * ny)
    return x0, y0, size, nx, ny, counts, items


def spatial_order(pos: np.ndarray, radius: np.ndarray, skin: float) -> np.ndarray:
    """Particle indices [n] int64 in the order of the neighbour grid's cells (rows of cells
    bottom to top, each left to right; by index within a cell): numbering particles in this
    order puts the partners of a contact close together in memory."""
    if pos.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    cell = 2.0 * float(radius.max()) + skin
    return _cell_sort(pos, cell, max(4 * pos.shape[0], 16))[6]


@njit(parallel=True, cache=True)
def _sorted_copy(pos, radius, items):
    """Positions [n, 2] and radii [n] in cell order (``items``), so that the pair scan reads the
    particles of a cell from consecutive memory."""
    n = items.shape[0]
    ps = np.empty((n, 2))
    rs = np.empty(n)
    for a in prange(n):
        q = np.uint64(items[a])
        ps[a, 0] = pos[q, 0]
        ps[a, 1] = pos[q, 1]
        rs[a] = radius[q]
    return ps, rs


@njit(parallel=True, cache=True)
def _scan_pairs(ps, rs, skin, x0, y0, size, nx, ny, cell_start, items, buf, counts):
    """Candidates j > i of every particle i over the 3x3 cell stencil, in one pass.

    ``ps``, ``rs``: positions and radii in cell order (:func:`_sorted_copy`).  Row i goes to
    ``buf[i, :counts[i]]``, sorted by j; ``counts[i]`` is the row's full length, so a count
    above ``buf.shape[1]`` means the row did not fit (the caller scans again with a wider buffer).
    """
    n = ps.shape[0]
    cap = buf.shape[1]
    for a0 in prange(n):
        i = items[a0]
        iu = np.uint64(i)  # unsigned indices: no wrap-around test (kernels.ball_ball_forces)
        xi = ps[a0, 0]
        yi = ps[a0, 1]
        ri = rs[a0]
        cx = min(int((xi - x0) / size), nx - 1)
        cy = min(int((yi - y0) / size), ny - 1)
        c = 0
        # the three cells of a stencil row are consecutive in cell order, so their particles are
        # one run of ``items``: one loop of ~5 rather than three of ~1-2, whose exits mispredict
        x_lo = max(cx - 1, 0)
        x_hi = min(cx + 1, nx - 1)
        for oy in range(-1, 2):
            yy = cy + oy
            if yy < 0 or yy >= ny:
                continue
            for a_ in range(cell_start[yy * nx + x_lo], cell_start[yy * nx + x_hi + 1]):
                # no branch on whether j is a candidate (unpredictable): the slot is written
                # either way and counted only if it is
                a = np.uint64(a_)  # unsigned index: no wrap-around test (kernels.ball_ball_forces)
                j = items[a]
                dx = ps[a, 0] - xi
                dy = ps[a, 1] - yi
                cut = ri + rs[a] + skin
                take = (j > i) & (dx * dx + dy * dy < cut * cut)
                if c < cap:
                    buf[iu, np.uint64(c)] = j
                c += take
        counts[iu] = c
        if c <= cap:  # insertion sort of the row by j (rows are short)
            for a in range(1, c):
                v = buf[iu, np.uint64(a)]
                b = a - 1
                while b >= 0 and buf[iu, np.uint64(b)] > v:
                    buf[iu, np.uint64(b + 1)] = buf[iu, np.uint64(b)]
                    b -= 1
                buf[iu, np.uint64(b + 1)] = v


@njit(parallel=True, cache=True)
def _fill_rows(buf, row_ptr, pair_i, pair_j):
    """The CSR half list from the scan's rows: pair_i, pair_j [m] (row i at row_ptr[i]:row_ptr[i+1])."""
    for i in prange(row_ptr.shape[0] - 1):
        lo = row_ptr[i]
        for a in range(row_ptr[i + 1] - lo):
            pair_i[np.uint64(lo + a)] = i
            pair_j[np.uint64(lo + a)] = buf[i, np.uint64(a)]


#: width of the scan's per-particle row buffer before the first rebuild (wider when a row overflows)
SCAN_WIDTH = 16


def _pair_list(pos, radius, skin, width):
    """(row_ptr [n+1] int64, pair_i [m], pair_j [m] (INDEX, or int64 beyond its range), widest
    row) of the candidates j > i; ``width`` is the first guess at the widest row."""
    n = pos.shape[0]
    small = _index_dtype(n)
    cell = 2.0 * float(radius.max()) + skin
    x0, y0, size, gx, gy, cell_start, items = _cell_sort(pos, cell, max(4 * n, 16))
    ps, rs = _sorted_copy(pos, radius, items)
    counts = np.empty(n, dtype=np.int64)
    while True:
        buf = np.empty((n, width), dtype=small)
        _scan_pairs(ps, rs, skin, x0, y0, size, gx, gy, cell_start, items, buf, counts)
        widest = int(counts.max())
        if widest <= width:
            break
        width = widest
    row_ptr, pair_i, pair_j = _offsets_and_slots(counts, n)
    _fill_rows(buf, row_ptr, pair_i, pair_j)
    return row_ptr, pair_i, pair_j, widest


@njit(parallel=True, cache=True)
def _match_pairs(old_ptr, old_j, new_ptr, new_j):
    """Index in the old list of every new pair, or -1 (rows sorted by j: a merge per row)."""
    n = new_ptr.shape[0] - 1
    out = np.full(new_j.shape[0], -1, dtype=np.int64)
    for i in prange(n):
        a = old_ptr[i]
        a_end = old_ptr[i + 1]
        for k in range(new_ptr[i], new_ptr[i + 1]):
            j = new_j[np.uint64(k)]
            while a < a_end and old_j[np.uint64(a)] < j:
                a += 1
            if a < a_end and old_j[np.uint64(a)] == j:
                out[np.uint64(k)] = a
    return out


@njit(cache=True)
def _columns(n, pair_j):
    """CSR of the pairs by their j particle: (col_ptr [n+1], col_pair [m]), k increasing."""
    return _buckets(pair_j, n)


@njit(cache=True, inline="always")
def _wall_near(pos, radius, skin, w_point, w_normal, p, w):
    d = (pos[p, 0] - w_point[w, 0]) * w_normal[w, 0] + (pos[p, 1] - w_point[w, 1]) * w_normal[w, 1]
    return d < radius[p] + skin


@njit(parallel=True, cache=True)
def _wall_counts(pos, radius, skin, w_point, w_normal, w_active, counts):
    """Number of ball-wall candidates of each particle into ``counts`` [n]."""
    for p in prange(pos.shape[0]):
        c = 0
        for w in range(w_point.shape[0]):
            if w_active[w] != 0 and _wall_near(pos, radius, skin, w_point, w_normal, p, w):
                c += 1
        counts[p] = c


@njit(parallel=True, cache=True)
def _wall_fill(pos, radius, skin, w_point, w_normal, w_active, ptr, wp, ww):
    """The candidates of particle p, by wall, into ``wp``, ``ww`` at ``ptr[p]:ptr[p+1]``; only
    the particles that have any are tested again (a few along the walls)."""
    for p in prange(pos.shape[0]):
        k = ptr[p]
        if ptr[p + 1] == k:  # predicted: most particles are far from every wall
            continue
        for w in range(w_point.shape[0]):
            if w_active[w] != 0 and _wall_near(pos, radius, skin, w_point, w_normal, p, w):
                wp[k] = p
                ww[k] = w
                k += 1


def _wall_candidates(pos, radius, skin, w_point, w_normal, w_active):
    """Ball-wall candidates ordered by particle then wall: (wall_ptr [n+1], wall_p, wall_w)."""
    n = pos.shape[0]
    counts = np.empty(n, dtype=np.int64)
    _wall_counts(pos, radius, skin, w_point, w_normal, w_active, counts)
    ptr, wp, ww = _offsets_and_slots(counts, n)
    _wall_fill(pos, radius, skin, w_point, w_normal, w_active, ptr, wp, ww)
    return ptr, wp, ww


@njit(cache=True)
def _match_walls(old_p, old_w, new_p, new_w):
    """Index in the old ball-wall list of every new candidate, or -1 (both sorted by p, w)."""
    out = np.full(new_p.shape[0], -1, dtype=np.int64)
    a = 0
    na = old_p.shape[0]
    for k in range(new_p.shape[0]):
        while a < na and (old_p[a] < new_p[k] or (old_p[a] == new_p[k] and old_w[a] < new_w[k])):
            a += 1
        if a < na and old_p[a] == new_p[k] and old_w[a] == new_w[k]:
            out[k] = a
    return out


@njit(parallel=True, cache=True)
def _carry_all(index, f0, f1, f2, rows, o0, o1, o2, out_rows):
    """The carried arrays of one list in one pass: o_q[k] = f_q[index[k]] for the three [m]
    arrays and out_rows[k] = rows[index[k]] for the [m, 4] one, zeros where index[k] is -1."""
    for k in prange(index.shape[0]):
        if index[k] >= 0:
            a = np.uint64(index[k])  # unsigned: no wrap-around test
            o0[k] = f0[a]
            o1[k] = f1[a]
            o2[k] = f2[a]
            for q in range(4):
                out_rows[k, q] = rows[a, q]
        else:
            o0[k] = 0.0
            o1[k] = 0.0
            o2[k] = 0.0
            for q in range(4):
                out_rows[k, q] = 0.0


def _carried_all(index: np.ndarray, f0, f1, f2, rows) -> tuple:
    """(f0, f1, f2 [m], rows [m, 4]) at ``index`` (the history of one list, :func:`_carry_all`)."""
    m = index.shape[0]
    out = (np.empty(m), np.empty(m), np.empty(m), np.empty((m, 4)))
    if f0.shape[0]:
        _carry_all(index, f0, f1, f2, rows.reshape(rows.shape[0], 4), *out)
    else:
        for o in out:
            o[:] = 0.0
    return out


@njit(cache=True, inline="always")
def series(a, b):
    """Series combination a b / (a + b) of two stiffnesses (Eqs. 12-13); 0 where both are 0."""
    s = a + b
    return a * b / s if s > 0.0 else 0.0


@njit(cache=True, inline="always")
def parameter_row(kn_i, ks_i, mu_i, kn_j, ks_j, mu_j):
    """(Kn, ks, mu) of a contact between bodies i and j: stiffnesses in series (Eqs. 12-13), the
    smaller friction."""
    return series(kn_i, kn_j), series(ks_i, ks_j), min(mu_i, mu_j)


@njit(parallel=True, cache=True)
def _fill_parameters(a, b, kn_a, ks_a, mu_a, kn_b, ks_b, mu_b, out):
    for k in prange(a.shape[0]):
        i = a[k]
        j = b[k]
        out[k, 0], out[k, 1], out[k, 2] = parameter_row(kn_a[i], ks_a[i], mu_a[i], kn_b[j], ks_b[j], mu_b[j])


@njit(parallel=True, cache=True)
def _rows_equal_first(par):
    """Whether every row of ``par`` [m, 3] equals its first (m > 0)."""
    differ = 0
    for k in prange(par.shape[0]):
        if par[k, 0] != par[0, 0] or par[k, 1] != par[0, 1] or par[k, 2] != par[0, 2]:
            differ += 1
    return differ == 0


@njit(parallel=True, cache=True)
def _fill_constant_rows(out, a, b, c):
    """Every row of ``out`` [m, 3] set to (a, b, c): a parallel pass (numpy's column fills are
    serial and strided)."""
    for k in prange(out.shape[0]):
        out[k, 0] = a
        out[k, 1] = b
        out[k, 2] = c


def _uniform(values: np.ndarray) -> bool:
    """Whether every entry of ``values`` [n] equals the first (False with a NaN)."""
    return bool(np.all(values == values[0]))


def pair_parameters(particles: Particles, walls: Walls, c: Contacts) -> None:
    """Fill the per-candidate stiffness and friction arrays from the particles and walls.

    Ball-ball: Kn (Eq. 12), ks (Eq. 13), mu = min(mu_i, mu_j).  Ball-wall: the same series law
    with the wall's own kn, ks and the smaller of the two friction coefficients.
    """
    p = particles
    c.pair_par = np.empty((c.n_pairs, 3))
    if c.n_pairs and _uniform(p.kn) and _uniform(p.ks) and _uniform(p.mu):
        # one material: every row is the same (the same operations on the same numbers), so it
        # is computed once instead of per pair, and the rows need no comparison
        row = parameter_row(p.kn[0], p.ks[0], p.mu[0], p.kn[0], p.ks[0], p.mu[0])
        _fill_constant_rows(c.pair_par, *row)
        c.pair_par_uniform = np.array(row)
    else:
        _fill_parameters(c.pair_i, c.pair_j, p.kn, p.ks, p.mu, p.kn, p.ks, p.mu, c.pair_par)
        uniform = c.n_pairs > 0 and _rows_equal_first(c.pair_par)
        c.pair_par_uniform = c.pair_par[0].copy() if uniform else np.zeros(0)
    c.wall_par = np.empty((c.n_wall, 3))
    if c.n_wall:
        _fill_parameters(c.wall_p, c.wall_w, p.kn, p.ks, p.mu, walls.kn, walls.ks, walls.mu, c.wall_par)


#: the parameter arrays' placeholder until pair_parameters fills them (no zeroed [m, 3] arrays)
_NO_PARAMETERS = np.zeros((0, 3))


def build_contacts(particles: Particles, walls: Walls, skin: float, previous: Contacts | None = None) -> Contacts:
    """Build the candidate lists for the current positions, carrying history from ``previous``.

    The previous list must refer to the same particles (same indices); pairs that are no longer
    candidates lose their history, new pairs start with zero shear force.
    """
    pos, radius = particles.positions, particles.radius
    n = particles.n
    nw = walls.count
    if n == 0:
        return contacts_from_arrays(particles, walls, {name: np.zeros(0) for name in PRIMARY_FIELDS}
                                    | {"ref_wall_points": walls.point.copy()})
    row_ptr, pair_i, pair_j, _ = _pair_list(pos, radius, skin, SCAN_WIDTH)
    m = pair_j.shape[0]
    col_ptr, col_pair = _columns(n, pair_j)
    wall_ptr, wall_p, wall_w = _wall_candidates(pos, radius, skin, walls.point, walls.normal,
                                                walls.active if nw else np.zeros(0, dtype=np.uint8))
    k = wall_p.shape[0]
    if previous is not None and previous.row_ptr.shape[0] == n + 1:
        pidx = _match_pairs(previous.row_ptr, previous.pair_j, row_ptr, pair_j)
        widx = _match_walls(previous.wall_p, previous.wall_w, wall_p, wall_w)
        fs, pair_fn, pair_mr, pair_out = _carried_all(pidx, previous.fs, previous.pair_fn, previous.pair_mr,
                                                      previous.pair_out)
        wall_fs, wall_mr, _, wall_out = _carried_all(widx, previous.wall_fs, previous.wall_mr, previous.wall_mr,
                                                     previous.wall_out)
    else:
        fs, pair_out, wall_fs, wall_out = np.zeros(m), np.zeros((m, 4)), np.zeros(k), np.zeros((k, 4))
        pair_fn, pair_mr, wall_mr = np.zeros(m), np.zeros(m), np.zeros(k)
    # history and last forces are carried, so measurements right after a rebuild stay valid
    c = Contacts(pair_i=pair_i, pair_j=pair_j, row_ptr=row_ptr, col_ptr=col_ptr, col_pair=col_pair,
                 pair_par=_NO_PARAMETERS, fs=fs, pair_out=pair_out, pair_fn=pair_fn, wall_p=wall_p,
                 wall_w=wall_w,
                 wall_ptr=wall_ptr, wall_par=_NO_PARAMETERS, wall_fs=wall_fs, wall_out=wall_out,
                 ref_positions=pos.copy(), ref_wall_points=walls.point.copy(), pair_mr=pair_mr, wall_mr=wall_mr)
    _compact_indices(c)
    pair_parameters(particles, walls, c)
    return c


#: dtype of the index arrays the kernels read every step: int32 halves their memory traffic
#: (the step is bound by memory traffic as much as by arithmetic, docs/engine.md "Cost")
INDEX = np.int32
INDEX_FIELDS = ("pair_i", "pair_j", "row_ptr", "col_ptr", "col_pair", "wall_p", "wall_w", "wall_ptr")


def _index_dtype(*sizes: int):
    """INDEX when every size (an array length or a largest value) fits it, else int64."""
    return INDEX if max(sizes) < np.iinfo(INDEX).max else np.int64


def _offsets_and_slots(counts: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR offsets [n+1] (int64) of the per-particle ``counts`` [n], and two uninitialised index
    arrays of the total length for the entries' two indices (int32 where they fit)."""
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    total = int(ptr[-1])
    dtype = _index_dtype(total, n)
    return ptr, np.empty(total, dtype=dtype), np.empty(total, dtype=dtype)


def _compact_indices(c: Contacts) -> None:
    """The index arrays as INDEX (no copy of those that already are), int64 beyond its range."""
    dtype = _index_dtype(c.pair_j.shape[0], c.row_ptr.shape[0])
    for name in INDEX_FIELDS:
        setattr(c, name, np.ascontiguousarray(getattr(c, name), dtype=dtype))


#: Contacts fields that are state (stored in checkpoints); the others are derived from them.
PRIMARY_FIELDS = ("pair_i", "pair_j", "fs", "pair_out", "pair_fn", "wall_p", "wall_w", "wall_fs", "wall_out",
                  "ref_positions", "ref_wall_points", "pair_mr", "wall_mr")
#: PRIMARY_FIELDS a stored state may lack (written by biax versions before they existed): zeros
OPTIONAL_FIELDS = ("pair_mr", "wall_mr")


def contacts_from_arrays(particles: Particles, walls: Walls, stored: dict) -> Contacts:
    """Rebuild the full candidate structure from its PRIMARY_FIELDS (e.g. a checkpoint), exactly."""
    n = particles.n
    pair_i = np.asarray(stored["pair_i"], dtype=np.int64).reshape(-1)
    pair_j = np.asarray(stored["pair_j"], dtype=np.int64).reshape(-1)
    wall_p = np.asarray(stored["wall_p"], dtype=np.int64).reshape(-1)
    m, k = pair_j.shape[0], wall_p.shape[0]
    row_ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(pair_i, minlength=n), out=row_ptr[1:])
    wall_ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(wall_p, minlength=n), out=wall_ptr[1:])
    col_ptr, col_pair = _columns(n, pair_j)
    f64 = lambda name, shape: np.array(stored[name], dtype=np.float64).reshape(shape)
    c = Contacts(pair_i=pair_i, pair_j=pair_j, row_ptr=row_ptr, col_ptr=col_ptr, col_pair=col_pair,
                 pair_par=_NO_PARAMETERS, fs=f64("fs", (m,)), pair_out=f64("pair_out", (m, 4)),
                 pair_fn=f64("pair_fn", (m,)),
                 wall_p=wall_p, wall_w=np.asarray(stored["wall_w"], dtype=np.int64).reshape(-1),
                 wall_ptr=wall_ptr, wall_par=_NO_PARAMETERS, wall_fs=f64("wall_fs", (k,)),
                 wall_out=f64("wall_out", (k, 4)), ref_positions=f64("ref_positions", (n, 2)),
                 ref_wall_points=f64("ref_wall_points", (-1, 2)),
                 pair_mr=f64("pair_mr", (m,)) if "pair_mr" in stored else None,
                 wall_mr=f64("wall_mr", (k,)) if "wall_mr" in stored else None)
    _compact_indices(c)
    pair_parameters(particles, walls, c)
    return c
