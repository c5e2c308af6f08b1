"""The committed grid tables are what ``experiments plot`` computes from the committed CSVs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sb3_scic.experiments.stats import grid_table

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
TABLES = sorted(RESULTS.glob("*_grid/figures/*_table.json"))


@pytest.mark.parametrize("table", TABLES, ids=[path.parent.parent.name for path in TABLES])
def test_committed_table_is_recomputed_from_the_committed_csvs(table: Path) -> None:
    committed = json.loads(table.read_text())
    grid_dir = table.parent.parent / "runs" / committed["grid"]
    bootstrap = committed["bootstrap"]
    recomputed = json.loads(json.dumps(grid_table(grid_dir, reps=bootstrap["reps"], seed=bootstrap["seed"])))
    assert recomputed == committed


def test_tables_are_committed() -> None:
    # The study's grids have their tables next to their runs: a rename or a missing plot would skip the check above.
    assert {path.parent.parent.name for path in TABLES} >= {"quick_grid"}
