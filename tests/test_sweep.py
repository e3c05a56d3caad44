"""The sweep runner: rows that depend only on the episodes (not on the jobs, the backend or the order), resume
after an interruption, errors recorded as rows."""

import json
import os

import pytest

from rrc_opt import InvalidInputError
from rrc_opt.evaluation import (
    ROW_FIELDS,
    WALL_FIELDS,
    EpisodeSpec,
    episode_problem,
    read_rows,
    row_key,
    run_sweep,
    summarise,
    sweep_specs,
    write_summary,
)
from rrc_opt.evaluation import sweep as sweep_module

# Short episodes: planning, the approach and the first part of the carry.
SHORT = dict(duration=2.5)
VARIANTS = {"default": {}, "rrt_only": {"plan.mode": "rrt_only"}}


def _specs():
    return sweep_specs(["cube"], [2], 2, VARIANTS, **SHORT)


def _machine_free(rows):
    """The rows without their wall times, to be compared bit for bit (in another process too)."""
    return sorted(tuple((k, json.dumps(r[k], sort_keys=True)) for k in ROW_FIELDS if k not in WALL_FIELDS)
                   for r in rows)


def test_problem_of_an_episode_is_fixed_by_its_cell_and_index():
    a = episode_problem("cube", 3, 5)
    b = episode_problem("cube", 3, 5)
    c = episode_problem("cube", 3, 6)
    assert a[0].object_pose == b[0].object_pose and a[1].pose == b[1].pose
    assert a[0].object_pose != c[0].object_pose
    assert episode_problem("cuboid", 3, 5)[1].obj.name == "cuboid"
    for bad in (("ball", 1, 0), ("cube", 5, 0), ("cube", 1, -1), ("cube", True, 0)):
        with pytest.raises(InvalidInputError):
            episode_problem(*bad)


def test_starts_anywhere_lie_in_the_arena_against_the_wall_and_on_the_cuboid_end_with_the_same_goals():
    from rrc_opt.evaluation.problems import NEAR_WALL
    from rrc_opt.model.objects import get_object
    from rrc_opt.workspace import ARENA_RADIUS, workspace_violation

    for obj in ("cube", "cuboid"):
        spec = get_object(obj)
        near, standing, far = 0, 0, 0
        for i in range(60):
            state, goal = episode_problem(obj, 3, i, starts="anywhere")
            standard = episode_problem(obj, 3, i)
            assert goal.pose == standard[1].pose  # the same goal as the RRC's start distribution
            p = state.object_pose
            assert workspace_violation(spec.corners, p) == ""
            corners = p.transform(spec.corners)
            assert abs(corners[:, 2].min()) < 1e-9  # on the floor
            gap = ARENA_RADIUS - (corners[:, 0] ** 2 + corners[:, 1] ** 2).max() ** 0.5
            near += gap <= NEAR_WALL
            far += gap > 0.06
            standing += abs(p.rotation[2, 1]) > 1 - 1e-9 and obj == "cuboid"
            assert episode_problem(obj, 3, i, starts="anywhere")[0].object_pose == p  # seeded
        assert near >= 60 // 3 and far >= 5
        assert (standing >= 60 // 8) if obj == "cuboid" else standing == 0
    with pytest.raises(InvalidInputError, match="starts"):
        episode_problem("cube", 1, 0, starts="wall")
    with pytest.raises(InvalidInputError, match="starts"):
        sweep_specs(["cube"], [2], 1, VARIANTS, starts="corner")


def test_specs_are_checked_before_anything_runs():
    with pytest.raises(InvalidInputError):
        sweep_specs(["cube"], [2], 1, {"bad": {"plan.no_such_option": 1}})
    with pytest.raises(InvalidInputError):
        sweep_specs(["cube"], [2], 1, {"bad": {"plan.mode": "sideways"}})
    with pytest.raises(InvalidInputError):
        sweep_specs(["sphere"], [2], 1, VARIANTS)
    with pytest.raises(InvalidInputError):
        sweep_specs(["cube"], [0], 1, VARIANTS)
    assert len(sweep_specs(["cube", "cuboid"], [1, 4], 3, VARIANTS)) == 2 * 2 * 3 * 2


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return run_sweep(_specs(), out, jobs=1), out


def test_rows_have_every_field_and_the_same_episode_twice_is_identical(serial, tmp_path):
    rows, _ = serial
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    assert all(tuple(r) == ROW_FIELDS for r in rows)
    assert all(r["starts"] == "standard" and r["gave_up"] is False for r in rows)
    again = run_sweep(_specs()[:1], tmp_path, jobs=1)
    first = next(r for r in rows if row_key(r) == row_key(again[0]))
    assert _machine_free([first]) == _machine_free(again)  # the reward bit for bit


def test_two_jobs_give_the_rows_of_one(serial, tmp_path):
    rows, _ = serial
    assert _machine_free(run_sweep(_specs(), tmp_path, jobs=2)) == _machine_free(rows)


def test_ray_gives_the_rows_of_the_pool(serial, tmp_path):
    pytest.importorskip("ray")
    import ray

    rows, _ = serial
    try:
        out = run_sweep(_specs(), tmp_path, jobs=2, backend="ray")
    finally:
        ray.shutdown()
    assert _machine_free(out) == _machine_free(rows)


def test_an_interrupted_sweep_resumes_with_every_episode_once(serial, tmp_path, monkeypatch):
    rows, _ = serial
    real = sweep_module.run_episode
    calls = []

    def interrupt_on_third(spec):
        calls.append(spec)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(spec)

    monkeypatch.setattr(sweep_module, "run_episode", interrupt_on_third)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(_specs(), tmp_path, jobs=1)
    assert len(read_rows(tmp_path / "episodes.jsonl")) == 2  # what finished is kept
    monkeypatch.setattr(sweep_module, "run_episode", real)
    with pytest.raises(InvalidInputError):  # nothing is overwritten without resume
        run_sweep(_specs(), tmp_path, jobs=1)
    out = run_sweep(_specs(), tmp_path, jobs=1, resume=True)
    assert sorted(map(row_key, out)) == sorted(map(row_key, rows))  # every episode exactly once
    assert _machine_free(out) == _machine_free(rows)


def test_an_episode_that_raises_is_a_row_with_its_error(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(sweep_module, "plan_and_execute", broken)
    rows = run_sweep([EpisodeSpec("cube", 2, 0, duration=1.0), EpisodeSpec("cube", 2, 1, duration=1.0)], tmp_path,
                     jobs=1)
    assert [r["status"] for r in rows] == ["error", "error"]
    assert all("RuntimeError: solver exploded" in r["error"] and r["reward"] is None for r in rows)
    entry = summarise(rows)[0]
    assert entry["episodes"] == 2 and entry["errors"] == 2 and entry["reward_mean"] is None


def test_summary_figures_are_those_of_the_rows(serial):
    rows, out = serial
    entries = write_summary(rows, out, "rrc-opt eval ...")
    assert {(e["variant"], e["episodes"]) for e in entries} == {("default", 2), ("rrt_only", 2)}
    for e in entries:
        mine = [r for r in rows if r["variant"] == e["variant"]]
        assert e["reward_mean"] == pytest.approx(sum(r["reward"] for r in mine) / 2)
        assert e["drops_mean"] == pytest.approx(sum(r["drops"] for r in mine) / 2)
    text = (out / "summary.md").read_text()
    assert "rrc-opt eval ..." in text and "| cube | 2 | default | 2 |" in text
    assert json.loads((out / "summary.json").read_text())["cells"] == entries


def _children(pid):
    """PIDs of the processes whose parent is ``pid`` (Linux /proc)."""
    import pathlib

    out = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="needs Linux /proc")
def test_sigterm_stops_the_command_line_sweep_with_its_workers_and_keeps_its_rows(tmp_path):
    import pathlib
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "rrc_opt", "eval", "--objects", "cube", "--levels", "2", "--episodes", "6",
           "--duration", "2.5", "--jobs", "2", "--quiet", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while not read_rows(out / "episodes.jsonl") and time.monotonic() < deadline:
            time.sleep(0.2)
        workers = _children(proc.pid)
        assert read_rows(out / "episodes.jsonl") and workers
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=120) == 130  # as after Ctrl-C
    finally:
        proc.kill()
    time.sleep(0.5)
    for pid in workers:  # none left running (a zombie waiting for its reaper counts as gone)
        try:
            state = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        assert state == "Z", f"worker {pid} still running"
    rows = read_rows(out / "episodes.jsonl")
    assert 1 <= len(rows) < 6 and len({row_key(r) for r in rows}) == len(rows)
    assert (out / "summary.md").exists()
