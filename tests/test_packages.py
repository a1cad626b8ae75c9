"""The package boundaries run one way: no two top-level packages import each other.

`handover_ml.cli` is the one module allowed to import every package (it is the
command line over all of them).
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGES = (
    "handover_core",
    "handover_ml",
    "handover_robot",
    "controller",
    "sim_generator",
    "handover_closed_loop",
    "handover_live",
)
ENTRY_POINT = Path("handover_ml") / "cli.py"


def imports_of(root: Path) -> dict[str, set[str]]:
    """Top-level project packages each package imports (anywhere in its modules)."""
    out: dict[str, set[str]] = {p: set() for p in PACKAGES}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            if path.relative_to(root) == ENTRY_POINT:
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    names = [node.module]
                out[pkg] |= {n.split(".")[0] for n in names if n.split(".")[0] in PACKAGES}
        out[pkg].discard(pkg)
    return out


def test_no_import_cycles_between_packages(pytestconfig) -> None:
    deps = imports_of(pytestconfig.rootpath)
    # The layers, bottom up; each imports only those below it.
    assert deps == {
        "handover_core": set(),
        "handover_ml": {"handover_core"},
        "handover_robot": set(),
        "controller": {"handover_core", "handover_robot"},
        # The simulator writes the published store's episodes and labels.
        "sim_generator": {"handover_core", "handover_ml", "handover_robot"},
        # The monitor reads the standard's tables (`handover_robot.iso_ts_15066`); the
        # learned detectors run in the loop.
        "handover_closed_loop": {
            "controller",
            "handover_core",
            "handover_ml",
            "handover_robot",
            "sim_generator",
        },
        # The live nodes: the detector (`serve`), the controller (`control`) and
        # replay's cell (`sim-cell`) on the wire, with the simulator's tracker model.
        "handover_live": {
            "controller",
            "handover_closed_loop",
            "handover_core",
            "handover_ml",
            "handover_robot",
            "sim_generator",
        },
    }


# Inside the two packages split by concern, each module imports only those before it
# (imports for type checking alone excepted): configs and results first, the stage last.
MODULE_LAYERS = {
    "handover_ml.train": (
        "config",
        "result",
        "data",
        "gbt",
        "lstm_fit",
        "rules",
        "force",
        "stage",
    ),
    # The controller: the standard's formulas (which the config's validation reads), the
    # config, the parts, and the sequence that composes them.
    "controller": (
        "safety",
        "config",
        "inputs",
        "clock",
        "trajectory",
        "admittance",
        "capsules",
        "ft_input",
        "person",
        "planning",
        "admittance_state",
        "safety_layer",
        "handover",
    ),
    "handover_closed_loop": (
        "config",
        "faults",
        "iso_monitor",
        "stops",
        "episode",
        "plots",
        "results",
        "runner",
        "replay",
    ),
}


def _runtime_nodes(tree: ast.AST):
    """Every node but those under `if TYPE_CHECKING:`."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            continue
        yield node
        yield from _runtime_nodes(node)


def test_modules_of_a_split_package_import_only_those_before_them(pytestconfig) -> None:
    for pkg, order in MODULE_LAYERS.items():
        folder = pytestconfig.rootpath.joinpath(*pkg.split("."))
        modules = {p.stem for p in folder.glob("*.py")} - {"__init__"}
        assert modules == set(order), f"{pkg}: modules {sorted(modules)} against {order}"
        for k, name in enumerate(order):
            tree = ast.parse((folder / f"{name}.py").read_text())
            used = {
                node.module.removeprefix(pkg + ".")
                for node in _runtime_nodes(tree)
                if isinstance(node, ast.ImportFrom)
                and node.module
                and node.module.startswith(pkg + ".")
            }
            assert used <= set(order[:k]), f"{pkg}.{name} imports {sorted(used - set(order[:k]))}"
