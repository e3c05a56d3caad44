import casadi as ca
import numpy as np
from scipy.spatial.transform import Rotation

from rrc_opt.geometry import quat_to_matrix
from rrc_opt.traj.symbolic import fingertip_function, rotation_expr


def test_symbolic_fk_equals_pinocchio(robot, rng):
    f = fingertip_function(robot)
    q = ca.SX.sym("q", 9)
    jac = ca.Function("J", [q], [ca.jacobian(f(q), q)])
    for qv in rng.uniform(robot.lower, robot.upper, size=(200, 9)):
        tips = np.asarray(f(qv)).reshape(3, 3)
        np.testing.assert_allclose(tips, robot.fingertip_positions(qv), atol=1e-12)
        J = np.asarray(jac(qv)).reshape(3, 3, 9)
        np.testing.assert_allclose(J, robot.fingertip_jacobians(qv), atol=1e-12)


def test_function_is_cached(robot):
    assert fingertip_function(robot) is fingertip_function(robot)


def test_rotation_expr(rng):
    x = ca.SX.sym("x", 4)
    f = ca.Function("R", [x], [rotation_expr(x)])
    for q in Rotation.random(20, random_state=rng).as_quat():
        np.testing.assert_allclose(np.asarray(f(q)), quat_to_matrix(q), atol=1e-15)
        np.testing.assert_allclose(np.asarray(f(q)), Rotation.from_quat(q).as_matrix(), atol=1e-12)
