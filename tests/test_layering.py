"""The folders are the data flow: ``models`` -> ``core`` -> ``systems`` ->
``diagrams`` -> ``analysis`` and ``bench`` -> ``cli``, with no import running
back up (read from the modules' own import statements)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "singularity_osc"
# Each layer and the layers it may import (itself included).
ALLOWED = {
    "models": {"models"},
    "core": {"core", "models"},
    "systems": {"systems", "core", "models"},
    "diagrams": {"diagrams", "systems", "core", "models"},
    "analysis": {"analysis", "diagrams", "systems", "core", "models"},
    "bench": {"bench", "diagrams", "systems", "core", "models"},
    "cli": {"cli", "analysis", "bench", "diagrams", "systems", "core", "models"},
}


def imported_layers(path: Path) -> set[tuple[str, int]]:
    """(layer, line) of every ``singularity_osc.<layer>`` the module imports,
    at any depth of the file (imports inside functions count too)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] == PACKAGE and len(parts) > 1:
                out.add((parts[1], node.lineno))
    return out


def modules(layer: str) -> list[Path]:
    return sorted((ROOT / layer).rglob("*.py"))


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_no_import_runs_back_up(layer):
    assert modules(layer), layer
    bad = [
        f"{path.relative_to(ROOT)}:{line} imports singularity_osc.{target}"
        for path in modules(layer)
        for target, line in sorted(imported_layers(path))
        if target not in ALLOWED[layer] and target != "__version__"
    ]
    assert bad == []


def test_every_layer_is_a_folder_of_the_package():
    folders = {p.name for p in ROOT.iterdir() if (p / "__init__.py").is_file()}
    assert set(ALLOWED) <= folders
    assert folders - set(ALLOWED) <= {"tests", "notebooks", "build"}


def test_systems_do_not_use_models():
    # Every system takes arrays, plants and frames (the torque, velocity and
    # position limits reach JointLimits and TorqueRateLimiter as arrays;
    # OscTorque no longer reads a RobotInfo).
    users = {
        p.name
        for p in modules("systems")
        if any(t == "models" for t, _ in imported_layers(p))
    }
    assert users == set()
