"""Aggregate statistics of a grid with rliable (Agarwal et al., NeurIPS 2021): bands, IQM, P(improvement), the table.

Every interval is rliable's stratified-bootstrap percentile interval (``rliable.library.get_interval_estimates``)
and every point estimate one of ``rliable.metrics``. rliable draws its bootstrap indices from NumPy's global
generator, so each call here seeds it (and restores it afterwards) to make the intervals reproducible.

A grid folder (``<out>/runs/<grid>``) holds ``grid.json`` (the grid's groups in legend order, its reference group,
its tasks, the planned runs and the methods that could not run) and one folder per run with ``run.json``,
``evaluations.csv``, ``episodes.csv`` and, for SCIC runs, ``bonus.csv``. :func:`grid_table` recomputes the table of
final results from these files alone; ``python -m sb3_scic.experiments plot`` writes the same structure as
``<grid>_table.json``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import warnings
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from rliable import library as rly
from rliable import metrics

from sb3_scic.experiments.grids import default_eval_episodes
from sb3_scic.experiments.methods import METHODS
from sb3_scic.experiments.run import read_csv

# The share of training at the end over which the bonus / extrinsic ratio of the table is averaged.
FINAL_FRACTION = 0.1
SINGLE_SEED = "1 seed: no interval"
SINGLE_REFERENCE_SEED = "reference has 1 seed: no interval"
CONFIDENCE = 0.95
# What each column of the table measures, written into the table so that its numbers carry their scale.
DEFINITIONS = {
    "greedy_return": "team-mean return per episode of the greedy policy: the sum over the episode's steps of the "
    "mean of the agents' rewards, i.e. what the env's scalar reward sums; each evaluation point is the mean over "
    "eval_episodes fixed-seed episodes",
    "final": "the last evaluation of each run that did all its env steps; unfinished runs count only in total",
    "final_return_iqm": "rliable's interquartile mean (25% trimmed mean) over finished seeds, with its "
    "stratified-bootstrap percentile interval",
    "final_train_mean_return": "mean over finished seeds of the mean return of the last up-to-1000 training "
    "episodes at the end (exploration noise on; the quantity of PMIC's published curves)",
    "bonus_to_extrinsic_final": "SCIC's bonus summed over estimator updates divided by the summed absolute "
    "extrinsic reward, averaged over the bonus.csv rows of the last final_fraction of training, then over seeds",
    "p_better_than_reference": "probability that a finished run of the group ends above one of the reference "
    "group (rliable's probability of improvement), with its stratified-bootstrap percentile interval",
    "late_return_iqm": "as final_return_iqm, of each finished run's mean greedy return over its evaluations of the "
    "last final_fraction of its env steps (less evaluation noise than one point)",
    "p_late_better_than_reference": "as p_better_than_reference, of those late means",
}


@dataclasses.dataclass(frozen=True)
class BonusLog:
    """
    SCIC's bonus over training, from a run's ``bonus.csv`` (one row per evaluation point).

    :param timesteps: ``(K,)`` env steps of each row
    :param bonus_to_extrinsic: ``(K,)`` sum of the bonus over the sum of the extrinsic reward's absolute value,
        over the estimator updates since the previous row (NaN where undefined, e.g. before the bonus is active)
    """

    timesteps: np.ndarray
    bonus_to_extrinsic: np.ndarray


@dataclasses.dataclass(frozen=True)
class RunCurve:
    """
    The evaluations of one run.

    :param grid: its grid
    :param task: env id
    :param group: what it is compared as (a group of the grid's ``grid.json``)
    :param seed: training seed
    :param timesteps: env steps of each evaluation
    :param returns: greedy return of each evaluation (mean over the evaluation episodes)
    :param finished: whether the run did all its env steps
    :param run_id: its folder's name in the grid
    :param train_returns: mean return of the last up-to-1000 training episodes at each evaluation (NaN before the
        first episode, and everywhere when ``evaluations.csv`` has no ``train_mean_return`` column)
    :param total_timesteps: env steps the run is meant to do (``None`` when ``run.json`` does not say)
    :param eval_episodes: greedy episodes behind each evaluation (``None`` when ``run.json`` does not say)
    :param episode_lengths: the distinct lengths of its training episodes (``()`` without ``episodes.csv``)
    :param bonus: SCIC's bonus log (``None`` for runs without ``bonus.csv``)
    """

    grid: str
    task: str
    group: str
    seed: int
    timesteps: np.ndarray
    returns: np.ndarray
    finished: bool
    run_id: str
    train_returns: np.ndarray
    total_timesteps: int | None
    eval_episodes: int | None
    episode_lengths: tuple[int, ...]
    bonus: BonusLog | None = None


@dataclasses.dataclass(frozen=True)
class Band:
    """
    A learning curve over seeds: the mean and its 95 % stratified-bootstrap interval at each evaluation.

    :param timesteps: ``(T,)`` env steps
    :param mean: ``(T,)`` mean over seeds
    :param lower: ``(T,)`` lower end of the interval
    :param upper: ``(T,)`` upper end
    :param n_runs: seeds behind it
    """

    timesteps: np.ndarray
    mean: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    n_runs: int


@dataclasses.dataclass(frozen=True)
class BonusCurve:
    """
    A group's bonus / extrinsic ratio over training: the mean over its seeds at each evaluation point.

    :param timesteps: ``(T,)`` env steps
    :param mean: ``(T,)`` mean over the seeds where the ratio is defined (NaN where it is defined for none)
    :param n_runs: seeds behind it
    """

    timesteps: np.ndarray
    mean: np.ndarray
    n_runs: int


@dataclasses.dataclass(frozen=True)
class GridInfo:
    """
    What ``grid.json`` says about a grid, completed by what its run folders hold.

    :param name: the grid's name
    :param groups: every group, in legend order: those ``grid.json`` lists, then any other found in its runs
    :param reference: the group every other one is compared with (``None``: no comparison)
    :param tasks: env ids, in panel order: those ``grid.json`` lists, then any other found
    :param missing: group -> why its method could not run
    :param planned: ``(task, group)`` -> run ids ``grid.json`` plans
    :param eval_episodes: the distinct numbers of greedy episodes per evaluation the runs record
    :param code: the code version ``grid.json`` records (``{}`` when it does not)
    """

    name: str
    groups: tuple[str, ...]
    reference: str | None
    tasks: tuple[str, ...]
    missing: dict[str, str]
    planned: dict[tuple[str, str], frozenset[str]]
    eval_episodes: tuple[int, ...]
    code: dict[str, Any]


@contextlib.contextmanager
def seeded_numpy(seed: int) -> Iterator[None]:
    """Seed NumPy's global generator for the block (rliable samples from it) and restore it after."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _column(rows: list[dict[str, float]], name: str) -> np.ndarray:
    # A column a file does not have reads as NaN, so that files of older runs still load.
    return np.array([row.get(name, np.nan) for row in rows], dtype=float)


def _episode_lengths(path: Path) -> tuple[int, ...]:
    if not path.is_file():
        return ()
    # Only the length column, split by hand: a run of 2e6 env steps has 80,000 episode rows.
    with path.open() as f:
        header = f.readline().strip().split(",")
        if header == [""]:
            return ()  # written before the first episode ended
        if "length" not in header:
            raise ValueError(f"{path} must have a length column, got the columns {header}")
        column = header.index("length")
        return tuple(sorted({int(float(line.split(",")[column])) for line in f if line.strip()}))


def _bonus_log(path: Path) -> BonusLog | None:
    if not path.is_file():
        return None
    rows = read_csv(path)
    return BonusLog(_column(rows, "timesteps"), _column(rows, "bonus_to_extrinsic"))


def load_curves(grid_dir: Path) -> list[RunCurve]:
    """
    Read every run of a grid folder (``<out>/runs/<grid>``) that has evaluations.

    :param grid_dir: the folder
    :return: the runs, in folder order
    """
    curves = []
    for record_path in sorted(grid_dir.glob("*/run.json")):
        folder = record_path.parent
        if not (folder / "evaluations.csv").is_file():
            continue  # started, but no evaluation written yet
        record = json.loads(record_path.read_text())
        rows = read_csv(folder / "evaluations.csv")
        total, episodes = record.get("total_timesteps"), record.get("eval_episodes")
        if episodes is None and "task" in record:
            episodes = default_eval_episodes(record["task"])  # the run's per-task default
        curves.append(
            RunCurve(
                grid=record.get("grid", grid_dir.name),
                task=record["task"],
                group=record["group"],
                seed=int(record["seed"]),
                timesteps=_column(rows, "timesteps"),
                returns=_column(rows, "mean_return"),
                finished=bool(record["finished"]),
                run_id=record.get("run_id", folder.name),
                train_returns=_column(rows, "train_mean_return"),
                total_timesteps=None if total is None else int(total),
                eval_episodes=None if episodes is None else int(episodes),
                episode_lengths=_episode_lengths(folder / "episodes.csv"),
                bonus=_bonus_log(folder / "bonus.csv"),
            )
        )
    return curves


def _in_order(*sequences: Iterable[str]) -> tuple[str, ...]:
    # Every distinct item, in the order of first appearance.
    return tuple(dict.fromkeys(item for sequence in sequences for item in sequence))


def _missing_groups(method: str, groups: tuple[str, ...], runs: list[dict[str, Any]]) -> list[str]:
    # The groups of a method that could not run: those grid.json gives it, else those named after its label.
    listed = [run["group"] for run in runs if run.get("method") == method and "group" in run]
    if listed:
        return list(dict.fromkeys(listed))
    label = METHODS[method].label if method in METHODS else method
    named = [group for group in groups if group == label or group.startswith(f"{label},")]
    return named or [label]


def load_grid_info(grid_dir: Path, curves: list[RunCurve]) -> GridInfo:
    """
    Read ``grid.json`` of a grid folder and complete it with the runs found.

    Its ``grid`` entry gives the groups (legend order), the reference group and the tasks; without it (a folder
    written before ``grid.json`` had one) the groups and tasks are taken in the order they are found and no group
    is a reference.

    :param grid_dir: the folder
    :param curves: its runs (:func:`load_curves`)
    :return: the grid
    """
    path = grid_dir / "grid.json"
    if not path.is_file():
        raise ValueError(f"grid_dir must be a grid folder holding grid.json, got {grid_dir}")
    record = json.loads(path.read_text())
    definition = record.get("grid") or {}
    runs = [run for run in record.get("runs", []) if isinstance(run, dict)]
    groups = _in_order(
        definition.get("groups") or [], (run["group"] for run in runs if "group" in run), (run.group for run in curves)
    )
    missing = {
        group: str(reason)
        for method, reason in (record.get("missing") or {}).items()
        for group in _missing_groups(method, groups, runs)
    }
    groups = _in_order(groups, missing)
    reference = definition.get("reference")
    if reference is not None and reference not in groups:
        raise ValueError(f"reference {reference!r} in {path} must be one of the grid's groups {list(groups)}")
    tasks = _in_order(
        definition.get("tasks") or [], (run["task"] for run in runs if "task" in run), (run.task for run in curves)
    )
    planned: dict[tuple[str, str], set[str]] = {}
    for run in runs:
        if {"task", "group", "run_id"} <= set(run):
            planned.setdefault((run["task"], run["group"]), set()).add(str(run["run_id"]))
    episodes = [
        default_eval_episodes(run["task"]) if run.get("eval_episodes") is None and "task" in run else run.get("eval_episodes")
        for run in runs
    ] + [run.eval_episodes for run in curves]
    episodes.append((record.get("settings") or {}).get("eval_episodes"))
    return GridInfo(
        name=str(definition.get("name") or grid_dir.name),
        groups=groups,
        reference=reference,
        tasks=tasks,
        missing=missing,
        planned={key: frozenset(ids) for key, ids in planned.items()},
        eval_episodes=tuple(sorted({int(n) for n in episodes if n is not None})),
        code=dict(record.get("code") or {}),
    )


def score_matrix(runs: list[RunCurve], field: str = "returns") -> tuple[np.ndarray, np.ndarray]:
    """
    Stack the curves of runs evaluated at the same env steps, cut to the evaluations they all have.

    :param runs: runs of one task and group
    :param field: which curve: ``returns`` (greedy) or ``train_returns`` (training-mean)
    :return: ``(T,)`` env steps and ``(n_runs, T)`` values
    """
    if not runs:
        raise ValueError("runs must hold at least one run")
    if field not in ("returns", "train_returns"):
        raise ValueError(f"field must be 'returns' or 'train_returns', got {field!r}")
    length = min(len(run.timesteps) for run in runs)
    steps = runs[0].timesteps[:length]
    for run in runs:
        if not np.array_equal(run.timesteps[:length], steps):
            raise ValueError(f"runs of {run.task} / {run.group} were evaluated at different env steps")
    return steps, np.stack([getattr(run, field)[:length] for run in runs])


def _interval(
    scores: np.ndarray | tuple[np.ndarray, np.ndarray], func: Callable[..., Any], reps: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    # One key per call, so that each quantity gets its own seeded bootstrap.
    with seeded_numpy(seed):
        points, intervals = rly.get_interval_estimates({"x": scores}, func, reps=reps, confidence_interval_size=CONFIDENCE)
    return np.atleast_1d(points["x"]), np.asarray(intervals["x"]).reshape(2, -1)


def curve_band(timesteps: np.ndarray, scores: np.ndarray, reps: int = 2000, seed: int = 0) -> Band:
    """
    Mean over seeds at each evaluation and its 95 % stratified-bootstrap interval (one task: over seeds).

    :param timesteps: ``(T,)`` env steps
    :param scores: ``(n_runs, T)`` returns
    :param reps: bootstrap replications
    :param seed: bootstrap seed
    :return: the band
    """
    per_task = scores[:, None, :]  # rliable's (runs, tasks, evaluations) layout

    def mean_per_evaluation(values: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_mean(values[..., t]) for t in range(values.shape[-1])])

    mean, interval = _interval(per_task, mean_per_evaluation, reps, seed)
    return Band(timesteps, mean, interval[0], interval[1], len(scores))


def iqm_interval(final: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """
    Interquartile mean of final returns and its 95 % stratified-bootstrap interval.

    rliable's IQM is the 25 % trimmed mean (``scipy.stats.trim_mean``): ``floor(n / 4)`` runs are cut at each end,
    so 3 runs give their mean, 4 the mean of the middle two, 5 the mean of the middle three.

    :param final: ``(n_runs, n_tasks)`` final returns
    :param reps: bootstrap replications
    :param seed: bootstrap seed
    :return: IQM, lower, upper
    """
    point, interval = _interval(final, lambda x: np.array([metrics.aggregate_iqm(x)]), reps, seed)
    return float(point[0]), float(interval[0, 0]), float(interval[1, 0])


def improvement_interval(x: np.ndarray, y: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """
    Probability that a run of X beats a run of Y (averaged over tasks), with its 95 % interval.

    :param x: ``(n_runs_x, n_tasks)`` final returns of X
    :param y: ``(n_runs_y, n_tasks)`` final returns of Y
    :param reps: bootstrap replications
    :param seed: bootstrap seed
    :return: P(X > Y), lower, upper
    """
    point, interval = _interval((x, y), metrics.probability_of_improvement, reps, seed)
    return float(point[0]), float(interval[0, 0]), float(interval[1, 0])


def runs_to_draw(runs: list[RunCurve]) -> list[RunCurve]:
    """
    The runs a group's curve is drawn from: its finished runs once it has some, else all of them.

    An unfinished run would cut a curve short at the steps it has reached.

    :param runs: the runs of one task and group
    :return: those to draw
    """
    return [run for run in runs if run.finished] or runs


def bonus_curves(curves: list[RunCurve]) -> dict[str, dict[str, BonusCurve]]:
    """
    The mean bonus / extrinsic ratio over training of every task and group whose runs wrote ``bonus.csv``.

    As for the return bands, a group's curve is drawn from :func:`runs_to_draw`.

    :param curves: runs of one grid
    :return: ``{task: {group: curve}}``, only tasks with at least one run with a bonus log
    """
    result: dict[str, dict[str, BonusCurve]] = {}
    for task, group in dict.fromkeys((run.task, run.group) for run in curves if run.bonus is not None):
        runs = runs_to_draw([run for run in curves if run.task == task and run.group == group and run.bonus is not None])
        logs = [run.bonus for run in runs if run.bonus is not None]  # (all of them: the filter narrows the type)
        length = min(len(log.timesteps) for log in logs)
        steps = logs[0].timesteps[:length]
        if any(not np.array_equal(log.timesteps[:length], steps) for log in logs):
            raise ValueError(f"bonus logs of {task} / {group} were written at different env steps")
        ratios = np.stack([log.bonus_to_extrinsic[:length] for log in logs])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a point where no seed has a ratio stays NaN
            mean = np.nanmean(ratios, axis=0)
        result.setdefault(task, {})[group] = BonusCurve(steps, mean, len(logs))
    return result


def late_bonus_rows(timesteps: np.ndarray, end: float, fraction: float = FINAL_FRACTION) -> np.ndarray:
    """
    Which ``bonus.csv`` rows cover the last ``fraction`` of training up to env step ``end``.

    A row at step t covers the estimator updates since the previous row, so the row at exactly
    ``(1 - fraction) * end`` covers the steps before that boundary and is left out. A run stopped before
    ``(1 - fraction) * end`` has no rows in the window.

    :param timesteps: ``(K,)`` env steps of the rows, increasing
    :param end: the last env step of the window (the run's total steps, or its last row for a run still going)
    :param fraction: the share of training at the end, in ``(0, 1]``
    :return: ``(K,)`` boolean mask
    """
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    return np.asarray(timesteps, dtype=float) > (1 - fraction) * end


def final_bonus_ratio(run: RunCurve, fraction: float = FINAL_FRACTION) -> float | None:
    """
    A run's mean bonus / extrinsic ratio over the last ``fraction`` of its training (rows of :func:`late_bonus_rows`).

    :param run: the run
    :param fraction: the share of training at the end, in ``(0, 1]``
    :return: the mean over those rows where it is defined, ``None`` without a bonus log or a defined value
    """
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    if run.bonus is None or len(run.bonus.timesteps) == 0:
        return None
    end = run.total_timesteps if run.total_timesteps is not None else float(run.bonus.timesteps[-1])
    values = run.bonus.bonus_to_extrinsic[late_bonus_rows(run.bonus.timesteps, end, fraction)]
    values = values[np.isfinite(values)]
    return float(values.mean()) if len(values) else None


def late_mean(timesteps: np.ndarray, values: np.ndarray, fraction: float = FINAL_FRACTION) -> float:
    """
    The mean of a curve over its points from ``(1 - fraction)`` of its last step on.

    :param timesteps: ``(T,)`` env steps, increasing
    :param values: ``(T,)`` the curve
    :param fraction: the share of the steps at the end, in ``(0, 1]``
    :return: the mean over those points (at least the last)
    """
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    if len(timesteps) == 0:
        raise ValueError("timesteps must hold at least one evaluation")
    return float(values[timesteps >= (1 - fraction) * timesteps[-1]].mean())


def late_greedy_return(run: RunCurve, fraction: float = FINAL_FRACTION) -> float:
    """
    A run's mean greedy return over the evaluations of the last ``fraction`` of its env steps (:func:`late_mean`).

    One evaluation point carries the noise of its greedy episodes (on Predator-Prey a standard error near 8 from
    100 episodes); the mean over the points from ``(1 - fraction)`` of the last step on (21 points at 1M steps
    with 5,000 steps between them) carries far less, at the price of averaging a still-learning policy.

    :param run: the run
    :param fraction: the share of the steps at the end, in ``(0, 1]``
    :return: the mean over those points (at least the last)
    """
    if len(run.timesteps) == 0:
        raise ValueError(f"run {run.run_id} has no evaluations")
    return late_mean(run.timesteps, run.returns, fraction)


def _estimate(point: float, lower: float | None, upper: float | None, note: str | None = None) -> dict[str, Any]:
    return {"point": float(point), "lower": lower, "upper": upper, "note": note}


def _iqm_estimate(final: np.ndarray, reps: int, seed: int) -> dict[str, Any] | None:
    if len(final) == 0:
        return None
    if len(final) == 1:
        return _estimate(float(final[0, 0]), None, None, SINGLE_SEED)
    return _estimate(*iqm_interval(final, reps, seed))


def _improvement_estimate(final: np.ndarray, reference: np.ndarray, reps: int, seed: int) -> dict[str, Any] | None:
    if len(final) == 0 or len(reference) == 0:
        return None
    if len(final) == 1 or len(reference) == 1:
        # The bootstrap cannot resample a single seed: the interval would hide that side's spread.
        point = float(metrics.probability_of_improvement(final, reference))
        return _estimate(point, None, None, SINGLE_SEED if len(final) == 1 else SINGLE_REFERENCE_SEED)
    return _estimate(*improvement_interval(final, reference, reps, seed))


def _mean_or_none(values: Iterable[float | None]) -> float | None:
    finite = [value for value in values if value is not None and np.isfinite(value)]
    return float(np.mean(finite)) if finite else None


def final_table(curves: list[RunCurve], info: GridInfo, reps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """
    The table of final results of a grid, as plain JSON values (what ``<grid>_table.json`` holds).

    One row per task and group that has runs on the task, planned or found, or whose method could not run
    (a grid whose arms give a group to some tasks only has no row for it on the others): finished and planned
    runs, the IQM of the final greedy returns with its 95 % interval, the mean final training-mean return, the
    mean bonus / extrinsic ratio over the last 10 % of training (groups with a bonus log) and P(group >
    reference) with its 95 % interval; then the same IQM and P(group > reference) of each run's mean greedy
    return over its last 10 % of steps (:func:`late_greedy_return`). Only runs that did all their env steps
    count in the final statistics; an estimate from a single seed has no interval (its ``note`` says so).

    :param curves: runs of the grid (:func:`load_curves`)
    :param info: the grid (:func:`load_grid_info`)
    :param reps: bootstrap replications
    :param seed: bootstrap seed
    :return: the table
    """
    finished = {
        (task, group): [run for run in curves if run.finished and run.task == task and run.group == group]
        for task in info.tasks
        for group in info.groups
    }
    final = {key: np.array([[run.returns[-1]] for run in runs]).reshape(-1, 1) for key, runs in finished.items()}
    late = {key: np.array([[late_greedy_return(run)] for run in runs]).reshape(-1, 1) for key, runs in finished.items()}
    rows = []
    for task in info.tasks:
        for group in info.groups:
            runs = finished[task, group]
            found = {run.run_id for run in curves if run.task == task and run.group == group}
            if not found and not info.planned.get((task, group)) and group not in info.missing:
                continue
            has_bonus = any(run.bonus is not None for run in curves if run.task == task and run.group == group)
            reference = info.reference
            better = late_better = None
            if reference is not None and group != reference:
                better = _improvement_estimate(final[task, group], final[task, reference], reps, seed)
                late_better = _improvement_estimate(late[task, group], late[task, reference], reps, seed)
            rows.append(
                {
                    "task": task,
                    "group": group,
                    "missing": info.missing.get(group),
                    "finished": len(runs),
                    "total": len(found | info.planned.get((task, group), frozenset())),
                    "seeds": sorted(run.seed for run in runs),
                    "final_return_iqm": _iqm_estimate(final[task, group], reps, seed),
                    "final_train_mean_return": _mean_or_none(float(run.train_returns[-1]) for run in runs),
                    "bonus_to_extrinsic_final": _mean_or_none(final_bonus_ratio(run) for run in runs) if has_bonus else None,
                    "p_better_than_reference": better,
                    "late_return_iqm": _iqm_estimate(late[task, group], reps, seed),
                    "p_late_better_than_reference": late_better,
                }
            )
    lengths = sorted({length for run in curves for length in run.episode_lengths})
    return {
        "grid": info.name,
        "groups": list(info.groups),
        "reference": info.reference,
        "tasks": list(info.tasks),
        "eval_episodes": list(info.eval_episodes),
        "episode_lengths": lengths,
        "definitions": DEFINITIONS,
        "final_fraction": FINAL_FRACTION,
        "bootstrap": {"reps": reps, "seed": seed, "confidence": CONFIDENCE},
        "code": info.code,
        "rows": rows,
    }


def grid_table(grid_dir: Path, reps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """
    Recompute the table of final results of a grid folder from its CSVs (what ``<grid>_table.json`` holds).

    :param grid_dir: the folder (``<out>/runs/<grid>``)
    :param reps: bootstrap replications
    :param seed: bootstrap seed
    :return: the table (:func:`final_table`)
    """
    curves = load_curves(grid_dir)
    return final_table(curves, load_grid_info(grid_dir, curves), reps, seed)
