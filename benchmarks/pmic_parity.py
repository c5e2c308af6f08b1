"""
Our MADDPG and PMIC-MADDPG in PMIC's protocol against PMIC's released code, in PMIC's metric, on PredatorPrey3.

PMIC's metric is the mean over the last 1000 training episodes of predator 0's episode return (the release's
``data/reward``; the grid runs' ``train_mean_return``, which on Predator-Prey, where every predator gets the same
reward, is the same quantity). The release's curves come from ``benchmarks.pmic_release_curves`` (a CSV of
``data/reward`` per run), ours from the ``pmic_protocol`` grid's ``evaluations.csv``. At every 250k env steps
from 500k on, each of our runs is placed against the release's runs of the same method: below, inside or
above the range of its seeds there (the release logs every 10 episodes, so its value at a step is the last one
logged at or before it).

With ``--swap``, the curves of the release's own training loop run on our env (``benchmarks.pmic_release_swap``,
read by ``benchmarks.pmic_release_curves``) are placed against the release's range the same way
(``swap_placement``) and drawn beside both: the release's algorithm on our env, which tells whether anything
of our env around a step makes our runs differ from the release's. With ``--reverse``, the runs of
``benchmarks.pmic_release_reverse`` (the grid's MADDPG trained on the release's env, a folder laid out as the
grid's) are placed and drawn the same way (``reverse_placement``): our algorithm on the release's env.
``--reverse-own`` does the same for those runs made with ``--generator own`` (``reverse_own_placement``), where
the release's env draws its resets and prey from a generator of its own instead of NumPy's global one.

PMIC's published points are read off its README figure (MPE predator-prey, 3 agents, 5 seeds): they are
approximate and drawn only to mark the scale.

Example::

    python -m benchmarks.pmic_release_curves /work/scratch/pmic_release/tensorboard \\
        benchmarks/results/pmic_release/release_curves.csv --max-step 2000000
    python -m benchmarks.pmic_parity --release benchmarks/results/pmic_release/release_curves.csv \\
        --grid benchmarks/results/pmic_protocol_grid/runs/pmic_protocol
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
import platform
from collections import defaultdict
from typing import Any

import numpy as np

from sb3_scic.common.atomic_files import atomic_write_text

RESULTS = pathlib.Path(__file__).parent / "results" / "pmic_release"
#: (method, env steps) -> PMIC's published training return, read off its README figure (approximate)
PUBLISHED = {
    "MADDPG": {1_000_000: 10.0, 2_000_000: 25.0, 4_000_000: 31.0},
    "PMIC": {2_000_000: 35.0, 4_000_000: 42.0},
}
#: the grid's methods and the release's coefficient settings of the same method
METHODS = {
    "MADDPG": {"grid": "maddpg_pmic_protocol", "release": (0.0, 0.0)},
    "PMIC": {"grid": "pmic_maddpg_pmic_protocol", "release": (0.01, 0.1)},
}
CHECK_STEPS = tuple(range(500_000, 2_000_001, 250_000))


def read_release(path: pathlib.Path) -> dict[str, dict[int, tuple[np.ndarray, np.ndarray]]]:
    """
    The release's curves by method.

    :param path: the CSV of ``benchmarks.pmic_release_curves``
    :return: ``{method: {seed: (steps, data_reward)}}``
    """
    rows: dict[tuple[str, int], list[tuple[int, float]]] = defaultdict(list)
    with path.open() as f:
        for row in csv.DictReader(f):
            coefficients = (float(row["max_adv_c"]), float(row["min_adv_c"]))
            method = next((name for name, spec in METHODS.items() if spec["release"] == coefficients), None)
            if method is not None:
                rows[(method, int(row["seed"]))].append((int(float(row["step"])), float(row["data_reward"])))
    curves: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] = defaultdict(dict)
    for (method, seed), points in rows.items():
        points.sort()
        curves[method][seed] = (np.array([p[0] for p in points]), np.array([p[1] for p in points]))
    return curves


def read_ours(grid_dir: pathlib.Path) -> dict[str, dict[int, tuple[np.ndarray, np.ndarray]]]:
    """
    Our runs' training-mean return by method.

    :param grid_dir: the ``pmic_protocol`` grid's folder (``<out>/runs/pmic_protocol``)
    :return: ``{method: {seed: (steps, train_mean_return)}}``
    """
    curves: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] = defaultdict(dict)
    for method, spec in METHODS.items():
        for run_dir in sorted(grid_dir.glob(f"PredatorPrey3_{spec['grid']}_seed*")):
            path = run_dir / "evaluations.csv"
            if not path.is_file():
                continue
            with path.open() as f:
                rows = [row for row in csv.DictReader(f) if row["train_mean_return"] not in ("", "nan")]
            seed = int(run_dir.name.rsplit("seed", 1)[1])
            curves[method][seed] = (
                np.array([int(float(row["timesteps"])) for row in rows]),
                np.array([float(row["train_mean_return"]) for row in rows]),
            )
    return curves


def value_at(steps: np.ndarray, values: np.ndarray, step: int) -> float | None:
    """The last value logged at or before ``step``, or ``None`` when the curve does not reach it."""
    if len(steps) == 0 or steps[-1] < step:
        return None
    return float(values[np.searchsorted(steps, step, side="right") - 1])


def placement(
    release: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]], ours: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]]
) -> list[dict[str, Any]]:
    """
    Each of our runs against the release's seed range of the same method, at every step of :data:`CHECK_STEPS`.

    :return: one row per (method, step, our seed) that both sides reach
    """
    rows = []
    for method in METHODS:
        for step in CHECK_STEPS:
            theirs = [value_at(*curve, step) for curve in release.get(method, {}).values()]
            theirs_reached = [value for value in theirs if value is not None]
            if not theirs_reached:
                continue
            low, high = min(theirs_reached), max(theirs_reached)
            for seed, curve in sorted(ours.get(method, {}).items()):
                value = value_at(*curve, step)
                if value is None:
                    continue
                where = "below" if value < low else "above" if value > high else "inside"
                rows.append(
                    {
                        "method": method,
                        "step": step,
                        "our_seed": seed,
                        "ours": value,
                        "release_min": low,
                        "release_max": high,
                        "release_seeds": len(theirs_reached),
                        "where": where,
                    }
                )
    return rows


def plot(
    release: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]],
    ours: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]],
    path: pathlib.Path,
    swap: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] | None = None,
    reverse: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] | None = None,
    reverse_own: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] | None = None,
) -> None:
    """
    One panel per method: release seeds, our seeds and PMIC's published points, in PMIC's metric.

    :param swap: the release's loop on our env (``--swap``), drawn too when given
    :param reverse: our MADDPG on the release's env (``--reverse``), drawn too when given
    :param reverse_own: the same on the release's env with a generator of its own (``--reverse-own``)
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(METHODS), figsize=(5.5 * len(METHODS), 4.0), sharey=True)
    for ax, method in zip(np.atleast_1d(axes), METHODS, strict=True):
        for index, (_seed, (steps, values)) in enumerate(sorted(release.get(method, {}).items())):
            ax.plot(steps, values, color="tab:gray", lw=1.0, label="PMIC release" if index == 0 else None)
        for index, (_seed, (steps, values)) in enumerate(sorted(ours.get(method, {}).items())):
            ax.plot(steps, values, color="tab:blue", lw=1.2, label="this project" if index == 0 else None)
        for index, (_seed, (steps, values)) in enumerate(sorted((swap or {}).get(method, {}).items())):
            ax.plot(steps, values, color="tab:orange", lw=1.2, ls="--",
                    label="PMIC release's loop on this project's env" if index == 0 else None)  # fmt: skip
        for index, (_seed, (steps, values)) in enumerate(sorted((reverse or {}).get(method, {}).items())):
            ax.plot(steps, values, color="tab:green", lw=1.2, ls=":",
                    label="this project's MADDPG on PMIC release's env" if index == 0 else None)  # fmt: skip
        for index, (_seed, (steps, values)) in enumerate(sorted((reverse_own or {}).get(method, {}).items())):
            ax.plot(steps, values, color="tab:purple", lw=1.2, ls="-.",
                    label="the same, release's env drawing from its own generator" if index == 0 else None)  # fmt: skip
        published = PUBLISHED[method]
        ax.scatter(list(published), list(published.values()), marker="x", color="tab:red", zorder=3,
                   label="PMIC's paper (read off its figure)")  # fmt: skip
        ax.set_title(f"{method}, PMIC protocol, PredatorPrey3")
        ax.set_xlabel("env steps")
        ax.set_xlim(0, 2_100_000)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    np.atleast_1d(axes)[0].set_ylabel("mean of the last 1000 training episodes'\npredator-0 return (PMIC's metric)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _last_steps(curves: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]]) -> dict[str, dict[str, int]]:
    return {method: {str(seed): int(curve[0][-1]) for seed, curve in runs.items()} for method, runs in curves.items()}


def main(argv: list[str] | None = None) -> None:
    """Write ``parity.json`` and ``parity.png``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].strip())
    parser.add_argument("--release", type=pathlib.Path, required=True, help="CSV of benchmarks.pmic_release_curves")
    parser.add_argument("--grid", type=pathlib.Path, required=True, help="the pmic_protocol grid's run folder")
    parser.add_argument("--swap", type=pathlib.Path, default=None,
                        help="CSV of benchmarks.pmic_release_curves for the release's loop on our env (pmic_release_swap)")
    parser.add_argument("--reverse", type=pathlib.Path, default=None,
                        help="folder of benchmarks.pmic_release_reverse's runs (our MADDPG on the release's env)")
    parser.add_argument("--reverse-own", type=pathlib.Path, default=None,
                        help="folder of benchmarks.pmic_release_reverse's runs with --generator own")
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS)
    args = parser.parse_args(argv)
    release, ours = read_release(args.release), read_ours(args.grid)
    swap = read_release(args.swap) if args.swap is not None else None
    reverse = read_ours(args.reverse) if args.reverse is not None else None
    reverse_own = read_ours(args.reverse_own) if args.reverse_own is not None else None
    rows = placement(release, ours)
    summary: dict[str, Any] = {
        "command": "python -m benchmarks.pmic_parity --release "
        f"{args.release.as_posix()} --grid {args.grid.as_posix()}"
        + (f" --swap {args.swap.as_posix()}" if args.swap is not None else "")
        + (f" --reverse {args.reverse.as_posix()}" if args.reverse is not None else "")
        + (f" --reverse-own {args.reverse_own.as_posix()}" if args.reverse_own is not None else ""),
        "metric": "mean of the last 1000 training episodes' predator-0 return (PMIC's data/reward)",
        "machine": f"{platform.machine()}, {platform.python_version()}",
        "release_runs_last_step": _last_steps(release),
        "our_runs_last_step": _last_steps(ours),
        "published": {method: {str(step): value for step, value in points.items()} for method, points in PUBLISHED.items()},
        "placement": rows,
    }
    if swap is not None:
        summary["swap_runs_last_step"] = _last_steps(swap)
        summary["swap_placement"] = placement(release, swap)
    if reverse is not None:
        summary["reverse_runs_last_step"] = _last_steps(reverse)
        summary["reverse_placement"] = placement(release, reverse)
    if reverse_own is not None:
        summary["reverse_own_runs_last_step"] = _last_steps(reverse_own)
        summary["reverse_own_placement"] = placement(release, reverse_own)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "parity.json", json.dumps(summary, indent=2) + "\n")
    plot(release, ours, args.out / "parity.png", swap, reverse, reverse_own)
    others = ("swap", "reverse", "reverse_own")
    labelled = [("ours", rows)] + [(label, summary.get(f"{label}_placement", [])) for label in others]
    for label, placed in labelled:
        for row in placed:
            print(
                f"{row['method']:6s} {row['step']:>9,d} seed {row['our_seed']}: {label} {row['ours']:6.2f}, release "
                f"[{row['release_min']:.2f}, {row['release_max']:.2f}] over {row['release_seeds']} seed(s): {row['where']}"
            )


if __name__ == "__main__":
    main()
