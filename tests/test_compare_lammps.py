"""scripts/compare_lammps.py (issue 20): the biax half on a tiny scene, and, where LAMMPS is
installed, a short trajectory against LAMMPS with a tolerance taken from rounding."""

from __future__ import annotations

import shutil

import numpy as np
import pytest


@pytest.fixture(scope="module")
def cl(script):
    return script("compare_lammps")


@pytest.fixture(scope="module")
def scene(cl):
    return cl.make_packing(60, seed=3)


def test_biax_half_writes_both_codes_files_and_the_tables(cl, tmp_path, capsys):
    out = tmp_path / "cmp"
    assert cl.main(["--no-lammps", "--out", str(out), "--particles", "60", "--steps", "10",
                    "--compress-steps", "40", "--replicas", "1"]) == 0
    text = capsys.readouterr().out
    assert "only the biax half runs" in text
    scene = np.loadtxt(out / "scene.csv", delimiter=",", skiprows=1)
    assert scene.shape == (60, 3) and np.all(scene[:, 2] > 0)
    for folder in ("trajectory", "compression-0", "compression-1"):
        data = (out / folder / "scene.data").read_text()
        assert "60 atoms" in data and "Atoms # sphere" in data and "Velocities" in data
        deck = (out / folder / "in.compare").read_text()
        for needle in ("gran/hooke/history", "nve/sphere disc", "density/disc", "wall/gran/region", "enforce2d"):
            assert needle in deck
    # the data file holds the scene exactly (17 digits): diameter 2 r, x, y
    rows = [ln.split() for ln in (out / "trajectory" / "scene.data").read_text().split("Atoms # sphere")[1]
            .split("Velocities")[0].strip().splitlines()]
    atoms = np.array(rows, dtype=np.float64)
    assert np.array_equal(atoms[:, 2], 2.0 * scene[:, 2]) and np.array_equal(atoms[:, 4:6], scene[:, :2])
    # table (a): one row per report step (1, 10) for each comparison biax can make alone
    lines = [ln for ln in text.splitlines() if ln.startswith("| biax")]
    floor = [ln for ln in lines if "rounding floor" in ln]
    contrast = [ln for ln in lines if "defaults vs LAMMPS conventions" in ln]
    assert [ln.split("|")[2].strip() for ln in floor] == ["1", "10"] and len(contrast) == 2
    assert all(len(ln.split("|")) == 7 for ln in floor + contrast)
    # table (b): the three biax variants at four strains, mean and standard deviation of 2 runs
    comp = [ln for ln in text.splitlines() if ln.startswith("| biax (")]
    assert len(comp) == 3 and all(ln.count("±") == 4 for ln in comp)
    assert np.load(out / "biax_walls.npy").shape == (11, 4, 2)


def test_the_initial_velocity_gives_leapfrog_positions(cl, scene):
    """LAMMPS's velocity Verlet from v(0) = a(0) dt / 2 reaches x(1) = x(0) + a(0) dt^2, which is
    biax's first leapfrog step from rest: checked on biax's own first step."""
    pos, radius, box = scene
    a0 = cl.initial_accelerations(pos, radius, box)
    sim = cl.biax_simulation(pos, radius, box, cl.LAMMPS_CONVENTIONS)
    sim.run(1)
    v_half = 0.5 * cl.DT * a0 + 0.5 * cl.DT * a0  # what LAMMPS's first half kick adds to v(0)
    assert np.array_equal(sim.particles.velocities, cl.DT * a0)
    assert np.allclose(sim.particles.positions, pos + cl.DT * v_half, rtol=0.0, atol=4 * np.spacing(pos).max())


@pytest.mark.skipif(shutil.which("lmp") is None, reason="LAMMPS (lmp) is not installed")
def test_short_trajectory_matches_lammps_to_rounding(cl, scene, tmp_path):
    """10 steps of the 60-disk frictional box, biax with LAMMPS's conventions and its shear
    projection (done by the script).  Tolerance from rounding: biax against itself with every
    coordinate moved by one ulp gives the floor, how far rounding alone takes the trajectory in
    10 steps; LAMMPS, whose sums round differently at every step, must be within 100 times that
    floor (positions and wall forces).  biax's defaults differ by far more, so the test tells
    the conventions apart."""
    pos, radius, box = scene
    steps, report = 10, (1, 10)
    run = lambda x, opts, project: cl.biax_trajectory(x, radius, box, opts, steps, report=report, project=project)
    mine, f_mine, _ = run(pos, cl.LAMMPS_CONVENTIONS, True)
    floor, f_floor, _ = run(cl.ulp_perturbed(pos), cl.LAMMPS_CONVENTIONS, True)
    defaults, _, _ = run(pos, cl.BIAX_DEFAULTS, False)
    theirs, f_theirs, _ = cl.lammps_trajectory("lmp", tmp_path, pos, radius, box, steps)
    dist = lambda a, b: float(np.abs(a - b).max())
    ulp = float(np.spacing(np.abs(pos).max()))
    tol = 100.0 * max(dist(mine[steps], floor[steps]), ulp)
    assert dist(mine[1], theirs[1]) <= 4 * ulp
    assert dist(mine[steps], theirs[steps]) <= tol
    assert dist(mine[steps], defaults[steps]) > 100.0 * tol
    rel = lambda f, g: float(np.abs(f[steps] - g[steps]).max() / np.abs(f[steps]).max())
    assert rel(f_mine, f_theirs) <= 100.0 * max(rel(f_mine, f_floor), np.finfo(float).eps)
