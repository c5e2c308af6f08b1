"""
Learning curves of PMIC's released code (yeshenpy/PMIC, ``run_maxminMADDPG.py``) from its tensorboard logs.

The release writes ``data/reward`` every 10 episodes: the mean over the last 1000 episodes of the episode
return of predator 0 (the sum over an episode's 25 steps of ``reward[0]``, i.e. +10 per predator touching
the prey per step). Its run folders are named ``PMIC_<MI_update_freq>_<max_adv_c>_<min_adv_c>_<env>_<seed>``
(``tensorboard/<name>/events.out.tfevents.*``), from which the run's settings are read back.

Example::

    python -m benchmarks.pmic_release_curves /path/to/pmic_release/tensorboard curves.csv --max-step 2000000

With ``--merge`` the CSV keeps the rows it has of other runs and gets those of the runs read, replacing any it
had of them: runs trained at different times (and whose tensorboard folders were not all kept) go into one CSV.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import re
from dataclasses import dataclass

from tensorboard.backend.event_processing import event_accumulator

#: the scalar the release logs its training return under
TAG = "data/reward"
#: ``"PMIC_%s_%s_%s_%s_%s" % (MI_update_freq, max_adv_c, min_adv_c, env_name, seed)`` (run_maxminMADDPG.py)
RUN_NAME = re.compile(r"^PMIC_(?P<freq>\d+)_(?P<max_c>[^_]+)_(?P<min_c>[^_]+)_(?P<env>.+)_(?P<seed>-?\d+)$")
COLUMNS = ("step", "data_reward", "run", "seed", "max_adv_c", "min_adv_c")


@dataclass(frozen=True)
class RunInfo:
    """
    The settings a release run's folder name encodes.

    :param name: the folder name
    :param seed: ``--seed``
    :param max_adv_c: ``--max_adv_c`` (the MINE lower-bound weight; 0 for plain MADDPG)
    :param min_adv_c: ``--min_adv_c`` (the CLUB upper-bound weight; 0 for plain MADDPG)
    :param env_name: ``--env_name``
    :param mi_update_freq: ``--MI_update_freq``
    """

    name: str
    seed: int
    max_adv_c: float
    min_adv_c: float
    env_name: str
    mi_update_freq: int


def parse_run_name(name: str) -> RunInfo:
    """
    :param name: a run folder name written by the release
    :return: the settings it encodes
    :raises ValueError: a name the release does not write
    """
    match = RUN_NAME.match(name)
    if match is None:
        raise ValueError(f"{name!r} is not a release run folder name (PMIC_<freq>_<max_c>_<min_c>_<env>_<seed>)")
    return RunInfo(
        name=name,
        seed=int(match["seed"]),
        max_adv_c=float(match["max_c"]),
        min_adv_c=float(match["min_c"]),
        env_name=match["env"],
        mi_update_freq=int(match["freq"]),
    )


def read_reward_curve(run_dir: pathlib.Path, max_step: int | None = None) -> list[tuple[int, float]]:
    """
    Every ``data/reward`` point of one run folder, sorted by step.

    A folder may hold several event files (a run restarted into the same folder); all are read, and for a
    step logged more than once the last value read wins.

    :param run_dir: a ``tensorboard/<run name>`` folder
    :param max_step: drop points after this env step (``None``: keep all)
    :return: ``(step, value)`` pairs
    """
    # size_guidance 0 keeps every point: the default reservoir keeps 10,000 scalars per tag and a 4e6-step
    # run logs 16,000.
    accumulator = event_accumulator.EventAccumulator(str(run_dir), size_guidance={event_accumulator.SCALARS: 0})
    accumulator.Reload()
    if TAG not in accumulator.Tags().get("scalars", []):
        return []
    points = {int(event.step): float(event.value) for event in accumulator.Scalars(TAG)}
    return sorted((step, value) for step, value in points.items() if max_step is None or step <= max_step)


def collect(tensorboard_dir: pathlib.Path, max_step: int | None = None) -> list[dict[str, object]]:
    """
    The rows of every run folder under ``tensorboard_dir`` whose name the release writes.

    :param tensorboard_dir: the release's ``tensorboard`` folder
    :param max_step: drop points after this env step (``None``: keep all)
    :return: one dict per point, keyed by :data:`COLUMNS`
    :raises FileNotFoundError: ``tensorboard_dir`` is not a folder
    """
    if not tensorboard_dir.is_dir():
        raise FileNotFoundError(f"{tensorboard_dir} is not a folder")
    rows: list[dict[str, object]] = []
    for run_dir in sorted(path for path in tensorboard_dir.iterdir() if path.is_dir()):
        try:
            info = parse_run_name(run_dir.name)
        except ValueError:
            continue  # not a release run (e.g. a folder someone put there)
        for step, value in read_reward_curve(run_dir, max_step):
            rows.append(
                {
                    "step": step,
                    "data_reward": value,
                    "run": info.name,
                    "seed": info.seed,
                    "max_adv_c": info.max_adv_c,
                    "min_adv_c": info.min_adv_c,
                }
            )
    return rows


def write_csv(rows: list[dict[str, object]], out: pathlib.Path) -> None:
    """
    :param rows: as returned by :func:`collect`
    :param out: the CSV to write (its folder is created)
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def merge(rows: list[dict[str, object]], existing: pathlib.Path) -> list[dict[str, object]]:
    """
    The rows of an existing CSV of other runs, followed by ``rows``.

    :param rows: as returned by :func:`collect`
    :param existing: a CSV written by :func:`write_csv`; its rows of the runs in ``rows`` are dropped
    :return: the merged rows, the existing ones first, in their order
    """
    replaced = {row["run"] for row in rows}
    with existing.open(newline="") as handle:
        reader = csv.DictReader(handle)
        if tuple(reader.fieldnames or ()) != COLUMNS:
            raise ValueError(f"{existing} has columns {reader.fieldnames}, expected {list(COLUMNS)}")
        kept: list[dict[str, object]] = [dict(row) for row in reader if row["run"] not in replaced]
    return kept + rows


def main(argv: list[str] | None = None) -> None:
    """
    :param argv: command-line arguments (``None``: ``sys.argv``)
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].strip())
    parser.add_argument("tensorboard_dir", type=pathlib.Path, help="the release's tensorboard folder")
    parser.add_argument("out", type=pathlib.Path, help="the CSV to write")
    parser.add_argument(
        "--max-step",
        type=int,
        default=None,
        help="keep points up to this env step (the release's loop runs to 4e6 steps with no option to stop earlier)",
    )
    parser.add_argument("--merge", action="store_true", help="keep the CSV's rows of other runs (see above)")
    args = parser.parse_args(argv)
    rows = collect(args.tensorboard_dir, args.max_step)
    if args.merge and args.out.is_file():
        rows = merge(rows, args.out)
    write_csv(rows, args.out)
    runs = sorted({str(row["run"]) for row in rows})
    print(f"{len(rows)} points from {len(runs)} run(s) -> {args.out}")
    for run in runs:
        steps = [int(row["step"]) for row in rows if row["run"] == run]  # type: ignore[call-overload]
        print(f"  {run}: steps {min(steps)}..{max(steps)} ({len(steps)} points)")


if __name__ == "__main__":
    main()
