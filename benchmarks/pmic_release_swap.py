"""
PMIC's released training loop on this project's PredatorPrey3: the swap run of the parity check.

Our MADDPG in PMIC's protocol learns faster than the release's MADDPG between 750k and 1M env steps
(``benchmarks/results/pmic_release/README.md``). The dynamics check shows the two envs step alike from the same
state, action and prey draw; what it does not cover is everything around a step: the reset distribution,
the episode boundaries, the observation dtype, the prey's random stream. This script runs the release's
``run_maxminMADDPG.py``, unchanged, with the release's ``MultiAgentEnv`` replaced by
:class:`ReleaseInterfaceEnv`, which steps ``sb3_scic/PredatorPrey3-v0`` (PettingZoo, learning agents only) behind
the release env's interface. If the release's MADDPG learns here as it does on its own env, the env is not
what makes ours faster; if it learns as ours does, it is.

It needs an interpreter with both the release's packages (``gym==0.26.2``, ``numpy<2``, ``tensorboardX``, torch)
and this project installed, and the release folder with its four compatibility changes
(``benchmarks/results/pmic_release/README.md``, Setup)::

    python -m benchmarks.pmic_release_swap --release <release folder> --out <run folder> --max-steps 1000000 \\
        -- --MI_update_freq=1 --min_adv_c=0.0 --max_adv_c=0.0 --env_name=simple_tag_coop_partial_obs_3_agents \\
        --policy_name=MA_MINE_DDPG --seed=1 --gpu-no=-1

The arguments after ``--`` are the release script's own (``run.sh``'s). The run writes the release's
``tensorboard/<run name>/`` under ``--out`` (read it with ``benchmarks.pmic_release_curves``) and stops at the
first episode end at or past ``--max-steps`` env steps, after the release has logged that step (it logs
``data/reward`` every 10 episodes, 250 env steps), closing its tensorboard writers first.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import runpy
import sys
from typing import Any

import numpy as np

ENV_ID = "sb3_scic/PredatorPrey3-v0"


class StepLimitReached(Exception):
    """Raised from :meth:`ReleaseInterfaceEnv.reset` once the run has its last logged step."""


class ReleaseInterfaceEnv:
    """
    ``sb3_scic/PredatorPrey3-v0`` behind the interface the release's loop uses of its ``MultiAgentEnv``.

    The release builds it as ``MultiAgentEnv(world, reset_callback, reward_callback, observation_callback, ...)``
    (``run_maxminMADDPG.py``, ``make_env``); those arguments, the release's own world and scenario, are ignored.
    The loop reads ``n``, ``observation_space[i].shape``, ``action_space[i].shape`` and ``unwrapped``, calls
    ``reset()`` every 25 steps and ``step(action_n)`` with one row ``[0, a_x, 0, a_y, 0]`` per predator, and
    takes ``reward[0]``. The release's env turns that row into the force ``(a_x, a_y)`` times the sensitivity
    (``multiagent/environment.py``, ``_set_action``); ours takes ``(a_x, a_y)`` as the force action
    (``wrappers/actions.py``), so the row is reduced the same way here: ``(u[1] - u[2], u[3] - u[4])``.
    Observations go back as float64 arrays, as the release's do.

    :param max_steps: env steps after which the next ``reset`` raises :class:`StepLimitReached`
    :param seed: the seed of the first reset (the release's ``--seed``)
    """

    max_steps: int = 0
    seed: int | None = None

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        from sb3_scic.wrappers import learner_parallel_env

        self.env = learner_parallel_env(ENV_ID)
        self.agents = list(self.env.possible_agents)
        self.n = len(self.agents)
        self.observation_space = [self.env.observation_space(agent) for agent in self.agents]
        self.action_space = [self.env.action_space(agent) for agent in self.agents]
        self.steps = 0
        self.resets = 0

    @property
    def unwrapped(self) -> ReleaseInterfaceEnv:
        return self

    def reset(self) -> list[np.ndarray]:
        if self.max_steps and self.steps >= self.max_steps:
            raise StepLimitReached(self.steps)
        obs, _ = self.env.reset(seed=self.seed if self.resets == 0 else None)
        self.resets += 1
        return [np.asarray(obs[agent], dtype=np.float64) for agent in self.agents]

    def step(self, action_n: np.ndarray) -> tuple[list[np.ndarray], list[float], list[bool], list[dict]]:
        action_n = np.asarray(action_n)
        if action_n.shape != (self.n, 5):
            raise ValueError(f"action_n must have one 5-way row per predator, shape ({self.n}, 5), got {action_n.shape}")
        forces = np.stack([action_n[:, 1] - action_n[:, 2], action_n[:, 3] - action_n[:, 4]], axis=1)
        actions = {agent: forces[i].astype(np.float32) for i, agent in enumerate(self.agents)}
        obs, rewards, terminations, _, _ = self.env.step(actions)
        self.steps += 1
        if any(terminations.values()):
            raise RuntimeError("PredatorPrey3 never terminates; the release's loop would not handle it")
        return (
            [np.asarray(obs[agent], dtype=np.float64) for agent in self.agents],
            [float(rewards[agent]) for agent in self.agents],
            # The release's env reports done = False on this task; the loop ends episodes at 25 steps itself.
            [False] * self.n,
            [{} for _ in self.agents],
        )


def run(release: pathlib.Path, out: pathlib.Path, max_steps: int, release_args: list[str]) -> int:
    """
    Run the release's training script on our env.

    :param release: the release folder (with ``run_maxminMADDPG.py`` and its ``multiagent`` package)
    :param out: the run folder (the release's ``tensorboard/`` and ``model/`` go there)
    :param max_steps: env steps to train
    :param release_args: the release script's arguments
    :return: the number of env steps trained
    """
    script = release / "run_maxminMADDPG.py"
    if not script.is_file():
        raise FileNotFoundError(f"--release must be the PMIC release folder, {script} does not exist")
    sys.path.insert(0, str(release))
    import multiagent.environment
    import tensorboardX

    writers: list[Any] = []

    class RegisteredWriter(tensorboardX.SummaryWriter):
        """The release's writer, remembered so it can be closed (flushed) when the run stops."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            writers.append(self)

    seeds = [arg.split("=", 1)[1] for arg in release_args if arg.startswith("--seed=")]
    ReleaseInterfaceEnv.seed = int(seeds[-1]) if seeds else 0
    ReleaseInterfaceEnv.max_steps = max_steps
    multiagent.environment.MultiAgentEnv = ReleaseInterfaceEnv
    tensorboardX.SummaryWriter = RegisteredWriter
    out.mkdir(parents=True, exist_ok=True)
    os.chdir(out)
    sys.argv = [str(script), *release_args]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except StepLimitReached as stop:
        for writer in writers:
            writer.close()
        return int(stop.args[0])
    raise RuntimeError("the release's loop ended before --max-steps")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--release", type=pathlib.Path, required=True, help="the PMIC release folder")
    parser.add_argument("--out", type=pathlib.Path, required=True, help="the run folder")
    parser.add_argument("--max-steps", type=int, default=1_000_000, help="env steps to train (default 1e6)")
    parser.add_argument("release_args", nargs=argparse.REMAINDER, help="after --: the release script's arguments")
    args = parser.parse_args()
    release_args = args.release_args[1:] if args.release_args[:1] == ["--"] else args.release_args
    steps = run(args.release.resolve(), args.out.resolve(), args.max_steps, release_args)
    print(f"stopped at {steps} env steps")


if __name__ == "__main__":
    main()
