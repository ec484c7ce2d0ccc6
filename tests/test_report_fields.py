"""Known answers of the report's local fields and band detection (biaxcli.report.fields, .band,
.summary's formulas) on synthetic assemblies built here: an affine displacement gives a uniform
strain field, a planted band is found at its angle and thickness, the local stresses average to
the global Love-Weber stress."""

from __future__ import annotations

import math

import numpy as np
import pytest

from biaxcli.engine import Particles, Simulation, Walls
from biaxcli.report import band as B
from biaxcli.report import fields as F
from biaxcli.report import fields as F_  # F is a deformation gradient in the finite-strain tests
from biaxcli.report import summary as S
from biaxcli.report.data import touching_contacts

R = 1.0e-3  # m, nominal radius
D = 2.0 * R


def random_assembly(nx=30, ny=60, seed=3, jitter=0.15):
    """Disks on a jittered square lattice of spacing D (radii 0.8-1.2 R): positions only, no
    contacts.  Returns (Particles, no-contact Contacts, Walls)."""
    rng = np.random.default_rng(seed)
    ij = np.array([(i, j) for j in range(ny) for i in range(nx)], dtype=float)
    xy = (ij + 0.5) * D + rng.normal(0.0, jitter * D, ij.shape)
    radius = R * (0.8 + 0.4 * rng.random(len(xy)))
    p = Particles.from_arrays(xy, radius, density=2630.0, kn=1e8, ks=1e8, mu=0.5)
    empty = np.zeros(0, dtype=np.int32)
    c = touching_contacts(p.n, 0, empty, empty, np.zeros((0, 2)), np.zeros(0), np.zeros(0), empty, empty,
                          np.zeros((0, 2)), np.zeros(0))
    return p, c, Walls()


def displaced(p: Particles, u: np.ndarray) -> Particles:
    q = p.copy()
    q.positions = p.positions + u
    return q


def strain_field(p: Particles, q: Particles, c, w, width=D, kind="gaussian"):
    grid = F.node_grid(F.specimen_bounds(q.positions, q.radius), 0.5 * width)
    return grid, F.cg_fields(grid, q, w, c, 1.0, reference=p.positions, reference_theta=p.theta, kind=kind,
                             width=width)


# -- uniform strain ---------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", F.KERNELS)
def test_affine_displacement_gives_the_uniform_strain(kind):
    """u = G (X - X_c): the best-fit gradient is exact in every cell and at every coarse-grained
    node inside the specimen, so the strain field is uniform and equal to sym(G)."""
    p, c, w = random_assembly()
    G = np.array([[0.004, 0.003], [-0.001, -0.012]])
    u = (p.positions - p.positions.mean(axis=0)) @ G.T
    q = displaced(p, u)
    grid, cg = strain_field(p, q, c, w, kind=kind)
    inside = cg["inside"]
    assert inside.mean() > 0.8
    assert np.max(np.abs(cg["gradient"][inside] - G)) < 1e-9
    Fd = np.eye(2) + G
    lam = np.linalg.svd(Fd, compute_uv=False)  # principal stretches
    assert np.allclose(cg["shear"][inside], lam[0] - lam[1], rtol=1e-7)
    assert np.allclose(cg["volumetric"][inside], np.linalg.det(Fd) - 1.0, rtol=1e-7)
    cells = F.cell_fields(F.cell_grid(F.specimen_bounds(q.positions, q.radius), 4 * D), q, w, c, 1.0,
                          reference=p.positions)
    ok = cells["count"] >= 3
    assert ok.all()
    assert np.max(np.abs(cells["gradient"][ok] - G)) < 1e-9


# -- finite strain: known answers ------------------------------------------------------------------
def rotation(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


@pytest.mark.parametrize("F, volumetric, shear, angle", [
    (np.array([[1.0, 1.0], [0.0, 1.0]]), 0.0, 1.0, None),                 # simple shear, gamma = 1
    (rotation(60.0), 0.0, 0.0, 60.0),                                     # a rigid rotation by 60 deg
    (math.sqrt(1.05) * np.eye(2), 0.05, 0.0, 0.0),                        # uniform dilation by 5 % (area)
    (rotation(60.0) @ np.array([[1.0, 1.0], [0.0, 1.0]]), 0.0, 1.0, None),  # simple shear, then rotated
])
def test_finite_strain_known_answers(F, volumetric, shear, angle):
    """det F - 1 and the Biot shear lambda_1 - lambda_2: simple shear gamma = 1 gives volumetric 0
    and shear 1; a rigid rotation gives every strain 0 (and its angle); a uniform dilation of the
    area by 5 % gives det F - 1 = 0.05; a rotation after a strain does not change the strain."""
    m = F_.strain_measures(F - np.eye(2))
    assert m["volumetric"] == pytest.approx(volumetric, abs=1e-12)
    assert m["shear"] == pytest.approx(shear, abs=1e-12)
    lam = np.linalg.svd(F, compute_uv=False)
    assert np.linalg.eigvalsh(m["strain"]) == pytest.approx(np.sort(lam) - 1.0, abs=1e-12)
    if angle is not None:
        assert math.degrees(m["rotation_angle"]) == pytest.approx(angle, abs=1e-9)
    if shear == 0.0:
        assert np.max(np.abs(m["strain"] - (lam[0] - 1.0) * np.eye(2))) < 1e-12


@pytest.mark.parametrize("F, volumetric, shear", [(np.array([[1.0, 1.0], [0.0, 1.0]]), 0.0, 1.0),
                                                  (rotation(60.0), 0.0, 0.0),
                                                  (math.sqrt(1.05) * np.eye(2), 0.05, 0.0)])
def test_finite_strain_fields_of_a_large_affine_deformation(F, volumetric, shear):
    """The same answers from the coarse-grained fields and the cells of an assembly deformed by F
    (the small-strain trace tr sym G would read -1 for the 60 deg rotation and 0.0494 for the
    dilation)."""
    p, c, w = random_assembly(nx=20, ny=20)
    X = p.positions - p.positions.mean(axis=0)
    q = displaced(p, X @ (F - np.eye(2)).T)
    grid, cg = strain_field(p, q, c, w)
    inside = cg["inside"]
    assert np.allclose(cg["volumetric"][inside], volumetric, atol=1e-9)
    assert np.allclose(cg["shear"][inside], shear, atol=1e-9)
    cells = F_.cell_fields(F_.cell_grid(F_.specimen_bounds(q.positions, q.radius), 4 * D), q, w, c, 1.0,
                           reference=p.positions)
    ok = cells["count"] >= 3
    assert np.allclose(cells["volumetric"][ok], volumetric, atol=1e-9)
    assert np.allclose(cells["shear"][ok], shear, atol=1e-9)


def test_noisy_uniform_strain_is_uniform_within_tolerance_and_has_no_band():
    """Non-affine fluctuations of 2 % of the mean displacement step between neighbours: the
    coarse-grained shear strain stays within 15 % of the imposed one at 95 % of the nodes, and no
    band is detected (a valid answer)."""
    p, c, w = random_assembly(seed=5)
    G = np.array([[0.004, 0.0], [0.0, -0.01]])
    rng = np.random.default_rng(8)
    u = (p.positions - p.positions.mean(axis=0)) @ G.T + rng.normal(0.0, 2e-4 * D, p.positions.shape)
    q = displaced(p, u)
    grid, cg = strain_field(p, q, c, w)
    inside = cg["inside"]
    rel = np.abs(cg["shear"][inside] / 0.014 - 1.0)
    assert np.percentile(rel, 95) < 0.15
    found = B.detect(grid, cg["shear"], inside, D, D)
    assert found["detected"] is False and found["count"] == 0 and found["inclination_deg"] is None


# -- planted band -------------------------------------------------------------------------------------
def planted(p: Particles, direction_deg: float, thickness: float, offset: float = 0.0, step: float = 0.12 * D,
            seed: int = 4):
    """Particles on the far side of a line (direction ``direction_deg`` from +x through the
    assembly's centre shifted by ``offset`` along its normal) displaced by ``step`` along the
    line; across a strip of ``thickness`` the displacement ramps linearly (a band of simple shear
    step / thickness); small random fluctuations everywhere."""
    a = math.radians(direction_deg)
    t, n = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    centre = 0.5 * (p.positions.min(axis=0) + p.positions.max(axis=0)) + offset * n
    s = (p.positions - centre) @ n
    ramp = np.clip(s / thickness + 0.5, 0.0, 1.0) if thickness > 0 else (s > 0).astype(float)
    rng = np.random.default_rng(seed)
    return step * ramp[:, None] * t[None, :] + rng.normal(0.0, 1e-3 * D, p.positions.shape)


@pytest.mark.parametrize("direction, thickness, offset", [(55.0, 6 * D, 0.0), (118.0, 8 * D, 3 * D),
                                                          (63.0, 5 * D, -4 * D)])
def test_planted_band_found_at_its_angle_thickness_and_place(direction, thickness, offset):
    p, c, w = random_assembly()
    q = displaced(p, planted(p, direction, thickness, offset))
    grid, cg = strain_field(p, q, c, w)
    found = B.detect(grid, cg["shear"], cg["inside"], D, D)
    assert found["detected"] is True and found["count"] == 1
    assert abs(found["direction_deg"] - direction) < 2.0
    assert found["inclination_deg"] == pytest.approx(direction if direction <= 90 else 180 - direction, abs=2.0)
    assert found["thickness_m"] == pytest.approx(thickness, rel=0.2)
    assert found["thickness_d"] == pytest.approx(thickness / D, rel=0.2)
    assert found["offset_m"] == pytest.approx(offset, abs=0.5 * D)
    # the centre point lies on the planted centre line
    a = math.radians(direction)
    centre = 0.5 * (p.positions.min(axis=0) + p.positions.max(axis=0))
    pt = np.array([found["position"]["x"], found["position"]["y"]])
    assert abs((pt - centre) @ np.array([-math.sin(a), math.cos(a)]) - offset) < 0.5 * D
    (x0, y0), (x1, y1) = found["line"]
    assert math.degrees(math.atan2(y1 - y0, x1 - x0)) % 180.0 == pytest.approx(found["direction_deg"], abs=1e-6)


def test_sharp_step_found_at_its_angle_with_the_kernel_resolution_as_thickness():
    """A plain step (zero thickness) reads as the kernel's own spread: about its FWHM, 2.35 w."""
    p, c, w = random_assembly(seed=11)
    q = displaced(p, planted(p, 58.0, 0.0))
    grid, cg = strain_field(p, q, c, w)
    found = B.detect(grid, cg["shear"], cg["inside"], D, D)
    assert found["detected"] and abs(found["direction_deg"] - 58.0) < 2.0
    assert 1.5 * D < found["thickness_m"] < 3.5 * D


def test_two_conjugate_bands_are_both_found():
    p, c, w = random_assembly(nx=50, ny=50, seed=2)
    u = planted(p, 55.0, 5 * D, seed=1) + planted(p, 125.0, 5 * D, seed=2)
    q = displaced(p, u)
    grid, cg = strain_field(p, q, c, w)
    found = B.detect(grid, cg["shear"], cg["inside"], D, D)
    assert found["count"] == 2
    assert sorted(round(b["direction_deg"]) for b in found["bands"]) == pytest.approx([55, 125], abs=2)


# -- local stresses against the global Love-Weber stress ------------------------------------------------
def packed_box(n_side=14, seed=1):
    """A squeezed hexagonal packing in four walls after a few steps (contact forces of every
    sign, not in equilibrium: the identities below hold for any forces)."""
    rng = np.random.default_rng(seed)
    xy = np.array([(i * D + (R if j % 2 else 0.0) + R, R + j * D * math.sqrt(3.0) / 2.0)
                   for j in range(2 * n_side) for i in range(n_side)])
    radius = R * (1.0 + 0.03 * (2.0 * rng.random(len(xy)) - 1.0))
    p = Particles.from_arrays(xy, radius, density=2630.0, kn=1e8, ks=1e8, mu=0.5)
    x1, y1 = (n_side + 0.5) * D, (2 * n_side - 1) * D * math.sqrt(3.0) / 2.0 + D
    w = Walls()
    for name, point, normal in (("bottom", (0, 1e-5), (0, 1)), ("top", (0, y1 - 1e-5), (0, -1)),
                                ("left", (1e-5, 0), (1, 0)), ("right", (x1 - 1e-5, 0), (-1, 0))):
        w.add(name, point, normal, kn=1e8, ks=1e8, mu=0.5)
    sim = Simulation(p, w)
    sim.run(3)
    return sim


def test_mean_of_cell_stresses_is_the_global_love_weber_stress():
    sim = packed_box()
    p = sim.particles
    assert np.count_nonzero(sim.contacts.fn > 0) > 300 and np.count_nonzero(sim.contacts.wall_fn > 0) > 20
    grid = F.cell_grid(F.specimen_bounds(p.positions, p.radius), 4 * D)
    assert grid.nx * grid.ny >= 12
    cells = F.cell_fields(grid, p, sim.walls, sim.contacts, sim.thickness, external=False)
    glob = sim.stress(grid.bounds)
    assert abs(glob[0, 0]) > 1e4
    # equal cells: the plain mean is the area-weighted mean
    assert np.allclose(cells["stress"].mean(axis=(0, 1)), glob, rtol=1e-10, atol=1e-9 * abs(glob).max())
    assert not np.allclose(cells["stress"][0, 0], glob, rtol=1e-2)  # the cells do differ
    assert cells["count"].sum() == p.n
    assert np.all((cells["porosity"] > 0.0) & (cells["porosity"] < 0.3))
    assert np.all(cells["coordination"] > 1.0)


@pytest.mark.parametrize("kind", F.KERNELS)
def test_coarse_grained_stress_integrates_to_the_global_love_weber_stress(kind):
    """The kernel integrates to 1, so the coarse-grained stress over a grid holding every arm with
    margin, times the node area, is the total Love-Weber sum (grid-quadrature error only)."""
    sim = packed_box(seed=4)
    p = sim.particles
    b = F.specimen_bounds(p.positions, p.radius)
    area = (b[1] - b[0]) * (b[3] - b[2])
    big = F.node_grid((b[0] - 5 * D, b[1] + 5 * D, b[2] - 5 * D, b[3] + 5 * D), 0.25 * D)
    cg = F.cg_fields(big, p, sim.walls, sim.contacts, sim.thickness, kind=kind, width=D, external=False)
    total = cg["stress"].sum(axis=(0, 1)) * big.dx * big.dy / area
    glob = sim.stress(b)
    assert np.allclose(total, glob, rtol=1e-4, atol=1e-4 * abs(glob).max())


def test_cell_porosity_of_a_square_lattice():
    """Disks of radius a/2 on a square lattice of spacing a cover pi/4 of every cell whose edges
    fall midway between lattice lines, wherever the disks' centres are."""
    a = D
    xy = np.array([(i * a, j * a) for j in range(12) for i in range(8)])
    p = Particles.from_arrays(xy, np.full(len(xy), 0.5 * a), density=1.0, kn=0.0, ks=0.0, mu=0.0)
    grid = F.cell_grid((0.5 * a, 6.5 * a, 0.5 * a, 10.5 * a), 2 * a)
    assert (grid.nx, grid.ny) == (3, 5)
    n = F.cell_porosity(grid, p.positions, p.radius)
    assert np.allclose(n, 1.0 - math.pi / 4.0, rtol=1e-3)


def test_membrane_force_counts_as_a_compressive_contact_on_the_outer_surface():
    """One disk pushed left by an external force F and held by the left wall: its stress is
    compressive, F (2 r) / (A t) with the two forces a diameter apart."""
    r, force = 1e-3, 50.0
    p = Particles.from_arrays([[r * 0.999, 0.0]], [r], density=2630.0, kn=1e8, ks=1e8, mu=0.0)
    p.external_force[0] = (-force, 0.0)
    w = Walls()
    w.add("left", (0.0, 0.0), (1.0, 0.0), kn=1e8)
    sim = Simulation(p, w)
    sim.run(1)
    c = sim.contacts
    assert c.wall_fn[0] > 0
    grid = F.Grid(-r, -r, 2 * r, 2 * r, 1, 1)
    cells = F.cell_fields(grid, p, w, c, 1.0)
    ov = r - p.positions[0, 0]
    expect = (force * r + c.wall_fn[0] * (r - 0.5 * ov)) / (4 * r * r)
    assert cells["stress"][0, 0, 0, 0] == pytest.approx(expect, rel=1e-9)
    no_ext = F.cell_fields(grid, p, w, c, 1.0, external=False)
    assert no_ext["stress"][0, 0, 0, 0] == pytest.approx(c.wall_fn[0] * (r - 0.5 * ov) / (4 * r * r), rel=1e-9)


# -- macro formulas ------------------------------------------------------------------------------------
def test_friction_dilatancy_and_secant_modulus_known_values():
    assert S.friction_angle(3e6, 1e6) == pytest.approx(30.0)
    t = np.linspace(0.0, 0.01, 50)
    # lateral expansion 3x the axial shortening: sin psi = (3 - 1) / (3 + 1) = 1/2, dilation
    psi = S.dilatancy_angles(eps_v=2.0 * t, eps_1=-t, eps_3=3.0 * t, window=5)
    assert np.allclose(psi, 30.0)
    psi_c = S.dilatancy_angles(eps_v=-0.5 * t, eps_1=-t, eps_3=0.5 * t, window=5)  # contraction
    assert np.allclose(psi_c, math.degrees(math.asin(-0.5 / 1.5)))
    q = np.minimum(5e8 * t, 2e6) + 1e5  # linear to the peak, then flat; offset q_0
    assert S.secant_modulus_50(-t, q) == pytest.approx(5e8, rel=1e-6)
    # a one-row spike on a plateau does not make the peak: the stresses are smoothed over 2 % of the rows
    n = 1000
    eps_y = -np.linspace(0.0, 0.015, n)
    q = np.minimum(2e9 * -eps_y, 1.5e6)
    q[700] = 3e6
    hist = {"deviatoric": q, "eps_y": eps_y, "eps_x": -0.5 * eps_y, "eps_v": 0.5 * eps_y, "sigma_x_applied": np.full(n, 1e6),
            "sigma_y_platen": 1e6 + q, "sigma_x_measured": np.full(n, 1.01e6)}
    m = S.macro(hist, 1e6)
    assert 1.5e6 <= m["deviatoric_max"] < 1.6e6
    assert m["phi_max_deg"] < S.friction_angle(2.6e6, 1e6)
    assert m["confining_stress_error_max"] == pytest.approx(0.01)
    assert np.array_equal(S.moving_average(q, 1), q)
    assert S.moving_average([1.0, 2.0, 3.0, 4.0], 3) == pytest.approx([1.5, 2.0, 3.0, 3.5])
    angles = S.band_angles(30.0, 10.0)
    assert angles == {"mohr_coulomb_deg": 60.0, "roscoe_deg": 50.0, "arthur_deg": 55.0}
    assert S.band_angles(None, None) == {"mohr_coulomb_deg": None, "roscoe_deg": None, "arthur_deg": None}
