"""The report of a user-defined grid on hand-made folders: the table's JSON, hand-computed IQMs, the bonus panel."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from grid_folders import write_grid_json, write_run
from matplotlib.figure import Figure
from rliable import library as rly
from rliable import metrics

from sb3_scic.experiments import figures
from sb3_scic.experiments.figures import bands_by_task, write_report
from sb3_scic.experiments.stats import RunCurve, grid_table, late_greedy_return, load_curves, load_grid_info

PP3, NAV3 = "sb3_scic/PredatorPrey3-v0", "sb3_scic/Navigation3-v0"
SCIC = "SCIC-MADDPG, alpha=0.01"
GROUPS = [SCIC, "SI", "MADDPG"]  # not alphabetical: the legend must follow grid.json
STEPS = list(range(0, 1001, 50))
REPS = 300
MADDPG_FINALS = [1.0, 2.0, 10.0, 4.0]
SCIC_FINALS = [5.0, 6.0, 13.0]
BONUS_START = 200  # the ratio is undefined (NaN) before, and 0 at this step


def ratio(seed: int, step: int) -> float:
    """SCIC's bonus / extrinsic ratio of a seed at a step of the fixture."""
    if step < BONUS_START:
        return math.nan
    return 0.0 if step == BONUS_START else (seed + 1) * 0.01 * step / 1000


def runs_of(grid_dir: Path, task: str, group: str, method: str, finals: list[float], **kwargs: Any) -> list[dict]:
    return [
        write_run(
            grid_dir,
            task=task,
            group=group,
            method=method,
            seed=seed,
            steps=STEPS,
            returns=[final * s / STEPS[-1] for s in STEPS],
            train=[math.nan] + [final - 0.5] * (len(STEPS) - 1),  # no training episode before the first step
            bonus=[ratio(seed, s) for s in STEPS] if method == "scic_maddpg" else None,
            eval_episodes=7,
            **kwargs,
        )
        for seed, final in enumerate(finals)
    ]


@pytest.fixture
def grid(tmp_path: Path) -> Path:
    """
    Grid ``mine``: on Predator-Prey 3, MADDPG (4 seeds), SCIC (3 seeds, with bonus logs) and SI (one finished
    seed, one unfinished); on Navigation 3 only MADDPG (2 seeds); PMIC missing.
    """
    grid_dir = tmp_path / "runs" / "mine"
    runs = runs_of(grid_dir, PP3, "MADDPG", "maddpg", MADDPG_FINALS)
    runs += runs_of(grid_dir, PP3, SCIC, "scic_maddpg", SCIC_FINALS, alpha=0.01)
    runs += runs_of(grid_dir, PP3, "SI", "si_maddpg", [7.0])
    unfinished = {"task": PP3, "group": "SI", "method": "si_maddpg", "seed": 1}
    runs.append(
        write_run(
            grid_dir, **unfinished, steps=STEPS[:5], returns=[50.0] * 5, finished=False, total_timesteps=1000, eval_episodes=7
        )
    )
    runs += runs_of(grid_dir, NAV3, "MADDPG", "maddpg", [-3.0, -1.0])
    definition = {"name": "mine", "groups": GROUPS, "reference": "MADDPG", "tasks": [PP3, NAV3]}
    write_grid_json(grid_dir, runs, definition, missing={"pmic_maddpg": "not in this checkout"})
    return tmp_path


def rows_of(table: dict) -> dict[tuple[str, str], dict]:
    return {(row["task"], row["group"]): row for row in table["rows"]}


def markdown_rows(path: Path) -> dict[tuple[str, str], list[str]]:
    lines = [line for line in path.read_text().splitlines() if line.startswith("| ")][1:]  # without the header
    cells = [[cell.strip() for cell in line.split("|")[1:-1]] for line in lines]
    return {(row[0], row[1]): row for row in cells}


def rliable_iqm(scores: list[float], seed: int) -> tuple[float, float, float]:
    np.random.seed(seed)
    func = lambda x: np.array([metrics.aggregate_iqm(x)])  # noqa: E731
    points, intervals = rly.get_interval_estimates({"k": np.array(scores)[:, None]}, func, reps=REPS)
    return float(points["k"][0]), float(intervals["k"][0, 0]), float(intervals["k"][1, 0])


def test_table_json_equals_recomputation(grid: Path) -> None:
    written = write_report(grid, reps=REPS, bootstrap_seed=2)
    names = {"mine.png", "mine.pdf", "mine_train.png", "mine_train.pdf", "mine_table.md", "mine_table.json"}
    assert sorted(p.name for p in written) == sorted(names)
    saved = json.loads((grid / "figures" / "mine_table.json").read_text())
    assert saved == grid_table(grid / "runs" / "mine", reps=REPS, seed=2)
    # The markdown prints the JSON's numbers.
    markdown = markdown_rows(grid / "figures" / "mine_table.md")
    for row in saved["rows"]:
        iqm = row["final_return_iqm"]
        if iqm is not None and iqm["note"] is None:
            cell = markdown[row["task"].split("/")[-1][:-3], row["group"]][3]
            assert cell == f"{iqm['point']:.2f} [{iqm['lower']:.2f}, {iqm['upper']:.2f}]"


def test_iqm_and_improvement_by_hand(grid: Path) -> None:
    rows = rows_of(grid_table(grid / "runs" / "mine", reps=REPS, seed=4))
    # rliable's IQM is scipy's 25 % trimmed mean: floor(n / 4) runs cut at each end. 4 seeds: the middle two of
    # (1, 2, 4, 10); 3 seeds: nothing cut, the mean of all three.
    assert rows[PP3, "MADDPG"]["final_return_iqm"]["point"] == (2.0 + 4.0) / 2
    assert rows[PP3, SCIC]["final_return_iqm"]["point"] == (5.0 + 6.0 + 13.0) / 3
    _, lower, upper = rliable_iqm(MADDPG_FINALS, seed=4)
    assert (rows[PP3, "MADDPG"]["final_return_iqm"]["lower"], rows[PP3, "MADDPG"]["final_return_iqm"]["upper"]) == (
        lower,
        upper,
    )
    # P(SCIC > MADDPG): of the 12 pairs, 5 beats 1, 2, 4; 6 beats 1, 2, 4; 13 beats all four.
    assert rows[PP3, SCIC]["p_better_than_reference"]["point"] == pytest.approx(10 / 12, abs=1e-12)
    assert rows[PP3, "MADDPG"]["p_better_than_reference"] is None
    # Unfinished runs stay out of the final statistics: SI's seed 1 would end at 50.
    assert (rows[PP3, "SI"]["finished"], rows[PP3, "SI"]["total"], rows[PP3, "SI"]["seeds"]) == (1, 2, [0])
    assert rows[PP3, "SI"]["final_return_iqm"]["point"] == 7.0


def test_single_seed_cell_and_warning(grid: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_report(grid, reps=50)
    markdown = markdown_rows(grid / "figures" / "mine_table.md")
    si = markdown["PredatorPrey3", "SI"]
    assert si[2] == "1/2 (seed 0)"
    assert si[3] == "7.00 (1 seed: no interval)"
    assert si[6] == "0.75 (1 seed: no interval)"  # 7 beats 1, 2 and 4 of MADDPG's (1, 2, 10, 4)
    saved = rows_of(json.loads((grid / "figures" / "mine_table.json").read_text()))
    assert saved[PP3, "SI"]["final_return_iqm"] == {"point": 7.0, "lower": None, "upper": None, "note": "1 seed: no interval"}
    assert "warning: mine: PredatorPrey3 / SI has 1 finished seed" in capsys.readouterr().err
    assert markdown["PredatorPrey3", "PMIC"][3] == "missing: not in this checkout"
    assert ("Navigation3", SCIC) not in markdown  # no SCIC run is planned there: no row, rather than "0/0"


def test_scale_training_mean_and_bonus_columns(grid: Path) -> None:
    write_report(grid, reps=50)
    text = (grid / "figures" / "mine_table.md").read_text()
    assert "the sum over 25 steps of the mean of the agents' rewards (what the env's scalar reward sums)" in text
    assert "the mean over 7 greedy episodes" in text
    assert "| P(group > MADDPG) [95% CI] |" in text
    rows = rows_of(json.loads((grid / "figures" / "mine_table.json").read_text()))
    assert rows[PP3, "MADDPG"]["final_train_mean_return"] == np.mean(MADDPG_FINALS) - 0.5
    # Last 10 % of 1000 steps: the rows at 950 and 1000 (the one at 900 covers steps 850-900), then over seeds.
    by_hand = np.mean([np.mean([ratio(seed, 950), ratio(seed, 1000)]) for seed in range(3)])
    assert rows[PP3, SCIC]["bonus_to_extrinsic_final"] == pytest.approx(by_hand, rel=1e-12)
    assert rows[PP3, "MADDPG"]["bonus_to_extrinsic_final"] is None
    assert markdown_rows(grid / "figures" / "mine_table.md")["PredatorPrey3", SCIC][5] == f"{by_hand:.3g}"


def drawn_figures(out: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Figure]:
    """The figures write_report draws, by file stem."""
    drawn: dict[str, Figure] = {}
    save = figures._save

    def keep(figure: Figure, stem: Path) -> list[Path]:
        drawn[stem.name] = figure
        return save(figure, stem)

    monkeypatch.setattr(figures, "_save", keep)
    write_report(out, reps=50)
    return drawn


def test_bonus_panel_log_scale(grid: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    figure = drawn_figures(grid, monkeypatch)["mine"]
    titles = [ax.get_title() for ax in figure.axes]
    assert titles == ["PredatorPrey3", "Navigation3", "PredatorPrey3: bonus / |extrinsic|"]
    returns, bonus = figure.axes[0], figure.axes[2]
    assert [ax.get_yscale() for ax in figure.axes] == ["linear", "linear", "log"]
    # Below its task's panel.
    position = bonus.get_subplotspec()
    assert (position.rowspan.start, position.colspan.start) == (1, 0)
    # SI has one finished and one unfinished run: its curve is the finished one's.
    assert [t.get_text() for t in returns.get_legend().get_texts()] == [f"{SCIC} (3)", "SI (1)", "MADDPG (4)"]
    assert [t.get_text() for t in bonus.get_legend().get_texts()] == [f"{SCIC} (3)"]
    # The mean over seeds, without the NaN steps and the step where the ratio is 0.
    (line,) = bonus.get_lines()
    shown = [s for s in STEPS if s > BONUS_START]
    np.testing.assert_array_equal(line.get_xdata(), shown)
    np.testing.assert_allclose(line.get_ydata(), [np.mean([ratio(seed, s) for seed in range(3)]) for s in shown], rtol=1e-12)


def test_no_bonus_panel_without_bonus_logs(grid: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for path in (grid / "runs" / "mine").glob("*/bonus.csv"):
        path.unlink()
    figure = drawn_figures(grid, monkeypatch)["mine"]
    assert [ax.get_title() for ax in figure.axes] == ["PredatorPrey3", "Navigation3"]
    assert all(ax.get_yscale() == "linear" for ax in figure.axes)
    table = rows_of(json.loads((grid / "figures" / "mine_table.json").read_text()))
    assert table[PP3, SCIC]["bonus_to_extrinsic_final"] is None


def test_training_mean_figure(grid: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    figure = drawn_figures(grid, monkeypatch)["mine_train"]
    assert [ax.get_title() for ax in figure.axes] == ["PredatorPrey3", "Navigation3"]
    assert figure.axes[0].get_ylabel() == "training-mean return"
    bands = bands_by_task(load_curves(grid / "runs" / "mine"), reps=50, field="train_returns")
    maddpg = bands[PP3]["MADDPG"]
    # Step 0 has no training episode yet (NaN) and is left out.
    assert list(maddpg.timesteps) == STEPS[1:]
    np.testing.assert_allclose(maddpg.mean, np.mean(MADDPG_FINALS) - 0.5, rtol=1e-12)


def test_groups_from_grid_json_and_fallback(grid: Path) -> None:
    grid_dir = grid / "runs" / "mine"
    curves = load_curves(grid_dir)
    info = load_grid_info(grid_dir, curves)
    assert (info.groups, info.reference, info.tasks) == ((*GROUPS, "PMIC"), "MADDPG", (PP3, NAV3))
    record = json.loads((grid_dir / "grid.json").read_text())
    # Without a grid entry: groups and tasks in the order grid.json lists the runs, no reference.
    fallback = {key: value for key, value in record.items() if key != "grid"}
    (grid_dir / "grid.json").write_text(json.dumps(fallback))
    info = load_grid_info(grid_dir, curves)
    assert (info.groups, info.reference, info.tasks) == (("MADDPG", SCIC, "SI", "PMIC"), None, (PP3, NAV3))
    write_report(grid, reps=50)
    assert "P(group >" not in (grid / "figures" / "mine_table.md").read_text()
    record["grid"]["reference"] = "QMIX"
    (grid_dir / "grid.json").write_text(json.dumps(record))
    with pytest.raises(ValueError, match="reference 'QMIX'"):
        load_grid_info(grid_dir, curves)


def test_late_columns_average_the_last_tenth_of_each_curve(grid: Path) -> None:
    # Every fixture curve is final * step / 1000: its points from step 900 on (900, 950, 1000) average 0.95 * final.
    rows = rows_of(grid_table(grid / "runs" / "mine", reps=REPS, seed=4))
    assert rows[PP3, "MADDPG"]["late_return_iqm"]["point"] == pytest.approx(0.95 * (2.0 + 4.0) / 2, abs=1e-12)
    assert rows[PP3, SCIC]["late_return_iqm"]["point"] == pytest.approx(0.95 * (5.0 + 6.0 + 13.0) / 3, abs=1e-12)
    assert rows[PP3, SCIC]["p_late_better_than_reference"]["point"] == pytest.approx(10 / 12, abs=1e-12)
    assert rows[PP3, "MADDPG"]["p_late_better_than_reference"] is None
    # SI's unfinished seed (50 at every point) stays out, as in the final columns.
    assert rows[PP3, "SI"]["late_return_iqm"]["point"] == pytest.approx(0.95 * 7.0, abs=1e-12)
    write_report(grid, reps=REPS, bootstrap_seed=4)
    markdown = markdown_rows(grid / "figures" / "mine_table.md")
    assert markdown["PredatorPrey3", "SI"][7] == "6.65 (1 seed: no interval)"
    assert markdown["PredatorPrey3", "MADDPG"][8] == "reference"
    assert markdown["PredatorPrey3", "PMIC"][7:] == ["", ""]


def test_late_greedy_return_of_one_run() -> None:
    steps = np.arange(0, 1_000_001, 5000, dtype=float)
    run = RunCurve(grid="g", task=PP3, group="MADDPG", seed=0, timesteps=steps, returns=steps / 1e4, finished=True,
                   run_id="r", train_returns=steps * np.nan, total_timesteps=1_000_000, eval_episodes=100,
                   episode_lengths=(25,))
    # 21 points from 900k to 1M, returns 90 to 100: mean 95.
    assert late_greedy_return(run) == pytest.approx(95.0, abs=1e-12)
    assert late_greedy_return(run, fraction=1.0) == pytest.approx(50.0, abs=1e-12)
    with pytest.raises(ValueError, match="fraction must be in"):
        late_greedy_return(run, fraction=0.0)
