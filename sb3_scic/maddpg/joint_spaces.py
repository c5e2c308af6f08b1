"""Validation of the joint observation / action layout that MADDPG and SCIC work on."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces


@dataclass(frozen=True)
class JointSpec:
    """
    Sizes derived from a joint observation and action space.

    :param n_agents: number of learning agents
    :param obs_dim: (padded) observation size of one agent
    :param action_dim: size of one agent's action as the critic sees it: the Box dimension,
        or the number of choices for ``MultiDiscrete`` (one-hot)
    :param discrete: whether actions are ``MultiDiscrete``
    """

    n_agents: int
    obs_dim: int
    action_dim: int
    discrete: bool


def joint_spec(observation_space: spaces.Space, action_space: spaces.Space) -> JointSpec:
    """
    Check that the spaces follow the joint layout and return their sizes.

    :param observation_space: must be ``Box((n_agents, obs_dim))``
    :param action_space: ``Box((n_agents, act_dim))`` or ``MultiDiscrete([n] * n_agents)``
    :raises ValueError: naming the space and the expected layout
    """
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 2:
        raise ValueError(
            "observation_space must be a joint Box of shape (n_agents, obs_dim), one row per agent "
            f"(see sb3_scic.wrappers), got {observation_space}"
        )
    n_agents, obs_dim = (int(d) for d in observation_space.shape)
    if isinstance(action_space, spaces.Box):
        if len(action_space.shape) != 2 or action_space.shape[0] != n_agents:
            raise ValueError(
                f"a Box action_space must have shape (n_agents={n_agents}, act_dim), got {action_space.shape}"
            )
        if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
            raise ValueError(f"a Box action_space must be bounded, got {action_space}")
        return JointSpec(n_agents, obs_dim, int(action_space.shape[1]), discrete=False)
    if isinstance(action_space, spaces.MultiDiscrete):
        nvec = np.asarray(action_space.nvec)
        if nvec.shape != (n_agents,):
            raise ValueError(
                f"a MultiDiscrete action_space must have one entry per agent (n_agents={n_agents}), got nvec={nvec}"
            )
        if not np.all(nvec == nvec[0]):
            raise ValueError(f"every agent must have the same number of discrete actions, got nvec={nvec}")
        if np.any(np.asarray(action_space.start) != 0):
            raise ValueError(f"MultiDiscrete actions must start at 0, got start={action_space.start}")
        return JointSpec(n_agents, obs_dim, int(nvec[0]), discrete=True)
    raise ValueError(
        "action_space must be a joint Box (n_agents, act_dim) or a MultiDiscrete with one entry per agent, "
        f"got {action_space}"
    )
