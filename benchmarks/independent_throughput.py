"""Training throughput of independent learners (one shared TD3) next to MADDPG's, on the same schedule.

Both fill their buffer first (``--learning-starts`` joint steps of random actions, untimed), then train for
``--steps`` joint steps while the time in the VecEnv's ``step`` and in ``train()`` is recorded. Throughput is
counted in joint steps of the game (one step of every agent), so the two rows compare directly: MADDPG steps
one joint env, the independent learners one sub-env per agent. Both update once per 25-step episode (MADDPG:
one gradient step of every agent's networks; IndependentTD3: ``n_agents`` gradient steps of the shared
network). The configurations alternate for ``--repeats`` rounds in one process so that load on a shared
machine hits both alike.

Example::

    python -m benchmarks.independent_throughput --env sb3_scic/Navigation3-v0 --steps 5000 --repeats 2
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
from typing import Any

import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

import sb3_scic  # noqa: F401  (registers the env ids)
from sb3_scic import MADDPG
from sb3_scic.baselines import IndependentTD3, make_independent_vec_env
from sb3_scic.common.atomic_files import atomic_write_text
from sb3_scic.common.timing import TimedVecEnv, timed_learn

RESULTS = pathlib.Path(__file__).parent / "results"
EPISODE = 25


def measure(method: str, env_id: str, steps: int, learning_starts: int, buffer_size: int, seed: int) -> dict[str, Any]:
    """
    Time ``steps`` joint steps of training after ``learning_starts`` untimed ones.

    :param method: ``"maddpg"`` or ``"independent_td3"``
    :param env_id: task id
    :param steps: timed joint steps
    :param learning_starts: joint steps collected before learning (untimed)
    :param buffer_size: replay capacity in joint steps
    :param seed: seed of model and env
    :return: one result row
    """
    if method == "maddpg":
        env = TimedVecEnv(make_vec_env(env_id, n_envs=1, seed=seed))
        model: OffPolicyAlgorithm = MADDPG(
            "MlpPolicy", env, seed=seed, train_freq=EPISODE, gradient_steps=1,
            learning_starts=learning_starts, buffer_size=buffer_size,
        )
        per_joint_step = 1
    elif method == "independent_td3":
        env = TimedVecEnv(make_independent_vec_env(env_id, n_envs=1, seed=seed))
        n_agents = env.venv.n_agents  # type: ignore[attr-defined]
        model = IndependentTD3(
            "MlpPolicy", env, seed=seed, learning_starts=learning_starts * n_agents, buffer_size=buffer_size * n_agents
        )
        per_joint_step = n_agents
    else:
        raise ValueError(f"method must be 'maddpg' or 'independent_td3', got {method!r}")
    model.learn(learning_starts * per_joint_step)
    total, train_time, updates = timed_learn(model, env, steps * per_joint_step)
    return {
        "method": method,
        "env": env_id,
        "steps": steps,
        "gradient_steps": updates,
        "joint_steps_per_s": steps / total,
        "env_fraction": env.step_time / total,
        "train_fraction": train_time / total,
        "train_ms_per_episode": 1000 * train_time / (steps / EPISODE),
        "wall_s": total,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="sb3_scic/Navigation3-v0")
    parser.add_argument("--steps", type=int, default=5000, help="timed joint steps per run")
    parser.add_argument("--learning-starts", type=int, default=2048, help="untimed joint steps before learning")
    parser.add_argument("--buffer-size", type=int, default=100_000, help="replay capacity in joint steps")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS / "independent_throughput.json")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    rows = []
    for repeat in range(args.repeats):
        for method in ("maddpg", "independent_td3"):
            row = measure(method, args.env, args.steps, args.learning_starts, args.buffer_size, seed=repeat)
            row["repeat"] = repeat
            rows.append(row)
            print(
                f"{method:>16} {args.env:<24} {row['joint_steps_per_s']:7.0f} joint steps/s "
                f"({row['gradient_steps']} gradient steps) env {row['env_fraction']:.0%} train {row['train_fraction']:.0%} "
                f"{row['train_ms_per_episode']:.1f} ms of training per episode"
            )
    result = {
        "machine": {"processor": platform.processor() or platform.machine(), "torch_threads": args.threads,
                    "torch": th.__version__},
        "args": {k: str(v) for k, v in vars(args).items() if k != "out"},
        "rows": rows,
    }
    atomic_write_text(args.out, json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
