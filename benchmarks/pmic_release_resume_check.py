"""
Whether a release run stopped and resumed from its checkpoint logs what an uninterrupted run logs.

PMIC's release (``run_maxminMADDPG.py``) has no checkpoints, and a 2M-step PMIC run takes longer than a working
session here, so the release runs use one more change to it: a checkpoint of the training loop's whole state
(``PMIC_CHECKPOINT``, see ``benchmarks/results/pmic_release/README.md``). This check compares every scalar the
release logs (``data/reward``, ``data/process_Q``, the MINE and CLUB losses, ``data/data_in_pos``) of two runs of
the same seed, one uninterrupted and one stopped after a checkpoint and resumed, at every step both logged. A
resume that lost or changed any part of the state (a replay buffer, a random generator, the noise process, the
good/bad-episode buffers) would show as a different value from the first update after the resume on.

Example::

    python -m benchmarks.pmic_release_resume_check RUN_A/tensorboard RUN_B/tensorboard \\
        --out benchmarks/results/pmic_release/resume_check.json
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
from typing import Any

from tensorboard.backend.event_processing import event_accumulator

from sb3_scic.common.atomic_files import atomic_write_text


def read_scalars(tensorboard: pathlib.Path) -> dict[tuple[str, int], float]:
    """
    Every scalar point of every event file under a release ``tensorboard/`` folder.

    :param tensorboard: the folder (one run folder in it, or several)
    :return: ``{(tag, step): value}``; for a step logged by more than one file (a resumed run logs again the steps
        between its checkpoint and the stop) the file read last wins
    """
    points: dict[tuple[str, int], float] = {}
    for events in sorted(tensorboard.glob("*/events.out.tfevents.*")):
        accumulator = event_accumulator.EventAccumulator(str(events), size_guidance={event_accumulator.SCALARS: 0})
        accumulator.Reload()
        for tag in accumulator.Tags()["scalars"]:
            for event in accumulator.Scalars(tag):
                points[(tag, event.step)] = event.value
    return points


def compare(first: dict[tuple[str, int], float], second: dict[tuple[str, int], float]) -> dict[str, Any]:
    """
    :return: the number of common ``(tag, step)`` points, per tag their count and last step, and the points whose
        values differ (NaN equals NaN)
    """
    common = sorted(set(first) & set(second))
    differing = [
        {"tag": tag, "step": step, "first": first[(tag, step)], "second": second[(tag, step)]}
        for tag, step in common
        if first[(tag, step)] != second[(tag, step)]
        and not (math.isnan(first[(tag, step)]) and math.isnan(second[(tag, step)]))
    ]
    tags: dict[str, dict[str, int]] = {}
    for tag, step in common:
        entry = tags.setdefault(tag, {"points": 0, "last_step": step})
        entry["points"] += 1
        entry["last_step"] = max(entry["last_step"], step)
    return {"common_points": len(common), "tags": tags, "differing_points": len(differing), "differing": differing[:20]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("uninterrupted", type=pathlib.Path, help="tensorboard folder of the uninterrupted run")
    parser.add_argument("resumed", type=pathlib.Path, help="tensorboard folder of the run stopped and resumed")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="write the result as JSON here")
    args = parser.parse_args()
    result = compare(read_scalars(args.uninterrupted), read_scalars(args.resumed))
    result["event_files"] = {
        "uninterrupted": len(list(args.uninterrupted.glob("*/events.out.tfevents.*"))),
        "resumed": len(list(args.resumed.glob("*/events.out.tfevents.*"))),
    }
    print(json.dumps({k: v for k, v in result.items() if k != "differing"}, indent=2))
    if args.out is not None:
        atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
