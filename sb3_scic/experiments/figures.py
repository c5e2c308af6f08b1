"""The paper's figures and a table of final results, drawn from a grid's CSVs.

``python -m sb3_scic.experiments plot --out DIR`` writes, for each grid found under ``DIR/runs`` (a named grid or a
user-defined one; the groups, their legend order, the reference group and the tasks come from its ``grid.json``):

- ``DIR/figures/<grid>.png`` and ``.pdf``: one learning-curve panel per task (greedy return, mean over seeds and its
  95 % stratified-bootstrap interval; for ``ablation`` and ``alpha`` that is the one panel of Figure 5a / 5b) and,
  for every task with SCIC runs, a panel of the bonus / extrinsic ratio over training (log scale) below it;
- ``DIR/figures/<grid>_train.png`` and ``.pdf``: the same panels for the training-mean return (the mean return of
  the last up-to-1000 training episodes), the quantity PMIC's published curves show;
- ``DIR/figures/<grid>_table.md`` and ``<grid>_table.json``: per task and group, the finished runs, the IQM of the
  final greedy returns with its 95 % interval, the final training-mean return, SCIC's bonus / extrinsic ratio at
  the end and P(group > reference) (:func:`sb3_scic.experiments.stats.final_table`; the markdown prints the JSON's
  numbers).
"""

from __future__ import annotations

import json
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import EngFormatter

from sb3_scic.experiments.stats import (
    Band,
    BonusCurve,
    RunCurve,
    bonus_curves,
    curve_band,
    final_table,
    load_curves,
    load_grid_info,
    runs_to_draw,
    score_matrix,
)

FIGURE_TITLES = {
    "paper": "Figure 4: greedy return over training",
    "quick": "Quick grid: greedy return over training",
    "ablation": "Figure 5a: SCIC without intervention (Predator-Prey 5)",
    "alpha": "Figure 5b: weight alpha of the SCIC bonus (Predator-Prey 5)",
}
GREEDY_LABEL = "greedy return"
TRAIN_LABEL = "training-mean return"


def figure_title(grid: str) -> str:
    """
    The title of a grid's figure and table: the paper's figure for a named grid, the grid's name otherwise.

    :param grid: the grid's name
    :return: the title
    """
    return FIGURE_TITLES.get(grid, f"Grid {grid}: greedy return over training")


def task_name(task: str) -> str:
    """The short name of an env id in panels and tables (``sb3_scic/PredatorPrey3-v0`` -> ``PredatorPrey3``)."""
    return task.split("/")[-1].removesuffix("-v0")


def bands_by_task(
    curves: list[RunCurve], reps: int = 2000, seed: int = 0, field: str = "returns"
) -> dict[str, dict[str, Band]]:
    """
    One band per task and group.

    The band of a group with finished runs is drawn from those; evaluation points where a run's value is NaN
    (the training-mean return before the first training episode)
    are left out of the group's band; a group with no such point left has no band.

    :param curves: runs of one grid
    :param reps: bootstrap replications
    :param seed: bootstrap seed
    :param field: which curve: ``returns`` (greedy) or ``train_returns`` (training-mean)
    :return: ``{task: {group: band}}``
    """
    bands: dict[str, dict[str, Band]] = {}
    for task in sorted({run.task for run in curves}):
        for group in sorted({run.group for run in curves if run.task == task}):
            runs = runs_to_draw([run for run in curves if run.task == task and run.group == group])
            steps, scores = score_matrix(runs, field)
            defined = np.isfinite(scores).all(axis=0)
            if defined.any():
                bands.setdefault(task, {})[group] = curve_band(steps[defined], scores[:, defined], reps=reps, seed=seed)
    return bands


def _legend_order(groups: list[str], present: Sequence[str]) -> list[str]:
    # The grid's order first, then any group the grid does not list.
    return [g for g in groups if g in present] + sorted(set(present) - set(groups))


def _draw_bonus(ax: Axes, task: str, curves: dict[str, BonusCurve], groups: list[str], colours: dict[str, str]) -> None:
    for group in _legend_order(groups, list(curves)):
        curve = curves[group]
        # A log axis cannot show a ratio that is undefined (bonus not active yet) or zero (alpha = 0).
        shown = np.isfinite(curve.mean) & (curve.mean > 0)
        label = f"{group} ({curve.n_runs})" if shown.any() else f"{group} ({curve.n_runs}): no positive ratio"
        ax.plot(curve.timesteps[shown], curve.mean[shown], color=colours.get(group), marker=".", label=label)
    ax.set_yscale("log")
    ax.set_title(f"{task_name(task)}: bonus / |extrinsic|")
    ax.set_xlabel("env steps")
    ax.set_ylabel("bonus / |extrinsic| (log scale)")
    ax.legend(fontsize="small")


def learning_curve_figure(
    bands: dict[str, dict[str, Band]],
    groups: list[str],
    title: str,
    missing: Sequence[str] = (),
    bonus: dict[str, dict[str, BonusCurve]] | None = None,
    ylabel: str = GREEDY_LABEL,
) -> Figure:
    """
    One panel per task: each group's mean return and its 95 % interval against env steps; below them, for every
    task in ``bonus``, a panel of each SCIC group's bonus / extrinsic ratio (mean over seeds, log scale).

    :param bands: ``{task: {group: band}}``, in panel order
    :param groups: the groups in legend order (colours are fixed by this order)
    :param title: the figure's title
    :param missing: labels of methods that could not run, named under the title
    :param bonus: ``{task: {group: curve}}`` of the tasks with SCIC runs (:func:`~sb3_scic.experiments.stats.bonus_curves`)
    :param ylabel: what the return panels show
    :return: the figure (return panels in task order, then bonus panels in task order)
    """
    tasks = list(bands)
    bonus = {task: bonus[task] for task in tasks if task in bonus} if bonus else {}
    columns = min(4, max(1, len(tasks)))
    return_rows = int(np.ceil(len(tasks) / columns)) if tasks else 1
    # Each bonus panel sits in its task's column; rows of tasks without SCIC runs get no bonus row.
    bonus_rows = list(dict.fromkeys(tasks.index(task) // columns for task in bonus))
    rows = return_rows + len(bonus_rows)
    figure, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.4 * rows), squeeze=False)
    colours = {group: f"C{i}" for i, group in enumerate(groups)}
    used = []
    for index, task in enumerate(tasks):
        ax = axes[index // columns, index % columns]
        used.append(ax)
        for group in _legend_order(groups, list(bands[task])):
            band = bands[task][group]
            colour = colours.get(group)
            ax.plot(band.timesteps, band.mean, color=colour, label=f"{group} ({band.n_runs})")
            ax.fill_between(band.timesteps, band.lower, band.upper, color=colour, alpha=0.2, linewidth=0)
        ax.set_title(task_name(task))
        ax.set_xlabel("env steps")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize="small")
    for task, curves in bonus.items():
        index = tasks.index(task)
        ax = axes[return_rows + bonus_rows.index(index // columns), index % columns]
        used.append(ax)
        _draw_bonus(ax, task, curves, groups, colours)
        # The same steps as the return panel above it, so that a ratio lines up with the return it came with.
        ax.set_xlim(axes[index // columns, index % columns].get_xlim())
    for ax in axes.flat:
        if not any(ax is kept for kept in used):
            ax.remove()
        else:
            # 350k rather than 350000: full step counts run into each other on a 4-inch panel.
            ax.xaxis.set_major_formatter(EngFormatter(sep=""))
    lines = [title, "returns: mean over seeds, 95% stratified-bootstrap interval"]
    if bonus:
        lines.append("bonus: mean over seeds")
    if missing:
        lines.append(f"missing (not run): {', '.join(missing)}")
    # Wrapped to the figure's width (about 11 characters per inch at the title's size).
    width = int(11 * figure.get_figwidth())
    figure.suptitle("\n".join(wrapped for line in lines for wrapped in textwrap.wrap(line, width)))
    figure.tight_layout()
    return figure


def _numbers(values: list[int], unknown: str) -> str:
    return " or ".join(str(value) for value in values) if values else unknown


def _estimate_cell(estimate: dict[str, Any] | None, empty: str = "") -> str:
    if estimate is None:
        return empty
    if estimate["note"] is not None:
        return f"{estimate['point']:.2f} ({estimate['note']})"
    return f"{estimate['point']:.2f} [{estimate['lower']:.2f}, {estimate['upper']:.2f}]"


def table_markdown(table: dict[str, Any], title: str) -> str:
    """
    The table of final results as markdown, with the scale of its numbers above it.

    :param table: what :func:`~sb3_scic.experiments.stats.final_table` returns
    :param title: the heading
    :return: the markdown
    """
    steps = _numbers(table["episode_lengths"], "the episode's")
    episodes = _numbers(table["eval_episodes"], "an unrecorded number of")
    bootstrap = table["bootstrap"]
    reference = table["reference"]
    percent = f"{100 * table['final_fraction']:g} %"
    notes = [
        f"- Greedy return: team-mean return per episode, the sum over {steps} steps of the mean of the agents' "
        "rewards (what the env's scalar reward sums); each evaluation point is the mean over "
        f"{episodes} greedy episodes on fixed seeds.",
        "- Final: the last evaluation of each run that did all its env steps; unfinished runs count only in finished/total.",
        f"- IQM: rliable's interquartile mean (25 % trimmed mean) over finished seeds, with its "
        f"{100 * bootstrap['confidence']:g} % stratified-bootstrap interval ({bootstrap['reps']} replications, "
        f"seed {bootstrap['seed']}).",
        "- Training-mean return: the mean return of the last up-to-1000 training episodes (exploration noise on) "
        "at the end, mean over finished seeds; the quantity of PMIC's published curves.",
        "- Bonus / extrinsic: SCIC's bonus summed over estimator updates divided by the summed |extrinsic reward|, "
        f"mean over the last {percent} of training, then over finished seeds.",
        f"- Last {percent}: each finished run's mean greedy return over its evaluations of the last {percent} of "
        "its env steps, then the IQM over seeds as above; less evaluation noise than the final point alone.",
    ]
    columns = [
        "Task",
        "Group",
        "Finished/total runs (seeds)",
        "Final greedy return, IQM [95% CI]",
        "Final training-mean return",
        f"Bonus / extrinsic, last {percent}",
    ]
    columns.append(f"Greedy return, last {percent}, IQM [95% CI]")
    if reference is not None:
        columns[-1:-1] = [f"P(group > {reference}) [95% CI]"]
        columns.append(f"P(group > {reference}), last {percent} [95% CI]")
    else:
        notes.append("- grid.json names no reference group, so no group is compared with another.")
    lines = [f"## {title}", "", *notes, "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in table["rows"]:
        name = task_name(row["task"])
        if row["missing"] is not None:
            cells = [name, row["group"], f"0/{row['total']}", f"missing: {row['missing']}", "", ""]
        else:
            label = "seed" if len(row["seeds"]) == 1 else "seeds"
            seeds = f" ({label} {', '.join(str(s) for s in row['seeds'])})" if row["seeds"] else ""
            train = row["final_train_mean_return"]
            ratio = row["bonus_to_extrinsic_final"]
            cells = [
                name,
                row["group"],
                f"{row['finished']}/{row['total']}{seeds}",
                _estimate_cell(row["final_return_iqm"], "no finished runs"),
                "" if train is None else f"{train:.2f}",
                "" if ratio is None else f"{ratio:.3g}",
            ]
        is_reference = row["group"] == reference
        if reference is not None:
            cells.append("reference" if is_reference else _estimate_cell(row["p_better_than_reference"]))
        cells.append("" if row["missing"] is not None else _estimate_cell(row["late_return_iqm"], "no finished runs"))
        if reference is not None:
            cells.append("reference" if is_reference else _estimate_cell(row["p_late_better_than_reference"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _save(figure: Figure, stem: Path) -> list[Path]:
    paths = []
    for suffix in ("png", "pdf"):
        path = stem.with_name(f"{stem.name}.{suffix}")
        figure.savefig(path, dpi=120)
        paths.append(path)
    plt.close(figure)
    return paths


def write_grid_report(grid_dir: Path, figures_dir: Path, reps: int = 2000, bootstrap_seed: int = 0) -> list[Path]:
    """
    Draw the figures and write the tables of one grid folder.

    :param grid_dir: the grid's folder (``<out>/runs/<grid>``)
    :param figures_dir: where to write them
    :param reps: bootstrap replications
    :param bootstrap_seed: bootstrap seed
    :return: the files written
    """
    grid = grid_dir.name
    curves = load_curves(grid_dir)
    info = load_grid_info(grid_dir, curves)
    groups = list(info.groups)
    missing = [group for group in groups if group in info.missing]
    title = figure_title(info.name)

    def in_task_order(bands: dict[str, dict[str, Band]]) -> dict[str, dict[str, Band]]:
        return {task: bands[task] for task in info.tasks if task in bands}

    bands = in_task_order(bands_by_task(curves, reps, bootstrap_seed))
    written = _save(learning_curve_figure(bands, groups, title, missing, bonus_curves(curves)), figures_dir / grid)
    train = in_task_order(bands_by_task(curves, reps, bootstrap_seed, field="train_returns"))
    if train:
        train_title = f"Grid {info.name}: training-mean return (mean of the last up-to-1000 training episodes)"
        figure = learning_curve_figure(train, groups, train_title, missing, ylabel=TRAIN_LABEL)
        written += _save(figure, figures_dir / f"{grid}_train")
    else:
        print(f"note: {grid}: no run records train_mean_return, so {grid}_train.png is not drawn", file=sys.stderr)

    table = final_table(curves, info, reps, bootstrap_seed)
    for row in table["rows"]:
        if row["finished"] == 1:
            print(
                f"warning: {grid}: {task_name(row['task'])} / {row['group']} has 1 finished seed, "
                "its final-return intervals are left out",
                file=sys.stderr,
            )
    for suffix, text in (("json", json.dumps(table, indent=2) + "\n"), ("md", table_markdown(table, title))):
        path = figures_dir / f"{grid}_table.{suffix}"
        path.write_text(text)
        written.append(path)
    return written


def write_report(out: Path, reps: int = 2000, bootstrap_seed: int = 0) -> list[Path]:
    """
    Draw the figures and write the tables of every grid under ``out/runs``.

    :param out: the ``--out`` folder of ``run``
    :param reps: bootstrap replications
    :param bootstrap_seed: bootstrap seed
    :return: the files written
    """
    runs_dir = out / "runs"
    grid_dirs = sorted(path.parent for path in runs_dir.glob("*/grid.json"))
    if not grid_dirs:
        raise ValueError(f"out must be the folder of a grid run (no {runs_dir}/<grid>/grid.json found in {out})")
    figures_dir = out / "figures"
    figures_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for grid_dir in grid_dirs:
        written += write_grid_report(grid_dir, figures_dir, reps, bootstrap_seed)
    return written
