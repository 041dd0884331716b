"""Inside storage, maintenance (verify, gc, export, info) sits above Store: no import cycle."""

from __future__ import annotations

from pathlib import Path

from tests.test_layers import imported_modules

STORAGE = Path(__file__).resolve().parents[2] / "storage"
BELOW_MAINTENANCE = ("store", "shards", "schema", "names", "backend")


def test_store_does_not_import_maintenance():
    for name in BELOW_MAINTENANCE:
        assert "storage.maintenance" not in imported_modules(STORAGE / f"{name}.py"), name
