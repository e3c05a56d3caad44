"""Tests of rrc_opt.model.capsules: capsule distances, the capsule fit and the URDF link meshes."""

import numpy as np
import pytest

from rrc_opt.model.capsules import LINKS, Capsule, fit_capsule, link_meshes


def dense_distance(capsule, points, n=20001):
    """Distance of points to the capsule surface by the nearest of n points along its segment (independent of
    the closed form; exact to half a step)."""
    seg = capsule.a + np.linspace(0.0, 1.0, n)[:, None] * (capsule.b - capsule.a)
    return np.array([np.min(np.linalg.norm(seg - p, axis=1)) for p in points]) - capsule.radius


def test_capsule_distance_against_dense_sampling():
    rng = np.random.default_rng(0)
    for _ in range(20):
        c = Capsule(rng.normal(size=3) * 0.05, rng.normal(size=3) * 0.05, rng.uniform(0.001, 0.02))
        points = rng.normal(size=(50, 3)) * 0.06
        step = np.linalg.norm(c.b - c.a) / 20000
        np.testing.assert_allclose(c.distance(points), dense_distance(c, points), atol=step / 2 + 1e-15)
    # A degenerate capsule is a ball.
    ball = Capsule(np.ones(3), np.ones(3), 0.5)
    np.testing.assert_allclose(ball.distance(np.array([[1.0, 1.0, 3.0], [1.0, 1.0, 1.0]])), [1.5, -0.5])


def test_fit_contains_every_vertex_and_touches_it():
    rng = np.random.default_rng(1)
    for _ in range(20):
        # Points in a random thin cylinder, and a few blobs.
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        pts = np.outer(rng.uniform(-0.05, 0.05, 300), axis) + rng.normal(scale=0.005, size=(300, 3))
        cap = fit_capsule(pts)
        d = cap.distance(pts)
        assert d.max() <= 1e-12  # every point inside
        assert d.max() >= -1e-12  # and the radius as small as that allows: one point on the surface
        # Along the principal axis.
        u = (cap.b - cap.a) / np.linalg.norm(cap.b - cap.a)
        assert abs(u @ axis) > 0.99
    blob = rng.normal(size=(100, 3)) * [0.01, 0.01, 0.01]
    assert fit_capsule(blob).distance(blob).max() <= 1e-12


def test_link_meshes_are_copies_of_the_urdf_meshes(robot):
    meshes = link_meshes(robot)
    assert set(meshes) == set(LINKS)
    for link, V in meshes.items():
        assert V.ndim == 2 and V.shape[1] == 3 and len(V) > 50, link
        assert np.all(np.isfinite(V))
    meshes["tip"][:] = 0.0
    assert np.any(link_meshes(robot)["tip"] != 0.0)  # the cached meshes are not the caller's
    # Each link's capsule holds its mesh.
    for link in LINKS:
        V = link_meshes(robot)[link]
        assert fit_capsule(V).distance(V).max() <= 1e-12, link


@pytest.mark.parametrize("link", ["upper", "middle", "lower"])
def test_long_links_fit_long_capsules(robot, link):
    """The upper, middle and lower links are bars: their capsules are several radii long."""
    cap = fit_capsule(link_meshes(robot)[link])
    assert np.linalg.norm(cap.b - cap.a) > 3 * cap.radius > 0.06


def test_tip_capsule_is_the_fingertip_sphere(robot):
    cap = fit_capsule(link_meshes(robot)["tip"])
    assert cap.radius == pytest.approx(0.01, abs=2e-5)  # the 1 cm fingertip sphere
