"""Tests of rrc_opt.model.wall: the arena wall profile against the wall mesh, and its closed-form capsule test."""

import coal
import numpy as np
import pytest

from rrc_opt.model.trifinger import package_dir
from rrc_opt.model.wall import WallProfile, sample_triangles


@pytest.fixture(scope="module")
def wall():
    return WallProfile.load()


@pytest.fixture(scope="module")
def mesh():
    """Vertices and triangles of the package's wall mesh, read here with Coal."""
    m = coal.MeshLoader().load(str(package_dir() / "meshes" / "high_table_boundary.stl"))
    return np.asarray(m.vertices()), np.array([[m.tri_indices(i)[j] for j in range(3)] for i in range(m.num_tris)])


def test_profile_is_loaded_once_and_ordered(wall):
    assert WallProfile.load() is wall
    assert wall.heights[0] == 0.0 and np.all(np.diff(wall.heights) > 0)
    assert len(wall.radii) == len(wall.heights) and wall.r_min == min(wall.radii)
    assert wall.top == pytest.approx(0.175, abs=1e-3)
    assert wall.radius_at(-0.01) == wall.radii[0]  # below the floor: the bottom tier
    assert wall.radius_at(wall.top + 1e-9) == np.inf
    assert wall.radius_at(0.01) == pytest.approx(0.195, abs=0.004)
    assert wall.radius_at(0.17) > 0.25  # the wall widens towards its top


def test_sample_triangles_covers_each_triangle_on_a_grid():
    V = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.004, 0.0]])
    P = sample_triangles(V, np.array([[0, 1, 2]]), 0.002)
    np.testing.assert_array_equal(P[:3], V)  # the vertices first
    # Longest edge 1.08 cm at steps <= 2 mm: 6 steps per edge, (6 + 1)(6 + 2)/2 barycentric points.
    assert len(P) == 3 + 28
    assert np.all(P[:, 0] >= 0) and np.all(P[:, 1] >= 0) and np.all(P[:, 0] / 0.01 + P[:, 1] / 0.004 <= 1 + 1e-12)
    gaps = np.sort(np.unique(np.round(P[3:, 0], 12)))
    assert np.max(np.diff(gaps)) <= 0.002


def test_wall_profile_contains_wall_mesh(wall, mesh):
    """Every point of the wall mesh (sampled finer than the profile was built) lies outside the free space."""
    V, T = mesh
    P = sample_triangles(V, T, 0.0014)  # finer than the profile's 2 mm
    r = np.hypot(P[:, 0], P[:, 1])
    tier = np.clip(np.searchsorted(wall.heights, P[:, 2], side="right") - 1, 0, None)
    R = np.where(P[:, 2] > wall.top, np.inf, np.asarray(wall.radii)[tier])
    for i in range(0, len(P), max(1, len(P) // 5000)):  # the vectorised lookup is radius_at
        assert wall.radius_at(P[i, 2]) == R[i]
    assert np.all(r >= R - 1e-9)


def test_cone_lies_below_every_tier(wall):
    z = np.array(wall.heights)
    upper = np.append(z[1:], wall.top)
    for lo, hi, radius in zip(z, upper, wall.radii):
        for h in (lo, hi):
            assert wall.cone_offset + wall.cone_slope * h <= radius + 1e-12
    assert wall.cone_slope > 0 and wall.cone_gain == pytest.approx(np.hypot(1.0, wall.cone_slope))


def test_wall_penetration_against_sampling(wall):
    """The closed-form wall test never reports clear when a sampled point of the capsule is in the wall."""
    rng = np.random.default_rng(12345)
    hits = 0
    for _ in range(3000):
        c = np.append(rng.uniform(-0.25, 0.25, 2), rng.uniform(-0.02, 0.22))
        a = c + rng.normal(0, 0.05, 3)
        radius = rng.uniform(0.005, 0.03)
        pen = wall.penetration(tuple(c), tuple(a), radius)
        t = np.linspace(0, 1, 60)[:, None]
        seg = c + t * (a - c)
        # Points of the capsule: around the segment in its meridian plane (outward and up/down), on the surface.
        radial = seg[:, :2] / np.maximum(np.linalg.norm(seg[:, :2], axis=1, keepdims=True), 1e-12)
        samples = [np.column_stack([seg[:, :2] + radius * np.cos(phi) * radial, seg[:, 2] + radius * np.sin(phi)])
                   for phi in np.linspace(-np.pi / 2, np.pi / 2, 7)]
        P = np.concatenate(samples)
        inside_wall = (P[:, 2] <= wall.top) & (P[:, 2] >= 0) & (
            np.hypot(P[:, 0], P[:, 1]) > np.array([wall.radius_at(z) for z in P[:, 2]]) + 1e-9
        )
        if inside_wall.any():
            hits += 1
            assert pen > 0
    assert hits > 100  # the check is exercised
    assert wall.penetration((0.0, 0.0, 0.3), (0.1, 0.0, 0.4), 0.01) == -np.inf  # above the wall
    assert wall.penetration((0.0, 0.0, 0.05), (0.05, 0.0, 0.05), 0.01) < 0  # near the centre
