"""Grid runs trained to the end, or stopped after their first checkpoint and resumed from it."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

from sb3_scic.experiments.run import ExperimentRun


def train(run: ExperimentRun) -> ExperimentRun:
    """Train a run to its end, chunk by chunk."""
    while not run.finished:
        run.train_chunk()
    return run


@dataclasses.dataclass
class Interrupted:
    """A run stopped after its first chunk (its logs then) and the run resumed from that checkpoint."""

    eval_rows: list[dict[str, float]]
    episode_rows: list[dict[str, float]]
    resumed: ExperimentRun


def interrupt_and_resume(open_run: Callable[[Path], ExperimentRun], tmp_path: Path, checkpoint_steps: int) -> Interrupted:
    """
    Train the first chunk of a run in ``tmp_path / "resumed"`` (which writes its checkpoint), drop it, and
    resume a new run of the same folder from that checkpoint (not yet trained further).

    :param open_run: opens the run in a folder
    :param tmp_path: the test's folder
    :param checkpoint_steps: the env steps of the first checkpoint
    """
    first = open_run(tmp_path / "resumed")
    first.train_chunk()  # up to the first checkpoint, then the process "dies"
    assert first.timesteps == checkpoint_steps and not first.finished
    eval_rows, episode_rows = list(first.eval_rows), list(first.episode_rows)
    del first
    resumed = open_run(tmp_path / "resumed")
    assert resumed.resume() is not None
    assert resumed.timesteps == checkpoint_steps
    return Interrupted(eval_rows, episode_rows, resumed)
