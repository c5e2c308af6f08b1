"""
The tasks as SuperSuit vector envs of independent learners: one sub-env per learning agent.

This is the usual PettingZoo + Stable-Baselines3 recipe: the task's PettingZoo ``ParallelEnv`` of the learning
agents (``sb3_scic.wrappers.learner_parallel_env``: scripted prey, reward mode and integration order applied
inside) is padded to one observation size, given a one-hot agent indicator so that one shared policy can tell
the agents apart, and flattened by ``pettingzoo_env_to_vec_env_v1`` into a vector env whose sub-envs are the
agents; ``n_envs`` copies of the game are stacked as ``concat_vec_envs_v1(..., base_class="stable_baselines3")``
stacks them. The joint Gymnasium env that MADDPG uses is
built from the same ``ParallelEnv``, so both see the same task.
"""

from __future__ import annotations

from typing import Any, TypeAlias

import supersuit as ss
from pettingzoo.utils import BaseParallelWrapper
from pettingzoo.utils.env import ParallelEnv
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn
from supersuit.vector import ConcatVecEnv, MarkovVectorEnv
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

from sb3_scic.common.validation import integer, optional

#: a task id, or a PettingZoo ParallelEnv that holds only learning agents
EnvSource: TypeAlias = "str | ParallelEnv"


class TimeLimitInfo(BaseParallelWrapper):
    """
    Marks time-limit ends in each agent's info as ``"TimeLimit.truncated"``.

    SuperSuit's Stable-Baselines3 adapter merges terminations and truncations into one ``done``; SB3's replay
    buffer reads this key to keep bootstrapping through the 25-step limit, as MADDPG does on the joint env.
    """

    def step(self, actions: dict[Any, Any]) -> tuple[dict, dict, dict, dict, dict]:
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        infos = {
            agent: {
                **(infos.get(agent) or {}),
                "TimeLimit.truncated": bool(truncations.get(agent, False)) and not bool(terminations.get(agent, False)),
            }
            for agent in observations
        }
        return observations, rewards, terminations, truncations, infos


class IndependentVecEnv(VecEnvWrapper):
    """
    The Stable-Baselines3 face of SuperSuit's vector env: sub-env ``k * n_agents + i`` is agent ``i`` of copy ``k``.

    SuperSuit's SB3 adapter has no ``seed``; here ``seed(s)`` makes the next ``reset`` reset copy ``k`` with
    seed ``s + k`` (SuperSuit's own rule), which is how SB3 seeds an algorithm's env.

    :param venv: the output of ``concat_vec_envs_v1(..., base_class="stable_baselines3")``
    :param n_agents: number of learning agents in one copy of the game
    """

    def __init__(self, venv: VecEnv, n_agents: int) -> None:
        super().__init__(venv)
        if venv.num_envs % n_agents:
            raise ValueError(f"the vector env has {venv.num_envs} sub-envs, not a multiple of n_agents={n_agents}")
        self.n_agents = n_agents
        self.n_copies = venv.num_envs // n_agents
        self._next_seed: int | None = None

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._next_seed = seed
        return [None if seed is None else seed + copy for copy in range(self.n_copies) for _ in range(self.n_agents)]

    def reset(self) -> VecEnvObs:
        if self._next_seed is None:
            return self.venv.reset()
        # Below SuperSuit's adapter, whose own reset(seed) would call the seed() its vector env lacks.
        inner: Any = self.venv
        observations, inner.reset_infos = inner.venv.reset(seed=self._next_seed)
        self.reset_infos = inner.reset_infos
        self._next_seed = None
        return observations

    def step_wait(self) -> VecEnvStepReturn:
        return self.venv.step_wait()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":
            # SuperSuit's adapter asks its gymnasium vector env, which has no get_attr; its own field is right.
            return [self.venv.render_mode for _ in self._get_indices(indices)]
        return self.venv.get_attr(attr_name, indices)


def learner_env(env_id: EnvSource, **env_kwargs: Any) -> ParallelEnv:
    """
    The PettingZoo env of a task's learning agents.

    :param env_id: a task id such as ``"sb3_scic/PredatorPrey3-v0"``, or a ``ParallelEnv`` holding only learners
    :param env_kwargs: the task's keywords (as for ``gym.make``); only with an id
    :return: the ``ParallelEnv``
    """
    if isinstance(env_id, ParallelEnv):
        if env_kwargs:
            raise ValueError(f"env_kwargs {sorted(env_kwargs)} apply to an env id, not to a ParallelEnv instance")
        return env_id
    if not isinstance(env_id, str):
        raise ValueError(f"env_id must be an env id string or a pettingzoo ParallelEnv, got {type(env_id).__name__}")
    from sb3_scic.wrappers import learner_parallel_env

    return learner_parallel_env(env_id, **env_kwargs)


def independent_parallel_env(env_id: EnvSource, **env_kwargs: Any) -> ParallelEnv:
    """
    A task's learner env as each independent learner sees it: observations zero-padded to the largest agent's
    and followed by a one-hot agent indicator; time-limit ends marked for SB3.

    :param env_id: a task id or a ``ParallelEnv`` holding only learners (see :func:`learner_env`)
    :param env_kwargs: the task's keywords (as for ``gym.make``); only with an id
    :return: the wrapped ``ParallelEnv``; agent ``i``'s observation is
        ``[obs_i, 0, ..., 0, onehot(i, n_agents)]``
    """
    env = learner_env(env_id, **env_kwargs)
    return TimeLimitInfo(ss.agent_indicator_v0(ss.pad_observations_v0(env)))


def make_independent_vec_env(
    env_id: EnvSource, n_envs: int = 1, seed: int | None = None, monitor: bool = True, **env_kwargs: Any
) -> IndependentVecEnv | VecMonitor:
    """
    The SuperSuit vector env of independent learners for one task: every learning agent of every copy of the
    game is one sub-env, so one shared SB3 policy acts for all of them.

    :param env_id: a task id such as ``"sb3_scic/Navigation3-v0"``, or a ``ParallelEnv`` holding only learners
    :param n_envs: number of copies of the game (the vector env has ``n_envs * n_agents`` sub-envs)
    :param seed: if given, the first reset uses seeds ``seed, seed + 1, ...`` for the copies
    :param monitor: wrap in ``VecMonitor`` so SB3 logs episode returns (each agent's own, per sub-env)
    :param env_kwargs: the task's keywords, e.g. ``reward="mpe2"``, ``integration="mpe2"``
    :return: an SB3 ``VecEnv``; ``.n_agents`` and ``.n_copies`` give the layout
    """
    integer(minimum=1)("n_envs", n_envs)
    optional(integer(minimum=0))("seed", seed)
    parallel_env = independent_parallel_env(env_id, **env_kwargs)
    n_agents = len(parallel_env.possible_agents)
    markov = ss.pettingzoo_env_to_vec_env_v1(parallel_env)
    if isinstance(env_id, str):
        # concat_vec_envs_v1 clones its env with cloudpickle. A task env pickles as "build this task again"
        # (LearnerParallelEnv.rebuild), so a clone would be right; building each copy directly says so plainly
        # and skips the pickling round trip, stacked as concat_vec_envs_v1 stacks them.
        def make_copy() -> MarkovVectorEnv:
            return ss.pettingzoo_env_to_vec_env_v1(independent_parallel_env(env_id, **env_kwargs))

        copies = [lambda: markov] + [make_copy] * (int(n_envs) - 1)
        stacked: VecEnv = SB3VecEnvWrapper(ConcatVecEnv(copies))
    else:
        stacked = ss.concat_vec_envs_v1(markov, int(n_envs), base_class="stable_baselines3")
    venv = IndependentVecEnv(stacked, n_agents)
    if seed is not None:
        venv.seed(int(seed))
    return VecMonitor(venv) if monitor else venv
