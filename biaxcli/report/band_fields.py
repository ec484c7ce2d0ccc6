"""Planted shear-strain fields: known bands on a log-normal strain noise field (physics only, no I/O).

The model the band detector (:mod:`biaxcli.report.band`) is tested and tuned on, so that its
thresholds come from fields whose answer is known, not from real runs' outcomes.  The field is
the coarse-grained maximum shear strain on a node grid like the report's (spacing w / 2 for a
kernel width w; by default a 50 w x 90 w specimen, :func:`grid`):

* noise: ``BACKGROUND * exp(LOG_SD * z)``, log-normal, where z is white Gaussian noise smoothed by
  a Gaussian of sd ``CORRELATION_WIDTHS`` w and rescaled to unit sd (:func:`smooth_noise`);
* each planted band (:class:`Planted`): a Gaussian profile across its centre line of FWHM
  ``THICKNESS_WIDTHS`` w (or its own thickness), times its amplitude, times its own log-normal
  scatter ``exp(BAND_LOG_SD * z' - BAND_LOG_SD**2 / 2)`` (mean 1), added to the noise; a half-band
  or a segment ends in a tanh taper of 2 w (half its amplitude at the end point).

Where the parameters come from: measured on the band study's runs (docs/shear-bands.md, the
directory /work/band-study/out: 5,201 disks, seeds 1-8, ``configs/shear-band.toml`` at the study
size; the measurement is described in docs/report.md, "Band detection").  Outside the bands (more
than 1.5 thicknesses from the band of the seven single-band runs and 6 nodes in from the edge)
the strain is log-normal, median 0.009-0.019 (``BACKGROUND`` 0.012) and sd of its log 0.74-0.81
(``LOG_SD`` 0.78; one run with branches: 1.35); the autocorrelation of its log falls to 1/2 at
2 w, that of white noise smoothed by a Gaussian of sd 1.2 w (``CORRELATION_WIDTHS``).  Inside a
band (its central half-thickness, the middle 60 % of its length) the strain has a median of
0.8-1.1 (planted amplitude 1 is a real band's) and sd of its log 0.25-0.48 (``BAND_LOG_SD``
0.35); the bands are 10-14 d thick (``THICKNESS_WIDTHS`` 10, with w = d).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from biaxcli.report import band as B
from biaxcli.report import fields as F

BACKGROUND = 0.012          # median strain outside the bands
LOG_SD = 0.78               # sd of its log
BAND_LOG_SD = 0.35          # sd of the log of a band's own scatter
CORRELATION_WIDTHS = 1.2    # sd of the Gaussian that smooths white noise into the noise (kernel widths)
THICKNESS_WIDTHS = 10.0     # planted bands' FWHM (kernel widths)
TAPER_WIDTHS = 2.0          # the tanh taper of a half-band's or a segment's end (kernel widths)
NX, NY = 101, 181           # nodes of the default grid: a 50 w x 90 w specimen at spacing w / 2


class Planted(NamedTuple):
    """One planted band: ``direction`` (deg from +x), ``amplitude`` (strain at its centre line,
    before its scatter), ``point`` (x, y) m on its centre line; ``half``: None (the whole line),
    +1 / -1 (only where t > 0 / t < 0 along the direction from ``point``: a half-band ending
    there); ``thickness`` m (FWHM; None: ``THICKNESS_WIDTHS`` w); ``length`` m (a segment of that
    length centred on ``point``; None: not cut).  A plain tuple in this order serves as well."""
    direction: float
    amplitude: float
    point: tuple
    half: int | None = None
    thickness: float | None = None
    length: float | None = None


def grid(width: float = 1e-3, nx: int = NX, ny: int = NY) -> F.Grid:
    """The node grid (spacing ``width`` / 2, m) of an nx x ny field from the origin."""
    return F.Grid(0.0, 0.0, 0.5 * width, 0.5 * width, nx, ny)


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], spacing: float, correlation: float) -> np.ndarray:
    """[ny, nx] Gaussian noise of mean 0 and unit sd: white noise smoothed by a Gaussian of sd
    ``correlation`` m on nodes ``spacing`` m apart (FFT, periodic)."""
    ny, nx = shape
    white = rng.standard_normal((ny, nx))
    ky = np.fft.fftfreq(ny, spacing)[:, None]
    kx = np.fft.fftfreq(nx, spacing)[None, :]
    f = np.real(np.fft.ifft2(np.fft.fft2(white) * np.exp(-2 * (math.pi * correlation) ** 2 * (kx ** 2 + ky ** 2))))
    return (f - f.mean()) / f.std()


def field(bands, seed: int = 0, amplitude: float = 1.0, width: float = 1e-3, nodes: F.Grid | None = None) -> np.ndarray:
    """[ny, nx] shear strain on ``nodes`` (default :func:`grid` of ``width``): the noise of the
    module docstring plus each band of ``bands`` (:class:`Planted` or tuples in its order), its
    amplitude times ``amplitude``.  The random numbers are drawn in a fixed order (the noise,
    then one scatter field per band, whatever its amplitude), so a band of amplitude 0 leaves
    the others' draws unchanged: the same noise with and without a band."""
    g0 = grid(width) if nodes is None else nodes
    h = g0.dx
    rng = np.random.default_rng(seed)
    xs, ys = g0.nodes()
    X, Y = np.meshgrid(xs, ys)
    corr = CORRELATION_WIDTHS * width
    taper = TAPER_WIDTHS * width
    g = BACKGROUND * np.exp(LOG_SD * smooth_noise(rng, X.shape, h, corr))
    for b in bands:
        b = Planted(*b)
        a = math.radians(b.direction)
        px, py = b.point
        s = -math.sin(a) * (X - px) + math.cos(a) * (Y - py)
        t = math.cos(a) * (X - px) + math.sin(a) * (Y - py)
        on = np.ones(X.shape) if b.half is None else 0.5 * (1 + np.tanh(b.half * t / taper))
        if b.length is not None:
            on = on * 0.25 * (1 + np.tanh((t + 0.5 * b.length) / taper)) * (1 + np.tanh((0.5 * b.length - t) / taper))
        sd = (THICKNESS_WIDTHS * width if b.thickness is None else b.thickness) / 2.3548
        scatter = np.exp(BAND_LOG_SD * smooth_noise(rng, X.shape, h, corr) - 0.5 * BAND_LOG_SD ** 2)
        g += amplitude * b.amplitude * on * np.exp(-0.5 * (s / sd) ** 2) * scatter
    return g


def detect(g: np.ndarray, width: float = 1e-3, nodes: F.Grid | None = None) -> dict:
    """:func:`biaxcli.report.band.detect` on a planted field ``g`` (every node inside the
    specimen, kernel width and mean diameter ``width`` m)."""
    g0 = grid(width) if nodes is None else nodes
    return B.detect(g0, g, np.ones(g.shape, dtype=bool), width, width)


def angle_error(found_deg: float, planted_deg: float) -> float:
    """|found - planted| (deg) of two line directions, modulo 180."""
    return abs((found_deg - planted_deg + 90.0) % 180.0 - 90.0)


def nearest(found: dict, direction: float) -> dict | None:
    """The band of :func:`detect`'s result nearest in direction to ``direction`` (deg); None when
    none was found."""
    return min(found["bands"], key=lambda b: angle_error(b["direction_deg"], direction), default=None)
