"""The influence account's summaries on runs built for the test, where every figure is known."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from grid_folders import write_run

from benchmarks.influence_grid_account import arm_summary, bonus_summary, ci_sum_over_faithful, curve_comparison, runs_table
from sb3_scic.experiments.run import read_csv
from sb3_scic.experiments.stats import final_bonus_ratio, load_curves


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


def _entry(seed: int, finished: bool, greedy: float, ci_last: float | None = None) -> dict[str, Any]:
    entry: dict[str, Any] = {"seed": seed, "finished": finished, "final_greedy_return": greedy,
                             "final_training_mean_return": greedy + 1.0,
                             "greedy_mean_last_10_percent": greedy - 1.0}
    if ci_last is not None:
        entry["bonus"] = {"started": True, "ci_sum_at_start": 0.1, "ratio_at_start": 0.5,
                          "ci_sum_last_10_percent": ci_last, "ratio_last_10_percent": ci_last / 10}
        entry["against_reference"] = {"mean_difference": greedy, "share_within_two_errors": None}
    return entry


def test_an_arm_summary_spreads_over_its_finished_seeds_only() -> None:
    arm = [_entry(2, True, 4.0, 0.3), _entry(0, True, 1.0, 0.1), _entry(1, False, 100.0, 9.0)]
    summary = arm_summary(arm)
    assert summary["seeds_finished"] == [0, 2]
    assert summary["final_greedy_return"] == {"min": 1.0, "mean": 2.5, "max": 4.0}
    assert summary["final_training_mean_return"]["mean"] == 3.5
    assert summary["greedy_mean_last_10_percent"]["min"] == 0.0
    assert summary["ci_sum_last_10_percent"] == pytest.approx({"min": 0.1, "mean": 0.2, "max": 0.3})
    assert summary["curve_mean_difference"]["max"] == 4.0
    # No run has reached the comparison's start: no share is made up from nothing.
    assert "curve_share_within_two_errors" not in summary and "view_median_ratio" not in summary
    assert arm_summary([_entry(0, False, 1.0)]) == {"seeds_finished": []}


def _estimator_run(steps: float, ci_at: dict[int, float], ci_last: float, started: bool = True) -> dict[str, Any]:
    bonus = {"started": started, "ci_sum_at": ci_at, "ci_sum_last_10_percent": ci_last} if started else {"started": False}
    return {"steps_reached": steps, "bonus": bonus}


def test_the_literal_ci_sum_is_divided_by_the_faithful_one_of_the_same_steps() -> None:
    literal = _estimator_run(1000.0, {400: 6.0, 600: 1.0}, ci_last=3.0)
    faithful = _estimator_run(1000.0, {400: 2.0, 600: 4.0, 900: 1.0}, ci_last=0.5)
    # Only the steps both reached; the last 10 % of both runs is the same window.
    assert ci_sum_over_faithful(literal, faithful) == {"at": {400: 3.0, 600: 0.25}, "last_10_percent": 6.0}
    # A faithful run still short of the literal one's steps has another last-10 % window: no ratio for it yet.
    assert ci_sum_over_faithful(literal, _estimator_run(600.0, {400: 2.0}, ci_last=0.5)) == {
        "at": {400: 3.0}, "last_10_percent": None}
    assert ci_sum_over_faithful(literal, _estimator_run(1000.0, {}, 0.0, started=False)) is None
    # Over an arm: per step and over the last 10 %, finished runs only.
    runs = [dict(_entry(seed, True, 0.0), ci_sum_over_faithful={"at": {400: r}, "last_10_percent": 2 * r})
            for seed, r in enumerate([3.0, 9.0])]
    summary = arm_summary([*runs, dict(_entry(2, False, 0.0), ci_sum_over_faithful={"at": {400: 99.0},
                                                                                    "last_10_percent": None})])
    assert summary["ci_sum_over_faithful_at"] == {"400": {"min": 3.0, "mean": 6.0, "max": 9.0}}
    assert summary["ci_sum_over_faithful_last_10_percent"] == {"min": 6.0, "mean": 12.0, "max": 18.0}


GROUPS = {"maddpg": "MADDPG", "scic_maddpg": "SCIC-MADDPG, alpha=0.01", "scic_literal": "SCIC-MADDPG (literal), alpha=0.01"}


def _table_entry(task: str, method: str, alpha: float, seed: int, **extra: Any) -> dict[str, Any]:
    return {"task": f"sb3_scic/{task}-v0", "group": GROUPS[method], "method": method, "alpha": alpha, "seed": seed,
            "finished": True,
            "steps_reached": 1_000_000.0, "final_greedy_return": 46.1, "greedy_mean_last_10_percent": 43.125,
            "final_training_mean_return": -6.111, **extra}


def test_the_runs_table_orders_runs_and_formats_each_figure() -> None:
    bonus = {"started": True, "ci_sum_at_start": 0.0216, "ci_sum_last_10_percent": 0.00384,
             "ratio_last_10_percent": 2.43e-5,
             "view": {"median_inside": 0.0161, "median_outside": 0.00108, "median_ratio": 14.94}}
    against = {"mean_difference": 0.684, "share_within_two_errors": 0.991}
    runs = {
        "line": _table_entry("Line3", "maddpg", 0.01, 0),
        "literal": _table_entry("PredatorPrey3", "scic_literal", 0.01, 0, bonus={"started": False},
                                against_reference={"mean_difference": -2.0, "share_within_two_errors": None}),
        "scic1": _table_entry("PredatorPrey3", "scic_maddpg", 0.01, 1, bonus=bonus, against_reference=against,
                              finished=False, steps_reached=150_000.0),
        "scic0": _table_entry("PredatorPrey3", "scic_maddpg", 0.01, 0, bonus=bonus, against_reference=against),
        "maddpg": _table_entry("PredatorPrey3", "maddpg", 0.01, 0),
    }
    # The grid's order: its tasks as grid.json lists them, then its groups in legend order, then the seeds.
    order = {"tasks": ["sb3_scic/PredatorPrey3-v0", "sb3_scic/Line3-v0"], "groups": list(GROUPS.values())}
    rows = [line for line in runs_table({"grid_dir": "g", "runs": runs, **order}).splitlines() if line.startswith("| ")][1:]
    assert [row.split(" | ")[0] for row in rows] == [
        "| PredatorPrey3, MADDPG, seed 0",
        "| PredatorPrey3, SCIC-MADDPG, alpha=0.01, seed 0",
        "| PredatorPrey3, SCIC-MADDPG, alpha=0.01, seed 1",
        "| PredatorPrey3, SCIC-MADDPG (literal), alpha=0.01, seed 0",
        "| Line3, MADDPG, seed 0",
    ]
    assert rows[0].endswith("| 1000k | 46.10 | 43.12 | -6.11 |  |  |  | reference |")
    assert rows[2] == ("| PredatorPrey3, SCIC-MADDPG, alpha=0.01, seed 1 | 150k* | 46.10 | 43.12 | -6.11 | 0.022 / 0.0038 "
                       "| 0.0024 % | 0.016 / 0.0011 (ratio 15) | +0.68, 99 % within 2 SE |")
    # A bonus that never started and a run short of the comparison's start leave their cells empty.
    assert rows[3].endswith("| -6.11 |  |  |  | -2.00 |")


def test_the_account_and_the_table_average_the_same_late_bonus_rows(tmp_path: Path) -> None:
    # Rows every 100 steps up to 1,000: the row at 900 covers steps 801-900 and so lies outside the last 10 %.
    steps = list(range(0, 1001, 100))
    ratios = [np.nan] + [float(k) for k in range(1, 11)]
    write_run(tmp_path, task="sb3_scic/PredatorPrey3-v0", group="SCIC", method="scic_maddpg", seed=0,
              steps=steps, returns=[0.0] * len(steps), bonus=ratios, alpha=0.5)
    (run,) = load_curves(tmp_path)
    rows = read_csv(next(tmp_path.glob("*/bonus.csv")))
    summary = bonus_summary(rows, alpha=0.5, ratio_at=[], view_from=0)
    assert final_bonus_ratio(run) == summary["ratio_last_10_percent"] == 10.0
    assert summary["ci_sum_last_10_percent"] == 20.0  # bonus_per_step 10 over alpha 0.5
    # A run still going is summarised up to its last row, by the same rule.
    partial = bonus_summary(rows[:6], alpha=0.5, ratio_at=[], view_from=0)
    assert partial["ratio_last_10_percent"] == 5.0
