"""benchmarks.regimes: both regimes' arms at equal env steps, and the committed table is what it computes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks.regimes import REGIMES, TASK, summary_at_steps, value_at
from sb3_scic.experiments.stats import RunCurve, load_curves

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "benchmarks" / "results" / "regimes" / "regimes.json"


def _run(group: str, seed: int, last_step: int, offset: float) -> RunCurve:
    steps = np.arange(0, last_step + 1, 250_000, dtype=float)
    train = steps / 1e5 + offset
    train[0] = np.nan  # no training episode before the first evaluation
    return RunCurve(grid="g", task=TASK, group=group, seed=seed, timesteps=steps, returns=steps / 1e4 + offset,
                    finished=last_step == 1_000_000, run_id=f"{group}{seed}", train_returns=train,
                    total_timesteps=1_000_000, eval_episodes=100, episode_lengths=(25,))


def test_arms_are_compared_at_equal_steps_over_the_runs_that_reached_them() -> None:
    runs = [_run("MADDPG", 0, 1_000_000, 0.0), _run("MADDPG", 1, 500_000, 2.0), _run("SCIC", 0, 250_000, -1.0)]
    table = summary_at_steps(runs, steps=(0, 500_000, 1_000_000, 2_000_000))
    # At 500k both MADDPG runs: greedy 50 and 52, training-mean 5 and 7.
    assert table["MADDPG"]["500000"]["returns"] == {"runs": 2, "mean": 51.0, "min": 50.0, "max": 52.0}
    assert table["MADDPG"]["500000"]["train_returns"] == {"runs": 2, "mean": 6.0, "min": 5.0, "max": 7.0}
    # At 1M only seed 0; no run reached 2M; at step 0 the training-mean is undefined and left out.
    assert table["MADDPG"]["1000000"]["returns"]["runs"] == 1
    assert "2000000" not in table["MADDPG"]
    assert set(table["MADDPG"]["0"]) == {"returns"}
    assert list(table["SCIC"]) == ["0"]


def test_value_at_reads_only_an_evaluated_finite_step() -> None:
    run = _run("MADDPG", 0, 1_000_000, 0.0)
    assert value_at(run, "returns", 750_000) == pytest.approx(75.0)
    assert value_at(run, "returns", 700_000) is None
    assert value_at(run, "train_returns", 0) is None


def test_committed_table_is_recomputed_from_the_committed_csvs() -> None:
    committed = json.loads(COMMITTED.read_text())
    assert list(committed["regimes"]) == list(REGIMES)
    for regime, folder in REGIMES.items():
        runs = [run for run in load_curves(folder) if run.task == TASK]
        recomputed = json.loads(json.dumps(summary_at_steps(runs, tuple(committed["steps"]))))
        assert recomputed == committed["regimes"][regime], regime
