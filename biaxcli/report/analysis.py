"""The report's computations on a run's frames: local fields over the load, the shear band, the
cells' history (no file writes; figures and files are :mod:`.figures` and :mod:`.page`).

Over the load: displacements, rotations and strains are from the ``start`` frame (the end of the
stage before load) to the ``end`` frame (the end of load, or the last checkpoint of a cut run);
stresses, porosity and coordination are those of the end frame.  The cells and the
coarse-graining grid cover the end frame's specimen (its disks' horizontal extent, between the
platens); at each snapshot the same nx x ny cells cover that snapshot's specimen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import band as B
from . import fields as F
from ..errors import UsageError
from .data import Frame, RunFrames, load_frames


@dataclass(frozen=True)
class Options:
    """Report options: measurement-cell size and coarse-graining width in mean diameters, the
    kernel (``gaussian`` | ``lucy``)."""

    cell_size: float = F.DEFAULT_CELL_SIZE
    cg_width: float = F.DEFAULT_CG_WIDTH
    kernel: str = "gaussian"

    def check(self) -> None:
        """ValueError naming the option when one is out of range."""
        for option, value in (("--cell-size", self.cell_size), ("--cg-width", self.cg_width)):
            if not math.isfinite(value):
                raise ValueError(f"{option} = {value}: must be a finite number (mean diameters)")
        if not self.cell_size > 0:
            raise ValueError(f"--cell-size = {self.cell_size}: must be > 0 (mean diameters)")
        if not self.cg_width > 0:
            raise ValueError(f"--cg-width = {self.cg_width}: must be > 0 (mean diameters)")
        if self.kernel not in F.KERNELS:
            raise ValueError(f"--kernel = {self.kernel!r}: allowed {', '.join(F.KERNELS)}")


    def check_specimen(self, width_d: float, height_d: float) -> None:
        """UsageError naming the option when the cells or the coarse-graining width do not fit the
        specimen (``width_d`` x ``height_d``, mean diameters): larger than its smaller side, or a
        grid of more than MAX_GRID_POINTS points (the memory the fields would take)."""
        side = min(width_d, height_d)
        for option, value in (("--cell-size", self.cell_size), ("--cg-width", self.cg_width)):
            if value > side:
                raise UsageError(f"{option} = {value:g}: larger than the specimen's smaller side ({side:.3g} mean "
                                 f"diameters)")
        cells = (width_d / self.cell_size) * (height_d / self.cell_size)
        nodes = (width_d / self.cg_width * F.CG_NODES_PER_WIDTH + 1) * (height_d / self.cg_width * F.CG_NODES_PER_WIDTH + 1)
        for option, value, count in (("--cell-size", self.cell_size, cells), ("--cg-width", self.cg_width, nodes)):
            if count > MAX_GRID_POINTS:
                raise UsageError(f"{option} = {value:g}: {count:.3g} grid points over a {width_d:.3g} x {height_d:.3g} "
                                 f"diameter specimen, more than {MAX_GRID_POINTS:,}; give a larger value")


#: the most cells or coarse-graining nodes one report computes: each node holds a few dozen float64
#: fields, so this bounds the report's memory to about a gigabyte
MAX_GRID_POINTS = 2_000_000


@dataclass
class Analysis:
    """Everything the figures and the summary need; pieces missing in a partial run are None."""

    frames: RunFrames
    options: Options
    mean_diameter: float | None = None
    bounds: tuple | None = None
    cells: dict | None = None          # cell_fields of the end frame over the load
    cell_grid: F.Grid | None = None
    cg: dict | None = None             # cg_fields of the end frame over the load
    cg_grid: F.Grid | None = None
    band: dict = field(default_factory=dict)
    history: list = field(default_factory=list)   # per snapshot: eps_y, step_count, cells, grid
    in_band: np.ndarray | None = None  # [ny, nx] bool, cells whose centre is in the band


def no_band(reason: str) -> dict:
    """The ``shear_band`` of a run that has no load to look at: detected None, with the reason."""
    return {**B.empty_result(), "detected": None, "count": None, "reason": reason}


def _no_load(fr: RunFrames) -> dict:
    """The band of a run without the load's two states, with the reason."""
    return no_band("no load stage state in the run" if fr.end is None else
                   "no end checkpoint of the stage before load")


def _load_fields(fr: RunFrames, start: Frame, end: Frame, opt: Options, a: Analysis) -> None:
    mask = fr.specimen(end)
    p = end.particles
    d = F.mean_diameter(p.radius[mask])
    bounds = F.specimen_bounds(p.positions[mask], p.radius[mask], end.platens)
    width = opt.cg_width * d
    opt.check_specimen((bounds[1] - bounds[0]) / d, (bounds[3] - bounds[2]) / d)
    a.mean_diameter, a.bounds = d, bounds
    a.cell_grid = F.cell_grid(bounds, opt.cell_size * d)
    a.cells = F.cell_fields(a.cell_grid, p, end.walls, end.contacts, end.thickness, mask,
                            reference=start.particles.positions, reference_theta=start.particles.theta)
    a.cg_grid = F.node_grid(bounds, width / F.CG_NODES_PER_WIDTH)
    a.cg = F.cg_fields(a.cg_grid, p, end.walls, end.contacts, end.thickness, mask,
                       reference=start.particles.positions, reference_theta=start.particles.theta,
                       kind=opt.kernel, width=width)
    a.band = B.detect(a.cg_grid, a.cg["shear"], a.cg["inside"], d, width)
    a.band["field"] = (f"coarse-grained max shear strain (Biot, lambda_1 - lambda_2) over the load ({opt.kernel}, "
                       f"w = {opt.cg_width:g} d)")


def band_membership(grid: F.Grid, band: dict) -> np.ndarray:
    """[ny, nx] bool: cells whose centre lies within half a thickness of any detected band's
    centre segment (between its end points along the line)."""
    cx, cy = grid.centres()
    X, Y = np.meshgrid(cx, cy)
    out = np.zeros(X.shape, dtype=bool)
    for b in band.get("bands", []):
        a = np.radians(b["direction_deg"])
        (x0, y0), (x1, y1) = b["line"]
        s = -np.sin(a) * (X - x0) + np.cos(a) * (Y - y0)
        t = np.cos(a) * (X - x0) + np.sin(a) * (Y - y0)
        out |= (np.abs(s) <= 0.5 * b["thickness_m"]) & (t >= 0) & (t <= math.hypot(x1 - x0, y1 - y0))
    return out


def analyse(run_dir: Path, options: Options | None = None, frames: RunFrames | None = None) -> Analysis:
    """Local fields, shear band and cell history of the run in ``run_dir`` (what exists)."""
    opt = options or Options()
    opt.check()
    fr = frames if frames is not None else load_frames(run_dir)
    a = Analysis(fr, opt)
    if fr.start is None or fr.end is None:
        a.band = _no_load(fr)
        return a
    _load_fields(fr, fr.start, fr.end, opt, a)
    a.in_band = band_membership(a.cell_grid, a.band)
    mask = fr.specimen(fr.start)
    for s in fr.snapshots:
        # the same cells (nx x ny) over the snapshot's own specimen: a cell follows the specimen's
        # box as it shortens and bulges, so no cell takes in outside void as the boundary moves
        p = s.particles
        grid = F.cell_grid_like(a.cell_grid, F.specimen_bounds(p.positions[mask], p.radius[mask], s.platens))
        cf = F.cell_fields(grid, p, s.walls, s.contacts, s.thickness, mask, reference=fr.start.particles.positions)
        a.history.append({"eps_y": s.eps_y, "step_count": s.step_count, "cells": cf, "grid": grid})
    return a


def end_analysis(run_dir: Path, options: Options | None = None) -> Analysis:
    """The fields and shear band over the load of the run in ``run_dir`` (no snapshots, no cell
    history); its ``band`` says why there is none in a run without the load's states."""
    opt = options or Options()
    fr = load_frames(run_dir, snapshots=False)
    a = Analysis(fr, opt)
    if fr.start is None or fr.end is None:
        a.band = _no_load(fr)
        return a
    _load_fields(fr, fr.start, fr.end, opt, a)
    return a


def band_from_run(run_dir: Path, options: Options | None = None) -> dict:
    """The ``shear_band`` section of the summary for the run in ``run_dir`` (no cell history)."""
    return end_analysis(run_dir, options).band
