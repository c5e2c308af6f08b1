"""Statistics and figures on hand-made CSVs: rliable's own numbers, hand-computed bands, every panel and row."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from grid_folders import write_grid_json, write_run
from rliable import library as rly
from rliable import metrics

from sb3_scic.experiments.figures import bands_by_task, learning_curve_figure, write_report
from sb3_scic.experiments.stats import (
    bonus_curves,
    curve_band,
    final_table,
    improvement_interval,
    iqm_interval,
    load_curves,
    load_grid_info,
)

STEPS = [0, 100, 200, 300]
REPS = 500
QUICK_TASKS = ("sb3_scic/PredatorPrey3-v0", "sb3_scic/Navigation3-v0")
QUICK_GROUPS = ["MADDPG", "SCIC-MADDPG", "SI", "PMIC", "Independent"]
LABELS = {"maddpg": "MADDPG", "scic_maddpg": "SCIC-MADDPG"}


@pytest.fixture
def quick_grid(tmp_path: Path) -> tuple[Path, dict[tuple[str, str], np.ndarray]]:
    """Five seeds of MADDPG and SCIC on both quick tasks, SCIC better by construction; SI, PMIC missing."""
    rng = np.random.default_rng(0)
    grid_dir = tmp_path / "runs" / "quick"
    finals = {}
    runs = []
    for task in QUICK_TASKS:
        for method, shift in (("maddpg", 0.0), ("scic_maddpg", 3.0)):
            values = []
            for seed in range(5):
                curve = list(np.cumsum(rng.uniform(0, 1, size=len(STEPS))) + shift)
                common = {"task": task, "group": LABELS[method], "method": method, "seed": seed}
                runs.append(write_run(grid_dir, **common, steps=STEPS, returns=curve))
                values.append(curve[-1])
            finals[task, method] = np.array(values)
    # An unfinished run counts in the curves up to where it got, not in the final table.
    unfinished = {"task": "sb3_scic/Navigation3-v0", "group": "MADDPG", "method": "maddpg", "seed": 9}
    runs.append(write_run(grid_dir, **unfinished, steps=STEPS[:2], returns=[0.0, 0.0], finished=False, total_timesteps=300))
    missing = {"si_maddpg": "not there", "pmic_maddpg": "not there", "independent": "not there"}
    definition = {"name": "quick", "groups": QUICK_GROUPS, "reference": "MADDPG", "tasks": list(QUICK_TASKS)}
    write_grid_json(grid_dir, runs, definition, missing)
    return tmp_path, finals


def rliable_direct(scores: object, func: object, seed: int) -> tuple[float, float, float]:
    np.random.seed(seed)
    points, intervals = rly.get_interval_estimates({"k": scores}, func, reps=REPS)  # type: ignore[arg-type]
    return float(np.ravel(points["k"])[0]), float(np.ravel(intervals["k"])[0]), float(np.ravel(intervals["k"])[1])


def test_iqm_and_improvement_equal_rliable(quick_grid: tuple[Path, dict]) -> None:
    _, finals = quick_grid
    scic, maddpg = (
        finals["sb3_scic/PredatorPrey3-v0", "scic_maddpg"][:, None],
        finals["sb3_scic/PredatorPrey3-v0", "maddpg"][:, None],
    )
    assert iqm_interval(scic, REPS, seed=3) == rliable_direct(scic, lambda x: np.array([metrics.aggregate_iqm(x)]), 3)
    assert improvement_interval(scic, maddpg, REPS, seed=3) == rliable_direct(
        (scic, maddpg), metrics.probability_of_improvement, 3
    )
    # SCIC's runs beat every MADDPG run by construction.
    assert improvement_interval(scic, maddpg, REPS)[0] == 1.0


def test_table_values_and_rows(quick_grid: tuple[Path, dict]) -> None:
    out, finals = quick_grid
    grid_dir = out / "runs" / "quick"
    curves = load_curves(grid_dir)
    table = final_table(curves, load_grid_info(grid_dir, curves), reps=REPS, seed=1)
    # Every task and group of the grid, missing methods included (named by their labels), in the grid's order.
    assert [(r["task"], r["group"]) for r in table["rows"]] == [(t, g) for t in QUICK_TASKS for g in QUICK_GROUPS]
    for task in QUICK_TASKS:
        scic, maddpg = finals[task, "scic_maddpg"][:, None], finals[task, "maddpg"][:, None]
        rows = {r["group"]: r for r in table["rows"] if r["task"] == task}
        assert rows["MADDPG"]["finished"] == 5  # the unfinished seed 9 is not counted...
        assert rows["MADDPG"]["total"] == (6 if task == "sb3_scic/Navigation3-v0" else 5)  # ...but is a run
        iqm = rliable_direct(maddpg, lambda x: np.array([metrics.aggregate_iqm(x)]), 1)
        assert rows["MADDPG"]["final_return_iqm"] == {"point": iqm[0], "lower": iqm[1], "upper": iqm[2], "note": None}
        assert rows["MADDPG"]["p_better_than_reference"] is None  # the reference itself
        poi = rliable_direct((scic, maddpg), metrics.probability_of_improvement, 1)
        assert rows["SCIC-MADDPG"]["p_better_than_reference"] == {
            "point": poi[0],
            "lower": poi[1],
            "upper": poi[2],
            "note": None,
        }
        assert rows["SI"]["missing"] == "not there" and rows["SI"]["finished"] == 0


def test_a_group_planned_on_one_task_only_has_no_row_on_the_others(tmp_path: Path) -> None:
    grid_dir = tmp_path / "runs" / "arms"
    pp3, nav3 = QUICK_TASKS
    runs = [
        write_run(grid_dir, task=task, group=LABELS[method], method=method, seed=0, steps=STEPS, returns=[0.0, 1, 2, 3])
        for task, method in ((pp3, "maddpg"), (pp3, "scic_maddpg"), (nav3, "maddpg"))
    ]
    # A planned run that has not started yet keeps its row.
    runs.append({**runs[0], "task": nav3, "group": "SI", "method": "si_maddpg", "run_id": "Navigation3_si_maddpg_seed0"})
    definition = {"name": "arms", "groups": ["MADDPG", "SCIC-MADDPG", "SI"], "reference": "MADDPG", "tasks": list(QUICK_TASKS)}
    write_grid_json(grid_dir, runs, definition, {})
    curves = load_curves(grid_dir)
    table = final_table(curves, load_grid_info(grid_dir, curves), reps=REPS)
    assert [(r["task"], r["group"], r["total"]) for r in table["rows"]] == [
        (pp3, "MADDPG", 1), (pp3, "SCIC-MADDPG", 1), (nav3, "MADDPG", 1), (nav3, "SI", 1),
    ]


def test_bonus_curve_of_finished_runs_once_a_group_has_some(tmp_path: Path) -> None:
    grid_dir = tmp_path / "runs" / "bonus"
    common = {"task": QUICK_TASKS[0], "group": "SCIC-MADDPG", "method": "scic_maddpg", "returns": [0.0, 1, 2, 3]}
    write_run(grid_dir, **common, seed=0, steps=STEPS, bonus=[np.nan, 0.2, 0.4, 0.6])
    write_run(grid_dir, **{**common, "returns": [0.0, 1]}, seed=1, steps=STEPS[:2], bonus=[np.nan, 0.8],
              finished=False, total_timesteps=STEPS[-1])
    curve = bonus_curves(load_curves(grid_dir))[QUICK_TASKS[0]]["SCIC-MADDPG"]
    # The unfinished seed would cut the curve at step 100 and move its mean there.
    assert curve.n_runs == 1 and list(curve.timesteps) == STEPS
    np.testing.assert_array_equal(curve.mean, [np.nan, 0.2, 0.4, 0.6])
    # With no finished run, the unfinished ones are drawn as far as they all got.
    only_unfinished = [run for run in load_curves(grid_dir) if not run.finished]
    curve = bonus_curves(only_unfinished)[QUICK_TASKS[0]]["SCIC-MADDPG"]
    assert curve.n_runs == 1 and list(curve.timesteps) == STEPS[:2]
    np.testing.assert_array_equal(curve.mean, [np.nan, 0.8])


def test_curve_band_matches_hand_bootstrap() -> None:
    rng = np.random.default_rng(5)
    scores = rng.normal(size=(6, 4))
    band = curve_band(np.array(STEPS), scores, reps=REPS, seed=11)
    np.testing.assert_array_equal(band.mean, scores.mean(axis=0))
    # By hand: resample the seeds with replacement (independently for each evaluation, as rliable's
    # stratified bootstrap does), take the mean, and the 2.5 / 97.5 percentiles over replications.
    np.random.seed(11)
    means = []
    for _ in range(REPS):
        index = np.random.choice(6, (6, 1, 4), replace=True)
        means.append(scores[index[:, 0, :], np.arange(4)].mean(axis=0))
    lower, upper = np.percentile(np.array(means), [2.5, 97.5], axis=0)
    np.testing.assert_allclose(band.lower, lower, rtol=0, atol=1e-12)
    np.testing.assert_allclose(band.upper, upper, rtol=0, atol=1e-12)
    assert np.all(band.lower <= band.mean) and np.all(band.mean <= band.upper)


def test_figure_has_one_panel_per_task(quick_grid: tuple[Path, dict]) -> None:
    out, _ = quick_grid
    bands = bands_by_task(load_curves(out / "runs" / "quick"), reps=100)
    figure = learning_curve_figure(bands, QUICK_GROUPS, "quick", missing=["SI", "PMIC"])
    assert [ax.get_title() for ax in figure.axes] == ["Navigation3", "PredatorPrey3"]
    for ax in figure.axes:
        labels = [text.get_text() for text in ax.get_legend().get_texts()]
        assert [label.split(" (")[0] for label in labels] == ["MADDPG", "SCIC-MADDPG"]
        assert len(ax.collections) == 2  # one interval band per method
    # Navigation3's MADDPG curve is that of its five finished seeds: the unfinished sixth would cut it short.
    nav = bands["sb3_scic/Navigation3-v0"]["MADDPG"]
    assert nav.n_runs == 5 and list(nav.timesteps) == [0, 100, 200, 300]
    assert "missing (not run): SI, PMIC" in figure.get_suptitle().replace("\n", " ")


def test_write_report_files(quick_grid: tuple[Path, dict]) -> None:
    out, _ = quick_grid
    written = write_report(out, reps=100)
    # No run records a training-mean return here, so there is no training-mean figure.
    assert sorted(p.name for p in written) == ["quick.pdf", "quick.png", "quick_table.json", "quick_table.md"]
    assert all(p.stat().st_size > 0 for p in written)
    assert re.search(
        r"\| PredatorPrey3 \| SCIC-MADDPG \| 5/5 \(seeds 0, 1, 2, 3, 4\) \|", (out / "figures" / "quick_table.md").read_text()
    )
    with pytest.raises(ValueError, match="out"):
        write_report(out / "nothing")
