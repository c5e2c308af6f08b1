"""
What a zoo training run left and what it did: the closing summary of ``scripts/quickstart.sh``.

``python -m sb3_scic.quickstart --algo scic_maddpg --env sb3_scic/Navigation3-v0 -f logs`` reads the latest
run of ``python -m sb3_scic.train`` with those options and prints

- where the model, the evaluations, the saved hyperparameters and the TensorBoard log went;
- for SCIC, how large its bonus was next to the extrinsic reward, from the values the run logged at every
  update (``scic/bonus_active``, ``scic/bonus_per_step``, ``scic/extrinsic_per_step``; written by
  ``SCICIntrinsicReward._account`` and kept in the TensorBoard log at each of SB3's log dumps, so the run
  must have been trained with ``-tb``);
- the greedy return of the final model: the team-mean reward summed over each episode (the scale of the
  zoo's ``evaluations.npz`` and of every greedy return this project reports), over fixed-seed episodes.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from huggingface_sb3 import EnvironmentName

from sb3_scic.algorithms import ALGORITHMS
from sb3_scic.common.evaluation import greedy_returns
from sb3_scic.common.threads import add_num_threads_argument, torch_threads
from sb3_scic.zoo.cli import run_folder

#: The SB3 logger keys of SCIC's bonus accounting that the summary reads.
BONUS_ACTIVE, BONUS_PER_STEP, EXTRINSIC_PER_STEP = "scic/bonus_active", "scic/bonus_per_step", "scic/extrinsic_per_step"


@dataclasses.dataclass(frozen=True)
class BonusShare:
    """
    SCIC's bonus over a run, from the values logged at SB3's log dumps (each the latest update's batch).

    :param logged_updates: log dumps that recorded whether the bonus was active (0: not a SCIC run)
    :param active_updates: those at which it was
    :param first_active_step: the env step of the first dump with the bonus active (``None``: never)
    :param last_step: the env step of the last dump
    :param bonus_sum: sum over the active dumps of ``scic/bonus_per_step`` (``alpha * sum_{j != i} CI^{ij}``,
        mean over the batch's transitions and agents)
    :param abs_extrinsic_sum: sum over the same dumps of ``|scic/extrinsic_per_step|``
    """

    logged_updates: int
    active_updates: int
    first_active_step: int | None
    last_step: int | None
    bonus_sum: float
    abs_extrinsic_sum: float

    @property
    def active(self) -> bool:
        """Whether the bonus was added at any logged update."""
        return self.active_updates > 0

    @property
    def active_fraction(self) -> float:
        """Share of the logged updates with the bonus active (0 when nothing was logged)."""
        return self.active_updates / self.logged_updates if self.logged_updates else 0.0

    @property
    def bonus_per_step(self) -> float:
        """Mean bonus per agent and step over the updates with the bonus active (0 when it never was)."""
        return self.bonus_sum / self.active_updates if self.active_updates else 0.0

    @property
    def abs_extrinsic_per_step(self) -> float:
        """Mean magnitude of the extrinsic reward per agent and step over the same updates (NaN when none)."""
        return self.abs_extrinsic_sum / self.active_updates if self.active_updates else math.nan

    @property
    def share(self) -> float:
        """
        The bonus as a share of the extrinsic reward's magnitude, ``sum bonus / sum |extrinsic|`` over the
        active updates, as the grid's ``bonus.csv`` defines ``bonus_to_extrinsic``; 0 when the bonus was never
        active, NaN when the extrinsic reward was 0 throughout.
        """
        if not self.active_updates:
            return 0.0
        return self.bonus_sum / self.abs_extrinsic_sum if self.abs_extrinsic_sum else math.nan


def read_scalars(tensorboard_run: Path) -> dict[str, list[tuple[int, float]]]:
    """
    Every scalar of a TensorBoard run folder.

    :param tensorboard_run: the folder holding the event files (e.g. ``tb/<env>/SCICMADDPG_1``)
    :return: tag -> ``[(step, value), ...]`` in the order they were written
    """
    # Imported here: the TensorBoard reader is only needed for this and is slow to import.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(tensorboard_run), size_guidance={"scalars": 0})  # 0: keep every event
    accumulator.Reload()
    return {tag: [(event.step, event.value) for event in accumulator.Scalars(tag)] for tag in accumulator.Tags()["scalars"]}


def bonus_share(scalars: dict[str, list[tuple[int, float]]]) -> BonusShare:
    """
    Sum up SCIC's logged bonus accounting.

    :param scalars: a run's TensorBoard scalars (:func:`read_scalars`)
    :return: the bonus over the run; ``logged_updates == 0`` for a run that logged no SCIC bonus
    """
    flags = scalars.get(BONUS_ACTIVE, [])
    bonus = dict(scalars.get(BONUS_PER_STEP, []))
    extrinsic = dict(scalars.get(EXTRINSIC_PER_STEP, []))
    active_steps = [step for step, value in flags if value > 0.5]
    # The accounting is logged at the same updates as the flag; a dump without it adds nothing.
    counted = [step for step in active_steps if step in bonus and step in extrinsic]
    return BonusShare(
        logged_updates=len(flags),
        active_updates=len(counted),
        first_active_step=min(counted) if counted else None,
        last_step=max(step for step, _ in flags) if flags else None,
        bonus_sum=float(sum(bonus[step] for step in counted)),
        abs_extrinsic_sum=float(sum(abs(extrinsic[step]) for step in counted)),
    )


def tensorboard_run(tensorboard_log: Path, env_id: str, model_path: Path) -> Path | None:
    """
    The TensorBoard folder of a zoo run: of the folders under ``<-tb>/<env name>/``, the one whose event file
    was last written closest to the time the model was saved.

    rl_zoo3 numbers its run folders and SB3 its TensorBoard folders independently, so the two numbers need
    not agree; SB3 writes the event file up to the end of ``learn``, right before the zoo saves the model.

    :param tensorboard_log: the run's ``-tb`` folder
    :param env_id: the run's env id
    :param model_path: the saved model
    :return: the folder, ``None`` when there is no event file
    """
    candidates = [folder for folder in (tensorboard_log / EnvironmentName(env_id)).glob("*") if folder.is_dir()]
    written_at = {}
    for folder in candidates:
        events = [file.stat().st_mtime for file in folder.glob("events.out.tfevents.*")]
        if events:
            written_at[folder] = max(events)
    if not written_at:
        return None
    saved = model_path.stat().st_mtime
    return min(written_at, key=lambda folder: abs(saved - written_at[folder]))


def _load_yaml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    # UnsafeLoader as in rl_zoo3: these files are the zoo's own dumps (an OrderedDict of hyperparameters).
    return dict(yaml.load(path.read_text(), Loader=yaml.UnsafeLoader) or {})


@dataclasses.dataclass(frozen=True)
class RunSummary:
    """
    What one zoo run left and what it did.

    :param algo: the ``--algo`` name
    :param env_id: the env id
    :param run_dir: the run folder ``<-f>/<algo>/<env name>_<n>``
    :param model: the final model
    :param config: the saved hyperparameters (``config.yml``)
    :param best_model: the best model of the evaluations (``None`` without ``--eval-freq``)
    :param evaluations: the evaluations (``None`` without ``--eval-freq``)
    :param tensorboard: the run's TensorBoard folder (``None`` without ``-tb``)
    :param timesteps: env steps the model was trained for
    :param bonus: SCIC's bonus over the run (``None`` without a TensorBoard log to read it from)
    :param greedy_returns: the final model's greedy returns, one per episode
    :param eval_seed: the seed of the first greedy episode (episode k uses ``eval_seed + k``)
    """

    algo: str
    env_id: str
    run_dir: Path
    model: Path
    config: Path
    best_model: Path | None
    evaluations: Path | None
    tensorboard: Path | None
    timesteps: int
    bonus: BonusShare | None
    greedy_returns: np.ndarray
    eval_seed: int

    def paths(self) -> list[Path]:
        """Every file or folder the summary names."""
        named = (self.run_dir, self.model, self.config, self.best_model, self.evaluations, self.tensorboard)
        return [path for path in named if path is not None]

    def lines(self) -> list[str]:
        """The summary as printed."""
        rows = [
            f"Summary of {self.run_dir} ({self.algo} on {self.env_id}, {self.timesteps} env steps)",
            f"  Model:          {self.model}",
            f"  Config:         {self.config}",
        ]
        if self.best_model is not None:
            rows.append(f"  Best model:     {self.best_model}")
        if self.evaluations is not None:
            rows.append(f"  Evaluations:    {self.evaluations}")
        if self.tensorboard is not None:
            logdir = self.tensorboard.parent.parent
            rows.append(f"  TensorBoard:    {self.tensorboard}  (.venv/bin/tensorboard --logdir {logdir})")
        rows.extend(self._bonus_lines())
        returns = self.greedy_returns
        last = self.eval_seed + len(returns) - 1
        rows.append(
            f"  Greedy return:  {returns.mean():.2f} +- {returns.std():.2f}: the team-mean reward summed over each "
            f"episode, mean +- std of {len(returns)} greedy episodes (seeds {self.eval_seed}-{last})"
        )
        return rows

    def _bonus_lines(self) -> list[str]:
        bonus = self.bonus
        if bonus is None:
            return ["  SCIC bonus:     unknown (no TensorBoard log: train with -tb to log it)"]
        if bonus.logged_updates == 0:
            return ["  SCIC bonus:     none logged (not a SCIC run, or no update was logged)"]
        if not bonus.active:
            return [
                f"  SCIC bonus:     not active: share 0 of the reward (0 of {bonus.logged_updates} logged updates; "
                "the estimator was still in its bonus_warmup_updates)"
            ]
        share = (
            "the extrinsic reward was 0 in every logged batch"
            if math.isnan(bonus.share)
            else f"{100 * bonus.share:.3g} % of it (scic/bonus_to_extrinsic)"
        )
        return [
            f"  SCIC bonus:     active in {bonus.active_updates} of {bonus.logged_updates} logged updates "
            f"({100 * bonus.active_fraction:.0f} %), from step {bonus.first_active_step} of {bonus.last_step}",
            f"                  {bonus.bonus_per_step:.3g} per agent and step next to an extrinsic reward of magnitude "
            f"{bonus.abs_extrinsic_per_step:.3g}: {share}",
        ]


def summarize_run(
    folder: Path, algo: str, env_id: str, exp_id: int = 0, n_episodes: int = 20, eval_seed: int = 10_000
) -> RunSummary:
    """
    Summarise a run of ``python -m sb3_scic.train``.

    :param folder: its ``-f`` folder
    :param algo: its ``--algo``
    :param env_id: its ``--env``
    :param exp_id: the run number (0: the latest)
    :param n_episodes: greedy episodes of the final model
    :param eval_seed: seed of the first greedy episode (episode k uses ``eval_seed + k``)
    :return: the summary
    :raises FileNotFoundError: when the run or its model does not exist
    :raises ValueError: for an algorithm that is not this project's, or fewer than one episode
    """
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {sorted(ALGORITHMS)}, got {algo!r}")
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
        raise ValueError(f"n_episodes must be a positive integer, got {n_episodes!r}")
    run_dir = run_folder(str(folder), algo, env_id, exp_id)
    name = EnvironmentName(env_id)
    model_path = run_dir / f"{name}.zip"
    if not model_path.is_file():
        raise FileNotFoundError(
            f"no model {model_path}: train with `python -m sb3_scic.train --algo {algo} --env {env_id} -f {folder}`"
        )
    params = run_dir / name
    config, args = _load_yaml(params / "config.yml"), _load_yaml(params / "args.yml")
    # The env as the zoo's enjoy builds it: the YAML's env_kwargs, overridden by the command line's.
    env_kwargs = {**(config.get("env_kwargs") or {}), **(args.get("env_kwargs") or {})}
    model = ALGORITHMS[algo].load(model_path, buffer_size=1, device="cpu")
    env = gym.make(env_id, **env_kwargs)
    try:
        returns = greedy_returns(model, env, n_episodes, eval_seed)
    finally:
        env.close()
    tensorboard_log = args.get("tensorboard_log") or ""
    tensorboard = tensorboard_run(Path(tensorboard_log), env_id, model_path) if tensorboard_log else None
    best_model, evaluations = run_dir / "best_model.zip", run_dir / "evaluations.npz"
    return RunSummary(
        algo=algo,
        env_id=env_id,
        run_dir=run_dir,
        model=model_path,
        config=params / "config.yml",
        best_model=best_model if best_model.is_file() else None,
        evaluations=evaluations if evaluations.is_file() else None,
        tensorboard=tensorboard,
        timesteps=int(model.num_timesteps),
        bonus=None if tensorboard is None else bonus_share(read_scalars(tensorboard)),
        greedy_returns=returns,
        eval_seed=eval_seed,
    )


def main(argv: Sequence[str] | None = None) -> RunSummary:
    """
    Print the summary of the latest (or ``--exp-id``) run.

    :param argv: the command line without the program name (``sys.argv[1:]`` when ``None``)
    :return: the summary
    """
    parser = argparse.ArgumentParser(
        prog="python -m sb3_scic.quickstart", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--algo", required=True, choices=sorted(ALGORITHMS))
    parser.add_argument("--env", required=True, help="the env id, e.g. sb3_scic/Navigation3-v0")
    parser.add_argument("-f", "--folder", type=Path, default=Path("logs"), help="the run's -f folder")
    parser.add_argument("--exp-id", type=int, default=0, help="the run number (0: the latest)")
    parser.add_argument("--episodes", type=int, default=20, help="greedy episodes of the final model")
    parser.add_argument("--eval-seed", type=int, default=10_000, help="seed of the first greedy episode")
    add_num_threads_argument(parser)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    with torch_threads(args.num_threads):
        summary = summarize_run(args.folder, args.algo, args.env, args.exp_id, args.episodes, args.eval_seed)
    print("\n".join(summary.lines()))
    return summary


if __name__ == "__main__":
    main()
