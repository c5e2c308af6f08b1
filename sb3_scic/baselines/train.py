"""
Train independent learners from the command line, on the same schedule and settings as MADDPG::

    python -m sb3_scic.baselines.train --env sb3_scic/Navigation3-v0 -n 1000000 --seed 0 \\
        --eval-freq 25000 --eval-episodes 20 -f logs

The budget and the evaluation period count joint steps of the game, as for ``python -m sb3_scic.train``. The
run writes ``<folder>/independent_td3/<task>_<seed>/``: ``model.zip`` (load with ``IndependentTD3.load`` or
SB3's ``TD3.load``), ``evaluations.csv`` (greedy team-mean return) and ``config.json``. Torch runs with one
thread unless ``--num-threads N`` (``--threads N`` is the same option) says otherwise.
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
from collections.abc import Sequence

from stable_baselines3.common.callbacks import BaseCallback

from sb3_scic.baselines.evaluation import IndependentEvalCallback
from sb3_scic.baselines.independent_td3 import train_independent
from sb3_scic.common.threads import add_num_threads_argument, torch_threads


def _json_dict(text: str) -> dict:
    value = json.loads(text)
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """
    Parse the command line.

    :param argv: arguments without the program name (``sys.argv[1:]`` when ``None``)
    :return: the parsed arguments
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", required=True, help="task id, e.g. sb3_scic/PredatorPrey3-v0")
    parser.add_argument("-n", "--n-timesteps", type=int, default=1_000_000, help="joint steps to train for")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-envs", type=int, default=1, help="copies of the game stepped together")
    parser.add_argument("--env-kwargs", type=_json_dict, default={}, help='task keywords as JSON, e.g. \'{"reward": "mpe2"}\'')
    parser.add_argument("--hyperparams", type=_json_dict, default={}, help="IndependentTD3 keywords as JSON")
    parser.add_argument("--eval-freq", type=int, default=25_000, help="joint steps between greedy evaluations (0: none)")
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--eval-seed", type=int, default=10_000, help="seed of the first evaluation episode")
    parser.add_argument("-f", "--log-folder", type=pathlib.Path, default=pathlib.Path("logs"))
    parser.add_argument("-tb", "--tensorboard-log", default=None)
    add_num_threads_argument(parser, "--threads")
    parser.add_argument("--verbose", type=int, default=1)
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> pathlib.Path:
    """
    Train, evaluate and save one run.

    :param argv: arguments without the program name (``sys.argv[1:]`` when ``None``)
    :return: the run's folder
    """
    args = parse_args(argv)
    with torch_threads(args.num_threads):
        return _train(args)


def _train(args: argparse.Namespace) -> pathlib.Path:
    """Train, evaluate and save the run that ``args`` describe; returns its folder."""
    run_dir = args.log_folder / "independent_td3" / f"{args.env.split('/')[-1]}_{args.seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    config = {key: str(value) if isinstance(value, pathlib.Path) else value for key, value in vars(args).items()}
    (run_dir / "config.json").write_text(json.dumps(config, indent=2))
    callbacks: list[BaseCallback] = []
    evaluation = None
    if args.eval_freq > 0:
        evaluation = IndependentEvalCallback(
            args.env, args.eval_freq, args.eval_episodes, args.eval_seed, args.env_kwargs, verbose=args.verbose
        )
        callbacks.append(evaluation)
    model = train_independent(
        args.env,
        args.n_timesteps,
        n_envs=args.n_envs,
        seed=args.seed,
        env_kwargs=args.env_kwargs,
        callback=callbacks,
        tensorboard_log=args.tensorboard_log,
        verbose=args.verbose,
        **args.hyperparams,
    )
    model.save(run_dir / "model.zip")
    if evaluation is not None:
        with open(run_dir / "evaluations.csv", "w", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=["joint_timesteps", "mean_return", "std_return"])
            writer.writeheader()
            writer.writerows(evaluation.rows)
    return run_dir


if __name__ == "__main__":
    main()
