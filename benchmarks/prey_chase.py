"""How catchable each scripted prey is: greedy full-information chasers on PredatorPrey3.

Each predator pushes straight at the prey with a unit force (it is given the prey's position, whatever its
view radius). Over 20 seeded episodes the script reports the share of steps with a predator-prey contact, the
prey's speed and the norm of the prey's own force (``action.u``, contact forces excluded), and writes them to
``benchmarks/results/prey_chase.json``.

Example::

    python -m benchmarks.prey_chase --prey pmic pmic_min escape random
"""

from __future__ import annotations

import argparse
import json
import pathlib

import gymnasium as gym
import numpy as np

import sb3_scic  # noqa: F401  (registers the env ids)
from sb3_scic.common.atomic_files import atomic_write_text

RESULTS = pathlib.Path(__file__).parent / "results"


def chase(prey_policy: str, episodes: int) -> dict[str, float]:
    """
    Run greedy chasers against one prey.

    :param prey_policy: the task's ``prey_policy`` keyword
    :param episodes: episodes, reset with seeds 0 .. episodes - 1
    :return: contact share, prey speed mean/max and prey force mean/max
    """
    env = gym.make("sb3_scic/PredatorPrey3-v0", prey_policy=prey_policy)
    touched = steps = 0
    speeds, forces = [], []
    for episode in range(episodes):
        env.reset(seed=episode)
        world = env.unwrapped.world
        predators = [agent for agent in world.agents if agent.adversary]
        prey = next(agent for agent in world.agents if not agent.adversary)
        done = False
        while not done:
            towards = np.stack([prey.state.p_pos - predator.state.p_pos for predator in predators])
            action = (towards / np.linalg.norm(towards, axis=1, keepdims=True)).astype(np.float32)
            _, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            steps += 1
            touched += bool(info["agent_rewards"][0] > 0)
            speeds.append(float(np.linalg.norm(prey.state.p_vel)))
            forces.append(float(np.linalg.norm(prey.action.u)))
    return {
        "steps": steps,
        "touched_share": touched / steps,
        "prey_speed_mean": float(np.mean(speeds)),
        "prey_speed_max": float(np.max(speeds)),
        "prey_force_mean": float(np.mean(forces)),
        "prey_force_max": float(np.max(forces)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--prey", nargs="+", default=["pmic", "pmic_min", "escape", "random"])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS / "prey_chase.json")
    args = parser.parse_args()
    results = {prey: chase(prey, args.episodes) for prey in args.prey}
    for prey, row in results.items():
        print(
            f"{prey}: touched in {row['touched_share']:.1%} of {row['steps']} steps; prey speed mean "
            f"{row['prey_speed_mean']:.3f} max {row['prey_speed_max']:.3f}; prey force mean "
            f"{row['prey_force_mean']:.3f} max {row['prey_force_max']:.3f}"
        )
    atomic_write_text(args.out, json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
