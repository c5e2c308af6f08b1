"""
Our PredatorPrey3 and PMIC's released env under one fixed policy: do their episodes have the same distribution?

The dynamics check (``benchmarks.pmic_release_dynamics``) replays identical states, actions and prey draws, so it
cannot see what lies around a step: the reset distribution and the prey's random stream (the release's prey
draws from NumPy's global generator, ours from the env's own). This benchmark runs the same scripted, deterministic
team on both envs for many episodes, each env with its own randomness, and compares the distributions of what
happens: the episode return (team mean, summed over the 25 steps), the share of rewarded steps, and how often
a predator sees the prey. If the envs are the same random process, the means agree within their standard errors.

The team (:func:`chaser_actions`): a predator that sees the prey pushes towards it at full force; one that does
not heads for its own point of a triangle of radius 0.5 around the centre, so that the three spread out and
the prey, which flees the nearest predators, meets one of them.

With ``--model`` the team is a trained agent instead, acting greedily (``predict(deterministic=True)``): a
learner's policy may visit states that the scripted team does not, so a difference that only a learned policy
meets shows there.

It needs an interpreter with the release's packages and this project (as ``benchmarks.pmic_release_reverse``)::

    python -m benchmarks.pmic_release_env_stats --release <release folder> --episodes 4000 \\
        --out benchmarks/results/pmic_release/env_stats.json
    python -m benchmarks.pmic_release_env_stats --release <release folder> --episodes 2000 \\
        --model <run>/checkpoints/0001000000/model.zip --algo maddpg --out <json>
"""

from __future__ import annotations

import argparse
import json
import math
import platform
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from benchmarks.pmic_release_env import ReleaseJointEnv
from sb3_scic.algorithms import ALGORITHMS
from sb3_scic.common.atomic_files import atomic_write_text

#: slots of a predator's observation (the release's ``observation``: velocity, position, two landmarks, the two
#: other predators, the prey, the prey's velocity)
OWN_POSITION, PREY_POSITION = slice(2, 4), slice(12, 14)
#: distance below which a predator has reached what it heads for and pushes no more (float32 observations
#: put a predator on its point only to about 1e-8)
ARRIVED = 1e-3
#: the points the predators head for while they do not see the prey
SEARCH_POINTS = 0.5 * np.array([[math.cos(a), math.sin(a)] for a in 2 * math.pi * np.arange(3) / 3])


def chaser_actions(obs: np.ndarray) -> np.ndarray:
    """
    The scripted team's joint action.

    :param obs: joint observation ``(3, 16)``
    :return: ``(3, 2)`` unit forces: towards the prey when it is in view (its slots are non-zero), else towards
        the predator's own search point; none within :data:`ARRIVED` of the point it heads for
    """
    prey = obs[:, PREY_POSITION].astype(np.float64)
    search = SEARCH_POINTS - obs[:, OWN_POSITION]
    sees = np.any(prey != 0.0, axis=1, keepdims=True)
    direction = np.where(sees, prey, search)
    norm = np.linalg.norm(direction, axis=1, keepdims=True)
    return np.where(norm > ARRIVED, direction / np.maximum(norm, ARRIVED), 0.0).astype(np.float32)


def greedy_actions(model_path: Path, algo: str) -> Callable[[np.ndarray], np.ndarray]:
    """
    A trained agent's greedy joint action, as a team for :func:`episode_stats`.

    :param model_path: a saved model (``.zip``) of one of the project's algorithms
    :param algo: its name in :data:`sb3_scic.algorithms.ALGORITHMS`
    """
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {sorted(ALGORITHMS)}, got {algo!r}")
    model = ALGORITHMS[algo].load(model_path, device="cpu")

    def act(obs: np.ndarray) -> np.ndarray:
        action, _ = model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=np.float32)

    return act


def episode_stats(
    env: gym.Env, episodes: int, seed: int, act: Callable[[np.ndarray], np.ndarray] = chaser_actions
) -> dict[str, np.ndarray]:
    """
    Run a fixed team for ``episodes`` episodes, seeding only the first reset.

    :param act: the team's joint action for a joint observation (default: the scripted :func:`chaser_actions`)
    :return: per episode: ``return``, ``rewarded_steps`` (steps with a reward) and ``seen_steps`` (predator-steps
        with the prey in view)
    """
    stats: dict[str, list[float]] = {"return": [], "rewarded_steps": [], "seen_steps": []}
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        total, rewarded, seen, done = 0.0, 0, 0, False
        while not done:
            seen += int(np.any(obs[:, PREY_POSITION] != 0.0, axis=1).sum())
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total += float(reward)
            rewarded += int(float(reward) > 0)
            done = terminated or truncated
        stats["return"].append(total)
        stats["rewarded_steps"].append(rewarded)
        stats["seen_steps"].append(seen)
    return {name: np.asarray(values) for name, values in stats.items()}


def compare(ours: dict[str, np.ndarray], release: dict[str, np.ndarray]) -> dict[str, Any]:
    """
    Mean, standard error and the difference in standard errors (Welch's z) of every statistic.

    :return: ``{statistic: {"ours": ..., "release": ..., "z": ...}}``
    """
    result: dict[str, Any] = {}
    for name in ours:
        a, b = ours[name], release[name]
        se_a, se_b = a.std(ddof=1) / math.sqrt(len(a)), b.std(ddof=1) / math.sqrt(len(b))
        z = (a.mean() - b.mean()) / math.sqrt(se_a**2 + se_b**2) if se_a + se_b > 0 else 0.0
        result[name] = {
            "ours": {"mean": float(a.mean()), "se": float(se_a), "episodes": len(a)},
            "release": {"mean": float(b.mean()), "se": float(se_b), "episodes": len(b)},
            "z": float(z),
        }
    return result


def main(argv: list[str] | None = None) -> None:
    """Write the comparison as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].strip())
    parser.add_argument("--release", type=Path, required=True, help="the folder of PMIC's release")
    parser.add_argument("--episodes", type=int, default=4000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--model", type=Path, default=None, help="a trained agent's .zip (default: the scripted team)")
    parser.add_argument("--algo", default="maddpg", help="the trained agent's algorithm (with --model)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    act = chaser_actions if args.model is None else greedy_actions(args.model, args.algo)
    ours = episode_stats(gym.make("sb3_scic/PredatorPrey3-v0"), args.episodes, args.seed, act)
    release = episode_stats(ReleaseJointEnv(args.release.resolve()), args.episodes, args.seed, act)
    summary: dict[str, Any] = {
        "command": f"python -m benchmarks.pmic_release_env_stats --release <release folder> --episodes {args.episodes} "
        f"--seed {args.seed}" + ("" if args.model is None else f" --model {args.model.as_posix()} --algo {args.algo}")
        + f" --out {args.out.as_posix()}",
        "machine": f"{platform.machine()}, Python {platform.python_version()}, NumPy {np.__version__}",
        "policy": "scripted chaser (benchmarks.pmic_release_env_stats.chaser_actions)" if args.model is None
        else f"greedy {args.algo} agent {args.model.as_posix()}",
        "statistics": compare(ours, release),
    }
    atomic_write_text(args.out, json.dumps(summary, indent=2) + "\n")
    for name, row in summary["statistics"].items():
        print(f"{name:15s} ours {row['ours']['mean']:.3f} +- {row['ours']['se']:.3f}, "
              f"release {row['release']['mean']:.3f} +- {row['release']['se']:.3f}, z = {row['z']:+.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
