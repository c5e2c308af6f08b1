"""Learning curves: train an algorithm on a task over several seeds, evaluating the greedy policy.

Every ``--eval-freq`` environment steps the deterministic policy is evaluated on ``--eval-episodes``
fixed-seed episodes; the return of an episode is the sum over its steps of the team-mean reward.
Runs are resumable: each seed keeps a checkpoint (model, replay buffer, evaluations so far) in
``<out>/runs/<algo>_<env>_seed<k>/`` and a rerun of the same command continues from it.

``--env-kwargs`` (a JSON dict) is passed to ``gym.make`` for the training and the evaluation env and
recorded in the summary; e.g. ``{"reward": "mpe2"}`` evaluates Navigation on mpe2's reward scale, the one
public MPE numbers use (the default ``reward="mpe"`` is the original MPE's team reward, N times larger).

Example (the MADDPG benchmark of issues 4 and 9: one update per 25-step episode, MADDPG's default)::

    python -m benchmarks.learning_curves --algo maddpg --env sb3_scic/Navigation3-v0 \
        --seeds 0 1 2 --timesteps 1000000 --eval-freq 25000 --eval-episodes 20 --env-kwargs '{"reward": "mpe2"}'
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

import sb3_scic
from sb3_scic import MADDPG
from sb3_scic.algorithms import ALGORITHMS
from sb3_scic.common.atomic_files import atomic_write_text
from sb3_scic.common.evaluation import greedy_returns

ALGOS = ALGORITHMS
RESULTS = pathlib.Path(__file__).parent / "results"


class EvalAndCheckpoint(BaseCallback):
    """
    Evaluate the greedy policy and checkpoint the run every ``eval_freq`` steps.

    :param run_dir: folder of this run
    :param eval_env: evaluation environment
    :param eval_freq: environment steps between evaluations
    :param n_episodes: evaluation episodes
    :param checkpoint_freq: environment steps between checkpoints (model, buffer, evaluations)
    :param rows: evaluations already done (when resuming)
    """

    def __init__(
        self,
        run_dir: pathlib.Path,
        eval_env: gym.Env,
        eval_freq: int,
        n_episodes: int,
        checkpoint_freq: int,
        rows: list[dict[str, float]],
    ) -> None:
        super().__init__()
        self.run_dir = run_dir
        self.eval_env = eval_env
        self.eval_freq = eval_freq
        self.n_episodes = n_episodes
        self.checkpoint_freq = checkpoint_freq
        self.rows = rows
        self.start = time.time()

    def evaluate(self) -> None:
        returns = greedy_returns(self.model, self.eval_env, self.n_episodes, seed=1_000_000)
        self.rows.append(
            {
                "timesteps": self.model.num_timesteps,
                "mean_return": float(returns.mean()),
                "std_return": float(returns.std()),
                "wall_time_s": time.time() - self.start,
            }
        )
        write_rows(self.run_dir / "evaluations.csv", self.rows)

    def checkpoint(self) -> None:
        # Model and buffer first, the evaluations last: a resumed run never has evaluations past its model.
        self.model.save(self.run_dir / "checkpoint.zip")
        assert isinstance(self.model, MADDPG)
        self.model.save_replay_buffer(self.run_dir / "replay_buffer.pkl")
        atomic_write_text(self.run_dir / "checkpoint.json", json.dumps({"timesteps": self.model.num_timesteps}))

    def _on_step(self) -> bool:
        steps = self.model.num_timesteps
        if steps % self.eval_freq == 0:
            self.evaluate()
        if steps % self.checkpoint_freq == 0:
            self.checkpoint()
        return True


def write_rows(path: pathlib.Path, rows: list[dict[str, float]]) -> None:
    fields = ["timesteps", "mean_return", "std_return", "wall_time_s"]
    lines = [",".join(fields)] + [",".join(str(row[f]) for f in fields) for row in rows]
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_rows(path: pathlib.Path) -> list[dict[str, float]]:
    if not path.exists():
        return []
    with path.open() as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def run_seed(args: argparse.Namespace, seed: int, hyperparams: dict[str, Any]) -> list[dict[str, float]]:
    run_dir = args.out / "runs" / f"{args.algo}_{args.env.split('/')[-1]}_seed{seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    algo = ALGOS[args.algo]
    env = gym.make(args.env, **args.env_kwargs)
    eval_env = gym.make(args.env, **args.env_kwargs)
    checkpoint = run_dir / "checkpoint.json"
    rows = read_rows(run_dir / "evaluations.csv")
    done = json.loads(checkpoint.read_text())["timesteps"] if checkpoint.exists() else 0
    if done >= args.timesteps:
        # Finished earlier (e.g. seeds run as separate processes): only collect its evaluations.
        return [row for row in rows if row["timesteps"] <= args.timesteps]
    if checkpoint.exists():
        model = algo.load(run_dir / "checkpoint.zip", env=env)
        model.load_replay_buffer(run_dir / "replay_buffer.pkl")
        rows = [row for row in rows if row["timesteps"] <= done]
        print(f"[{args.algo} seed {seed}] resuming at {done} steps")
    else:
        model = algo("MlpPolicy", env, seed=seed, **hyperparams)
        rows = []
    callback = EvalAndCheckpoint(run_dir, eval_env, args.eval_freq, args.eval_episodes, args.checkpoint_freq, rows)
    if model.num_timesteps == 0:
        callback.init_callback(model)
        callback.evaluate()
    remaining = args.timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=callback, reset_num_timesteps=False)
    print(f"[{args.algo} seed {seed}] final greedy return {rows[-1]['mean_return']:.2f} at {rows[-1]['timesteps']:.0f} steps")
    return rows


def plot(curves: dict[int, list[dict[str, float]]], title: str, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    steps = np.array([row["timesteps"] for row in next(iter(curves.values()))])
    length = min(len(rows) for rows in curves.values())
    values = np.array([[row["mean_return"] for row in rows[:length]] for rows in curves.values()])
    for seed, rows in curves.items():
        ax.plot([r["timesteps"] for r in rows], [r["mean_return"] for r in rows], alpha=0.3, label=f"seed {seed}")
    ax.plot(steps[:length], values.mean(axis=0), color="black", lw=2, label="mean")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("greedy return (sum of team-mean reward)")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=sorted(ALGOS), default="maddpg")
    parser.add_argument("--env", default="sb3_scic/Navigation3-v0", choices=sb3_scic.ENV_IDS)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--timesteps", type=int, default=1_000_000)
    parser.add_argument("--eval-freq", type=int, default=25_000)
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--checkpoint-freq", type=int, default=100_000)
    parser.add_argument("--hyperparams", type=json.loads, default={}, help='JSON dict, e.g. \'{"batch_size": 512}\'')
    parser.add_argument(
        "--env-kwargs", type=json.loads, default={}, help='JSON dict for gym.make (train, eval), e.g. \'{"reward": "mpe2"}\''
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads per process")
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS / "learning_curves")
    parser.add_argument("--tag", default="", help="suffix of the summary files")
    args = parser.parse_args()
    if not isinstance(args.env_kwargs, dict):
        parser.error(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}")
    if args.checkpoint_freq % args.eval_freq != 0:
        parser.error("--checkpoint-freq must be a multiple of --eval-freq")
    th.set_num_threads(args.threads)

    curves = {seed: run_seed(args, seed, args.hyperparams) for seed in args.seeds}
    name = f"{args.algo}_{args.env.split('/')[-1]}{args.tag}"
    finals = [rows[-1]["mean_return"] for rows in curves.values()]
    summary = {
        "algo": args.algo,
        "env": args.env,
        "seeds": args.seeds,
        "timesteps": args.timesteps,
        "eval_freq": args.eval_freq,
        "eval_episodes": args.eval_episodes,
        "hyperparams": args.hyperparams,
        "env_kwargs": args.env_kwargs,
        "final_mean_return_per_seed": finals,
        "final_mean_return": float(np.mean(finals)),
        "curves": {str(seed): rows for seed, rows in curves.items()},
    }
    atomic_write_text(args.out / f"{name}.json", json.dumps(summary, indent=2))
    plot(curves, f"{args.algo} on {args.env}", args.out / f"{name}.png")
    print(f"{name}: final greedy return {np.mean(finals):.2f} (per seed {np.round(finals, 2).tolist()})")


if __name__ == "__main__":
    main()
