"""Replay buffer that keeps every agent's own reward with each joint transition."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

from sb3_scic.maddpg.joint_spaces import joint_spec


class MultiAgentReplayBufferSamples(NamedTuple):
    """
    A batch of joint transitions.

    :param observations: ``(batch, n_agents, obs_dim)``
    :param actions: ``(batch, n_agents, act_dim)`` for Box actions (in [-1, 1]),
        ``(batch, n_agents)`` action indices for ``MultiDiscrete``
    :param next_observations: ``(batch, n_agents, obs_dim)``
    :param dones: ``(batch, 1)`` termination flags, zero on time-limit truncation
    :param rewards: ``(batch, n_agents)`` per-agent rewards
    :param indices: ``(batch,)`` flat buffer slot of each transition (``pos * n_envs + env``), so that
        per-transition caches (e.g. intrinsic-reward scores) can be kept beside the buffer
    :param behaviour_actions: ``(batch, n_agents, act_dim)`` the behaviour policy's actions before exploration
        noise (NaN for uniform warm-up actions), when the buffer stores them; else ``None``
    """

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    indices: th.Tensor
    behaviour_actions: th.Tensor | None = None


class MultiAgentReplayBuffer(ReplayBuffer):
    """
    SB3 replay buffer for joint multi-agent transitions.

    The scalar reward SB3 passes to :meth:`add` is the team mean; the per-agent rewards come from
    ``info["agent_rewards"]`` of every env (a float array of shape ``(n_agents,)``), which the joint
    environments of ``sb3_scic.wrappers`` provide. Without it (an env that only returns a team reward)
    every agent receives the scalar reward.

    :param buffer_size: Max number of transitions in the buffer
    :param observation_space: joint observation space ``Box((n_agents, obs_dim))``
    :param action_space: joint action space ``Box((n_agents, act_dim))`` or ``MultiDiscrete``
    :param device: PyTorch device
    :param n_envs: Number of parallel environments
    :param optimize_memory_usage: not supported for multi-agent buffers (kept for the SB3 signature)
    :param handle_timeout_termination: do not treat time-limit truncation as termination
    :param store_behaviour_actions: also keep, per transition, the behaviour policy's action before exploration
        noise (Box actions only), staged by the algorithm with :meth:`stage_behaviour_actions` before each
        :meth:`add`; NaN where none was staged (uniform warm-up actions, which do not depend on the state).
        A validation that compares recorded actions with other draws at the same state needs it
        (:func:`sb3_scic.influence.action_validation.same_state_actions`).
    """

    agent_rewards: np.ndarray
    insertion_index: np.ndarray
    behaviour_actions: np.ndarray | None

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        store_behaviour_actions: bool = False,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError("MultiAgentReplayBuffer does not support optimize_memory_usage=True")
        spec = joint_spec(observation_space, action_space)
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=False,
            handle_timeout_termination=handle_timeout_termination,
        )
        self.n_agents = spec.n_agents
        self.agent_rewards = np.zeros((self.buffer_size, self.n_envs, self.n_agents), dtype=np.float32)
        # Running count of add() calls at the time each slot was written (-1: never written). Caches kept
        # beside the buffer compare it with what they saw, to notice slots overwritten by the ring buffer.
        self.insertion_index = np.full(self.buffer_size, -1, dtype=np.int64)
        self.n_added = 0
        self.behaviour_actions = None
        self._staged_behaviour: np.ndarray | None = None
        if store_behaviour_actions:
            if not isinstance(action_space, spaces.Box):
                raise ValueError(
                    f"store_behaviour_actions needs a Box action space (actions before noise), got {action_space}"
                )
            shape = (self.buffer_size, self.n_envs, self.n_agents, spec.action_dim)
            self.behaviour_actions = np.full(shape, np.nan, dtype=np.float32)

    def stage_behaviour_actions(self, behaviour_actions: np.ndarray) -> None:
        """
        The behaviour actions of the transitions the next :meth:`add` stores.

        :param behaviour_actions: ``(n_envs, n_agents, act_dim)`` scaled actions before exploration noise, NaN
            for a state-independent behaviour (uniform warm-up actions)
        """
        if self.behaviour_actions is None:
            raise ValueError("this buffer was built without store_behaviour_actions=True")
        expected = self.behaviour_actions.shape[1:]
        if np.shape(behaviour_actions) != expected:
            raise ValueError(f"behaviour_actions must have shape {expected}, got {np.shape(behaviour_actions)}")
        self._staged_behaviour = np.asarray(behaviour_actions, dtype=np.float32)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        pos = self.pos
        for env_idx, info in enumerate(infos):
            agent_rewards = info.get("agent_rewards")
            if agent_rewards is None:
                self.agent_rewards[pos, env_idx] = reward[env_idx]
                continue
            agent_rewards = np.asarray(agent_rewards, dtype=np.float32)
            if agent_rewards.shape != (self.n_agents,):
                raise ValueError(
                    f"info['agent_rewards'] must have shape ({self.n_agents},), got {agent_rewards.shape}"
                )
            self.agent_rewards[pos, env_idx] = agent_rewards
        self.insertion_index[pos] = self.n_added
        self.n_added += 1
        if self.behaviour_actions is not None:
            # Consumed by this add(): a transition nobody staged for is marked state-independent (NaN).
            self.behaviour_actions[pos] = np.nan if self._staged_behaviour is None else self._staged_behaviour
            self._staged_behaviour = None
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> MultiAgentReplayBufferSamples:
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        rewards = self.agent_rewards[batch_inds, env_indices]
        if env is not None and env.norm_reward:
            # VecNormalize scales rewards by one running std; apply it to each agent's reward alike.
            rewards = env.normalize_reward(rewards).astype(np.float32)
        actions = self.actions[batch_inds, env_indices]
        if isinstance(self.action_space, spaces.MultiDiscrete):
            actions = actions.reshape(len(batch_inds), self.n_agents)
        else:
            actions = actions.reshape(len(batch_inds), self.n_agents, -1)
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        obs = self._normalize_obs(self.observations[batch_inds, env_indices], env)
        next_obs = self._normalize_obs(self.next_observations[batch_inds, env_indices], env)
        assert isinstance(obs, np.ndarray) and isinstance(next_obs, np.ndarray)
        if not isinstance(self.action_space, spaces.MultiDiscrete):
            actions = actions.astype(np.float32, copy=False)
        behaviour = None
        if self.behaviour_actions is not None:
            behaviour = self.to_torch(self.behaviour_actions[batch_inds, env_indices])
        # The networks are float32; an env with a float64 (or other) Box is sampled in their dtype.
        return MultiAgentReplayBufferSamples(
            observations=self.to_torch(obs.astype(np.float32, copy=False)),
            actions=self.to_torch(actions),
            next_observations=self.to_torch(next_obs.astype(np.float32, copy=False)),
            dones=self.to_torch(dones.reshape(-1, 1)),
            rewards=self.to_torch(rewards),
            indices=th.as_tensor(batch_inds * self.n_envs + env_indices, device=self.device),
            behaviour_actions=behaviour,
        )

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> MultiAgentReplayBufferSamples:  # type: ignore[override]
        upper_bound = self.buffer_size if self.full else self.pos
        if upper_bound == 0:
            raise ValueError("Cannot sample from an empty replay buffer")
        batch_inds = np.random.randint(0, upper_bound, size=batch_size)
        return self._get_samples(batch_inds, env=env)

    def insertion_of(self, flat_indices: np.ndarray) -> np.ndarray:
        """
        When each flat slot ``pos * n_envs + env`` was last written (its :attr:`insertion_index`).

        :param flat_indices: flat slot indices, as in :attr:`MultiAgentReplayBufferSamples.indices`
        """
        return self.insertion_index[np.asarray(flat_indices) // self.n_envs]
