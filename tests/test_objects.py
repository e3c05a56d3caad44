import numpy as np
import pytest

from rrc_opt import CUBE, CUBOID, InvalidInputError, ObjectSpec
from rrc_opt.model.objects import get_object


def test_specs():
    np.testing.assert_allclose(CUBE.size, [0.065] * 3)
    assert CUBE.mass == 0.094 and CUBOID.mass == 0.016
    np.testing.assert_allclose(CUBOID.size, [0.02, 0.08, 0.02])
    assert CUBE.friction == 0.5
    # Box inertia about the centre: m (b^2 + c^2) / 12.
    assert CUBOID.inertia[0, 0] == pytest.approx(0.016 * (0.08**2 + 0.02**2) / 12)
    assert CUBOID.inertia[1, 1] == pytest.approx(0.016 * (0.02**2 + 0.02**2) / 12)


@pytest.mark.parametrize("obj", [CUBE, CUBOID], ids=["cube", "cuboid"])
def test_surface_samples_lie_on_faces(obj):
    rng = np.random.default_rng(0)
    margin = 0.005
    pts, normals, faces = obj.sample_surface(2000, rng, margin=margin)
    h = obj.half_size
    for p, n, f in zip(pts, normals, faces):
        axis = int(np.argmax(np.abs(n)))
        assert p[axis] == pytest.approx(np.sign(n[axis]) * h[axis])
        others = [a for a in range(3) if a != axis]
        assert np.all(np.abs(p[others]) <= h[others] - margin + 1e-12)
        np.testing.assert_allclose(n, obj.face_normals[f])
    # Uniform over area: the face fractions follow the usable face areas.
    counts = np.bincount(faces, minlength=6) / len(faces)
    ext = [[obj.size[a] - 2 * margin for a in range(3) if a != ax] for ax in (0, 0, 1, 1, 2, 2)]
    area = np.array([e[0] * e[1] for e in ext])
    np.testing.assert_allclose(counts, area / area.sum(), atol=0.04)


def test_project_to_surface():
    pts = np.array([[0.001, 0.002, 0.03], [0.05, 0.0, 0.0], [-0.02, 0.0301, 0.0]])
    proj, normals = CUBE.project_to_surface(pts)
    np.testing.assert_allclose(proj[0], [0.001, 0.002, 0.0325])
    np.testing.assert_allclose(normals[0], [0, 0, 1])
    np.testing.assert_allclose(proj[1], [0.0325, 0.0, 0.0])
    np.testing.assert_allclose(normals[2], [0, 1, 0])


def test_bad_object_input():
    with pytest.raises(InvalidInputError):
        ObjectSpec("x", np.array([0.1, -0.1, 0.1]), 0.1)
    with pytest.raises(InvalidInputError):
        ObjectSpec("x", np.array([0.1, 0.1, 0.1]), 0.0)
    with pytest.raises(InvalidInputError):
        ObjectSpec("x", np.array([0.1, 0.1, 0.1]), 0.1, friction=-1)
    with pytest.raises(InvalidInputError):
        get_object("sphere")
    with pytest.raises(InvalidInputError):
        CUBOID.sample_surface(10, np.random.default_rng(0), margin=0.05)
    with pytest.raises(InvalidInputError):
        CUBE.sample_surface(10, 0)
