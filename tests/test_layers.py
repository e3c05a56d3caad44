"""The package's layers import downward only.

errors, checks, clocks and the ProxSuite build -> geometry and workspace bounds -> model -> task rules -> grasp,
traj -> planning -> control -> evaluation -> command line (and the package's own namespace, which exposes everything).
"""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1] / "rrc_opt"

LAYERS = {
    "errors": 0, "_checks": 0, "clock": 0, "_proxsuite": 0,
    "geometry": 1, "workspace": 1,
    "model": 2,
    "task": 3,
    "grasp": 4, "traj": 4,
    "planning": 5,
    "control": 6,
    "evaluation": 7,
    "cli": 8, "__main__": 8, "__init__": 8,
}


def module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def layer(module: str) -> int:
    """Layer of ``rrc_opt.<top>...``: that of its first component below the package."""
    parts = module.split(".")
    top = parts[1] if len(parts) > 1 else "__init__"
    if top not in LAYERS:
        raise AssertionError(f"module {module} is in no layer: add it to LAYERS")
    return LAYERS[top]


def imports(path: pathlib.Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every rrc_opt import in ``path``, also inside functions."""
    here = module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "rrc_opt"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "rrc_opt":
                continue
            for a in node.names:  # from pkg import x: x is a submodule, or a name of pkg
                sub = ROOT.parent.joinpath(*f"{target}.{a.name}".split("."))
                is_module = sub.with_suffix(".py").is_file() or (sub / "__init__.py").is_file()
                out.append((node.lineno, f"{target}.{a.name}" if is_module else target))
    return out


SOURCES = sorted(ROOT.rglob("*.py"))


def test_every_module_has_a_layer():
    for path in SOURCES:
        layer(module_name(path) if path.name != "__init__.py" or path.parent != ROOT else "rrc_opt")


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_upward_import(path):
    name = module_name(path)
    mine = layer(name) if name != "rrc_opt" else LAYERS["__init__"]
    upward = [(line, target, layer(target)) for line, target in imports(path)
              if target != "rrc_opt" and layer(target) > mine]
    assert not upward, f"{name} (layer {mine}) imports from above: {upward}"


def test_the_walk_sees_an_upward_import():
    """The check itself: a module of the model layer importing the planning package is caught."""
    fake = ROOT / "model" / "_layer_probe.py"
    source = "from ..planning import plan\nimport rrc_opt.control\nfrom .. import geometry\n"
    targets = [t for _, t in _imports_of(fake, source)]
    assert targets == ["rrc_opt.planning", "rrc_opt.control", "rrc_opt.geometry"], targets
    assert [layer(t) > LAYERS["model"] for t in targets] == [True, True, False]


def _imports_of(path: pathlib.Path, source: str) -> list[tuple[int, str]]:
    class _Fake(type(path)):  # a path whose text is ``source``
        def read_text(self, *args, **kwargs):
            return source

    return imports(_Fake(path))
