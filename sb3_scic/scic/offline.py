"""
SCIC's estimator trained and scored offline, on transitions recorded from a task.

The benchmarks and the tests that check the estimator on the tasks' own data (how much influence it reports
where the truth is 0, where it puts it on a trained policy's data, what a mixture of behaviour policies does
to it) share these steps: record transitions of a task (uniform random actions, or a model's greedy policy
plus exploration noise), train a fresh :class:`sb3_scic.influence.CausalInfluenceEstimator` on them as SCIC
builds it, and split its CI by whether agent ``i`` is inside agent ``j``'s view.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_scic.influence import CausalInfluenceEstimator
from sb3_scic.influence.action_validation import heldout_groups
from sb3_scic.scic.bonus import DEFAULT_MINE_BATCH_SIZE

Transitions = tuple[th.Tensor, th.Tensor, th.Tensor]

# A predator's observation: [self_vel (2), self_pos (2), landmark_rel_pos (2 x 2), other_agent_rel_pos
# (3 x 2: the other predators in order, then the prey), prey_vel (2)] (sb3_scic.wrappers.predator_prey).
_OTHER_AGENTS_START = 8
#: The tasks' episode length: :func:`collect_transitions` resets every 25 steps from index 0, so index // 25
#: is the episode of a transition.
EPISODE_LENGTH = 25


def collect_transitions(
    env_id: str, n_transitions: int, seed: int, model: BaseAlgorithm | None = None, noise: float = 0.1
) -> Transitions:
    """
    Transitions of a joint task under uniform random actions, or under a model's policy.

    :param env_id: registered joint env id (observations ``(N, obs_dim)``, actions ``(N, 2)`` in ``[-1, 1]``)
    :param n_transitions: number of transitions
    :param seed: seed of the env resets and of the actions
    :param model: ``None`` for uniform actions in ``[-1, 1]``; else the model's greedy actions plus Gaussian
        noise of std ``noise``, clipped to ``[-1, 1]``
    :param noise: standard deviation of the noise added to a model's actions (MADDPG's exploration noise)
    :return: ``obs``, ``actions`` and ``next_obs``, float32 tensors ``(T, N, ...)``
    """
    return collect_transitions_with_behaviour(env_id, n_transitions, seed, model, noise)[:3]


def collect_transitions_with_behaviour(
    env_id: str, n_transitions: int, seed: int, model: BaseAlgorithm | None = None, noise: float = 0.1
) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
    """
    :func:`collect_transitions`, and each transition's behaviour action: the action before its noise.

    :return: ``obs``, ``actions``, ``next_obs`` and ``behaviour`` (the model's greedy actions; NaN for uniform
        actions, which do not depend on the state), float32 tensors ``(T, N, ...)``
    """
    if n_transitions < 1:
        raise ValueError(f"n_transitions must be positive, got {n_transitions}")
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    observations, actions, next_observations, behaviours = [], [], [], []
    for _ in range(n_transitions):
        if model is None:
            action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
            behaviour = np.full_like(action, np.nan)
        else:
            behaviour, _ = model.predict(obs, deterministic=True)
            action = np.clip(behaviour + noise * rng.standard_normal(behaviour.shape), -1.0, 1.0).astype(np.float32)
        next_obs, _, terminated, truncated, _ = env.step(action)
        observations.append(obs)
        actions.append(action)
        behaviours.append(behaviour)
        # The observation returned with the truncation is the true next state; only the step after
        # it starts from the reset.
        next_observations.append(next_obs)
        obs = env.reset()[0] if terminated or truncated else next_obs
    env.close()
    stacked = (observations, actions, next_observations, behaviours)
    return tuple(th.as_tensor(np.stack(x), dtype=th.float32) for x in stacked)  # type: ignore[return-value]


def train_estimator(
    estimator_name: str,
    data: Transitions,
    n_steps: int,
    batch_size: int,
    seed: int,
    context: th.Tensor | None = None,
    behaviour: th.Tensor | None = None,
    **kwargs: Any,
) -> CausalInfluenceEstimator:
    """
    An estimator with its defaults (``mine_batch_size`` as SCIC) trained on uniformly drawn batches.

    :param estimator_name: ``"mine"`` or ``"gaussian_kl"``
    :param data: ``obs``, ``actions``, ``next_obs``
    :param n_steps: number of ``train_step`` calls
    :param batch_size: transitions per call
    :param seed: seed of the estimator and of the batch draws
    :param context: per-transition context ``(T, C)`` given to ``train_step``; the estimator is then built
        with ``context_dim=C``
    :param behaviour: per-transition behaviour actions ``(T, N, action_dim)`` given to ``train_step`` (see
        :func:`collect_transitions_with_behaviour`), which ``action_validation_reference="same_state"`` needs
    :param kwargs: further ``CausalInfluenceEstimator`` arguments
    :return: the trained estimator
    """
    obs, actions, next_obs = data
    options = {"mine_batch_size": DEFAULT_MINE_BATCH_SIZE, "seed": seed, "device": "cpu", **kwargs}
    if context is not None:
        options["context_dim"] = context.shape[1]
    estimator = CausalInfluenceEstimator(obs.shape[1], obs.shape[2], actions.shape[2], estimator=estimator_name, **options)
    generator = th.Generator().manual_seed(seed)
    validation = estimator.action_validation
    for _ in range(n_steps):
        index = th.randint(len(obs), (batch_size,), generator=generator)
        # Whole episodes are held out, as SCIC holds out blocks of its buffer (see heldout_groups).
        heldout = None if validation is None else heldout_groups(index // EPISODE_LENGTH, validation.heldout_fraction)
        estimator.train_step(
            obs[index],
            actions[index],
            next_obs[index],
            context=None if context is None else context[index],
            heldout=heldout,
            behaviour_actions=None if behaviour is None else behaviour[index],
        )
    return estimator


def off_diagonal_mean(ci: th.Tensor) -> float:
    """:param ci: ``(B, N, N)`` influence. :return: the mean over states and ordered pairs ``i != j``."""
    off_diagonal = ~th.eye(ci.shape[1], dtype=th.bool)
    return ci[:, off_diagonal].mean().item()


def predator_view_mask(obs: th.Tensor) -> th.Tensor:
    """
    Which predator sees which on PredatorPrey3, read from the observations.

    :param obs: PredatorPrey3 joint observations ``(B, N, 16)``
    :return: ``(B, N, N)`` bool, ``[b, i, j]`` true when agent ``i`` is inside agent ``j``'s view radius
        (agent ``j``'s slot for agent ``i`` is non-zero); false on the diagonal
    """
    n_agents = obs.shape[1]
    mask = th.zeros(obs.shape[0], n_agents, n_agents, dtype=th.bool)
    for j in range(n_agents):
        others = [k for k in range(n_agents) if k != j]
        for slot, i in enumerate(others):
            start = _OTHER_AGENTS_START + 2 * slot
            mask[:, i, j] = (obs[:, j, start : start + 2] != 0).any(dim=-1)
    return mask


def view_split(ci: th.Tensor, inside: th.Tensor) -> dict[str, Any]:
    """
    Mean CI where agent ``i`` is inside agent ``j``'s view radius and where it is outside, overall and per pair.

    :param ci: influence ``(B, N, N)``
    :param inside: :func:`predator_view_mask` of the same states
    :return: ``mean_ci_inside_view``, ``mean_ci_outside_view``, ``share_inside_view``, ``pairs`` (per ordered
        pair ``"i->j"``: ``inside``, ``None`` if never inside, and ``outside``) and ``pairs_larger_inside``
    """
    n = ci.shape[1]
    off_diagonal = ~th.eye(n, dtype=th.bool).expand_as(inside)
    pairs: dict[str, dict[str, float | None]] = {}
    larger_inside = 0
    for i in range(n):
        for j in range(n):
            if i != j:
                pair_inside = inside[:, i, j]
                mean_inside = ci[pair_inside, i, j].mean().item() if pair_inside.any() else None
                mean_outside = ci[~pair_inside, i, j].mean().item()
                pairs[f"{i}->{j}"] = {"inside": mean_inside, "outside": mean_outside}
                larger_inside += mean_inside is not None and mean_inside > mean_outside
    return {
        "mean_ci_inside_view": ci[inside].mean().item(),
        "mean_ci_outside_view": ci[~inside & off_diagonal].mean().item(),
        "share_inside_view": inside[off_diagonal].float().mean().item(),
        "pairs": pairs,
        "pairs_larger_inside": larger_inside,
    }
