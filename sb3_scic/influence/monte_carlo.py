"""Monte-Carlo scoring of causal influence: candidate actions, the mixture marginal, and chunking.

Agent ``i``'s action is intervened on with ``K`` candidates drawn from a full-support distribution (uniform
over the action space, or the replay buffer's actions for the ablation); the marginal
``p(s^j_{t+1} | s^i_t)`` is the mixture of the forward models' predictions for the candidates. The
conditional mutual information between the candidate and the target is then taken either in closed form
(the Durrieu et al. approximation of :mod:`sb3_scic.influence.gaussian_kl`) or with MINE's statistics
networks (:class:`sb3_scic.influence.mine.MineTrainer`), whose marginal samples pair each candidate with the
target drawn for another.
"""

from __future__ import annotations

import dataclasses

import torch as th
from torch import nn

from sb3_scic.common.chunking import chunk_elements
from sb3_scic.common.validation import integer, optional
from sb3_scic.influence.config_checks import check_fields, flag
from sb3_scic.influence.forward_model import PairwiseGaussianForwardModel
from sb3_scic.influence.gaussian_kl import gaussian_mixture_mutual_information
from sb3_scic.influence.mine import MineTrainer, donsker_varadhan_bound, sample_shift

INTERVENTIONS = ("uniform", "buffer")
ACTION_TYPES = ("box", "discrete")



@dataclasses.dataclass(frozen=True)
class MonteCarloConfig:
    """
    Settings of the Monte-Carlo scoring.

    :param chunk_size: Number of states scored (and trained on by MINE) at a time, ``N (N - 1) * chunk_size * K``
        samples per chunk. ``None`` picks it from the device: each hidden tensor holds about half a million
        numbers on CPU and about 128 million on an accelerator.
    :param clip_at_zero: Default of the scoring's ``clip_at_zero``: whether each state's estimate is clipped at
        0 from below. ``False``: the plain Monte-Carlo value, which Monte-Carlo noise can take below 0 but
        which is unbiased where the true CI is 0, so averages (and regressions) of the estimate stay right.
        ``True``: a mutual information is non-negative, the estimator read literally; the clip turns that
        noise into a positive bias wherever the true CI is near 0.
    """

    chunk_size: int | None = None
    clip_at_zero: bool = False

    def __post_init__(self) -> None:
        check_fields(self, {"chunk_size": optional(integer(minimum=1)), "clip_at_zero": flag()})


class MonteCarloInfluence:
    """
    Scores ``CI^{ij}(s^i)`` for every ordered pair with ``K`` candidate actions per state.

    :param n_agents: Number of agents ``N``.
    :param action_dim: Size of every agent's action (number of categories if discrete).
    :param n_samples: Number ``K`` of candidate actions per state (at least 2).
    :param intervention: ``"uniform"``: candidates uniform over the action space; ``"buffer"``: drawn from an
        action pool (the replay buffer's actions).
    :param action_type: ``"box"`` (actions in ``[-1, 1]^action_dim``) or ``"discrete"`` (one-hot).
    :param config: Chunking and the default of ``clip_at_zero``.
    :param hidden_width: Width of the widest hidden layer evaluated per sample (the forward models', or twice
        the statistics networks', which see joint and marginal samples at once): the automatic chunk size
        keeps ``N (N - 1) * chunk * K * hidden_width`` at the device's budget.
    """

    def __init__(
        self,
        n_agents: int,
        action_dim: int,
        n_samples: int,
        intervention: str,
        action_type: str,
        config: MonteCarloConfig,
        hidden_width: int,
    ) -> None:
        if intervention not in INTERVENTIONS:
            raise ValueError(f"Unknown intervention {intervention!r}: expected one of {INTERVENTIONS}")
        if action_type not in ACTION_TYPES:
            raise ValueError(f"Unknown action_type {action_type!r}: expected one of {ACTION_TYPES}")
        if action_dim < 1 or (action_type == "discrete" and action_dim < 2):
            raise ValueError(f"action_dim must be positive (at least 2 categories if discrete), got {action_dim}")
        if n_samples < 2:
            raise ValueError(f"n_samples must be at least 2 (the marginal is a mixture of candidates), got {n_samples}")
        self.n_agents = n_agents
        self.action_dim = action_dim
        self.n_samples = n_samples
        self.intervention = intervention
        self.action_type = action_type
        self.config = config
        self.elements_per_state = n_agents * (n_agents - 1) * n_samples * hidden_width

    def states_per_chunk(self, device: th.device) -> int:
        """
        :param device: Device the scoring runs on.
        :return: Number of states scored (or trained on) at a time: ``chunk_size``, or automatic for the device.
        """
        if self.config.chunk_size is not None:
            return self.config.chunk_size
        # The largest hidden tensor of a chunk, (M, b, K, width), within the shared budget.
        return max(1, chunk_elements(device) // self.elements_per_state)

    def sample_candidate_actions(
        self, batch_size: int, action_pool: th.Tensor | None, generator: th.Generator | None, device: th.device
    ) -> th.Tensor:
        """
        Candidate actions of the intervention, ``K`` per agent and state.

        :param batch_size: Number of states ``B``.
        :param action_pool: For ``"buffer"``, the actions to draw from, ``(P, N, action_dim)`` (agent ``i``'s
            candidates from column ``i``) or ``(P, action_dim)`` (shared); ignored for ``"uniform"``.
        :param generator: Generator of the draws; the global one if ``None``.
        :param device: Device of the generator and of the candidates.
        :return: ``(B, N, K, action_dim)`` candidates: uniform over ``[-1, 1]^action_dim`` (Box) or uniform
            one-hot categories (discrete), or drawn uniformly with replacement from ``action_pool``.
        """
        shape = (batch_size, self.n_agents, self.n_samples)
        if self.intervention == "buffer":
            if action_pool is None:
                raise ValueError("action_pool is required with intervention='buffer' (candidates come from it)")
            pool = action_pool.to(device, th.float32)
            indices = th.randint(pool.shape[0], shape, generator=generator, device=device)
            if pool.dim() == 2:
                return pool[indices]
            agents = th.arange(self.n_agents, device=device).view(1, -1, 1)
            return pool[indices, agents]
        if self.action_type == "discrete":
            categories = th.randint(self.action_dim, shape, generator=generator, device=device)
            return nn.functional.one_hot(categories, self.action_dim).to(th.float32)
        return th.rand(*shape, self.action_dim, generator=generator, device=device) * 2.0 - 1.0

    @th.no_grad()
    def influence(
        self,
        forward_model: PairwiseGaussianForwardModel,
        obs: th.Tensor,
        action_pool: th.Tensor | None,
        mine: MineTrainer | None,
        generator: th.Generator | None,
        clip_at_zero: bool | None = None,
    ) -> th.Tensor:
        """
        Causal influence of every agent on every other agent in the given situations.

        :param forward_model: The fitted forward models.
        :param obs: Raw observations ``(B, N, obs_dim)``, on the forward models' device.
        :param action_pool: The actions candidates are drawn from (see :meth:`sample_candidate_actions`).
        :param mine: The statistics networks for a MINE estimate, ``None`` for the closed form.
        :param generator: Generator of every draw (candidates, MINE's shift and targets); the global one if ``None``.
        :param clip_at_zero: Clip each state's estimate at 0 from below; ``None``: the config's ``clip_at_zero``.
        :return: ``(B, N, N)`` with ``[b, i, j] = CI^{ij}`` in nats and a zero diagonal.
        """
        if clip_at_zero is None:
            clip_at_zero = self.config.clip_at_zero
        batch_size, device = obs.shape[0], obs.device
        normalized_obs = forward_model.normalize_obs(obs)
        shift = sample_shift(self.n_samples, generator, device) if mine is not None else 0
        chunk = self.states_per_chunk(device)
        pair_values = [
            self._pair_influence(forward_model, normalized_obs[start : start + chunk], action_pool, shift, mine, generator)
            for start in range(0, batch_size, chunk)
        ]
        flat = th.zeros(batch_size, self.n_agents * self.n_agents, device=device)
        if pair_values:
            pair_index = forward_model.source_agents * self.n_agents + forward_model.target_agents
            values = th.cat(pair_values, dim=1).t()
            flat[:, pair_index] = values.clamp(min=0.0) if clip_at_zero else values
        return flat.reshape(batch_size, self.n_agents, self.n_agents)

    def _pair_influence(
        self,
        forward_model: PairwiseGaussianForwardModel,
        normalized_obs: th.Tensor,
        action_pool: th.Tensor | None,
        shift: int,
        mine: MineTrainer | None,
        generator: th.Generator | None,
    ) -> th.Tensor:
        """Per-pair influence ``(M, b)``, not clipped, of a chunk of normalised observations ``(b, N, input_dim)``."""
        pair_obs = forward_model.by_source(normalized_obs)
        candidates = self.sample_candidate_actions(normalized_obs.shape[0], action_pool, generator, normalized_obs.device)
        pair_actions = forward_model.by_source(candidates)
        prediction = forward_model(pair_obs, pair_actions)
        if mine is None:
            mean, var, zero_logit = prediction
            return gaussian_mixture_mutual_information(mean, var, zero_logit, clip_at_zero=False)
        t_joint, t_marginal = mine.statistics(pair_obs, pair_actions, prediction, shift, generator)
        return donsker_varadhan_bound(t_joint, t_marginal, dim=-1)
