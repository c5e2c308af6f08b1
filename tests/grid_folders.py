"""Grid folders written by hand, in the on-disk format ``python -m sb3_scic.experiments run`` writes.

The figures and tables are tested on these instead of on trained runs, so every number behind them is known.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sb3_scic.experiments.run import EVALUATION_FIELDS as EVALUATION_COLUMNS
from sb3_scic.scic.bonus_accounting import BONUS_FIELDS as BONUS_COLUMNS


def _csv(path: Path, columns: Sequence[str], rows: list[dict[str, float]]) -> None:
    lines = [",".join(columns)] + [",".join(repr(float(row[c])) for c in columns) for row in rows]
    path.write_text("\n".join(lines) + "\n")


def write_run(
    grid_dir: Path,
    *,
    task: str,
    group: str,
    method: str,
    seed: int,
    steps: Sequence[int],
    returns: Sequence[float],
    train: Sequence[float] | None = None,
    bonus: Sequence[float] | None = None,
    finished: bool = True,
    total_timesteps: int | None = None,
    eval_episodes: int = 10,
    episode_length: int = 25,
    alpha: float | None = None,
) -> dict[str, Any]:
    """
    Write one run folder: ``run.json``, ``evaluations.csv``, ``episodes.csv`` and, with ``bonus``, ``bonus.csv``.

    :param grid_dir: the grid folder
    :param task: env id
    :param group: its group
    :param method: its method name
    :param seed: its seed
    :param steps: env steps of the evaluations done (fewer than planned for an unfinished run)
    :param returns: greedy return of each evaluation
    :param train: training-mean return of each evaluation (``None``: a file without that column)
    :param bonus: bonus / extrinsic ratio of each evaluation point (``None``: no ``bonus.csv``)
    :param finished: whether it did all its env steps
    :param total_timesteps: its planned env steps (default: the last of ``steps``)
    :param eval_episodes: greedy episodes per evaluation
    :param episode_length: length of its training episodes
    :param alpha: SCIC's bonus weight
    :return: its entry of ``grid.json``'s runs
    """
    total = steps[-1] if total_timesteps is None else total_timesteps
    run_id = f"{task.split('/')[-1].removesuffix('-v0')}_{method}_{group.replace(' ', '').replace(',', '_')}_seed{seed}"
    folder = grid_dir / run_id
    folder.mkdir(parents=True)
    columns = EVALUATION_COLUMNS if train is not None else tuple(c for c in EVALUATION_COLUMNS if c != "train_mean_return")
    rows = [
        {"timesteps": s, "mean_return": r, "std_return": 0.0, "train_mean_return": math.nan, "wall_time_s": 1.0}
        for s, r in zip(steps, returns, strict=True)
    ]
    for row, value in zip(rows, train or [], strict=False):
        row["train_mean_return"] = value
    _csv(folder / "evaluations.csv", columns, rows)
    episodes = [
        {"timesteps": (k + 1) * episode_length, "return": 0.0, "length": episode_length, "wall_time_s": 0.0} for k in range(3)
    ]
    _csv(folder / "episodes.csv", ("timesteps", "return", "length", "wall_time_s"), episodes)
    if bonus is not None:
        bonus_rows = [
            {
                "timesteps": s,
                "updates": 10.0,
                "bonus_per_step": ratio,
                "extrinsic_per_step": -1.0,
                "bonus_to_extrinsic": ratio,
                "ci_inside_view": math.nan,
                "ci_outside_view": math.nan,
            }
            for s, ratio in zip(steps, bonus, strict=True)
        ]
        _csv(folder / "bonus.csv", BONUS_COLUMNS, bonus_rows)
    spec = {
        "grid": grid_dir.name,
        "task": task,
        "method": method,
        "seed": seed,
        "timesteps": total,
        "alpha": alpha,
        "eval_episodes": eval_episodes,
        "run_id": run_id,
        "group": group,
    }
    record = {**spec, "total_timesteps": total, "env_steps": steps[-1], "finished": finished}
    (folder / "run.json").write_text(json.dumps(record))
    return spec


def write_grid_json(
    grid_dir: Path,
    runs: list[dict[str, Any]],
    definition: dict[str, Any] | None = None,
    missing: dict[str, str] | None = None,
) -> None:
    """
    Write ``grid.json``.

    :param grid_dir: the grid folder
    :param runs: the entries :func:`write_run` returned
    :param definition: its ``grid`` entry (name, groups, reference, tasks); ``None``: a file without one
    :param missing: method -> why it could not run
    """
    record: dict[str, Any] = {"runs": runs, "settings": {}, "code": {"commit": "abc", "dirty": False}}
    record["missing"] = missing or {}
    if definition is not None:
        record["grid"] = definition
    grid_dir.mkdir(parents=True, exist_ok=True)
    (grid_dir / "grid.json").write_text(json.dumps(record))
