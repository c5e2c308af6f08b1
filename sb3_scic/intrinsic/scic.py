"""SCIC's intrinsic reward: the causal influence an agent's action has on the other agents."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch as th

from sb3_scic.influence import CausalInfluenceEstimator
from sb3_scic.intrinsic.score_cache import TransitionScoreCache
from sb3_scic.maddpg.buffers import MultiAgentReplayBufferSamples
from sb3_scic.maddpg.intrinsic_hook import IntrinsicRewardHook

if TYPE_CHECKING:
    from sb3_scic.maddpg.maddpg import MADDPG


# States per gradient step on which the MINE statistics networks are trained (each with K candidates, so
# 32 * 64 joint samples per pair). Training T is the largest cost of SCIC; at 32 states SCIC-MADDPG stays
# near 2x MADDPG's wall time per env step at N = 3 (benchmarks/train_throughput.py).
DEFAULT_MINE_BATCH_SIZE = 32


class SCICIntrinsicReward(IntrinsicRewardHook):
    """
    Situation-dependent causal influence as a per-agent bonus (SCIC, Du et al., AAAI 2024).

    On every gradient step of the host algorithm the estimator is trained on the sampled batch, and
    agent i's reward becomes ``r_ex^i + alpha * sum_{j != i} CI^{ij}(s_t)``, with
    ``CI^{ij}(s) = I(S^j_{t+1}; A^i_t | S^i_t = s^i)`` from :class:`CausalInfluenceEstimator`.

    Scoring a batch (B states, N (N - 1) pairs, K candidate actions each) is the expensive part, so the
    scores are cached per stored transition and recomputed only when the transition is new to the cache,
    its slot was overwritten, or its score is older than ``max_staleness`` estimator updates.

    :param alpha: weight of the intrinsic reward (0.01 in the paper)
    :param n_samples: candidate actions K per state for the intervention (64 in the paper)
    :param estimator: ``"mine"`` (the paper) or ``"gaussian_kl"``
    :param intervention: ``"uniform"`` (the paper) or ``"buffer"`` (the "SCIC w/o intervention" ablation,
        candidates taken from the sampled batch's stored actions)
    :param estimator_kwargs: further keyword arguments of :class:`CausalInfluenceEstimator`; unless given
        there, ``mine_batch_size`` is :data:`DEFAULT_MINE_BATCH_SIZE`
    :param estimator_updates_per_step: estimator training steps per gradient step of the host
        (the first on the host's batch, the others on fresh samples)
    :param bonus_warmup_steps: environment steps before the bonus is added (the estimator trains meanwhile)
    :param bonus_clip: clip each agent's bonus (after alpha) to ``[0, bonus_clip]``; ``None``: no clipping
    :param max_staleness: largest age, in estimator updates, of a cached score that is reused;
        0 rescores every sampled transition with the current models. Keeping scores at most S updates old
        costs about ``buffer size / S`` rescorings per update once the buffer is older than S updates, on
        top of scoring each new transition once; the default (10,000 updates, 1M env steps at the default
        schedule) keeps the cost near one scoring per stored transition, ``scic/score_age_mean`` logs the age
    :param significance_threshold: CI (in nats) above which a state counts as "significant" for a pair,
        for the logged share of significant states
    :param seed: seed of the estimator (defaults to the host's seed)
    """

    def __init__(
        self,
        alpha: float = 0.01,
        n_samples: int = 64,
        estimator: str = "mine",
        intervention: str = "uniform",
        estimator_kwargs: dict[str, Any] | None = None,
        estimator_updates_per_step: int = 1,
        bonus_warmup_steps: int = 0,
        bonus_clip: float | None = None,
        max_staleness: int = 10_000,
        significance_threshold: float = 0.1,
        seed: int | None = None,
    ) -> None:
        if alpha < 0:
            raise ValueError(f"alpha must be >= 0, got {alpha}")
        if estimator_updates_per_step < 0:
            raise ValueError(f"estimator_updates_per_step must be >= 0, got {estimator_updates_per_step}")
        if bonus_warmup_steps < 0:
            raise ValueError(f"bonus_warmup_steps must be >= 0, got {bonus_warmup_steps}")
        if bonus_clip is not None and bonus_clip <= 0:
            raise ValueError(f"bonus_clip must be positive or None, got {bonus_clip}")
        if max_staleness < 0:
            raise ValueError(f"max_staleness must be >= 0, got {max_staleness}")
        self.alpha = alpha
        self.n_samples = n_samples
        self.estimator_name = estimator
        self.intervention = intervention
        self.estimator_kwargs = {"mine_batch_size": DEFAULT_MINE_BATCH_SIZE, **(estimator_kwargs or {})}
        self.estimator_updates_per_step = estimator_updates_per_step
        self.bonus_warmup_steps = bonus_warmup_steps
        self.bonus_clip = bonus_clip
        self.max_staleness = max_staleness
        self.significance_threshold = significance_threshold
        self.seed = seed
        self.estimator: CausalInfluenceEstimator | None = None
        self.cache: TransitionScoreCache | None = None
        self.n_estimator_updates = 0

    def build_estimator(self, model: MADDPG) -> CausalInfluenceEstimator:
        """Create the estimator for the model's team (called on attach when none exists yet)."""
        spec = model.spec
        seed = self.seed if self.seed is not None else model.seed
        return CausalInfluenceEstimator(
            spec.n_agents,
            spec.obs_dim,
            spec.action_dim,
            n_samples=self.n_samples,
            estimator=self.estimator_name,
            intervention=self.intervention,
            action_type="discrete" if spec.discrete else "box",
            seed=seed,
            device=model.device,
            **self.estimator_kwargs,
        )

    def attach(self, model: MADDPG) -> None:
        if self.estimator is None:
            self.estimator = self.build_estimator(model)
        elif (self.estimator.n_agents, self.estimator.obs_dim, self.estimator.action_dim) != (
            model.spec.n_agents,
            model.spec.obs_dim,
            model.spec.action_dim,
        ):
            raise ValueError(
                f"the SCIC estimator was built for (n_agents, obs_dim, action_dim) = "
                f"{(self.estimator.n_agents, self.estimator.obs_dim, self.estimator.action_dim)}, the model has "
                f"{(model.spec.n_agents, model.spec.obs_dim, model.spec.action_dim)}"
            )
        self._reset_cache(model)

    def _reset_cache(self, model: MADDPG) -> None:
        buffer = model.replay_buffer
        if buffer is None:
            self.cache = None
            return
        self.cache = TransitionScoreCache(buffer.buffer_size * buffer.n_envs, model.spec.n_agents, self.max_staleness)
        self._cache_buffer_id = id(buffer)

    # --- the hook ------------------------------------------------------------------------------------

    def reward_bonus(self, replay_data: MultiAgentReplayBufferSamples, model: MADDPG) -> th.Tensor | None:
        assert self.estimator is not None, "attach() the hook to a model first"
        if self.cache is None or self._cache_buffer_id != id(model.replay_buffer):
            self._reset_cache(model)  # the buffer was replaced (load_replay_buffer)
        assert self.cache is not None
        actions = model.policy.critic_actions(replay_data.actions)
        logs: dict[str, float] = {}
        for k in range(self.estimator_updates_per_step):
            if k == 0:
                obs, acts, next_obs = replay_data.observations, actions, replay_data.next_observations
            else:
                extra = model.replay_buffer.sample(replay_data.observations.shape[0], env=model._vec_normalize_env)
                obs, acts, next_obs = extra.observations, model.policy.critic_actions(extra.actions), extra.next_observations
            logs = self.estimator.train_step(obs, acts, next_obs, action_pool=acts if self.intervention == "buffer" else None)
            self.n_estimator_updates += 1

        intrinsic = self._intrinsic_rewards(replay_data, actions, model)
        for key, value in logs.items():
            model.logger.record(f"scic/{key}", value)
        if model.num_timesteps < self.bonus_warmup_steps or self.alpha == 0:
            return None
        bonus = self.alpha * intrinsic
        if self.bonus_clip is not None:
            bonus = bonus.clamp(0.0, self.bonus_clip)
        return bonus

    def _intrinsic_rewards(self, replay_data: MultiAgentReplayBufferSamples, actions: th.Tensor, model: MADDPG) -> th.Tensor:
        """``sum_{j != i} CI^{ij}`` for every sampled transition, from the cache where it is fresh enough."""
        assert self.estimator is not None and self.cache is not None
        slots = replay_data.indices.cpu().numpy()
        insertion = model.replay_buffer.insertion_of(slots)
        stale = self.cache.stale_mask(slots, insertion, self.n_estimator_updates)
        model.logger.record("scic/rescored_fraction", float(stale.mean()))
        if stale.any():
            stale_t = th.as_tensor(stale, device=replay_data.observations.device)
            with th.no_grad():
                ci = self.estimator.influence(
                    replay_data.observations[stale_t],
                    action_pool=actions if self.intervention == "buffer" else None,
                )
            self.cache.store(slots[stale], insertion[stale], ci.sum(dim=2).cpu().numpy(), self.n_estimator_updates)
            self._log_influence(ci, model)
        model.logger.record("scic/score_age_mean", float(self.cache.ages(slots, self.n_estimator_updates).mean()))
        return th.as_tensor(self.cache.scores[slots], device=replay_data.rewards.device)

    def _log_influence(self, ci: th.Tensor, model: MADDPG) -> None:
        n = ci.shape[1]
        off_diagonal = ~th.eye(n, dtype=th.bool, device=ci.device)
        matrix = ci.mean(dim=0).cpu().numpy()
        model.logger.record("scic/ci_mean", float(matrix[off_diagonal.cpu().numpy()].mean()))
        model.logger.record(
            "scic/significant_share", float((ci[:, off_diagonal] > self.significance_threshold).float().mean())
        )
        for i in range(n):
            model.logger.record(f"scic/intrinsic_reward_agent_{i}", float(matrix[i].sum()))
            for j in range(n):
                if i != j:
                    model.logger.record(f"scic/ci_{i}_{j}", float(matrix[i, j]))
