"""The package boundaries run one way: no two top-level packages import each other.

`handover_cli` is the one package allowed to import every other package (it is the
command line over all of them), and no package imports it.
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
    "handover_cli",
)


def imports_of(root: Path) -> dict[str, set[str]]:
    """Top-level project packages each package imports (anywhere in its modules)."""
    out: dict[str, set[str]] = {p: set() for p in PACKAGES}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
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
        "handover_robot": {"handover_core"},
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
        # replay's cell (`sim-cell`, through the closed loop's tick loop) on the wire.
        "handover_live": {
            "controller",
            "handover_closed_loop",
            "handover_core",
            "handover_ml",
            "handover_robot",
        },
        # The command line over the others: parse, load config, call the stage (the
        # robot's parameters reach it only through the controller and the simulator).
        # No other set names it: nothing imports the command line.
        "handover_cli": {
            "controller",
            "handover_closed_loop",
            "handover_core",
            "handover_live",
            "handover_ml",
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
        "safety_kernel",
        "admittance_kernel",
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
        "iso_kernels",
        "iso_monitor",
        "stops",
        "episode",
        "loop",
        "plots",
        "results",
        "runner",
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


# The size a reader can hold: a module, a function body (a command's option block in its
# signature is not counted), the state of the controller and of the simulated world.
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 60
MAX_STATE_ATTRIBUTES = 24
STATEFUL = {
    ("controller", "handover.py", "HandoverController"),
    ("sim_generator", "world.py", "HandoverWorld"),
}


def _body_lines(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    body = fn.body
    first = body[0]
    if len(body) > 1 and isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
        first = body[1]  # the docstring is not code
    return fn.end_lineno - first.lineno + 1  # type: ignore[operator]


def _instance_attributes(cls: ast.ClassDef) -> set[str]:
    names = {
        node.attr
        for node in ast.walk(cls)
        if isinstance(node, ast.Attribute)
        and isinstance(node.ctx, ast.Store)
        and isinstance(node.value, ast.Name)
        and node.value.id == "self"
    }
    return names | {
        st.target.id
        for st in cls.body
        if isinstance(st, ast.AnnAssign) and isinstance(st.target, ast.Name)
    }


def test_modules_functions_and_state_stay_readable(pytestconfig) -> None:
    root = pytestconfig.rootpath
    too_long = []
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            text = path.read_text()
            rel = path.relative_to(root)
            if text.count("\n") > MAX_MODULE_LINES:
                too_long.append(f"{rel}: {text.count(chr(10))} lines")
            for node in ast.walk(ast.parse(text)):
                fn = isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
                if fn and (n := _body_lines(node)) > MAX_FUNCTION_LINES:
                    too_long.append(f"{rel}:{node.lineno} {node.name}: {n} lines")
                state = isinstance(node, ast.ClassDef) and (pkg, path.name, node.name) in STATEFUL
                if state and (n := len(_instance_attributes(node))) > MAX_STATE_ATTRIBUTES:
                    too_long.append(f"{rel}: {node.name} has {n} attributes")
    assert not too_long, "\n".join(too_long)
