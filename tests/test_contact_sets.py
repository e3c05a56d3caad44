"""Tests of rrc_opt.grasp.contact_sets: the predefined and axis contact sets, and the two-contact pinch test,
against SciPy linear programmes (tests/verify.py)."""

import numpy as np
from verify import box_distance, force_closure_lp, squeeze_lp

from rrc_opt import CUBE, CUBOID
from rrc_opt.grasp.contact_sets import axis_contacts, heuristic_contacts, pinch_holds


def test_pinch_holds_agrees_with_a_squeeze_lp():
    """On random contact pairs (opposite and adjacent faces): a pinch the library accepts can squeeze the
    object inside a pyramid circumscribing the cone, and one it rejects cannot inside an inscribed one."""
    rng = np.random.default_rng(5)
    disagree = 0
    for obj in (CUBE, CUBOID):
        for _ in range(400):
            pts, outward, _ = obj.sample_surface(2, rng, 0.002)
            ok = pinch_holds(pts[0], -outward[0], pts[1], -outward[1], obj.friction)
            if ok:
                assert squeeze_lp(pts, -outward, obj.friction, circumscribed=True)
            else:
                disagree += squeeze_lp(pts, -outward, obj.friction, n_edges=64, circumscribed=False)
    assert disagree == 0


def test_pinch_holds_needs_a_line_near_the_centre():
    p_a, p_b = np.array([0.0325, 0.01, 0.0]), np.array([-0.0325, 0.01, 0.0])
    n_a, n_b = np.array([-1.0, 0, 0]), np.array([1.0, 0, 0])
    assert pinch_holds(p_a, n_a, p_b, n_b, 0.5)
    assert pinch_holds(p_a, n_a, p_b, n_b, 0.5, max_offset=0.01 + 1e-12)
    assert not pinch_holds(p_a, n_a, p_b, n_b, 0.5, max_offset=0.0099)
    assert not pinch_holds(p_a, n_a, p_a, n_b, 0.5)  # one point
    assert not pinch_holds(p_a, -n_a, p_b, n_b, 0.5)  # pulling, not pushing


def test_axis_contacts_pinch_on_the_surface():
    rng = np.random.default_rng(6)
    for obj in (CUBE, CUBOID):
        centres = obj.face_centers
        for _ in range(200):
            axis = rng.normal(size=3)
            sets = axis_contacts(obj, axis, 0.004)
            assert len(sets) == 4
            for pts, inward in sets:
                np.testing.assert_allclose(box_distance(pts, np.zeros(3), [0, 0, 0, 1.0], obj.half_size), 0, atol=1e-12)
                assert np.all(np.abs(pts[:2]) <= obj.half_size + 1e-12)
                # The two axis contacts are the same in every set (checked by one LP below) ...
                np.testing.assert_array_equal(pts[:2], sets[0][0][:2])
                np.testing.assert_array_equal(inward[:2], sets[0][1][:2])
            assert squeeze_lp(sets[0][0][:2], sets[0][1][:2], obj.friction, circumscribed=False)
            # ... and the third contacts are the centres of the four other faces.
            thirds = np.array([pts[2] for pts, _ in sets])
            others = [c for c in centres if not any(np.allclose(c, p) for p in (sets[0][0][0], sets[0][0][1]))
                      and abs(c @ sets[0][1][0]) < 1e-12]
            assert len(others) == 4
            for c in others:
                assert np.any(np.all(np.isclose(thirds, c, atol=1e-15), axis=1))
            # Within the friction cone the pinch line is the axis itself.
            u = axis / np.linalg.norm(axis)
            d = sets[0][0][0] - sets[0][0][1]
            cos_normal = abs(d @ sets[0][1][0]) / np.linalg.norm(d)
            inner = np.all(np.abs(sets[0][0][0]) < obj.half_size - 0.004)
            if cos_normal > 1 / np.sqrt(1 + (0.9 * obj.friction) ** 2) + 1e-9 and inner:
                assert abs(abs(d @ u) / np.linalg.norm(d) - 1) < 1e-9
    assert axis_contacts(CUBE, np.zeros(3), 0.004) == []


def test_heuristic_sets_are_on_the_surface_and_in_force_closure():
    for obj in (CUBE, CUBOID):
        sets = heuristic_contacts(obj)
        assert len(sets) == (12 if obj is CUBE else 4)
        for pts, inward in sets:
            proj, outward = obj.project_to_surface(pts)
            np.testing.assert_allclose(proj, pts, atol=1e-12)
            np.testing.assert_allclose(outward, -inward)
            assert force_closure_lp(pts, inward, obj.friction)


def test_sampler_module_exports_the_contact_sets():
    from rrc_opt.grasp import sampler

    assert sampler.heuristic_contacts is heuristic_contacts and sampler.axis_contacts is axis_contacts
    assert sampler.pinch_holds is pinch_holds
