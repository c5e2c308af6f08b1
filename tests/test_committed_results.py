"""The committed grid tables and the influence account are what their commands compute from the committed CSVs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from benchmarks.influence_grid_account import account, runs_table
from sb3_scic.experiments.stats import grid_table

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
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


def test_committed_influence_account_is_recomputed_from_the_committed_csvs() -> None:
    # The per-run figures the influence grid's account in benchmarks/README.md quotes.
    committed = json.loads((RESULTS / "influence_grid" / "account.json").read_text())
    config = dict(committed["config"])
    if config["bonus_share"] is not None:
        config["bonus_share"] = ROOT / config["bonus_share"]
    recomputed = account(ROOT / committed["grid_dir"], argparse.Namespace(**config))
    assert json.loads(json.dumps(recomputed)) == committed
    # The account covers every run folder of the grid that has started.
    started = {path.parent.name for path in (ROOT / committed["grid_dir"]).glob("*/run.json")}
    assert set(committed["runs"]) == started


def test_committed_per_run_table_is_rendered_from_the_committed_account() -> None:
    committed = json.loads((RESULTS / "influence_grid" / "account.json").read_text())
    assert (RESULTS / "influence_grid" / "account_runs.md").read_text() == runs_table(committed)
