"""The package boundaries run one way: no two top-level packages import each other.

`handover_ml.cli` is the one module allowed to import every package (it is the
command line over all of them).
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGES = (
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
        "handover_ml": set(),
        "handover_robot": set(),
        "controller": {"handover_ml", "handover_robot"},
        "sim_generator": {"handover_ml", "handover_robot"},
        "handover_closed_loop": {"controller", "handover_ml", "sim_generator"},
        "handover_live": {"handover_ml"},
    }
