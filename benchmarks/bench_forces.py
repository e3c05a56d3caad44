"""Benchmark of rrc_opt.grasp's closure and distribution: force-closure test, margin and wrench distribution.

Run:  .venv/bin/python benchmarks/bench_forces.py [--repeats 7] [--calls 200]

Times are medians over ``repeats`` runs of the mean time per call over ``calls``
calls (the minimum over the runs is shown too: on a shared machine it is the
figure least disturbed by other processes). Cases:

- closure test (``is_force_closure``): random 3-contact grasps of the cube
  (about 12 % in closure, the planner's workload), and closure grasps only.
  The test is an NNLS cone test plus an SVD: no QP object, so cold = warm.
- margin (``force_closure_margin``) of closure grasps: the t* LP through
  qpsolvers (ProxQP), warm-started from the closure certificate; it keeps no
  solver state between calls.
- wrench distribution (``WrenchDistributor.solve``, 3 contacts, min normal
  force 0.1 N): "control loop" = a slowly rotating grasp with a slowly varying
  wrench (consecutive problems close, as at 1 kHz), warm = one distributor
  reused, cold = ``warm_start=False`` (a new QP object every call); "random" =
  unrelated closure grasps and wrenches, one distributor reused; "infeasible" =
  random 2-contact problems (rejected by the NNLS feasibility test).

Results are printed as a table and saved to benchmarks/results/bench_forces.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import proxsuite
import qpsolvers
import scipy

from rrc_opt.grasp import WrenchDistributor, force_closure_margin, is_force_closure

# Private kernels, for the solver-only figures (where the time goes).
from rrc_opt.grasp.closure import _closure_test, _lambda_min
from rrc_opt.grasp.cones import _default_scale, _frames, _grasp_matrix, _normalise, _primitive_wrenches, _validate_grasp
from rrc_opt.model.objects import CUBE

MU = 0.5
TARGET_US = {"closure test, random grasps": 30.0, "wrench distribution, control loop, warm": 30.0}
RESULTS = Path(__file__).resolve().parent / "results" / "bench_forces.json"
GRAVITY = np.r_[0.0, 0.0, CUBE.mass * 9.81, 0.0, 0.0, 0.0]  # holding the cube [N, N m]


def _time(fn, args_list, repeats: int) -> dict:
    """Median and min over repeats of the mean time per call [us]."""
    means = []
    for _ in range(repeats):
        total = 0.0
        for args in args_list:
            t0 = time.perf_counter()
            fn(*args)
            total += time.perf_counter() - t0
        means.append(total / len(args_list) * 1e6)
    return {"median_us": float(np.median(means)), "min_us": float(np.min(means)), "runs_us": means}


def _grasps(rng, n, closure_only: bool):
    out = []
    while len(out) < n:
        p, outward, _ = CUBE.sample_surface(3, rng, 0.002)
        if not closure_only or is_force_closure(p, -outward, MU):
            out.append((p, -outward))
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    calls, repeats = args.calls, args.repeats
    load_before = os.getloadavg()

    mixed = _grasps(rng, calls, closure_only=False)
    closed = _grasps(rng, calls, closure_only=True)
    frac = float(np.mean([is_force_closure(p, n, MU) for p, n in mixed]))

    rows = {}
    rows["closure test, random grasps"] = _time(lambda p, n: is_force_closure(p, n, MU), mixed, repeats)
    rows["closure test, closure grasps"] = _time(lambda p, n: is_force_closure(p, n, MU), closed, repeats)
    margin = lambda p, n: force_closure_margin(p, n, MU, scale=0.0325)  # noqa: E731
    rows["margin, closure grasps"] = _time(margin, closed, repeats)
    rows["margin, random grasps"] = _time(margin, mixed, repeats)

    # Wrench distribution: a control-loop sequence (1 ms steps of a slow motion).
    p0, n0 = closed[0]
    loop = []
    for step in range(calls):
        th = 0.002 * step
        R = np.array([[np.cos(th), -np.sin(th), 0.0], [np.sin(th), np.cos(th), 0.0], [0.0, 0.0, 1.0]])
        w = GRAVITY + 0.05 * np.sin(0.02 * step) * np.r_[1.0, 0.5, 0.0, 0.0, 0.0, 0.01]
        loop.append((p0 @ R.T, n0 @ R.T, w))
    warm = WrenchDistributor(3, MU, 4, 0.1)
    cold = WrenchDistributor(3, MU, 4, 0.1, warm_start=False)
    for d in (warm, cold):  # build the QP objects; the warm one starts from the loop's last state
        for a in loop:
            d.solve(*a)
    rows["wrench distribution, control loop, warm"] = _time(warm.solve, loop, repeats)
    rows["wrench distribution, control loop, cold"] = _time(cold.solve, loop, repeats)
    wrng = np.random.default_rng(args.seed + 1)
    random_problems = [
        (p, n, GRAVITY + np.r_[wrng.uniform(-0.2, 0.2, 3), wrng.uniform(-0.005, 0.005, 3)]) for p, n in closed
    ]
    rows["wrench distribution, random problems, warm"] = _time(warm.solve, random_problems, repeats)
    two = WrenchDistributor(2, MU, 4, 0.1)
    infeasible = []
    while len(infeasible) < calls:
        p, outward, _ = CUBE.sample_surface(2, wrng, 0.002)
        w = np.r_[wrng.uniform(-1, 1, 3), wrng.uniform(-0.02, 0.02, 3)]
        if not two.solve(p, -outward, w).found:
            infeasible.append((p, -outward, w))
    rows["wrench distribution, infeasible (2 contacts)"] = _time(two.solve, infeasible, repeats)

    # Solver-only figures (private API), to show where the time goes.
    fqp = warm._qps[3]
    prepared = []
    for p, n, w in loop:
        nn = _normalise(np.asarray(n, float))
        scale = _default_scale(p.tolist())
        b = w.copy()
        b[3:] /= scale
        prepared.append((_grasp_matrix(p, scale).copy(), b, fqp.constraints(_frames(nn)).copy()))
    qp_only = lambda A, b, C: fqp.solve(A, b, C, "warm")  # noqa: E731
    rows["  of which ProxSuite update + solve (warm)"] = _time(qp_only, prepared, repeats)
    certs = []
    for p, n in closed:
        pp, nn, mu, m, s = _validate_grasp(p, n, MU, 4, 0.0325)
        W = _primitive_wrenches(pp, nn, mu, m, s)
        test = _closure_test(W, 1e-9)
        if test.lam is not None:
            certs.append((W, test.t_low, test.lam))
    rows["  of which closure test (margin)"] = _time(lambda W, t, lam: _closure_test(W, 1e-9), certs, repeats)
    rows["  of which qpsolvers ProxQP LP (margin, warm)"] = _time(_lambda_min, certs, repeats)

    found = {
        "control loop": all(warm.solve(*a).found for a in loop),
        "random problems": all(warm.solve(*a).found for a in random_problems),
    }
    result = {
        "benchmark": "bench_forces",
        "repeats": repeats,
        "calls": calls,
        "seed": args.seed,
        "closure_fraction_random": frac,
        "all_found": found,
        "results": rows,
        "targets_us": TARGET_US,
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpu_count": os.cpu_count(),
            "loadavg_before": load_before,
            "loadavg_after": os.getloadavg(),
        },
        "versions": {
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "proxsuite": proxsuite.__version__,
            "qpsolvers": qpsolvers.__version__,
        },
    }

    width = max(len(k) for k in rows)
    print(f"{'case':<{width}}  median us    min us  target")
    for name, r in rows.items():
        target = TARGET_US.get(name)
        mark = "" if target is None else f"{target:.0f} ({'met' if r['median_us'] <= target else 'missed'})"
        print(f"{name:<{width}}  {r['median_us']:9.1f} {r['min_us']:9.1f}  {mark}")
    print(f"closure fraction of the random grasps: {frac:.2f}; all found: {found}")
    print(f"load average before/after: {load_before} / {result['machine']['loadavg_after']}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    print(f"saved {RESULTS}")
    return result


if __name__ == "__main__":
    main()
