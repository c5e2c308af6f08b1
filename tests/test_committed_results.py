"""The committed grid tables and the influence account are what their commands compute from the committed CSVs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from benchmarks.influence_grid_account import account, curve_comparison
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


def test_a_run_short_of_the_comparison_start_has_null_error_shares() -> None:
    # A run that just started has points only before ``compare_from``: its shares are null, which strict JSON
    # (and the recomputation above, where NaN != NaN) accepts, while the differences it has are still given.
    rows = [{"timesteps": float(t), "mean_return": float(r), "std_return": 2.0} for t, r in [(0, 1), (5000, 3)]]
    reference = [{"timesteps": float(t), "mean_return": 0.0, "std_return": 2.0} for t in (0, 5000, 10000)]
    short = curve_comparison(rows, reference, episodes=100, compare_from=10000)
    assert short["points"] == 2 and short["mean_difference"] == 2.0 and short["largest_difference"] == 3.0
    assert short["mean_standard_error"] is None and short["share_within_two_errors"] is None
    json.dumps(short, allow_nan=False)
    reached = curve_comparison(rows, reference, episodes=100, compare_from=5000)
    assert reached["share_within_one_error"] == 0.0  # |3| > hypot(2, 2) / 10
