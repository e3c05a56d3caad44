"""Randomised physics and injected faults: what they change, that the scene comes back as built, and that an
episode whose loop fails still ends with a result."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rrc_opt import InvalidInputError, Pose
from rrc_opt.control import EpisodeOptions, plan_and_execute
from rrc_opt.evaluation import EpisodeSpec, episode_problem, run_episode
from rrc_opt.model.mujoco_scene import build_scene
from rrc_opt.model.perturb import Fault, FaultyPlatform, Randomisation, apply_physics
from rrc_opt.planning import Planner, PlanOptions

Q0 = np.tile([0.0, 0.9, -1.7], 3)


def _physics(scene):
    m = scene.model
    return [a.copy() for a in (m.body_mass, m.body_inertia, m.geom_friction, m.geom_size, m.geom_rbound,
                               m.actuator_gear, m.actuator_gainprm, m.actuator_biasprm,
                               m.actuator_forcerange, m.dof_damping)]


def test_randomised_physics_is_within_its_ranges_and_restored_exactly():
    scene = build_scene("cube")
    before = _physics(scene)
    r = Randomisation()
    a, b = r.sample(np.random.default_rng(3)), r.sample(np.random.default_rng(3))
    assert a == b and a != r.sample(np.random.default_rng(4))
    for name, value in a.items():
        low, high = getattr(r, name)
        assert low <= value <= high
    apply_physics(scene, a)
    m = scene.model
    body, geom = m.body("object").id, m.geom("object").id
    assert m.body_mass[body] == pytest.approx(before[0][body] * a["mass"])
    assert m.geom_friction[geom, 0] == pytest.approx(before[2][geom, 0] * a["friction"])
    assert np.allclose(m.geom_size[geom], before[3][geom] + a["size"] / 2)
    assert scene.torque_gain == pytest.approx(a["torque_gain"])
    assert np.allclose(m.dof_damping[scene.qvel_adr], before[-1][scene.qvel_adr] * a["joint_damping"])
    assert m.dof_damping[scene._obj_vadr] == before[-1][scene._obj_vadr]  # the object's untouched
    apply_physics(scene, None)
    assert all(np.array_equal(x, y) for x, y in zip(_physics(scene), before))


@pytest.mark.parametrize("gain", [0.9, 1.1])
def test_a_torque_gain_scales_the_torque_and_keeps_the_pd_set_point(gain):
    import mujoco

    scene = build_scene("cube")
    kp, kd = 10.0, 0.1
    scene.set_pd_gains(kp, kd)
    q = Q0 + np.linspace(-0.2, 0.2, 9)
    dq = np.linspace(0.5, -0.5, 9)

    def torques(ctrl):
        scene.reset(q, dq)
        scene.set_torques_unchecked(ctrl)
        mujoco.mj_forward(scene.model, scene.data)
        return scene.data.qfrc_actuator[scene.qvel_adr].copy()

    small = kp * (q + 0.01) + kd * dq + 0.01  # a commanded torque of 0.11 N m on every joint
    at_rest = kp * q + kd * dq  # the set point where the joints are: nothing commanded
    large = kp * q + kd * dq + 5.0  # beyond the limit
    nominal = [torques(c) for c in (small, at_rest, large)]
    apply_physics(scene, {"torque_gain": gain})
    assert scene.pd_gains == pytest.approx((kp, kd))
    scaled = [torques(c) for c in (small, at_rest, large)]
    assert np.allclose(nominal[0], 0.11) and np.allclose(scaled[0], gain * 0.11)
    assert np.allclose(nominal[1], 0.0, atol=1e-12) and np.allclose(scaled[1], 0.0, atol=1e-12)
    assert np.allclose(nominal[2], scene.torque_limit) and np.allclose(scaled[2], gain * scene.torque_limit)
    apply_physics(scene, None)
    assert scene.torque_gain == 1.0 and scene.pd_gains == pytest.approx((kp, kd))
    scene.set_pd_gains(0.0, 0.0)


def _run(platform, steps):
    rows = np.empty((steps, 7))
    platform.advance(steps, None, rows)
    return rows


@pytest.mark.parametrize("kind", ["knock", "drop"])
def test_a_knock_or_a_drop_changes_the_objects_velocity_at_its_step(kind):
    scene = build_scene("cube")
    sim = FaultyPlatform(scene, (Fault(kind, time=0.05, size=0.4),))
    sim.reset(Q0, None, Pose([0.03, 0.0, 0.15]))  # in the air: falling, no contact yet
    sim.set_torques_unchecked(np.zeros(9))
    _run(sim, 49)
    v0 = scene.object_velocity()
    _run(sim, 1)
    dv = scene.object_velocity() - v0
    g = scene.model.opt.gravity * scene.timestep
    if kind == "knock":
        assert np.allclose(dv[:2], [0.4, 0.0], atol=1e-9)  # away from the centre (the object is at +x)
        R = scene.object_pose().rotation
        assert (R @ dv[3:])[2] == pytest.approx(4.0, abs=1e-6)  # a turn about the vertical
    else:
        assert dv[2] - g[2] == pytest.approx(-0.4, abs=1e-6)


def test_a_blocked_finger_stays_where_it_was_and_moves_again_after():
    scene = build_scene("cube")
    sim = FaultyPlatform(scene, (Fault("block", time=0.1, duration=0.2, finger=1),))
    sim.reset(Q0)
    sim.set_torques_unchecked(np.full(9, 0.2))  # every motor pushes
    _run(sim, 100)
    held = scene.joint_positions()[3:6].copy()
    _run(sim, 150)
    q = scene.joint_positions()
    assert np.array_equal(q[3:6], held) and not np.allclose(q[:3], Q0[:3])
    _run(sim, 100)
    assert not np.allclose(scene.joint_positions()[3:6], held)


def test_bad_perturbations_are_refused():
    for bad in (dict(kind="sneeze", time=1.0), dict(kind="block", time=1.0, finger=3),
                dict(kind="knock", time=-1.0)):
        with pytest.raises(InvalidInputError):
            Fault(**bad)
    with pytest.raises(InvalidInputError):
        Fault.of({"kind": "knock", "when": 1.0})
    for bad in (dict(mass=(1.2, 0.8)), dict(friction=(0.0, 1.0)), dict(size=3.0)):
        with pytest.raises(InvalidInputError):
            Randomisation(**bad)
    with pytest.raises(InvalidInputError):
        EpisodeOptions(faults=[{"kind": "knock"}])  # no time
    state, goal = episode_problem("cube", 1, 0)
    with pytest.raises(InvalidInputError, match="camera"):
        plan_and_execute(state, goal, options=EpisodeOptions(duration=0.1, faults=[Fault("blackout", 0.0)]))
    assert EpisodeOptions(randomise=True).randomise == Randomisation()
    assert EpisodeOptions(faults=[{"kind": "knock", "time": 1.0}]).faults == (Fault("knock", 1.0),)


def test_a_perturbed_episode_is_deterministic_and_leaves_the_scene_as_built():
    scene = build_scene("cube")
    before = _physics(scene)
    state, goal = episode_problem("cube", 2, 1)
    options = EpisodeOptions(duration=4.0, plan=PlanOptions(seed=1), observation="tracker", randomise=True,
                             faults=(Fault("knock", 3.0), Fault("blackout", 1.0, duration=0.5)))
    a = plan_and_execute(state, goal, options=options, platform=scene)
    assert all(np.array_equal(x, y) for x, y in zip(_physics(scene), before))
    b = plan_and_execute(state, goal, options=options, platform=scene)
    assert a.reward == b.reward and a.events == b.events and a.status == "ok"
    c = plan_and_execute(state, goal, options=dataclasses.replace(options, noise_seed=9), platform=scene)
    assert c.reward != a.reward


def test_a_loop_that_fails_mid_episode_holds_still_and_says_so(monkeypatch):
    real = Planner.plan
    calls = []

    def fail_second(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("solver exploded")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Planner, "plan", fail_second)
    # Cube level 4, seed 0: its first plan leads to an align step and a second plan.
    row = run_episode(EpisodeSpec("cube", 4, 0, duration=6.0))
    assert len(calls) >= 2
    assert row["status"] == "loop_error" and "solver exploded" in row["error"]
    assert row["steps"] == 6000 and np.isfinite(row["reward"]) and row["reward"] < 0


def test_after_a_drop_the_grip_gets_firmer_and_holds_a_slippery_heavy_cube():
    """A cube 20 % heavier and 26 % more slippery than its model, on motors 7 % weak, slips out of the nominal
    grip again and again; from the second drop on the controller assumes 0.8 times the friction and holds it."""
    world = Randomisation(mass=(1.2, 1.2), friction=(0.74, 0.74), size=(0.0, 0.0), torque_gain=(0.93, 0.93),
                          joint_damping=(1.0, 1.0))
    state, goal = episode_problem("cube", 2, 16)
    base = EpisodeOptions(duration=30.0, plan=PlanOptions(seed=16), randomise=world)
    firm = plan_and_execute(state, goal, options=base)
    grips = [e for _, e in firm.events if e.startswith("firmer grip")]
    steps = ["0.400", "0.320", "0.300"]  # 0.5 * 0.8, * 0.8 again, then 0.6 * 0.5 at the least
    assert 2 <= firm.drops <= 3 and grips == [f"firmer grip: friction {m} assumed" for m in steps[: firm.drops - 1]]
    assert firm.final_cost <= 0.02
    nominal = plan_and_execute(state, goal, options=dataclasses.replace(base, duration=15.0, drop_friction_factor=1.0))
    assert nominal.drops >= 3 and not any(e.startswith("firmer grip") for _, e in nominal.events)
