"""Disk use of a grid run: each checkpoint's files, the replay buffer per transition, what a finished run keeps.

Each task and method is trained as one run of a grid (:class:`sb3_scic.experiments.ExperimentRun`, the code the
Ray Tune trainable calls, without Ray) for two checkpoint periods, then finished. The warm-up is shortened to
``--learning-starts`` steps (and SCIC's bonus and amortised network to start after 10 estimator updates) so that
every network and optimizer state a trained model saves is there; their sizes do not grow with training. The
replay buffer's bytes per transition are the growth of ``replay_buffer.pkl`` between the two checkpoints (the
slope, free of the pickle's fixed overhead), and its size per million steps is that slope times 1e6 (the zoo
configs' ``buffer_size`` is 1e6: a longer run's buffer stops growing there). ``state.pkl`` grows with the logs
it carries, one row per training episode.

Example::

    python -m benchmarks.checkpoint_disk --steps 10000
"""

from __future__ import annotations

import argparse
import json
import pathlib
import tempfile
from typing import Any

from benchmarks.learning_curves import RESULTS, atomic_write_text
from sb3_scic.experiments import ExperimentRun, RunSettings, RunSpec
from sb3_scic.experiments.run import complete_checkpoints

TASKS = ("PredatorPrey3", "PredatorPrey5", "Line3", "Navigation5")
# The zoo configs' episode length: the run's periods must be whole episodes.
EPISODE = 25
# SCIC's bonus and amortised network start early, so that their optimizers hold state when the model is saved.
SCIC_METHODS = ("scic_maddpg", "scic_no_intervention", "scic_literal")
SCIC_WARMUP = {"bonus_warmup_updates": 10, "amortized_lead_updates": 10}


def file_sizes(folder: pathlib.Path) -> dict[str, int]:
    """Bytes of every file under ``folder``, by path relative to it."""
    return {str(path.relative_to(folder)): path.stat().st_size for path in sorted(folder.rglob("*")) if path.is_file()}


class MeasuredRun(ExperimentRun):
    """A grid run that records its last checkpoint's files before finishing drops the replay buffer."""

    last_checkpoint: dict[str, int]

    def finish(self) -> None:
        self.last_checkpoint = file_sizes(self.checkpoint_dir(self.timesteps))
        super().finish()


def measure(task: str, method: str, steps: int, learning_starts: int, root: pathlib.Path) -> dict[str, Any]:
    """
    Train one run for two checkpoints of ``steps // 2`` env steps each, finish it, and record the files.

    :param task: a task name of the grids (``PredatorPrey3``)
    :param method: a method name of the grids (``maddpg``)
    :param steps: env steps of the run, a multiple of two episodes
    :param learning_starts: random steps before the first update
    :param root: where the run's folder is made
    :return: sizes of both checkpoints, the buffer's bytes per transition and the finished run's files
    """
    half = steps // 2
    spec = RunSpec(grid="disk", task=f"sb3_scic/{task}-v0", method=method, seed=0, timesteps=steps, eval_episodes=1)
    run_dir = root / spec.run_id
    settings = RunSettings(
        eval_freq=half,
        checkpoint_freq=half,
        hyperparams={"learning_starts": learning_starts},
        method_hyperparams=dict.fromkeys(SCIC_METHODS, SCIC_WARMUP),
    )
    run = MeasuredRun(spec, run_dir, settings)
    run.train_chunk()
    first = file_sizes(run.checkpoint_dir(half))
    run.train_chunk()
    second = run.last_checkpoint
    assert run.finished, f"{spec.run_id} did not finish at {steps} env steps"
    kept = file_sizes(run_dir)
    per_transition = (second["replay_buffer.pkl"] - first["replay_buffer.pkl"]) / half
    episodes = half // EPISODE
    return {
        "task": task,
        "method": method,
        "gradient_steps": int(run.model._n_updates),
        "checkpoint_at_half": first,
        "checkpoint_at_end": second,
        "replay_buffer_bytes_per_transition": per_transition,
        "replay_buffer_gb_per_million_steps": per_transition * 1e6 / 1e9,
        "state_bytes_per_episode": (second["state.pkl"] - first["state.pkl"]) / episodes,
        "finished_run_files": kept,
        "finished_run_bytes": sum(kept.values()),
        "finished_checkpoints": [path.name for path in complete_checkpoints(run_dir)],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--methods", nargs="+", default=["maddpg", "scic_maddpg"])
    parser.add_argument("--steps", type=int, default=10_000, help="env steps per run (two checkpoints)")
    parser.add_argument("--learning-starts", type=int, default=9_000, help="random steps before the first update")
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS / "checkpoint_disk.json")
    args = parser.parse_args()
    if args.steps % (2 * EPISODE) != 0:
        parser.error(f"--steps must be a multiple of {2 * EPISODE} (two checkpoints of whole episodes)")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for task in args.tasks:
            for method in args.methods:
                row = measure(task, method, args.steps, args.learning_starts, pathlib.Path(tmp))
                rows.append(row)
                print(
                    f"{task:14s} {method:12s} buffer {row['replay_buffer_bytes_per_transition']:.0f} B/transition "
                    f"({row['replay_buffer_gb_per_million_steps']:.3f} GB per 1M steps), "
                    f"model.zip {row['checkpoint_at_end']['model.zip'] / 1e3:.0f} kB, "
                    f"state.pkl {row['checkpoint_at_end']['state.pkl'] / 1e3:.0f} kB, "
                    f"finished run {row['finished_run_bytes'] / 1e6:.2f} MB"
                )
    options = ["--tasks", *args.tasks, "--methods", *args.methods]
    options += ["--steps", str(args.steps), "--learning-starts", str(args.learning_starts)]
    command = "python -m benchmarks.checkpoint_disk " + " ".join(options)
    atomic_write_text(args.out, json.dumps({"command": command, "steps": args.steps, "rows": rows}, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
