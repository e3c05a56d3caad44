"""Variants of the episode options: named sets of overrides (``"plan.mode": "rrt_only"``), the ablations
of the RRC 2020 paper's Table 1 and of rrc_opt's own stages, and variants read from TOML or JSON files.

An override names an option by its dotted path from :class:`~rrc_opt.control.EpisodeOptions`
(``duration``, ``plan.mode``, ``plan.timing.profile``, ``control.kp_rot``, ...); its value is checked by
the option's own dataclass when the options are built.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sys
from collections.abc import Mapping
from typing import Any

from ..control.options import EpisodeOptions
from ..errors import InvalidInputError

__all__ = ["VARIANTS", "ABLATIONS", "ROBUSTNESS", "apply_overrides", "parse_override", "load_variants"]

VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    # The RRC 2020 paper's Table 1: motion planning (MP) with PD tracking of the planned joints, force
    # control (FC: the fingertip forces that hold the object), tip adjustment (TP) while holding.
    "pd": {"control.force_control": False, "tip_period": 0.0},
    "pd+tips": {"control.force_control": False},
    "pd+force": {"tip_period": 0.0},
    "full": {},
    # rrc_opt's own stages: the path (optimised or raw RRT), its timing, object-pose feedback.
    "rrt_only": {"plan.mode": "rrt_only"},
    "rrt_then_opt": {"plan.mode": "rrt_then_opt"},
    "smooth_timing": {"plan.timing.profile": "smooth"},
    "feedback": {"control.kp_pos": 20.0, "control.kd_pos": 0.5, "control.kp_rot": 0.05, "control.kd_rot": 0.002},
    # Where no grasp exists, wait instead of pushing the object out of that place.
    "no_push": {"push.max_pushes": 0},
    # Robustness: the object's pose through a camera model of its own profile (10 Hz, 90 ms late, noisy), the
    # joints noisy; with the world randomised per episode; the exact world with faults injected.
    "tracker": {"observation": "tracker"},
    "tracker+random": {"observation": "tracker", "randomise": True},
    "faults": {"faults": [{"kind": "block", "time": 1.0, "duration": 0.5, "finger": 1},
                          {"kind": "knock", "time": 3.0, "size": 0.3},
                          {"kind": "drop", "time": 6.0, "size": 0.5}]},
    "tracker+random+faults": {"observation": "tracker", "randomise": True,
                              "faults": [{"kind": "block", "time": 1.0, "duration": 0.5, "finger": 1},
                                         {"kind": "blackout", "time": 2.0, "duration": 1.0},
                                         {"kind": "knock", "time": 3.0, "size": 0.3},
                                         {"kind": "drop", "time": 6.0, "size": 0.5}]},
    # The same episodes on the organisers' simulator (trifinger_simulation, PyBullet; pip install rrc-opt[pybullet]).
    "pybullet": {"platform": "pybullet"},
}
"""Built-in variants by name: their overrides of the default :class:`~rrc_opt.control.EpisodeOptions`."""

ABLATIONS = ("pd", "pd+tips", "pd+force", "full", "rrt_only", "rrt_then_opt", "smooth_timing", "feedback")
"""The ablation table's variants: the paper's rows (PD tracking only, + tip adjustment, + force control,
the full system) and rrc_opt's (raw RRT paths, RRT then optimisation, the smooth timing profile, object-pose
feedback on)."""


ROBUSTNESS = ("default", "tracker", "tracker+random", "faults", "tracker+random+faults")
"""The robustness table's variants: exact observation, the object's camera profile, that with the world
randomised, the exact world with faults (a finger blocked at 1 s for 0.5 s, a knock at 3 s, a drop at 6 s),
and everything at once (with a camera blackout from 2 s to 3 s)."""


def parse_override(text: str) -> tuple[str, Any]:
    """``"path=value"`` -> ``(path, value)``; the value read as JSON (numbers, ``true``, ``null``, lists,
    quoted strings), else taken as a plain string."""
    path, sep, raw = text.partition("=")
    if not sep or not path.strip():
        raise InvalidInputError(f"an override must look like path=value (e.g. plan.mode=rrt_only), got {text!r}")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return path.strip(), value


def _replace(obj: Any, path: str, value: Any, full: str) -> Any:
    head, _, rest = path.partition(".")
    names = [f.name for f in dataclasses.fields(obj)]
    if head not in names:
        raise InvalidInputError(f"no option {full!r}: {type(obj).__name__} has {', '.join(names)}")
    current = getattr(obj, head)
    if rest:
        if not dataclasses.is_dataclass(current) or isinstance(current, type):
            raise InvalidInputError(f"no option {full!r}: {head} is {current!r}, not a group of options")
        value = _replace(current, rest, value, full)
    elif isinstance(current, tuple) and isinstance(value, list):
        value = tuple(value)
    elif isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    return dataclasses.replace(obj, **{head: value})


def apply_overrides(options: EpisodeOptions, overrides: Mapping[str, Any]) -> EpisodeOptions:
    """``options`` with each ``path: value`` of ``overrides`` applied in turn (see the module docstring).
    Unknown paths and bad values raise :class:`~rrc_opt.InvalidInputError`."""
    out = options
    for path, value in overrides.items():
        try:
            out = _replace(out, path, value, path)
        except TypeError as exc:  # a value of the wrong kind that a dataclass check did not name
            raise InvalidInputError(f"bad value {value!r} for option {path!r}: {exc}") from exc
    return out


def load_variants(path: str | pathlib.Path) -> dict[str, dict[str, Any]]:
    """Variants from a TOML (``[name]`` tables of ``"path" = value``) or JSON (``{"name": {...}}``) file."""
    p = pathlib.Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InvalidInputError(f"cannot read the variants file {str(p)!r}: {exc}") from exc
    data: Any
    if p.suffix.lower() == ".toml":
        if sys.version_info < (3, 11):
            raise InvalidInputError("TOML variant files need Python >= 3.11; use JSON")
        import tomllib

        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise InvalidInputError(f"{p} is not valid TOML: {exc}") from exc
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InvalidInputError(f"{p} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise InvalidInputError(f"{p} must map variant names to tables of overrides")
    out: dict[str, dict[str, Any]] = {}
    for name, table in data.items():
        flat: dict[str, Any] = {}

        def walk(prefix: str, t: dict[str, Any], flat: dict[str, Any] = flat) -> None:
            for k, v in t.items():
                if isinstance(v, dict):
                    walk(f"{prefix}{k}.", v)
                else:
                    flat[f"{prefix}{k}"] = v

        walk("", table)
        apply_overrides(EpisodeOptions(), flat)  # check now, not in the middle of a sweep
        out[str(name)] = flat
    return out
