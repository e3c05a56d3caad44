"""Trajectories: object-pose paths, their optimisation and their time parametrisation.

- :mod:`~rrc_opt.traj.rrt`: RRT searches over object poses that keep a grasp feasible, and shortcutting;
- :mod:`~rrc_opt.traj.optimize`: contact-preserving trajectory optimisation (CasADi + IPOPT), with the
  symbolic kinematics of :mod:`~rrc_opt.traj.symbolic`;
- :mod:`~rrc_opt.traj.timing`: time parametrisation of a waypoint path (options, result, dispatch), by
  TOPPRA (:mod:`~rrc_opt.traj.toppra_backend`) or the minimum-jerk law (:mod:`~rrc_opt.traj.smooth`),
  into a :class:`~rrc_opt.traj.trajectory.Trajectory`.
"""
