"""storage/ points down only: no step modules, and maintenance above Store (not a cycle)."""

from __future__ import annotations

import ast
from pathlib import Path

STORAGE = Path(__file__).resolve().parents[2] / "storage"
# Storage's errors still come from ghost_tasks.errors until storage has its own (issue 13, part A).
ALLOWED_FROM_GHOST_TASKS = {"ghost_tasks.errors"}
BELOW_MAINTENANCE = ("store", "shards", "schema", "names", "backend")


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_storage_imports_no_step_module():
    for path in STORAGE.glob("*.py"):
        upward = {name for name in _imports(path) if name.startswith("ghost_tasks")} - ALLOWED_FROM_GHOST_TASKS
        assert not upward, f"{path.name} imports {upward}"


def test_store_does_not_import_maintenance():
    for name in BELOW_MAINTENANCE:
        assert "storage.maintenance" not in _imports(STORAGE / f"{name}.py"), name
