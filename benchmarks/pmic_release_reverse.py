"""
This project's MADDPG in PMIC's protocol, trained on PMIC's released env: the reverse of the swap run.

Our MADDPG in PMIC's protocol learns faster than the release's MADDPG between 750k and 1M env steps, and the
release's own training loop run on our env (``benchmarks.pmic_release_swap``) moved only part of the way
towards ours. This script runs the other diagonal of that 2 x 2: the ``pmic_protocol`` grid's run of
``maddpg_pmic_protocol`` exactly as the grid runs it (the zoo config, the evaluation every 20,000 env steps on
100 greedy episodes, the checkpoints that resume exactly), except that it trains on the release's env
(:class:`benchmarks.pmic_release_env.ReleaseJointEnv`) instead of ``sb3_scic/PredatorPrey3-v0``. The greedy
evaluations still run on our env, whose dynamics are the release's (``benchmarks.pmic_release_dynamics``) and
which has a random generator of its own, so evaluating does not shift the training's random stream.

It needs an interpreter with the release's packages (``numpy<2``, ``gym==0.26.2``) and this project, and the
release's folder (the env files are the release's, unchanged)::

    python -m benchmarks.pmic_release_reverse --release <release folder> --seed 0 --timesteps 1000000 \\
        --out benchmarks/results/pmic_release/reverse_runs

Each run writes ``<out>/PredatorPrey3_maddpg_pmic_protocol_seed<seed>/`` with the grid's files
(``evaluations.csv`` with ``train_mean_return``, PMIC's metric; ``episodes.csv``; ``run.json``; checkpoints);
started again, it continues from its newest checkpoint. ``benchmarks.pmic_parity --reverse <out>`` places it
against the release's seed band. With ``--generator own`` the release's env draws its resets and prey from a
generator of its own, as ours does, instead of NumPy's global one, which it shares with the learner's noise and
replay sampling in the release; use another ``--out`` for those runs.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from benchmarks.pmic_release_env import GENERATORS, ReleaseJointEnv
from sb3_scic.experiments.grids import GRIDS, RunSpec
from sb3_scic.experiments.run import ExperimentRun, RunSettings

TASK = "sb3_scic/PredatorPrey3-v0"
METHOD = "maddpg_pmic_protocol"


class ReleaseEnvRun(ExperimentRun):
    """
    A ``pmic_protocol`` grid run whose training env is the release's.

    The grid's :class:`~sb3_scic.experiments.run.ExperimentRun` builds the zoo config, our env and the model; before
    the first evaluation the training env is replaced by the release's (same spaces), seeded with the run's seed.
    Everything after that, the checkpoints included, is the grid's: the release env pickles its own state.

    :param spec: the run
    :param run_dir: its folder
    :param settings: the grid's evaluation and checkpoint settings
    :param release: the folder of PMIC's release
    :param generator: where the release env's resets and prey draw from (:class:`ReleaseJointEnv`): NumPy's
        global generator, as in the release, or one of the env's own
    """

    def __init__(self, spec: RunSpec, run_dir: Path, settings: RunSettings, release: Path, generator: str = "global") -> None:
        self.release = release
        self.generator = generator
        super().__init__(spec, run_dir, settings)

    def start(self) -> None:
        self.env.close()
        self.env = DummyVecEnv([lambda: Monitor(ReleaseJointEnv(self.release, generator=self.generator))])
        # The first reset seeds the generator the release's env draws from.
        self.env.seed(self.spec.seed)
        self.model.set_env(self.env)
        super().start()


def run_settings(eval_freq: int | None = None, checkpoint_freq: int | None = None) -> RunSettings:
    """
    The ``pmic_protocol`` grid's evaluation and checkpoint settings.

    :param eval_freq: env steps between evaluations (``None``: the grid's)
    :param checkpoint_freq: env steps between checkpoints (``None``: the grid's)
    """
    grid = GRIDS["pmic_protocol"]
    assert grid.eval_freq is not None  # the grid sets its own
    return RunSettings(
        eval_freq=grid.eval_freq if eval_freq is None else eval_freq,
        checkpoint_freq=grid.checkpoint_freq if checkpoint_freq is None else checkpoint_freq,
    )


def main(argv: list[str] | None = None) -> None:
    """Train (or continue) one run to ``--timesteps`` env steps."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].strip())
    parser.add_argument("--release", type=Path, required=True, help="the folder of PMIC's release")
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--timesteps", type=float, default=1e6, help="env steps, e.g. 1e6")
    parser.add_argument("--out", type=Path, required=True, help="folder of the runs")
    parser.add_argument("--eval-freq", type=int, default=None, help="default: the pmic_protocol grid's")
    parser.add_argument("--checkpoint-freq", type=int, default=None, help="default: the pmic_protocol grid's")
    parser.add_argument("--eval-episodes", type=int, default=None, help="default: the task's (100)")
    parser.add_argument("--generator", choices=GENERATORS, default="global",
                        help="what the release env draws its resets and prey from: NumPy's global generator (the "
                        "release) or one of its own (as our env)")  # fmt: skip
    args = parser.parse_args(argv)
    timesteps = int(args.timesteps)
    if not math.isclose(timesteps, args.timesteps):
        parser.error(f"--timesteps must be a whole number of env steps, got {args.timesteps}")
    grid = "pmic_release_env" if args.generator == "global" else f"pmic_release_env_{args.generator}_generator"
    spec = RunSpec(grid=grid, task=TASK, method=METHOD, seed=args.seed, timesteps=timesteps,
                   eval_episodes=args.eval_episodes)  # fmt: skip
    settings = run_settings(args.eval_freq, args.checkpoint_freq)
    run = ReleaseEnvRun(spec, args.out / spec.run_id, settings, args.release.resolve(), args.generator)
    resumed = run.resume()
    how = f"resumed from {resumed}" if resumed else "started"
    print(f"{spec.run_id}: {how} at {run.timesteps} env steps", flush=True)
    while not run.finished:
        result = run.train_chunk()
        print(f"{spec.run_id}: {result['env_steps']} env steps, greedy return {result['eval_return']:.2f}", flush=True)


if __name__ == "__main__":
    main()
