"""A sweep's figures: the PNG files of the plot command, the episodes it runs again (the rows' own), and the
cells and variants it picks."""

import json
import logging
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from rrc_opt import InvalidInputError
from rrc_opt.cli import main
from rrc_opt.control.episode import EpisodeResult
from rrc_opt.evaluation import EpisodeSpec, run_episode
from rrc_opt.evaluation.plots import cell_specs, plot_costs, plot_rewards, plot_sweep, spec_of_row, trace_episode
from rrc_opt.geometry import Pose

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SHORT = EpisodeSpec("cube", 2, 0, duration=1.5)


def _row(obj, level, seed, variant, reward, status="ok", options=None, duration=120.0):
    return {"object": obj, "level": level, "seed": seed, "variant": variant, "options": options or {},
            "duration": duration, "reward": reward if status == "ok" else None, "status": status,
            "final_cost": 0.01, "reach_time": None, "drops": 0, "plans": 1, "wall_total": 1.0,
            "error": None if status == "ok" else "RuntimeError: boom"}


def _fake_rows():
    return [_row("cube", 1, s, v, -100.0 * (s + 1) - (50 if v == "pd" else 0)) for s in range(4)
            for v in ("default", "pd")] + [
        _row("cube", 1, 4, "pd", None, status="error"),
        _row("cuboid", 3, 0, "rrt_only", -900.0, options={"plan.mode": "rrt_only"}),
        _row("cuboid", 3, 1, "rrt_only", -700.0, options={"plan.mode": "rrt_only"}),
        _row("cuboid", 3, 0, "default", -800.0),
    ]


def _png_size(path):
    assert path.read_bytes()[:8] == PNG_MAGIC
    with Image.open(path) as im:
        return im.size


@pytest.fixture(scope="module")
def real_row():
    return run_episode(SHORT)


def test_rewards_png_has_a_panel_per_cell(tmp_path):
    rows = _fake_rows()
    one = plot_rewards([r for r in rows if r["object"] == "cube"], tmp_path / "one.png")
    both = plot_rewards(rows, tmp_path / "both.png")
    (w1, h1), (w2, h2) = _png_size(one), _png_size(both)
    assert w2 > w1 and h2 > h1  # two objects x two levels against one cell
    with pytest.raises(InvalidInputError):
        plot_rewards([], tmp_path / "none.png")


def test_cells_and_variants_of_the_traced_episodes():
    rows = _fake_rows()
    picked = cell_specs(rows, n=2)
    assert [(s.obj, s.level, s.index, s.variant) for s, _ in picked] == [("cube", 1, 0, "default"),
                                                                         ("cube", 1, 1, "default")]
    (spec, row), = cell_specs(rows, obj="cuboid", variant="rrt_only", n=1, base_seed=7, duration=2.0)
    assert (spec.index, spec.base_seed, spec.duration) == (0, 7, 2.0) and row["reward"] == -900.0
    assert spec.options().plan.mode == "rrt_only" and spec.options().duration == 2.0
    assert spec_of_row(rows[0]) == EpisodeSpec("cube", 1, 0, "default", (), 120.0, 0)
    assert cell_specs(rows, obj="cuboid", level=3, n=5)[0][0].variant == "default"
    for bad in ({"obj": "cuboid", "level": 1}, {"variant": "feedback"}, {"n": 0}):
        with pytest.raises(InvalidInputError):
            cell_specs(rows, **bad)
    with pytest.raises(InvalidInputError):
        spec_of_row({"object": "cube"})


def test_a_traced_episode_is_the_rows_episode(real_row):
    res = trace_episode(SHORT)
    assert res.reward == real_row["reward"] and res.steps == real_row["steps"] == 1500
    t, c = res.cost_trace[:, 0], res.cost_trace[:, 1]
    assert np.allclose(t, np.arange(1, 151) * 0.01) and np.all(c > 0)
    assert np.isclose(-res.reward, np.sum(c) * 10, rtol=0.05)  # every 10th step's cost


def test_plot_command_writes_its_pngs(tmp_path, real_row, caplog, capsys):
    rows = [real_row, _row("cube", 2, 0, "pd", -400.0, duration=1.5), _row("cube", 3, 0, "default", -300.0)]
    (tmp_path / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows), encoding="utf-8")
    out = tmp_path / "figures"
    with caplog.at_level(logging.WARNING, logger="rrc_opt.evaluation.plots"):
        assert main(["plot", str(tmp_path), "--out", str(out), "--prefix", "s_", "--traces", "2"]) == 0
    assert not [r for r in caplog.records if "re-run" in r.getMessage()]  # the row's reward, re-run
    names = sorted(p.name for p in out.iterdir())
    assert names == ["s_cost.png", "s_rewards.png", "s_trajectory.png"]
    for p in out.iterdir():
        w, h = _png_size(p)
        assert w >= 400 and h >= 300 and p.stat().st_size > 5000
    printed = capsys.readouterr().out
    assert printed.count("wrote ") == 3
    assert main(["plot", str(tmp_path), "--traces", "0"]) == 0
    assert (tmp_path / "rewards.png").is_file() and not (tmp_path / "cost.png").exists()
    assert main(["plot", str(tmp_path / "nowhere")]) == 2
    assert main(["plot", str(tmp_path), "--object", "cuboid"]) == 2


def test_a_rerun_unlike_its_row_is_reported(tmp_path, real_row, caplog):
    (tmp_path / "episodes.jsonl").write_text(json.dumps({**real_row, "reward": -1.0}) + "\n", encoding="utf-8")
    with caplog.at_level(logging.WARNING, logger="rrc_opt.evaluation.plots"):
        paths = plot_sweep(tmp_path, traces=1)
    assert [p.name for p in paths] == ["rewards.png", "cost.png", "trajectory.png"]
    assert any("re-run" in r.getMessage() and "base seed" in r.getMessage() for r in caplog.records)


def test_cost_plot_takes_zero_costs_and_drops(tmp_path):
    trace = np.column_stack([np.arange(1, 101) * 0.01, np.r_[np.linspace(0.3, 0.0, 50), np.zeros(50)]])
    res = EpisodeResult(reward=-5.0, steps=1000, final_pose=Pose([0, 0, 0.03]), final_cost=0.0,
                        events=[(0.2, "object dropped; releasing")], cost_trace=trace)
    assert _png_size(plot_costs([(SHORT, res)], tmp_path / "cost.png"))[0] > 300
    with pytest.raises(InvalidInputError):
        plot_costs([], tmp_path / "none.png")


def test_library_modules_do_not_import_matplotlib():
    code = ("import sys, rrc_opt.evaluation, rrc_opt.evaluation.plots, rrc_opt.evaluation.render, rrc_opt.cli; "
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "False"
