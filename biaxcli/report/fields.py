"""Local fields of an assembly ("to fish the shear band"): physics only, no I/O.

Two ways, both over the specimen's particles (``mask``; boundary balls of the velocity mode
left out, their contacts with the specimen counting like wall contacts):

* **Measurement cells** on a rectangular grid covering the specimen, the paper's measurement
  areas done on a grid: in each cell the average (Love-Weber) stress of the particles whose
  centres lie in it, its porosity, its coordination number and the best-fit strain of their
  displacements (:func:`cell_fields`).
* **Coarse-grained continuous fields** (Goldhirsch 2010, "Stress, stress asymmetry and couple
  stress: from discrete particles to continuous fields", Granular Matter 12; as in MercuryDPM's
  coarse-graining, Weinhart et al. 2012/2016): a Gaussian or Lucy kernel W of width w spreads
  the particles' area, displacement and rotation, and the contact stress along each
  particle-to-contact arm, onto a fine grid of nodes (:func:`cg_fields`).

Conventions: positions, displacements in m; stresses Pa, compression positive (as
:mod:`biaxcli.engine.measure`); strains from the deformation gradient F = I + G of the
best-fit displacement gradient G, compression negative, finite (:func:`strain_measures`): the
volumetric strain is the area change det F - 1, the maximum shear strain the Biot shear
lambda_1 - lambda_2 of the principal stretches (exactly gamma in simple shear, and the same
number as the small-strain engineering gamma = 2 sqrt(((e_xx - e_yy)/2)^2 + e_xy^2) of sym G).

The best-fit strain (cells and coarse-grained alike) is the least-squares displacement gradient
G minimising sum_p w_p |u_p - u_0 - G (X_p - X_0)|^2 over the particles of the cell (w_p = 1,
Cundall's best-fit strain, as PFC's measurement logic) or of the kernel (w_p = A_p W(X_p - r),
a kernel-weighted local linear fit): with the weighted moments C_XX = <X X^T> - <X><X>^T and
C_uX = <u X^T> - <u><X>^T, G = C_uX C_XX^-1.  It is exact for an affine displacement whatever the
particles' arrangement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..engine import measure

#: kernels of the coarse-graining
KERNELS = ("gaussian", "lucy")
#: default coarse-graining width w, in mean particle diameters (the kernel's standard deviation
#: per axis, for both kernels); default measurement-cell size, in mean diameters
DEFAULT_CG_WIDTH = 1.0
DEFAULT_CELL_SIZE = 4.0
#: the Gaussian is cut at this many widths (and renormalised)
GAUSS_CUTOFF = 3.0
#: Lucy's cutoff c over w: the 2-D Lucy kernel with c = sqrt(56/5) w has the Gaussian's variance
#: <r^2> = 2 w^2 (its <r^2> is 5 c^2 / 28)
LUCY_CUTOFF = math.sqrt(56.0 / 5.0)
#: Gauss-Legendre nodes and weights on [0, 1] of the line integral along a contact arm
_GL_S = 0.5 + 0.5 * np.array([-math.sqrt(3.0 / 5.0), 0.0, math.sqrt(3.0 / 5.0)])
_GL_W = np.array([5.0, 8.0, 5.0]) / 18.0
#: nodes of the coarse-graining grid per width w
CG_NODES_PER_WIDTH = 2.0
#: a node is inside the specimen where the coarse-grained solid fraction is above this fraction of
#: the specimen's median
INSIDE_FRACTION = 0.5


@dataclass(frozen=True)
class Grid:
    """A rectangular grid: ``nx`` x ``ny`` cells (or nodes) of size ``dx`` x ``dy`` (m) from the
    lower-left corner (``x0``, ``y0``).  Arrays on it are indexed [iy, ix]."""

    x0: float
    y0: float
    dx: float
    dy: float
    nx: int
    ny: int

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) of the cells, m."""
        return self.x0, self.x0 + self.nx * self.dx, self.y0, self.y0 + self.ny * self.dy

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres (x [nx], y [ny]), m."""
        return (self.x0 + (np.arange(self.nx) + 0.5) * self.dx, self.y0 + (np.arange(self.ny) + 0.5) * self.dy)

    def nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """Node coordinates (x [nx], y [ny]) of a node grid (nodes at x0 + i dx), m."""
        return self.x0 + np.arange(self.nx) * self.dx, self.y0 + np.arange(self.ny) * self.dy


def mean_diameter(radius: np.ndarray) -> float:
    """Mean particle diameter 2 <r>, m."""
    return 2.0 * float(np.mean(radius))


def specimen_bounds(positions: np.ndarray, radius: np.ndarray, platens: tuple[float, float] | None = None):
    """(x0, x1, y0, y1), m: the disks' horizontal extent and the platens (or the disks' vertical
    extent without them)."""
    x0, x1 = float((positions[:, 0] - radius).min()), float((positions[:, 0] + radius).max())
    if platens is None:
        return x0, x1, float((positions[:, 1] - radius).min()), float((positions[:, 1] + radius).max())
    return x0, x1, float(platens[0]), float(platens[1])


def cell_grid(bounds, cell_size: float) -> Grid:
    """Cells of about ``cell_size`` (m) tiling ``bounds = (x0, x1, y0, y1)`` exactly (at least one
    cell per direction)."""
    x0, x1, y0, y1 = bounds
    nx = max(1, int(round((x1 - x0) / cell_size)))
    ny = max(1, int(round((y1 - y0) / cell_size)))
    return Grid(x0, y0, (x1 - x0) / nx, (y1 - y0) / ny, nx, ny)


def cell_grid_like(grid: Grid, bounds) -> Grid:
    """The cells of ``grid`` (same nx x ny) stretched over ``bounds = (x0, x1, y0, y1)``."""
    x0, x1, y0, y1 = bounds
    return Grid(x0, y0, (x1 - x0) / grid.nx, (y1 - y0) / grid.ny, grid.nx, grid.ny)


def node_grid(bounds, spacing: float) -> Grid:
    """Nodes at ``spacing`` (m, adjusted to fit) from corner to corner of ``bounds``."""
    x0, x1, y0, y1 = bounds
    nx = max(2, int(math.ceil((x1 - x0) / spacing)) + 1)
    ny = max(2, int(math.ceil((y1 - y0) / spacing)) + 1)
    return Grid(x0, y0, (x1 - x0) / (nx - 1), (y1 - y0) / (ny - 1), nx, ny)


def cell_index(grid: Grid, positions: np.ndarray) -> np.ndarray:
    """Flat cell index iy * nx + ix of each position ([n] int64), -1 outside the grid."""
    ix = np.floor((positions[:, 0] - grid.x0) / grid.dx).astype(np.int64)
    iy = np.floor((positions[:, 1] - grid.y0) / grid.dy).astype(np.int64)
    # a centre exactly on the far edge belongs to the last cell
    ix[(ix == grid.nx) & np.isclose(positions[:, 0], grid.x0 + grid.nx * grid.dx)] = grid.nx - 1
    iy[(iy == grid.ny) & np.isclose(positions[:, 1], grid.y0 + grid.ny * grid.dy)] = grid.ny - 1
    ok = (ix >= 0) & (ix < grid.nx) & (iy >= 0) & (iy < grid.ny)
    return np.where(ok, iy * grid.nx + ix, -1)


def interior(mask: np.ndarray, margin: int) -> np.ndarray:
    """[ny, nx] bool: the entries of ``mask`` at least ``margin`` entries from its edge and from
    any False entry along x and along y (an erosion by a cross); an axis with no more than 2 ``margin`` entries is not
    eroded (a grid too small to lose its edges keeps them)."""
    m = np.asarray(mask, dtype=bool)
    out = m.copy()
    for axis in (0, 1):
        if m.shape[axis] <= 2 * margin:
            continue
        for k in range(1, margin + 1):
            for sgn in (-1, 1):
                shifted = np.roll(m, sgn * k, axis=axis)
                edge = [slice(None)] * 2
                edge[axis] = slice(0, k) if sgn > 0 else slice(m.shape[axis] - k, None)
                shifted[tuple(edge)] = False
                out &= shifted
    return out


# -- per-particle and per-arm stress contributions -------------------------------------------------
def external_arms(particles) -> tuple[np.ndarray, np.ndarray]:
    """The membrane's external force as a contact: applied at the particle's surface on the side
    it pushes from, x_e = x_p - r f / |f| (the pressure acts on the outer surface).  Returns
    (arm [n, 2] m, force [n, 2] N); zero rows where there is no external force."""
    f = particles.external_force
    mag = np.hypot(f[:, 0], f[:, 1])
    safe = np.where(mag > 0, mag, 1.0)
    arm = -(particles.radius / safe)[:, None] * f
    return np.where(mag[:, None] > 0, arm, 0.0), f


def particle_dyads(particles, walls, contacts, external: bool = True) -> np.ndarray:
    """Per-particle sums of (x_c - x_p) (x) f_p, [n, 2, 2] N m: :func:`measure.contact_dyads`
    plus, with ``external``, the membrane's force (:func:`external_arms`)."""
    d = measure.contact_dyads(particles, walls, contacts)
    if external:
        arm, f = external_arms(particles)
        d += arm[:, :, None] * f[:, None, :]
    return d


def contact_arms(particles, walls, contacts, external: bool = True):
    """Every particle-to-contact arm: (base x_p [k, 2] m, arm x_c - x_p [k, 2] m, force on the
    particle [k, 2] N, particle [k] int), ball-ball (both ends, contact point of Eq. 3),
    ball-wall and, with ``external``, the membrane's force.  The coarse-grained stress spreads
    each arm's dyad along the arm.  Summed per particle, arm (x) force is
    :func:`particle_dyads`."""
    p, c = particles, contacts
    r = p.radius
    nrm, overlap = measure.pair_geometry(p, c)
    f_j = np.column_stack([c.fx, c.fy])
    parts = [(c.pair_i, (r[c.pair_i] - 0.5 * overlap)[:, None] * nrm, -f_j),
             (c.pair_j, -(r[c.pair_j] - 0.5 * overlap)[:, None] * nrm, f_j)]
    if c.n_wall:
        parts.append((c.wall_p, measure.wall_arms(p, walls, c), np.column_stack([c.wall_fx, c.wall_fy])))
    if external:
        arm, f = external_arms(p)
        on = np.flatnonzero(np.any(f != 0, axis=1))
        parts.append((on, arm[on], f[on]))
    idx = np.concatenate([np.asarray(q[0], dtype=np.int64) for q in parts])
    arms = np.concatenate([q[1] for q in parts])
    forces = np.concatenate([q[2] for q in parts])
    return p.positions[idx], arms, forces, idx


def stress_tensor(sums: np.ndarray, area, thickness: float) -> np.ndarray:
    """Average stress [..., 2, 2] Pa (compression positive, symmetrised) from dyad sums
    [..., 2, 2] N m over ``area`` (m^2, broadcast) and thickness t: -sum / (A t)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        s = -sums / (np.asarray(area, dtype=float)[..., None, None] * thickness)
    return 0.5 * (s + np.swapaxes(s, -1, -2))


# -- best-fit displacement gradient ------------------------------------------------------------------
def fit_moments(weights: np.ndarray, X: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Per-particle moment channels [n, 12] of the least-squares fit: w (1, X, Y, X^2, XY, Y^2,
    u, v, uX, uY, vX, vY).  Summed over a cell or under a kernel they give :func:`fit_gradient`'s
    input.  ``X`` [n, 2] reference positions (m, best shifted near the region), ``u`` [n, 2]
    displacements (m), ``weights`` [n]."""
    x, y = X[:, 0], X[:, 1]
    a, b = u[:, 0], u[:, 1]
    cols = [np.ones_like(x), x, y, x * x, x * y, y * y, a, b, a * x, a * y, b * x, b * y]
    return weights[:, None] * np.column_stack(cols)


def fit_gradient(m: np.ndarray, min_weight: float = 0.0) -> np.ndarray:
    """Displacement gradient G [..., 2, 2] (G_ab = d u_a / d X_b) from summed moments [..., 12]
    (:func:`fit_moments`); NaN where the weight is below ``min_weight`` or the positions do not
    span two dimensions."""
    w = m[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        mx, my = m[..., 1] / w, m[..., 2] / w
        cxx = m[..., 3] / w - mx * mx
        cxy = m[..., 4] / w - mx * my
        cyy = m[..., 5] / w - my * my
        mu_, mv = m[..., 6] / w, m[..., 7] / w
        cux, cuy = m[..., 8] / w - mu_ * mx, m[..., 9] / w - mu_ * my
        cvx, cvy = m[..., 10] / w - mv * mx, m[..., 11] / w - mv * my
        det = cxx * cyy - cxy * cxy
        scale = (cxx + cyy) ** 2
        bad = ~(w > min_weight) | ~(det > 1e-8 * scale)
        inv = 1.0 / np.where(bad, np.nan, det)
        g = np.empty(w.shape + (2, 2))
        # [C_uX] [C_XX]^-1 with C_XX^-1 = [[cyy, -cxy], [-cxy, cxx]] / det
        g[..., 0, 0] = (cux * cyy - cuy * cxy) * inv
        g[..., 0, 1] = (-cux * cxy + cuy * cxx) * inv
        g[..., 1, 0] = (cvx * cyy - cvy * cxy) * inv
        g[..., 1, 1] = (-cvx * cxy + cvy * cxx) * inv
    return g


def strain_measures(g: np.ndarray) -> dict:
    """Finite-strain measures of displacement gradients G [..., 2, 2] (G = du/dX, so the
    deformation gradient is F = I + G), exact at any strain and blind to rigid rotation:

    * ``volumetric``: the area change det F - 1 (dilation positive);
    * ``shear``: the maximum engineering shear of the Biot strain U - I (U the right stretch
      tensor, F = R U), lambda_1 - lambda_2 with lambda the principal stretches (the singular
      values of F); in closed form sqrt((F_xx - F_yy)^2 + (F_xy + F_yx)^2).  Simple shear by
      gamma gives exactly gamma, a rigid rotation 0.  It is, at any strain, the same number as
      the small-strain formula 2 sqrt(((e_xx - e_yy)/2)^2 + e_xy^2) of e = sym G (F_xx - F_yy =
      G_xx - G_yy, F_xy + F_yx = 2 e_xy): the max shear was never rotation-sensitive, the trace
      was;
    * ``strain`` [..., 2, 2]: the spatial Biot strain V - I (V = F R^T the left stretch tensor,
      principal values lambda - 1 along the current principal directions; sym G as G -> 0);
    * ``rotation_angle``: the angle of the polar rotation R, rad, counter-clockwise positive,
      atan2(F_yx - F_xy, F_xx + F_yy) (the small-strain vorticity (G_yx - G_xy)/2 as G -> 0).

    Where det F <= 0 (a fit through crossed particles) every measure is NaN.  (The small-strain
    trace tr sym G reads 2 (cos theta - 1) under a rigid rotation by theta, -1 at 60 deg, and
    the strain of simple shear gamma as lambda - 1 ~ gamma/2 only while gamma is small: the
    material rotation inside a shear band then reads as compaction; these measures do not.)"""
    a, b = 1.0 + g[..., 0, 0], g[..., 0, 1]
    c, d = g[..., 1, 0], 1.0 + g[..., 1, 1]
    det = a * d - b * c
    ok = det > 0
    with np.errstate(invalid="ignore"):
        theta = np.where(ok, np.arctan2(c - b, a + d), np.nan)
        shear = np.where(ok, np.hypot(a - d, b + c), np.nan)
    cos, sin = np.cos(theta), np.sin(theta)
    # V = F R^T, R = [[cos, -sin], [sin, cos]]
    v = np.empty(g.shape)
    v[..., 0, 0] = a * cos - b * sin
    v[..., 0, 1] = a * sin + b * cos
    v[..., 1, 0] = c * cos - d * sin
    v[..., 1, 1] = c * sin + d * cos
    strain = 0.5 * (v + np.swapaxes(v, -1, -2)) - np.eye(2)
    return {"strain": strain, "volumetric": np.where(ok, det - 1.0, np.nan), "shear": shear,
            "rotation_angle": theta}


def principal(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(major, minor) principal values of symmetric tensors [..., 2, 2]."""
    c = 0.5 * (s[..., 0, 0] + s[..., 1, 1])
    r = np.sqrt((0.5 * (s[..., 0, 0] - s[..., 1, 1])) ** 2 + s[..., 0, 1] ** 2)
    return c + r, c - r


# -- rasters and kernels (numba) ----------------------------------------------------------------------
@njit(cache=True)
def _scatter(px, py, vals, x0, y0, dx, dy, nx, ny, lucy, width, cutoff, out):
    """out[j, i, :] += W(node - source) vals[p, :] over sources p within the cutoff; nodes at
    (x0 + i dx, y0 + j dy).  W: 2-D Gaussian of standard deviation ``width`` cut at ``cutoff``
    and renormalised, or (``lucy``) Lucy's 5 / (pi c^2) (1 + 3 s) (1 - s)^3, s = d / c."""
    c2 = cutoff * cutoff
    if lucy:
        norm = 5.0 / (math.pi * c2)
    else:
        norm = 1.0 / (2.0 * math.pi * width * width * (1.0 - math.exp(-0.5 * c2 / (width * width))))
    m = vals.shape[1]
    for p in range(px.shape[0]):
        i0 = max(0, int(math.ceil((px[p] - cutoff - x0) / dx)))
        i1 = min(nx - 1, int(math.floor((px[p] + cutoff - x0) / dx)))
        j0 = max(0, int(math.ceil((py[p] - cutoff - y0) / dy)))
        j1 = min(ny - 1, int(math.floor((py[p] + cutoff - y0) / dy)))
        for j in range(j0, j1 + 1):
            ey = y0 + j * dy - py[p]
            for i in range(i0, i1 + 1):
                ex = x0 + i * dx - px[p]
                d2 = ex * ex + ey * ey
                if d2 >= c2:
                    continue
                if lucy:
                    s = math.sqrt(d2) / cutoff
                    w = norm * (1.0 + 3.0 * s) * (1.0 - s) ** 3
                else:
                    w = norm * math.exp(-0.5 * d2 / (width * width))
                for k in range(m):
                    out[j, i, k] += w * vals[p, k]


def kernel_cutoff(kind: str, width: float) -> float:
    """Cutoff radius (m) of the kernel ``kind`` of width ``width`` (m)."""
    if kind not in KERNELS:
        raise ValueError(f"kernel {kind!r}: allowed {list(KERNELS)}")
    return (LUCY_CUTOFF if kind == "lucy" else GAUSS_CUTOFF) * width


def coarse_grain(grid: Grid, points: np.ndarray, values: np.ndarray, kind: str, width: float) -> np.ndarray:
    """sum_p W(node - points_p) values_p on the nodes of ``grid``: [ny, nx, m] (values [k, m])."""
    if not width > 0:
        raise ValueError(f"coarse-graining width = {width}: must be > 0")
    vals = np.ascontiguousarray(values, dtype=np.float64)
    vals = vals.reshape(points.shape[0], vals.shape[-1] if vals.ndim > 1 else 1)
    out = np.zeros((grid.ny, grid.nx, vals.shape[1]))
    pts = np.ascontiguousarray(points, dtype=np.float64)
    _scatter(pts[:, 0].copy(), pts[:, 1].copy(), vals, grid.x0, grid.y0, grid.dx, grid.dy, grid.nx, grid.ny,
             kind == "lucy", float(width), kernel_cutoff(kind, width), out)
    return out


def cell_porosity(grid: Grid, positions: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Porosity [ny, nx] of each cell: 1 - (area of the cell the disks cover) / A_cell, every
    disk's exact area in the cell (:func:`measure.disk_area_in_rectangle`; overlaps of disks
    counted twice, as PFC's gross porosity), also where its centre lies in another cell."""
    out = np.empty((grid.ny, grid.nx))
    xs, ys = grid.x0 + np.arange(grid.nx + 1) * grid.dx, grid.y0 + np.arange(grid.ny + 1) * grid.dy
    reach = float(radius.max()) if radius.size else 0.0
    for iy in range(grid.ny):  # post-processing: one vectorised call per cell, over the disks near it
        band = np.abs(positions[:, 1] - 0.5 * (ys[iy] + ys[iy + 1])) <= 0.5 * grid.dy + reach
        for ix in range(grid.nx):
            near = band & (np.abs(positions[:, 0] - 0.5 * (xs[ix] + xs[ix + 1])) <= 0.5 * grid.dx + reach)
            cell = (xs[ix], xs[ix + 1], ys[iy], ys[iy + 1])
            covered = measure.disk_area_in_rectangle(positions[near], radius[near], cell).sum()
            out[iy, ix] = 1.0 - covered / (grid.dx * grid.dy)
    return out


# -- measurement cells --------------------------------------------------------------------------------
def cell_fields(grid: Grid, particles, walls, contacts, thickness: float, mask: np.ndarray | None = None,
                reference: np.ndarray | None = None, reference_theta: np.ndarray | None = None,
                external: bool = True) -> dict:
    """Measurement cells: per cell of ``grid`` ([ny, nx] arrays unless noted), over the particles
    of ``mask`` whose centres lie in the cell:

    * ``count``: particles;
    * ``stress`` [ny, nx, 2, 2] Pa: -sum_p sum_c (x_c - x_p) (x) f / (A_cell t) (Love-Weber,
      compression positive, with the membrane's force when ``external``); over cells that tile a
      region, the area-weighted mean equals the Love-Weber stress of that region;
    * ``porosity``: :func:`cell_porosity` of the disks of ``mask``; ``void_ratio`` n / (1 - n);
    * ``coordination``: contacts per particle of the cell's particles (ball-ball counted at each
      end in the mask, ball-wall and contacts with particles outside the mask once);
    * with ``reference`` [n, 2] (positions at the start): ``gradient`` [ny, nx, 2, 2] best-fit
      displacement gradient (module docstring; NaN with fewer than 3 particles) and its
      :func:`strain_measures`; with ``reference_theta`` [n]: ``rotation`` mean rotation, rad.
    """
    p = particles
    mask = np.ones(p.n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    ncell = grid.nx * grid.ny
    shape = (grid.ny, grid.nx)
    idx = cell_index(grid, p.positions)
    sel = mask & (idx >= 0)
    cid = idx[sel]
    count = np.bincount(cid, minlength=ncell)
    dy = particle_dyads(p, walls, contacts, external)[sel].reshape(-1, 4)
    sums = np.stack([np.bincount(cid, weights=dy[:, k], minlength=ncell) for k in range(4)], axis=-1)
    area = grid.dx * grid.dy
    out = {"count": count.reshape(shape),
           "stress": stress_tensor(sums.reshape(shape + (2, 2)), np.full(shape, area), thickness)}
    out["porosity"] = cell_porosity(grid, p.positions[mask], p.radius[mask])
    with np.errstate(invalid="ignore", divide="ignore"):
        porosity = out["porosity"]
        out["void_ratio"] = porosity / (1.0 - porosity)
    # coordination: contacts per particle, each end in the cell
    c = contacts
    on = c.fn > 0
    ends = np.concatenate([c.pair_i[on], c.pair_j[on], c.wall_p[c.wall_fn > 0]]).astype(np.int64)
    z = np.bincount(ends, minlength=p.n)
    with np.errstate(invalid="ignore", divide="ignore"):
        out["coordination"] = (np.bincount(cid, weights=z[sel], minlength=ncell) / count).reshape(shape)
    if reference is not None:
        cx, cy = grid.centres()
        centre = np.column_stack([cx[idx[sel] % grid.nx], cy[idx[sel] // grid.nx]])
        X = reference[sel] - centre
        mom = fit_moments(np.ones(cid.size), X, p.positions[sel] - reference[sel])
        m = np.stack([np.bincount(cid, weights=mom[:, k], minlength=ncell) for k in range(12)], axis=-1)
        g = fit_gradient(m.reshape(shape + (12,)), min_weight=2.5)
        out["gradient"] = g
        out.update(strain_measures(g))
    if reference_theta is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            rot = np.bincount(cid, weights=(p.theta - reference_theta)[sel], minlength=ncell) / count
        out["rotation"] = rot.reshape(shape)
    return out


# -- coarse-grained fields ---------------------------------------------------------------------------
def cg_fields(grid: Grid, particles, walls, contacts, thickness: float, mask: np.ndarray | None = None,
              reference: np.ndarray | None = None, reference_theta: np.ndarray | None = None,
              kind: str = "gaussian", width: float | None = None, external: bool = True) -> dict:
    """Coarse-grained fields on the nodes of ``grid`` ([ny, nx] arrays unless noted), kernel
    ``kind`` of width ``width`` (m; default :data:`DEFAULT_CG_WIDTH` mean diameters):

    * ``solid_fraction`` phi = sum_p pi r_p^2 W(r - x_p) (point-area approximation);
      ``void_ratio`` (1 - phi) / phi; ``inside`` (bool) where phi exceeds
      :data:`INSIDE_FRACTION` of its median over the nodes with phi > 0.3;
    * ``stress`` [ny, nx, 2, 2] Pa: -1/t sum_arms (x_c - x_p) (x) f int_0^1 W(r - x_p - s (x_c -
      x_p)) ds (Goldhirsch 2010, Eq. 36's contact part in 2-D; 3-point Gauss-Legendre along each
      arm, symmetrised; the kinetic part is left out, quasi-static); its integral over the plane
      is the total Love-Weber sum, so the mean over a region holding every contact with margin
      equals the global stress;
    * with ``reference`` [n, 2]: ``displacement`` [ny, nx, 2] (area-weighted kernel mean, m),
      ``gradient`` [ny, nx, 2, 2] (kernel-weighted best fit, weights A_p W) and its
      :func:`strain_measures`;
    * with ``reference_theta`` [n]: ``rotation`` (area-weighted kernel mean of the particles'
      rotation, rad).
    """
    p = particles
    mask = np.ones(p.n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if width is None:
        width = DEFAULT_CG_WIDTH * mean_diameter(p.radius[mask])
    pos = p.positions[mask]
    area = np.pi * p.radius[mask] ** 2
    # every channel is spread from the current positions; the fit regresses the displacement on
    # the reference positions (exact for an affine displacement whatever the weights)
    cols = [area[:, None]]
    if reference is not None:
        X = reference[mask]
        cols.append(fit_moments(area, X - X.mean(axis=0), pos - X)[:, 1:])  # channel 0 is the area
    if reference_theta is not None:
        cols.append((area * (p.theta[mask] - reference_theta[mask]))[:, None])
    field = coarse_grain(grid, pos, np.column_stack(cols), kind, width)
    phi = field[..., 0]
    out: dict = {"solid_fraction": phi}
    with np.errstate(invalid="ignore", divide="ignore"):
        out["void_ratio"] = (1.0 - phi) / phi
        ref = np.median(phi[phi > 0.3]) if np.any(phi > 0.3) else np.max(phi)
        out["inside"] = phi > INSIDE_FRACTION * ref
        k = 1
        if reference is not None:
            m = field[..., :12]
            k = 12
            out["displacement"] = m[..., 6:8] / phi[..., None]
            g = fit_gradient(m)
            out["gradient"] = g
            out.update(strain_measures(g))
        if reference_theta is not None:
            out["rotation"] = field[..., k] / phi
    # stress along the arms; arms of particles outside the mask are left out
    b, arm, f, owner = contact_arms(p, walls, contacts, external)
    keep = mask[owner]
    b, arm, f = b[keep], arm[keep], f[keep]
    dyad = (arm[:, :, None] * f[:, None, :]).reshape(-1, 4)
    pts = np.concatenate([b + s * arm for s in _GL_S])
    vals = np.concatenate([-w * dyad / thickness for w in _GL_W])
    s = coarse_grain(grid, pts, vals, kind, width).reshape(grid.ny, grid.nx, 2, 2)
    out["stress"] = 0.5 * (s + np.swapaxes(s, -1, -2))
    out["width"] = float(width)
    out["kind"] = kind
    return out
