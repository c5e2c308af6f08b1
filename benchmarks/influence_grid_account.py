"""The figures of the influence grid's account (benchmarks/README.md, "Influence grid") from its committed CSVs.

The grid's table (``python -m sb3_scic.experiments plot``) gives the final returns over seeds. The account also
quotes, per run, what the bonus measured and how a SCIC run's curve compares with the MADDPG run of the same
seed; this script computes those from the run folders alone and writes them as JSON:

- per run: final greedy and training-mean returns, the mean greedy return over the last 10 % of the steps
  reached, the env steps reached, and for SCIC runs the CI summed over the other agents (``bonus_per_step`` /
  alpha) when the bonus starts and over the last 10 % of the steps reached, the bonus / extrinsic ratio and the
  CI sum at chosen steps, the ratio over that last 10 %, and (tasks with a view radius) the median CI of pairs
  inside and outside the view from ``--view-from`` steps on, with the percentiles of their ratio;
- per literal-estimator run against the faithful run of its task, seed and alpha: its CI sum over the faithful
  one's at the chosen steps both reached, and over the last 10 % when both reached the same steps;
- per SCIC run against the reference run of its seed: the mean and largest difference of the greedy curves
  over their common evaluation points, and the share of differences from ``--compare-from`` steps on within one
  and two standard errors of a difference of two means (each point's ``std_return`` over sqrt(episodes));
- the reference runs' training-mean return at ``--train-mean-at`` steps;
- per arm (task, method, alpha): the spread (min, mean, max) of those figures over its finished seeds;
- with ``--bonus-share``: the same window statistics for a ``benchmarks.bonus_share`` CSV and for the grid's
  run of that task, seed and alpha, over ``--window``.

Beside the JSON it writes the same per-run figures as one markdown table (``--table``), one row per run, grouped
by task and arm, so that a reader can compare seeds without reading the JSON.

Example (the committed result)::

    python -m benchmarks.influence_grid_account --bonus-share benchmarks/results/bonus_share/PredatorPrey3_alpha0.01_seed0.csv
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
from typing import Any

import numpy as np

from sb3_scic.common.atomic_files import atomic_write_text
from sb3_scic.experiments.grids import default_eval_episodes
from sb3_scic.experiments.run import read_csv
from sb3_scic.experiments.stats import late_bonus_rows, late_mean, load_grid_info

ROOT = pathlib.Path(__file__).resolve().parents[1]
GRID_DIR = ROOT / "benchmarks" / "results" / "influence_grid" / "runs" / "influence"
#: The options the figures depend on, recorded in the JSON so that it can be recomputed.
CONFIG_KEYS = ("ratio_at", "view_from", "compare_from", "train_mean_at", "bonus_share", "window")
REFERENCE_METHOD = "maddpg"
#: The literal estimator's runs are compared with the faithful estimator's of the same task, seed and alpha.
LITERAL_METHOD, FAITHFUL_METHOD = "scic_literal", "scic_maddpg"


def _finite(values: list[float]) -> list[float]:
    return [value for value in values if math.isfinite(value)]


def bonus_summary(rows: list[dict[str, float]], alpha: float, ratio_at: list[int], view_from: int) -> dict[str, Any]:
    """
    What one run's ``bonus.csv`` says.

    :param rows: its rows
    :param alpha: the run's bonus weight
    :param ratio_at: env steps at which to report the bonus / extrinsic ratio and the CI sum (those the run reached)
    :param view_from: env steps from which the CI inside / outside the view is summarised
    :return: CI at the start and over the last 10 %, ratios, and the inside / outside medians where defined
    """
    defined = [row for row in rows if math.isfinite(row["bonus_per_step"])]
    if not defined:
        return {"started": False}
    # The same rows as the grid table's bonus column (``final_bonus_ratio``), for a run still going up to its last row.
    in_window = late_bonus_rows(np.array([row["timesteps"] for row in rows]), rows[-1]["timesteps"])
    last = [row for row, keep in zip(rows, in_window, strict=True) if keep and math.isfinite(row["bonus_per_step"])]
    summary: dict[str, Any] = {
        "started": True,
        "start_step": defined[0]["timesteps"],
        "ci_sum_at_start": defined[0]["bonus_per_step"] / alpha,
        "ratio_at_start": defined[0]["bonus_to_extrinsic"],
        "ci_sum_last_10_percent": float(np.mean([row["bonus_per_step"] / alpha for row in last])),
        "ratio_last_10_percent": float(np.mean([row["bonus_to_extrinsic"] for row in last])),
        "ratio_at": {int(row["timesteps"]): row["bonus_to_extrinsic"] for row in defined if row["timesteps"] in ratio_at},
        "ci_sum_at": {int(row["timesteps"]): row["bonus_per_step"] / alpha for row in defined if row["timesteps"] in ratio_at},
    }
    view = [row for row in defined if row["timesteps"] >= view_from]
    inside = np.array([row["ci_inside_view"] for row in view])
    outside = np.array([row["ci_outside_view"] for row in view])
    if len(view) and np.isfinite(inside).all() and np.isfinite(outside).all():
        ratio = inside / outside
        summary["view"] = {
            "from_step": view_from,
            "points": len(view),
            "median_inside": float(np.median(inside)),
            "median_outside": float(np.median(outside)),
            "share_inside_larger": float(np.mean(inside > outside)),
            "median_ratio": float(np.median(ratio)),
            "ratio_p10_p90": [float(v) for v in np.percentile(ratio, [10, 90])],
            "start_inside_outside": [defined[0]["ci_inside_view"], defined[0]["ci_outside_view"]],
        }
    return summary


def curve_comparison(run: list[dict[str, float]], reference: list[dict[str, float]], episodes: int,
                     compare_from: int) -> dict[str, Any]:
    """
    A run's greedy curve against the reference run of its seed, over their common evaluation points.

    :param run: the run's ``evaluations.csv`` rows
    :param reference: the reference run's rows
    :param episodes: greedy episodes per point
    :param compare_from: env steps from which the differences are set against their standard errors
    :return: common points, last common step, mean and largest difference, shares within one and two errors
    """
    ours = {row["timesteps"]: row for row in run}
    theirs = {row["timesteps"]: row for row in reference}
    steps = sorted(set(ours) & set(theirs))
    diff = np.array([ours[s]["mean_return"] - theirs[s]["mean_return"] for s in steps])
    later = [s for s in steps if s >= compare_from]
    later_diff = np.array([ours[s]["mean_return"] - theirs[s]["mean_return"] for s in later])
    error = np.array([math.hypot(ours[s]["std_return"], theirs[s]["std_return"]) / math.sqrt(episodes) for s in later])
    result: dict[str, Any] = {
        "points": len(steps),
        "last_step": steps[-1],
        "mean_difference": float(diff.mean()),
        "largest_difference": float(np.abs(diff).max()),
        "compare_from": compare_from,
    }
    # A run that has not reached ``compare_from`` has nothing to set against the errors yet: JSON null, not NaN.
    result["mean_standard_error"] = float(error.mean()) if later else None
    result["share_within_one_error"] = float(np.mean(np.abs(later_diff) < error)) if later else None
    result["share_within_two_errors"] = float(np.mean(np.abs(later_diff) < 2 * error)) if later else None
    return result


def window_summary(rows: list[dict[str, float]], step_key: str, window: tuple[int, int], alpha: float) -> dict[str, Any]:
    """Mean bonus and extrinsic reward per step and the median CI inside / outside the view over a window."""
    inside = [row for row in rows if window[0] < row[step_key] <= window[1]]
    return {
        "rows": len(inside),
        "mean_bonus_per_step": float(np.mean([row["bonus_per_step"] for row in inside])),
        "mean_extrinsic_per_step": float(np.mean([row["extrinsic_per_step"] for row in inside])),
        "mean_ci_sum": float(np.mean([row["bonus_per_step"] for row in inside])) / alpha,
        "median_ci_inside_view": float(np.median(_finite([row["ci_inside_view"] for row in inside]))),
        "median_ci_outside_view": float(np.median(_finite([row["ci_outside_view"] for row in inside]))),
    }


def ci_sum_over_faithful(literal: dict[str, Any], faithful: dict[str, Any]) -> dict[str, Any] | None:
    """
    How many times the literal estimator's CI sum is the faithful one's, on two runs of the same task, seed and
    alpha.

    :param literal: the literal run's entry (of :func:`account`)
    :param faithful: the faithful run's entry
    :return: the ratio at each step of ``ratio_at`` both reached and, when both reached the same steps, over the
        last 10 % of them; ``None`` while either bonus has not started
    """
    lit, fai = literal.get("bonus", {}), faithful.get("bonus", {})
    if not (lit.get("started") and fai.get("started")):
        return None
    at = {step: value / fai["ci_sum_at"][step] for step, value in lit["ci_sum_at"].items() if step in fai["ci_sum_at"]}
    # The last 10 % of two runs at different steps are different windows, so that ratio waits for both to meet.
    same_steps = literal["steps_reached"] == faithful["steps_reached"]
    last = lit["ci_sum_last_10_percent"] / fai["ci_sum_last_10_percent"] if same_steps else None
    return {"at": at, "last_10_percent": last}


def _spread(values: list[float]) -> dict[str, float]:
    return {"min": float(min(values)), "mean": float(np.mean(values)), "max": float(max(values))}


def arm_summary(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """
    One arm (task, method, alpha) over its finished runs: the spread (min, mean, max) over seeds of the per-run
    figures the account quotes for a whole arm. Unfinished runs are left out so that a figure does not move
    as a run goes on.

    :param entries: the arm's per-run entries (of :func:`account`)
    :return: the seeds finished and the spreads
    """
    done = sorted((entry for entry in entries if entry["finished"]), key=lambda entry: entry["seed"])
    summary: dict[str, Any] = {"seeds_finished": [entry["seed"] for entry in done]}
    if not done:
        return summary
    for key in ("final_greedy_return", "final_training_mean_return", "greedy_mean_last_10_percent"):
        summary[key] = _spread([entry[key] for entry in done])
    bonus = [entry["bonus"] for entry in done if entry.get("bonus", {}).get("started")]
    if bonus:
        for key in ("ci_sum_at_start", "ratio_at_start", "ci_sum_last_10_percent", "ratio_last_10_percent"):
            summary[key] = _spread([b[key] for b in bonus])
        views = [b["view"] for b in bonus if "view" in b]
        if views:
            for key in ("median_inside", "median_outside", "median_ratio", "share_inside_larger"):
                summary[f"view_{key}"] = _spread([view[key] for view in views])
    over = [entry["ci_sum_over_faithful"] for entry in done if entry.get("ci_sum_over_faithful")]
    if over:
        steps = sorted(set.intersection(*(set(o["at"]) for o in over)))
        summary["ci_sum_over_faithful_at"] = {str(step): _spread([o["at"][step] for o in over]) for step in steps}
        last = [o["last_10_percent"] for o in over if o["last_10_percent"] is not None]
        if last:
            summary["ci_sum_over_faithful_last_10_percent"] = _spread(last)
    against = [entry["against_reference"] for entry in done if "against_reference" in entry]
    if against:
        summary["curve_mean_difference"] = _spread([a["mean_difference"] for a in against])
        within = [a["share_within_two_errors"] for a in against if a["share_within_two_errors"] is not None]
        if within:
            summary["curve_share_within_two_errors"] = _spread(within)
    trained = [entry["training_mean_at"] for entry in done if "training_mean_at" in entry]
    if trained:
        steps = sorted(set.intersection(*(set(t) for t in trained)))
        summary["training_mean_at"] = {str(step): _spread([t[step] for t in trained]) for step in steps}
    return summary


def _relative(path: pathlib.Path) -> str:
    """A path as the JSON records it: relative to the repository when it lies inside."""
    path = path.resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def account(grid_dir: pathlib.Path, args: argparse.Namespace) -> dict[str, Any]:
    """
    Every figure of the account, from the run folders of ``grid_dir``.

    :param grid_dir: a grid's run folder (``<out>/runs/<grid>``)
    :param args: the options of :data:`CONFIG_KEYS` (``bonus_share`` a path or ``None``)
    :return: the JSON values
    """
    runs: dict[str, dict[str, Any]] = {}
    for folder in sorted(path for path in grid_dir.iterdir() if (path / "run.json").is_file()):
        record = json.loads((folder / "run.json").read_text())
        evaluations = read_csv(folder / "evaluations.csv")
        entry: dict[str, Any] = {
            "task": record["task"],
            "group": record["group"],
            "method": record["method"],
            "alpha": record["alpha"],
            "seed": record["seed"],
            "finished": record["finished"],
            "steps_reached": evaluations[-1]["timesteps"],
            "final_greedy_return": evaluations[-1]["mean_return"],
            "final_training_mean_return": evaluations[-1]["train_mean_return"],
            # The same late mean as the grid table's (less evaluation noise than the final point alone).
            "greedy_mean_last_10_percent": late_mean(
                np.array([row["timesteps"] for row in evaluations]), np.array([row["mean_return"] for row in evaluations])
            ),
            "_evaluations": evaluations,
            "_episodes": record["eval_episodes"] or default_eval_episodes(record["task"]),
        }
        if (folder / "bonus.csv").is_file() and record["alpha"]:
            entry["bonus"] = bonus_summary(read_csv(folder / "bonus.csv"), record["alpha"], args.ratio_at, args.view_from)
        runs[folder.name] = entry
    references = {(r["task"], r["seed"]): r for r in runs.values() if r["method"] == REFERENCE_METHOD}
    faithful = {(r["task"], r["seed"], r["alpha"]): r for r in runs.values() if r["method"] == FAITHFUL_METHOD}
    for entry in runs.values():
        twin = faithful.get((entry["task"], entry["seed"], entry["alpha"]))
        if entry["method"] == LITERAL_METHOD and twin is not None:
            ratio = ci_sum_over_faithful(entry, twin)
            if ratio is not None:
                entry["ci_sum_over_faithful"] = ratio
        reference = references.get((entry["task"], entry["seed"]))
        if entry["method"] != REFERENCE_METHOD and reference is not None:
            entry["against_reference"] = curve_comparison(
                entry["_evaluations"], reference["_evaluations"], entry["_episodes"], args.compare_from
            )
        if entry["method"] == REFERENCE_METHOD:
            at = {row["timesteps"]: row["train_mean_return"] for row in entry["_evaluations"]}
            entry["training_mean_at"] = {int(s): at[s] for s in args.train_mean_at if s in at}
    config = {key: getattr(args, key) for key in CONFIG_KEYS}
    if config["bonus_share"] is not None:
        config["bonus_share"] = _relative(config["bonus_share"])
    # The grid's own panel and legend order (grid.json, then any run it does not list), which the per-run table
    # follows.
    info = load_grid_info(grid_dir, [])
    result: dict[str, Any] = {
        "grid_dir": _relative(grid_dir),
        "config": config,
        "tasks": list(dict.fromkeys([*info.tasks, *(entry["task"] for entry in runs.values())])),
        "groups": list(dict.fromkeys([*info.groups, *(entry["group"] for entry in runs.values())])),
        "runs": {name: {k: v for k, v in entry.items() if not k.startswith("_")} for name, entry in runs.items()},
    }
    arms: dict[str, list[dict[str, Any]]] = {}
    for name, entry in result["runs"].items():
        arms.setdefault(name.rsplit("_seed", 1)[0], []).append(entry)
    result["arms"] = {arm: arm_summary(entries) for arm, entries in sorted(arms.items())}
    if args.bonus_share is not None:
        window = (args.window[0], args.window[1])  # a list when read back from the JSON
        name = args.bonus_share.stem  # <Task>_alpha<alpha>_seed<seed>
        task, alpha_part, seed_part = name.split("_")
        alpha, seed = float(alpha_part.removeprefix("alpha")), int(seed_part.removeprefix("seed"))
        grid_run = next(
            folder for folder, r in runs.items()
            if r["task"].endswith(f"/{task}-v0") and r["method"] == "scic_maddpg" and r["alpha"] == alpha and r["seed"] == seed
        )
        result["bonus_share_comparison"] = {
            "window": list(window),
            "bonus_share_csv": window_summary(read_csv(args.bonus_share), "total_timesteps", window, alpha),
            grid_run: window_summary(read_csv(grid_dir / grid_run / "bonus.csv"), "timesteps", window, alpha),
        }
    return result


#: The columns of :func:`runs_table`, each with what it shows.
TABLE_COLUMNS = (
    ("Run", "task, arm, seed"),
    ("Steps", "env steps reached (an unfinished run is marked *)"),
    ("Final", "greedy return at the last evaluation"),
    ("Last 10 %", "mean greedy return over the evaluations of the last 10 % of the steps reached"),
    ("Training-mean", "mean return of the last up-to-1000 training episodes at the last evaluation"),
    ("CI sum, start / last 10 %", "CI in nats summed over the other agents when the bonus starts / over the last 10 %"),
    ("Bonus / extrinsic, last 10 %", "the bonus summed over updates over the summed |extrinsic reward|, in %"),
    ("CI inside / outside view", "median CI of pairs inside / outside the view radius from --view-from steps on, and "
                                 "the median of their ratio"),
    ("Against MADDPG", "mean difference of the greedy curves over their common points, and the share of "
                       "differences from --compare-from steps on within two standard errors"),
)


def _number(value: float, digits: int = 2) -> str:
    """A figure with ``digits`` significant digits (small CI and bonus values span several decades)."""
    return f"{value:.{digits}g}"


def _run_row(entry: dict[str, Any]) -> list[str]:
    steps = f"{entry['steps_reached'] / 1000:g}k" + ("" if entry["finished"] else "*")
    task = entry["task"].split("/")[-1].removesuffix("-v0")
    cells = [
        f"{task}, {entry['group']}, seed {entry['seed']}",
        steps,
        f"{entry['final_greedy_return']:.2f}",
        f"{entry['greedy_mean_last_10_percent']:.2f}",
        f"{entry['final_training_mean_return']:.2f}",
    ]
    bonus = entry.get("bonus", {})
    if bonus.get("started"):
        cells.append(f"{_number(bonus['ci_sum_at_start'])} / {_number(bonus['ci_sum_last_10_percent'])}")
        cells.append(f"{_number(100 * bonus['ratio_last_10_percent'])} %")
        view = bonus.get("view")
        cells.append(
            f"{_number(view['median_inside'])} / {_number(view['median_outside'])} "
            f"(ratio {_number(view['median_ratio'])})" if view else ""
        )
    else:
        cells += ["", "", ""]
    against = entry.get("against_reference")
    if against is None:
        cells.append("reference" if entry["method"] == REFERENCE_METHOD else "")
    else:
        within = against["share_within_two_errors"]
        share = "" if within is None else f", {100 * within:.0f} % within 2 SE"
        cells.append(f"{against['mean_difference']:+.2f}{share}")
    return cells


def runs_table(result: dict[str, Any]) -> str:
    """
    The per-run figures of an account as a markdown table.

    :param result: what :func:`account` returns (or its JSON read back)
    :return: the markdown: a legend of the columns, then one row per run, by task and group in the grid's own
        order (``tasks`` and ``groups`` of the account, from ``grid.json``), then by seed
    """
    tasks, groups = result["tasks"], result["groups"]

    def order(entry: dict[str, Any]) -> tuple[int, int, int]:
        return tasks.index(entry["task"]), groups.index(entry["group"]), entry["seed"]

    lines = [
        "## Influence grid: per-run account",
        "",
        f"Computed by `python -m benchmarks.influence_grid_account` from `{result['grid_dir']}`. Greedy return: the "
        "team mean summed over the 25-step episode, each point the mean over the grid's greedy episodes.",
        "",
        *(f"- {title}: {meaning}" for title, meaning in TABLE_COLUMNS),
        "",
        "| " + " | ".join(title for title, _ in TABLE_COLUMNS) + " |",
        "|" + "---|" * len(TABLE_COLUMNS),
    ]
    for entry in sorted(result["runs"].values(), key=order):
        lines.append("| " + " | ".join(_run_row(entry)) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--grid-dir", type=pathlib.Path, default=GRID_DIR)
    parser.add_argument("--ratio-at", type=int, nargs="+", default=[150_000, 400_000, 600_000, 900_000])
    parser.add_argument("--view-from", type=int, default=200_000)
    parser.add_argument("--compare-from", type=int, default=100_000)
    parser.add_argument("--train-mean-at", type=int, nargs="+", default=[250_000, 1_000_000])
    parser.add_argument("--bonus-share", type=pathlib.Path, default=None, help="a benchmarks.bonus_share CSV")
    parser.add_argument("--window", type=int, nargs=2, default=[150_000, 200_000])
    parser.add_argument("--out", type=pathlib.Path, default=GRID_DIR.parents[1] / "account.json")
    parser.add_argument("--table", type=pathlib.Path, default=GRID_DIR.parents[1] / "account_runs.md",
                        help="where to write the per-run markdown table")
    args = parser.parse_args()
    if not args.grid_dir.is_dir():
        raise SystemExit(f"--grid-dir must be a grid's run folder, got {args.grid_dir}")
    result = account(args.grid_dir.resolve(), args)
    atomic_write_text(args.out, json.dumps(result, indent=2, allow_nan=False) + "\n")
    atomic_write_text(args.table, runs_table(result))
    print(f"wrote {args.out} and {args.table}")


if __name__ == "__main__":
    main()
