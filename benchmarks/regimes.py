"""
PredatorPrey3 in both training regimes, side by side: the paper's Algorithm 1 and PMIC's release protocol.

Algorithm 1 (one update per 25-step episode, lr 1e-3, Gaussian noise 0.1, one critic per agent) is the
``influence`` grid; PMIC's protocol (one update per 100 env steps, actor lr 1e-4, decaying Ornstein-Uhlenbeck
noise, one team critic) is the ``pmic_protocol`` grid. Both record, at every evaluation, the greedy return (mean
of 100 fixed-seed episodes, team mean per step summed over the episode) and the training-mean return (the mean
of the last up-to-1000 training episodes, PMIC's metric), which on Predator-Prey, where every predator gets the
same reward, are on one scale.

The figure has the two quantities in its rows and the two regimes in its columns, the axes shared (equal env
steps line up): each arm's mean over its runs and the 95 % stratified-bootstrap interval (as ``experiments plot`` draws
them; a group with finished runs is drawn from those only). PMIC's own release, where ``--release`` gives its
curves (``benchmarks.pmic_release_curves``), is drawn per seed in the training-mean panel of its protocol.

The JSON gives, at each of :data:`STEPS` and for every regime and arm, the runs that reached it and the mean,
smallest and largest value of both quantities over them, so that arms are compared at equal env steps.

Example::

    python -m benchmarks.regimes --release benchmarks/results/pmic_release/release_curves.csv
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import EngFormatter

from benchmarks.pmic_parity import read_release
from sb3_scic.common.atomic_files import atomic_write_text
from sb3_scic.experiments.figures import TRAIN_LABEL, bands_by_task
from sb3_scic.experiments.stats import RunCurve, load_curves

RESULTS = pathlib.Path(__file__).parent / "results"
TASK = "sb3_scic/PredatorPrey3-v0"
#: regime label -> its grid folder
REGIMES = {
    "Algorithm 1 (influence grid)": RESULTS / "influence_grid" / "runs" / "influence",
    "PMIC's release protocol (pmic_protocol grid)": RESULTS / "pmic_protocol_grid" / "runs" / "pmic_protocol",
}
STEPS = (200_000, 500_000, 1_000_000, 2_000_000)
FIELDS = {"returns": "greedy return", "train_returns": TRAIN_LABEL}


def value_at(run: RunCurve, field: str, step: int) -> float | None:
    """A run's value at an evaluation step, or ``None`` when it has no finite value there."""
    hits = np.flatnonzero(run.timesteps == step)
    if len(hits) == 0:
        return None
    value = float(getattr(run, field)[hits[0]])
    return value if np.isfinite(value) else None


def summary_at_steps(curves: list[RunCurve], steps: tuple[int, ...] = STEPS) -> dict[str, Any]:
    """
    Every arm's value at equal env steps.

    :param curves: the runs of one regime's grid on one task
    :param steps: the env steps
    :return: ``{group: {step: {field: {"runs", "mean", "min", "max"}}}}``; a step no run reached is left out
    """
    table: dict[str, Any] = {}
    for group in dict.fromkeys(run.group for run in curves):
        runs = [run for run in curves if run.group == group]
        for step in steps:
            for field in FIELDS:
                values = [v for v in (value_at(run, field, step) for run in runs) if v is not None]
                if values:
                    table.setdefault(group, {}).setdefault(str(step), {})[field] = {
                        "runs": len(values),
                        "mean": float(np.mean(values)),
                        "min": float(np.min(values)),
                        "max": float(np.max(values)),
                    }
    return table


def regimes_figure(
    curves: dict[str, list[RunCurve]],
    release: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] | None,
    reps: int = 2000,
    seed: int = 0,
) -> Figure:
    """
    The two quantities (rows) in both regimes (columns).

    :param curves: regime label -> its runs on the task, in :data:`REGIMES` order
    :param release: the release's training-mean curves by method (``{method: {seed: (steps, values)}}``), drawn in
        the last regime's training-mean panel, or ``None``
    :param reps: bootstrap replications
    :param seed: bootstrap seed
    :return: the figure
    """
    figure, axes = plt.subplots(len(FIELDS), len(curves), figsize=(6.0 * len(curves), 4.0 * len(FIELDS)),
                                squeeze=False, sharex=True, sharey="row")
    for column, (regime, runs) in enumerate(curves.items()):
        for row, (field, label) in enumerate(FIELDS.items()):
            ax = axes[row, column]
            bands = bands_by_task(runs, reps, seed, field=field).get(TASK, {})
            for index, (group, band) in enumerate(bands.items()):
                ax.plot(band.timesteps, band.mean, color=f"C{index}", label=f"{group} ({band.n_runs})")
                ax.fill_between(band.timesteps, band.lower, band.upper, color=f"C{index}", alpha=0.2, linewidth=0)
            if release and field == "train_returns" and column == len(curves) - 1:
                for index, (method, by_seed) in enumerate(sorted(release.items())):
                    for k, (_seed, (steps, values)) in enumerate(sorted(by_seed.items())):
                        ax.plot(steps, values, color=f"C{len(bands) + index}", linewidth=0.7, linestyle="--",
                                label=f"PMIC's release, {method} ({len(by_seed)} seed{'s' if len(by_seed) > 1 else ''})"
                                if k == 0 else None)
            ax.set_title(f"{regime}\n{label}", fontsize="medium")
            ax.set_xlabel("env steps")
            ax.set_ylabel(f"{label} (PredatorPrey3, team mean)")
            ax.xaxis.set_major_formatter(EngFormatter(sep=""))
            ax.legend(fontsize="x-small")
    figure.suptitle("PredatorPrey3 in both regimes: mean over seeds, 95% stratified-bootstrap interval")
    figure.tight_layout()
    return figure


def main(argv: list[str] | None = None) -> None:
    """Draw the figure and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].strip())
    parser.add_argument("--release", type=pathlib.Path, default=None,
                        help="the release's curves (CSV of benchmarks.pmic_release_curves)")
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS / "regimes" / "regimes")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap replications")
    args = parser.parse_args(argv)
    curves = {}
    for regime, folder in REGIMES.items():
        if not folder.is_dir():
            parser.error(f"{folder} does not exist: the regime {regime!r} has no runs")
        curves[regime] = [run for run in load_curves(folder) if run.task == TASK]
    release = read_release(args.release) if args.release is not None else None
    args.out.parent.mkdir(parents=True, exist_ok=True)
    figure = regimes_figure(curves, release, reps=args.reps)
    for suffix in (".png", ".pdf"):
        figure.savefig(args.out.with_suffix(suffix), dpi=120)
    plt.close(figure)
    record = {
        "description": __doc__.split("\n\n")[0].strip(),
        "command": "python -m benchmarks.regimes" + (f" --release {args.release}" if args.release else ""),
        "task": TASK,
        "steps": list(STEPS),
        "regimes": {regime: summary_at_steps(runs) for regime, runs in curves.items()},
    }
    atomic_write_text(args.out.with_suffix(".json"), json.dumps(record, indent=2) + "\n")
    for regime, table in record["regimes"].items():
        print(regime)
        for group, by_step in table.items():
            cells = [
                f"{int(step) // 1000}k: {entry['returns']['mean']:.1f} ({entry['returns']['runs']})"
                for step, entry in by_step.items() if "returns" in entry
            ]
            print(f"  {group:<36} greedy " + ", ".join(cells))


if __name__ == "__main__":
    main()
