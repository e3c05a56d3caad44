"""Tests of rrc_opt.grasp.cones: friction pyramid edges, grasp matrix, primitive wrenches.

The edges are checked against their definition (normal component, length,
spacing, winding), the grasp matrix and the primitive wrenches against sums
and cross products written here.
"""

from __future__ import annotations

import numpy as np
import pytest
from force_refs import MU, good_grasp, ref_wrenches, sample_contacts

from rrc_opt.errors import InvalidInputError
from rrc_opt.grasp import friction_cone_edges, grasp_matrix, primitive_wrenches
from rrc_opt.model.objects import CUBE


@pytest.mark.parametrize("n_edges", [3, 4, 6, 8])
def test_friction_cone_edges_lie_on_the_cone(n_edges):
    rng = np.random.default_rng(1)
    normals = rng.normal(size=(50, 3)) * rng.uniform(0.1, 5.0, size=(50, 1))  # not unit on purpose
    E = friction_cone_edges(normals, 0.7, n_edges)
    assert E.shape == (50, n_edges, 3)
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    # Unit normal component, tangential part of length mu: the edges lie on the cone surface.
    np.testing.assert_allclose(np.einsum("kmi,ki->km", E, n), 1.0, atol=1e-12)
    tang = E - n[:, None, :]
    np.testing.assert_allclose(np.linalg.norm(tang, axis=2), 0.7, atol=1e-12)
    # Evenly spaced around the normal.
    cosines = np.einsum("kmi,kmi->km", tang, np.roll(tang, -1, axis=1)) / 0.49
    np.testing.assert_allclose(cosines, np.cos(2 * np.pi / n_edges), atol=1e-12)
    # Same winding for every contact: (t_j x t_j+1) along +n.
    assert np.all(np.einsum("kmi,ki->km", np.cross(tang, np.roll(tang, -1, axis=1)), n) > 0)


def test_friction_cone_edges_small_and_large_batches_agree():
    # few contacts go through a plain-float path, many through numpy
    rng = np.random.default_rng(5)
    normals = rng.normal(size=(40, 3))
    normals[:4] = [[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0, -1.0, 0]]
    np.testing.assert_allclose(friction_cone_edges(normals[:3], MU), friction_cone_edges(normals, MU)[:3], atol=1e-15)
    np.testing.assert_allclose(friction_cone_edges(normals[3:9], MU), friction_cone_edges(normals, MU)[3:9], atol=1e-15)


def test_friction_cone_edges_axis_aligned_for_face_normals():
    E = friction_cone_edges(-CUBE.face_normals, MU, 4)
    for face in range(6):
        tang = E[face] + CUBE.face_normals[face]
        # each tangential part is +-mu along one coordinate axis
        assert np.all(np.sort(np.abs(tang), axis=1)[:, :2] == 0.0)
        np.testing.assert_allclose(np.abs(tang).max(axis=1), MU)


def test_grasp_matrix_maps_forces_to_scaled_wrench():
    rng = np.random.default_rng(2)
    for k in (1, 2, 3, 5):
        p = rng.uniform(-0.05, 0.05, size=(k, 3))
        f = rng.normal(size=(k, 3))
        scale = 0.0325
        G = grasp_matrix(p, scale)
        assert G.shape == (6, 3 * k)
        w = G @ f.ravel()
        np.testing.assert_allclose(w[:3], f.sum(axis=0), atol=1e-12)
        np.testing.assert_allclose(w[3:] * scale, np.cross(p, f).sum(axis=0), atol=1e-12)


def test_primitive_wrenches_match_reference():
    rng = np.random.default_rng(3)
    p, n = sample_contacts(CUBE, 3, rng)
    np.testing.assert_allclose(primitive_wrenches(p, n, MU, 4, 0.04), ref_wrenches(p, n, MU, 4, 0.04), atol=1e-12)


def test_cones_bad_input():
    p, _ = good_grasp()
    with pytest.raises(InvalidInputError, match="scale"):
        grasp_matrix(p, -1.0)
    with pytest.raises(InvalidInputError, match=r"normals\[1\]"):
        friction_cone_edges([[0, 0, 1.0], [0, 0, 0]], MU)
