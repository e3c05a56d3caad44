"""Property-based tests of the options dataclasses: every field with valid and invalid values.

Each test builds one options class from 1000 generated field sets, most with one or more bad fields (a
wrong type, a bool or a string for a number, a float for an integer, a value out of range), and checks that
the build either succeeds or raises InvalidInputError naming a bad field (see fuzz_inputs).
"""

import math

import fuzz_inputs as fz
import numpy as np
from fuzz_inputs import FUZZ, Arg, calls, check_call, either, values
from hypothesis import given

from rrc_opt.clock import WorkCosts
from rrc_opt.control.controller import ControlOptions, ObjectReference
from rrc_opt.control.options import EpisodeOptions
from rrc_opt.grasp.sampler import GraspOptions
from rrc_opt.model.mujoco_scene import SceneOptions
from rrc_opt.model.observation import FilterOptions, ObservationModel
from rrc_opt.model.perturb import FAULT_KINDS, Fault, Randomisation
from rrc_opt.model.platform import PLATFORMS
from rrc_opt.planning import MODES, REGRASP, PlanOptions
from rrc_opt.traj.optimize import MAX_KNOTS, OptOptions
from rrc_opt.traj.rrt import MAX_NODES, MAX_SHORTCUTS, PLANNERS, RRTOptions
from rrc_opt.traj.timing import MAX_GRID_POINTS, PROFILES, TimingOptions


def positive(high=10.0, cap=None):
    """A number > 0."""
    return fz.number(0.0, high, low_open=True, cap=cap)


def share():
    """A number in (0, 1]."""
    return fz.number(0.0, 1.0, low_open=True, cap=1.0)


def fraction():
    """A number in [0, 1]."""
    return fz.number(0.0, 1.0, cap=1.0)


def check_options(cls, args):
    """Build ``cls`` from the generated fields; a built one keeps the good values given."""
    failed, opts = check_call(cls, args)
    if not failed:
        assert isinstance(opts, cls)
        for name, (value, _) in args.items():
            got = getattr(opts, name)
            if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_)):
                assert got == value and type(got) in (int, float), (name, value, got)


FRACTIONS = Arg(lambda rng: tuple(rng.uniform(1e-3, 1.0) for _ in range(rng.randrange(4))),
                values([[0.5], (0.0,), (1.5,), (math.nan,), ("0.5",), (True,), 0.5, None, (0.5, -0.1)]))


@FUZZ
@given(args=calls({}, {
    "budget": positive(5.0), "grasp_share": share(), "max_attempts": fz.integer(1, 20),
    "tolerance_min": fz.number(0.0, 0.05, low_open=True),
    "tolerance_max": Arg(fz.number(0.05, 1.0).good, positive().bad),
    "seed": fz.integer(0, 2**31), "rrt": fz.instance_of(values([RRTOptions()])),
    "grasp": fz.instance_of(values([GraspOptions()])), "mode": fz.choice(MODES),
    "optimize": fz.instance_of(values([OptOptions()])),
    "timing": fz.optional(fz.instance_of(values([TimingOptions()]))),
    "time_raw": fz.flag(), "regrasp": fz.choice(REGRASP), "regrasp_after": share(), "via_fractions": FRACTIONS,
    "via_lift": fz.number(0.0, 0.05, cap=0.05), "clock": fz.choice(("work", "wall"))}))
def test_plan_options(args):
    check_options(PlanOptions, args)


def test_plan_options_rejects_the_examples_of_the_requirements():
    for bad in ({"budget": True}, {"seed": 1.5}, {"max_attempts": 2.0}):
        failed, exc = check_call(PlanOptions, {k: (v, True) for k, v in bad.items()})
        assert failed and repr(next(iter(bad.values()))) in str(exc)
    failed, exc = check_call(RRTOptions, {"goal_bias": ("x", True)})
    assert failed and "'x'" in str(exc) and "[0, 1]" in str(exc)


@FUZZ
@given(args=calls({}, {
    "planner": fz.choice(PLANNERS), "step_position": positive(0.1), "step_rotation": positive(1.0),
    "goal_bias": fraction(), "edge_resolution": positive(0.1), "max_joint_step": positive(1.0),
    "max_nodes": fz.integer(1, 5000, cap=MAX_NODES), "budget": positive(5.0),
    "n_shortcuts": fz.integer(0, 100, cap=MAX_SHORTCUTS)}))
def test_rrt_options(args):
    check_options(RRTOptions, args)


@FUZZ
@given(args=calls({}, {
    "n_random": fz.integer(0, 50, cap=10_000), "edge_margin": fz.optional(fz.number(0.0, 0.01)),
    "use_heuristics": fz.flag(), "allow_partial": fz.flag(), "pinch_offset": fz.optional(fz.number(0.0, 0.01)),
    "partial_penalty": fz.number(0.0, 10.0),
    "floor_tolerance": fz.number(0.0, 0.01), "require_force_closure": fz.flag(), "defer_heavy": fz.flag(),
    "max_hold_force": fz.optional(positive(10.0)), "hold_normal_force": fz.number(0.0, 5.0),
    "max_hold_torque": fz.optional(positive(1.0)), "budget": positive(5.0), "max_batches": fz.integer(0, 100),
    "n_pool": fz.integer(0, 500, cap=10_000)}))
def test_grasp_options(args):
    check_options(GraspOptions, args)


@FUZZ
@given(args=calls({}, {
    "knot_spacing": positive(0.1), "min_knots": fz.integer(3, 16),
    "max_knots": Arg(fz.integer(16, 64).good, fz.integer(3, 64, cap=MAX_KNOTS).bad),  # (not below min_knots)
    "trust_region": positive(1.0), "max_joint_step": positive(1.0), "w_length": fz.number(0.0, 10.0),
    "w_goal": fz.number(0.0, 1e3), "max_iter": fz.integer(1, 500), "max_time": positive(5.0),
    "clearance": fz.number(0.0, 0.01), "clearance_points": fz.integer(0, 10, cap=100),
    "floor_clearance": fz.number(0.0, 0.01), "floor_ramp": fz.integer(1, 10)}))
def test_opt_options(args):
    check_options(OptOptions, args)


@FUZZ
@given(args=calls({}, {
    "velocity_limit": positive(10.0, cap=10.0), "acceleration_limit": positive(100.0),
    "torque_margin": fz.number(0.0, 0.3, low_open=True, cap=0.396, high_open=True),
    "object_acceleration_limit": positive(10.0), "grid_points": fz.integer(2, 500, cap=MAX_GRID_POINTS),
    "use_torque": fz.flag(), "profile": fz.choice(PROFILES), "grasp_force": fz.optional(fz.number(0.0, 5.0)),
    "wrench_force_cap": fz.optional(positive(5.0)), "wrench_margin": fz.number(0.0, 1.0),
    "object_angular_acceleration_limit": fz.optional(positive(50.0))}))
def test_timing_options(args):
    check_options(TimingOptions, args)


GAINS = ("kp", "kd", "min_normal_force", "max_tip_force", "kp_pos", "kd_pos", "kp_rot", "kd_rot")


@FUZZ
@given(args=calls({}, {**{name: fz.number(0.0, 100.0) for name in GAINS},
                       "friction": fz.optional(positive(2.0)), "force_control": fz.flag()}))
def test_control_options(args):
    check_options(ControlOptions, args)


OBJECT_SWITCH = Arg(values([True, False, np.True_, (), ("cube",), ("cube", "cuboid"), ("cuboid",)]),
                    values([["cube"], "cube", ("sphere",), (1,), None, 1, 0.0, ("Cube",)]))


@FUZZ
@given(args=calls({}, {
    **{name: positive(10.0) for name in ("duration", "approach_time", "grasp_ramp", "drop_distance",
                                         "settle_time")},
    "tip_max_shift": fz.optional(positive(1.0)),
    **{name: fz.number(0.0, 1.0) for name in ("approach_clearance", "approach_lift", "tip_period", "carry_height",
                                           "centre_carry_height", "tip_max_rotation", "contact_settle",
                                           "direct_tolerance", "place_adjust_time", "place_tolerance")},
    "control_period": positive(0.02, cap=1.0),
    "plan": fz.instance_of(values([PlanOptions()])), "control": fz.instance_of(values([ControlOptions()])),
    "scene": fz.instance_of(values([SceneOptions()])),
    "motion_timing": fz.optional(fz.instance_of(values([TimingOptions()]))),
    "timed_moves": OBJECT_SWITCH, "direct_first": OBJECT_SWITCH,
    "centre_radius": fz.optional(fz.number(0.0, 0.2)),
    "direct_budget": fz.optional(positive(2.0)), "align_tolerance": fz.optional(fz.number(0.0, 1.0)),
    "tip_gain": fraction(), "tip_rotation_gain": fraction(), "max_plans": fz.integer(1, 20),
    "max_preliminary": fz.integer(0, 10), "count_planning_time": fz.flag(),
    "home_between_steps": fz.flag(), "plan_during_release": fz.flag(), "approach_while_planning": fz.flag(),
    "place_level": fz.flag(), "approach_in_one": fz.flag(),
    "retry_cost": fz.optional(positive(100.0)), "stall_time": positive(10.0),
    "platform": fz.choice(PLATFORMS),
    "observation": Arg(either(values(["exact", "cube", "cuboid", "tracker"]), values([ObservationModel()])),
                       values(["camera", "Cube", None, 1, True, ObservationModel, FilterOptions()])),
    "noise_seed": fz.optional(fz.integer(0, 2**31)), "min_pose_confidence": fraction(),
    "randomise": Arg(values([None, True, False, Randomisation(), {"mass": (0.9, 1.1)}, {"size": [0.0, 0.001]}]),
                     values([1, "yes", {"mass": (1.1, 0.9)}, {"weight": (1, 2)}, {"friction": (-1.0, 1.0)},
                             {"mass": 1.0}])),
    "faults": Arg(values([(), [], (Fault("knock", 1.0),), [{"kind": "drop", "time": 2.0, "size": 0.1}]]),
                  values([Fault("knock", 1.0), "knock", ({"kind": "knock"},), ({"kind": "push", "time": 1.0},),
                          [{"kind": "block", "time": 1.0, "finger": 3}], None, ({"time": 1.0},)])),
    "stop_at": Arg(either(values([None, "plan", "episode over"]), fz.text), values([1, b"plan", True, ["plan"]]))}))
def test_episode_options(args):
    check_options(EpisodeOptions, args)


@FUZZ
@given(args=calls({}, {
    "camera_rate": fz.number(0.0, 100.0, cap=1000.0), "camera_delay": fz.number(0.0, 0.5),
    **{name: fz.number(0.0, 0.01) for name in ("position_noise", "joint_position_noise", "joint_velocity_noise",
                                              "torque_noise")},
    "orientation_noise": fz.number(0.0, 0.5, cap=math.pi), "roll_noise": fz.number(0.0, 0.5, cap=math.pi),
    "miss_probability": fraction(), "flip_probability": fraction(), "noise_in_pd": fz.flag(),
    "filter": fz.instance_of(values([FilterOptions()]))}))
def test_observation_model(args):
    check_options(ObservationModel, args)


@FUZZ
@given(args=calls({}, {
    "moving_gain": share(), "max_average": fz.integer(1, 100), "rest_position": positive(0.01),
    "rest_angle": positive(0.5), "jump_position": positive(0.1), "jump_angle": positive(1.0),
    "min_confidence": fraction(), "confidence_decay": fraction(), "floor_height": fz.number(0.0, 0.01),
    "floor_tilt": fz.number(0.0, 0.5)}))
def test_filter_options(args):
    check_options(FilterOptions, args)


@FUZZ
@given(args=calls({"kind": fz.choice(FAULT_KINDS), "time": fz.number(0.0, 120.0)}, {
    "duration": fz.number(0.0, 5.0), "size": fz.number(0.0, 2.0), "finger": fz.integer(0, 2, cap=2)}))
def test_fault(args):
    check_options(Fault, args)


def _range(low, high):
    """A (low, high) pair within [low, high]; bad: reversed pairs, wrong lengths, junk inside."""
    def good(rng):
        a, b = sorted(rng.uniform(low, high) for _ in range(2))
        return (a, b) if rng.random() < 0.7 else [a, b]

    def bad(rng):
        a, b = sorted(rng.uniform(low, high) for _ in range(2))
        return rng.choice([(b + 1.0, a), (a,), (a, b, b), (math.nan, b), ("0.9", b), a, None, (True, b)])

    return Arg(good, bad)


@FUZZ
@given(args=calls({}, {"mass": _range(0.5, 1.5), "friction": _range(0.5, 1.5), "size": _range(-0.001, 0.001),
                       "torque_gain": _range(0.8, 1.2), "joint_damping": _range(0.1, 3.0)}))
def test_randomisation(args):
    failed, r = check_call(Randomisation, args)
    if not failed:
        world = r.sample(np.random.default_rng(0))
        assert all(getattr(r, k)[0] <= v <= getattr(r, k)[1] for k, v in world.items())


@FUZZ
@given(args=calls({}, {name: fz.number(0.0, 1e-3) for name in (
    "pose_check", "rrt_step", "rrt_node", "ik_point", "candidate", "closure", "collision", "hold_force",
    "opt_iteration", "timing_point", "plan")}))
def test_work_costs(args):
    check_options(WorkCosts, args)


@FUZZ
@given(args=calls({"pose": Arg(fz.inside, fz.NOT_A_POSE)}, {"velocity": fz.vector((6,), -1.0, 1.0),
                                                      "acceleration": fz.vector((3,), -10.0, 10.0)}))
def test_object_reference(args):
    failed, ref = check_call(ObjectReference, args)
    assert failed or (ref.velocity.shape == (6,) and ref.acceleration.shape == (3,))
