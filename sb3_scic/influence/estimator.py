"""Situation-dependent causal influence ``CI^{ij} = I(S^j_{t+1}; A^i_t | S^i_t = s^i_t)`` between agents.

The estimator follows SCIC (Du et al., AAAI 2024): a Gaussian forward model ``p(s^j_{t+1} | s^i_t, a^i_t)``
is learned for every ordered pair ``(i, j)``; agent ``i``'s action is intervened on with ``K``
candidates drawn from a full-support distribution (uniform over the action space); the marginal
``p(s^j_{t+1} | s^i_t)`` is the Monte-Carlo mixture over the candidates; the conditional mutual
information is then estimated either with MINE (the paper) or in closed form from the Gaussians.

:class:`CausalInfluenceEstimator` composes four components, each with its own config: the forward models
(:mod:`sb3_scic.influence.forward_model`), the MINE statistics networks (:mod:`sb3_scic.influence.mine`), the
held-out validation of the forward models' action decay (:mod:`sb3_scic.influence.action_validation`) and the
Monte-Carlo scoring (:mod:`sb3_scic.influence.monte_carlo`).

Nothing here assumes a particular environment or anything about what the observation dimensions
mean; the host decides what ``next_obs`` is and may select part of it with ``target_slice``.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch as th
from torch import nn

from sb3_scic.influence.action_validation import ActionValidationConfig, HeldoutActionValidation
from sb3_scic.influence.forward_model import ForwardModelConfig, ForwardModelTrainer, PairwiseGaussianForwardModel
from sb3_scic.influence.mine import MineConfig, MineTrainer, PairwiseStatisticsNetwork, sample_shift
from sb3_scic.influence.monte_carlo import ACTION_TYPES, INTERVENTIONS, MonteCarloConfig, MonteCarloInfluence

__all__ = [
    "ACTION_TYPES",
    "COMPONENT_CONFIGS",
    "ESTIMATORS",
    "FLAT_KEYWORDS",
    "INTERVENTIONS",
    "CausalInfluenceEstimator",
    "ComponentConfigs",
    "resolve_configs",
]

ESTIMATORS = ("mine", "gaussian_kl")

# Tolerance on the [-1, 1] action bounds and on one-hot sums (float32 round-off from the host).
_ACTION_TOLERANCE = 1e-4


@dataclasses.dataclass(frozen=True)
class ComponentConfigs:
    """
    The configs of the estimator's components.

    :param forward_model: The forward models: networks, normalisation and training.
    :param mine: The MINE statistics networks and their training (used with ``estimator="mine"``).
    :param action_validation: The held-out validation of the forward models' action decay.
    :param monte_carlo: The Monte-Carlo scoring: chunking and the default of ``clip_at_zero``.
    """

    forward_model: ForwardModelConfig = dataclasses.field(default_factory=ForwardModelConfig)
    mine: MineConfig = dataclasses.field(default_factory=MineConfig)
    action_validation: ActionValidationConfig = dataclasses.field(default_factory=ActionValidationConfig)
    monte_carlo: MonteCarloConfig = dataclasses.field(default_factory=MonteCarloConfig)


#: The config class of each component, by the name of the estimator's keyword argument that takes it.
COMPONENT_CONFIGS: dict[str, type] = {
    "forward_model": ForwardModelConfig,
    "mine": MineConfig,
    "action_validation": ActionValidationConfig,
    "monte_carlo": MonteCarloConfig,
}

#: Every flat keyword argument of :class:`CausalInfluenceEstimator` and the component config field(s) it sets,
#: ``{keyword: ((component, field), ...)}``; ``activation_fn`` sets both networks' activation.
FLAT_KEYWORDS: dict[str, tuple[tuple[str, str], ...]] = {
    "forward_model_net_arch": (("forward_model", "net_arch"),),
    "activation_fn": (("forward_model", "activation_fn"), ("mine", "activation_fn")),
    "forward_model_learning_rate": (("forward_model", "learning_rate"),),
    "forward_model_weight_decay": (("forward_model", "weight_decay"),),
    "forward_model_batch_size": (("forward_model", "batch_size"),),
    "min_std": (("forward_model", "min_std"),),
    "max_std": (("forward_model", "max_std"),),
    "clip_obs": (("forward_model", "clip_obs"),),
    "point_mass_at_zero": (("forward_model", "point_mass_at_zero"),),
    "context_dim": (("forward_model", "context_dim"),),
    "statistics_net_arch": (("mine", "net_arch"),),
    "statistics_learning_rate": (("mine", "learning_rate"),),
    "mine_batch_size": (("mine", "batch_size"),),
    "mine_moving_average_rate": (("mine", "moving_average_rate"),),
    "statistics_residual_features": (("mine", "residual_features"),),
    "heldout_fraction": (("action_validation", "heldout_fraction"),),
    "heldout_size": (("action_validation", "heldout_size"),),
    "decay_validation_interval": (("action_validation", "interval"),),
    "max_forward_model_weight_decay": (("action_validation", "max_decay"),),
    "action_validation_reference": (("action_validation", "reference"),),
    "decay_validation_significance": (("action_validation", "significance"),),
    "chunk_size": (("monte_carlo", "chunk_size"),),
    "clip_at_zero": (("monte_carlo", "clip_at_zero"),),
}


def resolve_configs(given: Mapping[str, Any], flat_keywords: Mapping[str, Any]) -> ComponentConfigs:
    """
    The config of every component, from the configs given and the flat keyword arguments.

    A component's config is either given whole (``forward_model=ForwardModelConfig(...)``) or made from its
    defaults and the flat keywords that :data:`FLAT_KEYWORDS` routes to it; a flat keyword for a component
    whose config is given is refused rather than silently preferred to it (or to the config).

    :param given: ``{component: config or None}``, the component configs given (keys of :data:`COMPONENT_CONFIGS`).
    :param flat_keywords: ``{keyword: value}``, keys of :data:`FLAT_KEYWORDS`.
    :return: The four configs.
    :raises ValueError: For an unknown keyword (listing the valid ones), a config of the wrong class, a flat
        keyword for a component given as a config, or a bad value (naming the config field and the keyword).
    """
    unknown = sorted(set(flat_keywords) - set(FLAT_KEYWORDS))
    if unknown:
        raise ValueError(
            f"unknown keyword argument(s) {unknown} of CausalInfluenceEstimator: the flat keywords are "
            f"{sorted(FLAT_KEYWORDS)}, the component configs {sorted(COMPONENT_CONFIGS)}"
        )
    fields: dict[str, dict[str, Any]] = {component: {} for component in COMPONENT_CONFIGS}
    keywords: dict[str, list[str]] = {component: [] for component in COMPONENT_CONFIGS}
    for keyword, value in flat_keywords.items():
        for component, field in FLAT_KEYWORDS[keyword]:
            fields[component][field] = value
            keywords[component].append(keyword)
    configs: dict[str, Any] = {}
    for component, config_class in COMPONENT_CONFIGS.items():
        config = given.get(component)
        if config is not None:
            if not isinstance(config, config_class):
                raise ValueError(f"{component} must be a {config_class.__name__} or None, got {config!r}")
            if keywords[component]:
                raise ValueError(
                    f"{keywords[component]} set fields of {component}, which is given as a {config_class.__name__}: "
                    "set them in that config instead"
                )
            configs[component] = config
            continue
        try:
            configs[component] = config_class(**fields[component])
        except ValueError as error:
            values = ", ".join(f"{keyword}={flat_keywords[keyword]!r}" for keyword in keywords[component])
            raise ValueError(f"{error} (from the keyword argument(s) {values})") from error
    return ComponentConfigs(**configs)


class _ConstructorSignature:
    """
    The signature the class advertises (:func:`inspect.signature`, ``help``): its own parameters, with
    ``**flat_keywords`` spelled out as keyword-only parameters whose defaults are those of the component
    configs. On an instance the attribute is absent, so that the signature of a call is that of ``forward``.
    """

    def __get__(self, instance: Any, owner: type) -> inspect.Signature:
        if instance is not None:
            raise AttributeError("__signature__")
        own = inspect.signature(owner.__init__)  # type: ignore[misc]
        parameters = [p for p in list(own.parameters.values())[1:] if p.kind is not inspect.Parameter.VAR_KEYWORD]
        defaults = ComponentConfigs()
        for keyword, ((component, field), *_) in FLAT_KEYWORDS.items():
            default = getattr(getattr(defaults, component), field)
            parameters.append(inspect.Parameter(keyword, inspect.Parameter.KEYWORD_ONLY, default=default))
        return own.replace(parameters=parameters, return_annotation=inspect.Signature.empty)


def _resolve_device(device: th.device | str) -> th.device:
    if device == "auto":
        return th.device("cuda" if th.cuda.is_available() else "cpu")
    return th.device(device)


def _resolve_target_indices(target_slice: slice | Sequence[int] | None, obs_dim: int) -> list[int]:
    if target_slice is None:
        return list(range(obs_dim))
    if isinstance(target_slice, slice):
        indices = list(range(obs_dim))[target_slice]
    else:
        indices = [int(index) for index in target_slice]
        if any(not -obs_dim <= index < obs_dim for index in indices):
            raise ValueError(f"target_slice indices must lie in [0, {obs_dim}), got {indices}")
        indices = [index % obs_dim for index in indices]
    if len(indices) == 0:
        raise ValueError(f"target_slice selects no dimension of an observation of size {obs_dim}: {target_slice}")
    return indices


class CausalInfluenceEstimator(nn.Module):
    """
    Situation-dependent causal influence between agents, from SCIC:
    "Situation-Dependent Causal Influence-Based Cooperative Multi-agent Reinforcement Learning"
    (Du et al., AAAI 2024, https://arxiv.org/abs/2312.09539).

    ``influence(obs)[b, i, j]`` estimates ``CI^{ij} = I(S^j_{t+1}; A^i_t | S^i_t = obs[b, i])``: how much
    agent ``i``'s action, in the situation agent ``i`` observes, changes what agent ``j`` sees next.
    ``train_step`` fits the pairwise forward models (Gaussian negative log-likelihood on replay
    transitions) and, for ``estimator="mine"``, the statistics networks (Donsker-Varadhan bound).

    The estimator composes its components, each set by its own config: ``forward_model``
    (:class:`~sb3_scic.influence.forward_model.ForwardModelConfig`), ``mine``
    (:class:`~sb3_scic.influence.mine.MineConfig`), ``action_validation``
    (:class:`~sb3_scic.influence.action_validation.ActionValidationConfig`) and ``monte_carlo``
    (:class:`~sb3_scic.influence.monte_carlo.MonteCarloConfig`); ``configs`` holds the four. A config may
    also be given field by field as a flat keyword argument (as SCIC's ``estimator_kwargs`` do), routed by
    :data:`FLAT_KEYWORDS`:

    - ``forward_model``: ``forward_model_net_arch``, ``activation_fn``, ``forward_model_learning_rate``,
      ``forward_model_weight_decay``, ``forward_model_batch_size``, ``min_std``, ``max_std``, ``clip_obs``,
      ``point_mass_at_zero``, ``context_dim``
    - ``mine``: ``statistics_net_arch``, ``activation_fn``, ``statistics_learning_rate``, ``mine_batch_size``,
      ``mine_moving_average_rate``, ``statistics_residual_features``
    - ``action_validation``: ``heldout_fraction``, ``heldout_size``, ``decay_validation_interval``,
      ``max_forward_model_weight_decay``, ``action_validation_reference``, ``decay_validation_significance``
    - ``monte_carlo``: ``chunk_size``, ``clip_at_zero``

    All networks, the normalisation statistics and the MINE moving average are submodules or buffers,
    so ``state_dict()`` holds the whole estimator; the optimizers are ``forward_model_optimizer`` and
    ``statistics_optimizer`` (``None`` for ``"gaussian_kl"``).

    :param n_agents: Number of agents ``N`` (at least 2).
    :param obs_dim: Size of every agent's observation (zero-padded to a common size by the host).
    :param action_dim: Size of every agent's action; for ``action_type="discrete"`` the number of
        categories, actions being passed as one-hot (or relaxed one-hot) vectors.
    :param n_samples: Number ``K`` of candidate actions per state for the intervention (at least 2).
    :param estimator: ``"mine"`` (the paper: MINE statistics networks) or ``"gaussian_kl"`` (closed-form
        Gaussian-mixture KL with the Durrieu et al. 2012 approximation; no extra network, deterministic
        given the forward model and the candidates).
    :param intervention: ``"uniform"`` (the paper: candidates uniform over the action space) or
        ``"buffer"`` (the "SCIC w/o intervention" ablation: candidates drawn from ``action_pool``).
    :param action_type: ``"box"`` for continuous actions in ``[-1, 1]^action_dim`` or ``"discrete"``
        for one-hot categorical actions.
    :param target_slice: Part of agent ``j``'s next observation used as the target ``S^j_{t+1}``
        (a ``slice`` or a sequence of indices); the whole next observation if ``None``.
    :param seed: Seed of the generator used for candidate actions, forward-model samples, MINE
        permutations and subsamples, and of the network initialisation; the global generator if ``None``.
        Moving the estimator to another device restarts the sampling stream from ``seed`` there.
    :param device: Device of the estimator (``"auto"``: CUDA if available).
    :param forward_model: The forward models' config; defaults and flat keywords if ``None``.
    :param mine: The statistics networks' config; defaults and flat keywords if ``None``.
    :param action_validation: The held-out validation's config; defaults and flat keywords if ``None``.
    :param monte_carlo: The Monte-Carlo scoring's config; defaults and flat keywords if ``None``.
    :param flat_keywords: Fields of the component configs not given, by their flat names (see above).
    """

    mine_log_moving_average: th.Tensor
    mine_moving_average_initialized: th.Tensor
    __signature__ = _ConstructorSignature()

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        action_dim: int,
        n_samples: int = 64,
        estimator: str = "mine",
        intervention: str = "uniform",
        action_type: str = "box",
        target_slice: slice | Sequence[int] | None = None,
        *,
        seed: int | None = None,
        device: th.device | str = "auto",
        forward_model: ForwardModelConfig | None = None,
        mine: MineConfig | None = None,
        action_validation: ActionValidationConfig | None = None,
        monte_carlo: MonteCarloConfig | None = None,
        **flat_keywords: Any,
    ) -> None:
        super().__init__()
        given = {"forward_model": forward_model, "mine": mine, "action_validation": action_validation}
        configs = resolve_configs({**given, "monte_carlo": monte_carlo}, flat_keywords)
        if estimator not in ESTIMATORS:
            raise ValueError(f"Unknown estimator {estimator!r}: expected one of {ESTIMATORS}")
        if n_agents < 2:
            raise ValueError(f"n_agents must be at least 2 (influence is between agents), got {n_agents}")
        if obs_dim < 1:
            raise ValueError(f"obs_dim must be positive, got {obs_dim}")
        forward_config, validation_config = configs.forward_model, configs.action_validation
        if validation_config.enabled and not forward_config.learning_rate * validation_config.max_decay < 1.0:
            raise ValueError(
                "ForwardModelConfig.learning_rate (forward_model_learning_rate) * ActionValidationConfig.max_decay "
                "(max_forward_model_weight_decay) must be below 1 (each step shrinks the action weights by that "
                f"factor), got {forward_config.learning_rate} * {validation_config.max_decay}"
            )

        self.configs = configs
        self.n_agents = n_agents
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.n_samples = n_samples
        self.estimator = estimator
        self.intervention = intervention
        self.action_type = action_type
        self.target_indices = _resolve_target_indices(target_slice, obs_dim)
        # The statistics network sees joint and marginal samples at once: twice the candidates.
        widths = [*forward_config.net_arch, *(2 * width for width in configs.mine.net_arch if estimator == "mine")]
        self.monte_carlo = MonteCarloInfluence(
            n_agents, action_dim, n_samples, intervention, action_type, configs.monte_carlo, max(widths, default=1)
        )
        self.seed = seed
        self._generator: th.Generator | None = None

        with th.random.fork_rng(devices=[], enabled=seed is not None):
            if seed is not None:
                th.manual_seed(seed)
            self.forward_model = PairwiseGaussianForwardModel.from_config(
                n_agents, obs_dim, action_dim, self.target_indices, forward_config
            )
            self.n_pairs = self.forward_model.n_pairs
            self.statistics_network: PairwiseStatisticsNetwork | None = None
            if estimator == "mine":
                # A sampled target is given as its normalised value and, with an atom, its "is zero" flag.
                target_dim = (2 if forward_config.point_mass_at_zero else 1) * len(self.target_indices)
                self.statistics_network = PairwiseStatisticsNetwork(
                    self.n_pairs,
                    self.forward_model.input_dim,
                    action_dim,
                    target_dim,
                    net_arch=configs.mine.net_arch,
                    activation_fn=configs.mine.activation_fn,
                    residual_dim=target_dim if configs.mine.residual_features else 0,
                )
        self.action_validation: HeldoutActionValidation | None = None
        if validation_config.enabled:
            self.action_validation = HeldoutActionValidation(
                self.n_pairs, n_agents * (2 * obs_dim + action_dim), validation_config, forward_config.weight_decay
            )
        self.register_buffer("mine_log_moving_average", th.zeros(self.n_pairs))
        self.register_buffer("mine_moving_average_initialized", th.zeros((), dtype=th.bool))

        self.to(_resolve_device(device))
        self.forward_model_trainer = ForwardModelTrainer(self.forward_model, forward_config)
        self.mine_trainer: MineTrainer | None = None
        if self.statistics_network is not None:
            self.mine_trainer = MineTrainer(self.statistics_network, configs.mine)

    @property
    def device(self) -> th.device:
        """Device of the estimator's parameters."""
        return self.forward_model.state_layer.weight.device

    @property
    def states_per_chunk(self) -> int:
        """Number of states scored (or trained on) at a time: ``chunk_size``, or automatic for the device."""
        return self.monte_carlo.states_per_chunk(self.device)

    @property
    def forward_model_optimizer(self) -> th.optim.Optimizer:
        """The forward models' Adam optimizer."""
        return self.forward_model_trainer.optimizer

    @property
    def statistics_optimizer(self) -> th.optim.Optimizer | None:
        """The statistics networks' Adam optimizer (``None`` for ``"gaussian_kl"``)."""
        return None if self.mine_trainer is None else self.mine_trainer.optimizer

    @property
    def clip_at_zero(self) -> bool:
        """Default of :meth:`influence`'s ``clip_at_zero`` (:attr:`MonteCarloConfig.clip_at_zero`)."""
        return self.configs.monte_carlo.clip_at_zero

    @property
    def forward_model_weight_decay(self) -> float:
        """The forward models' (smallest) action weight decay (:attr:`ForwardModelConfig.weight_decay`)."""
        return self.configs.forward_model.weight_decay

    @property
    def mine_batch_size(self) -> int | None:
        """States per statistics-network step (:attr:`MineConfig.batch_size`)."""
        return self.configs.mine.batch_size

    def extra_repr(self) -> str:
        return (
            f"n_agents={self.n_agents}, obs_dim={self.obs_dim}, action_dim={self.action_dim}, "
            f"n_samples={self.n_samples}, estimator={self.estimator!r}, intervention={self.intervention!r}, "
            f"action_type={self.action_type!r}, target_dim={len(self.target_indices)}"
        )

    # --- public API ----------------------------------------------------------------------------------
    def train_step(
        self,
        obs: th.Tensor,
        actions: th.Tensor,
        next_obs: th.Tensor,
        action_pool: th.Tensor | None = None,
        context: th.Tensor | None = None,
        heldout: th.Tensor | None = None,
        behaviour_actions: th.Tensor | None = None,
    ) -> dict[str, float]:
        """
        One gradient step of the forward models and, for ``"mine"``, of the statistics networks.

        :param obs: Observations ``(B, N, obs_dim)``.
        :param actions: Actions ``(B, N, action_dim)``, in ``[-1, 1]`` (one-hot if discrete).
        :param next_obs: Next observations ``(B, N, obs_dim)``.
        :param action_pool: For ``intervention="buffer"``, the actions candidates are drawn from when
            training the statistics networks, ``(P, N, action_dim)`` or ``(P, action_dim)``; defaults to
            ``actions``, itself a sample of the replay buffer. Ignored for ``"uniform"``.
        :param context: Per-transition context ``(B, context_dim)`` of the forward models
            (:attr:`ForwardModelConfig.context_dim`); zeros if ``None``. The statistics networks are trained,
            like influence is scored, at context 0.
        :param heldout: With held-out validation, which transitions the forward models hold out for the
            validation of their action decay, ``(B,)`` bool; ``None``: a fixed hash of each transition's values
            decides. A host that knows how its transitions are grouped should hold out whole groups
            (:func:`sb3_scic.influence.action_validation.heldout_groups` of episode or buffer-block ids, as SCIC
            does): a fitted transition makes its held-out neighbours of the same episode predictable.
        :param behaviour_actions: The behaviour policy's actions before exploration noise ``(B, N, action_dim)``,
            NaN for transitions of a state-independent behaviour (uniform warm-up actions); required by held-out
            validation against same-state draws (``action_validation_reference="same_state"``), else unused.
        :return: Scalars to log: ``forward_model_nll`` (mean over pairs, summed over target dimensions),
            ``forward_model_mse`` and ``forward_model_std`` (normalised units; absent when every transition of
            the batch is held out), with held-out validation ``forward_model_action_decay`` (mean over pairs)
            and, once validated, ``forward_model_heldout_action_gain`` (mean held-out NLL gain of the recorded
            over the reference actions, nats), and for ``"mine"``
            ``mine_bound`` (pooled Donsker-Varadhan bound, mean over pairs), ``mine_loss`` and
            ``mine_log_moving_average`` (mean over pairs).
        """
        obs = self._check_obs(obs, "obs")
        batch_size = obs.shape[0]
        actions = self._check_actions(actions, "actions", batch_size)
        next_obs = self._check_obs(next_obs, "next_obs", batch_size)
        if context is not None:
            context = self._check_context(context, batch_size)
        if heldout is not None:
            heldout = self._check_heldout(heldout, batch_size)
        if behaviour_actions is not None:
            behaviour_actions = self._check_behaviour_actions(behaviour_actions, batch_size)
        if self.intervention == "buffer":
            action_pool = actions if action_pool is None else self._check_action_pool(action_pool)

        forward_model = self.forward_model
        forward_model.update_normalization(obs, forward_model.select_target(next_obs))
        info = self._train_forward_model(obs, actions, next_obs, context, heldout, behaviour_actions)
        if self.mine_trainer is not None:
            info.update(self._train_statistics_network(obs, action_pool))
        return info

    @th.no_grad()
    def influence(self, obs: th.Tensor, action_pool: th.Tensor | None = None, clip_at_zero: bool | None = None) -> th.Tensor:
        """
        Causal influence of every agent on every other agent in the given situations.

        :param obs: Observations ``(B, N, obs_dim)``.
        :param action_pool: Actions the candidates are drawn from, ``(P, N, action_dim)`` (agent ``i``'s
            candidates from column ``i``) or ``(P, action_dim)`` (shared); required for
            ``intervention="buffer"``, ignored for ``"uniform"``.
        :param clip_at_zero: Clip each state's estimate at 0 from below (the mutual information cannot be
            negative). Without it, a state's estimate is the plain Monte-Carlo value, which Monte-Carlo noise
            can take below 0: clipping turns that noise into a positive bias wherever the true CI is near 0,
            so averages (and regressions) of the estimate should use ``clip_at_zero=False``. ``None``:
            :attr:`clip_at_zero`.
        :return: ``(B, N, N)`` float tensor on the estimator's device whose entry ``[b, i, j]`` is
            ``CI^{ij} = I(S^j_{t+1}; A^i_t | S^i_t = obs[b, i])`` in nats, with a zero diagonal; non-negative
            with ``clip_at_zero``.
        """
        obs = self._check_obs(obs, "obs")
        if self.intervention == "buffer":
            if action_pool is None:
                raise ValueError("action_pool is required with intervention='buffer' (candidates come from it)")
            action_pool = self._check_action_pool(action_pool)
        return self.monte_carlo.influence(
            self.forward_model, obs, action_pool, self.mine_trainer, self._get_generator(), clip_at_zero
        )

    def sample_candidate_actions(self, batch_size: int, action_pool: th.Tensor | None = None) -> th.Tensor:
        """
        Candidate actions of the intervention, ``K`` per agent and state, from the estimator's generator.

        :param batch_size: Number of states ``B``.
        :param action_pool: Actions to draw from for ``intervention="buffer"`` (see :meth:`influence`).
        :return: ``(B, N, K, action_dim)`` candidates (:meth:`MonteCarloInfluence.sample_candidate_actions`).
        """
        return self.monte_carlo.sample_candidate_actions(batch_size, action_pool, self._get_generator(), self.device)

    # --- training ------------------------------------------------------------------------------------
    def _train_forward_model(
        self,
        obs: th.Tensor,
        actions: th.Tensor,
        next_obs: th.Tensor,
        context: th.Tensor | None,
        heldout: th.Tensor | None = None,
        behaviour_actions: th.Tensor | None = None,
    ) -> dict[str, float]:
        """One gradient step of the forward models on the transitions not held out; the decay validation."""
        generator = self._get_generator()
        validation = self.action_validation
        action_weight_decay = None
        if validation is not None:
            if context is None:
                context = th.zeros(obs.shape[0], self.forward_model.context_dim, device=obs.device)
            obs, actions, next_obs, context = validation.hold_out(obs, actions, next_obs, context, heldout, behaviour_actions)
            action_weight_decay = validation.action_weight_decay
        info = self.forward_model_trainer.step(obs, actions, next_obs, context, action_weight_decay, generator)
        if validation is not None:
            validation.step(self.forward_model, generator)
            info["forward_model_action_decay"] = validation.action_weight_decay.mean().item()
            if validation.last_gain is not None:
                info["forward_model_heldout_action_gain"] = validation.last_gain.mean().item()
        return info

    def _train_statistics_network(self, obs: th.Tensor, action_pool: th.Tensor | None) -> dict[str, float]:
        """One gradient step of the statistics networks on a subset of the batch's states, with fresh candidates."""
        assert self.mine_trainer is not None
        generator = self._get_generator()
        obs = self.mine_trainer.subset(obs, generator)
        forward_model = self.forward_model
        pair_obs = forward_model.by_source(forward_model.normalize_obs(obs))
        candidates = self.monte_carlo.sample_candidate_actions(obs.shape[0], action_pool, generator, self.device)
        pair_actions = forward_model.by_source(candidates)
        shift = sample_shift(self.n_samples, generator, self.device)
        moving_average = (self.mine_log_moving_average, self.mine_moving_average_initialized)
        return self.mine_trainer.step(
            forward_model, pair_obs, pair_actions, shift, self.states_per_chunk, moving_average, generator
        )

    def _get_generator(self) -> th.Generator | None:
        if self.seed is None:
            return None
        if self._generator is None or self._generator.device != self.device:
            self._generator = th.Generator(device=self.device)
            self._generator.manual_seed(self.seed)
        return self._generator

    # --- input checks --------------------------------------------------------------------------------
    def _as_tensor(self, value: Any, name: str, allow_nan: bool = False) -> th.Tensor:
        if isinstance(value, np.ndarray):
            value = th.as_tensor(value)
        if not isinstance(value, th.Tensor):
            raise ValueError(f"{name} must be a torch.Tensor, got {type(value).__name__}")
        if not (value.is_floating_point() or value.dtype in (th.bool, th.uint8, th.int8, th.int16, th.int32, th.int64)):
            raise ValueError(f"{name} must hold real numbers, got dtype {value.dtype}")
        value = value.to(self.device, th.float32 if not value.is_floating_point() else value.dtype)
        if allow_nan:
            if th.isinf(value).any():
                raise ValueError(f"{name} contains infinite values")
        elif not th.isfinite(value).all():
            raise ValueError(f"{name} contains NaN or infinite values")
        return value

    def _check_obs(self, obs: Any, name: str, batch_size: int | None = None) -> th.Tensor:
        obs = self._as_tensor(obs, name)
        expected = (self.n_agents, self.obs_dim)
        if obs.dim() != 3 or tuple(obs.shape[1:]) != expected:
            raise ValueError(f"{name} must have shape (B, {expected[0]}, {expected[1]}), got {tuple(obs.shape)}")
        if batch_size is not None and obs.shape[0] != batch_size:
            raise ValueError(f"{name} has batch size {obs.shape[0]}, but obs has {batch_size}")
        return obs

    def _check_actions(self, actions: Any, name: str, batch_size: int) -> th.Tensor:
        actions = self._as_tensor(actions, name)
        expected = (self.n_agents, self.action_dim)
        if actions.dim() != 3 or tuple(actions.shape[1:]) != expected:
            raise ValueError(f"{name} must have shape (B, {expected[0]}, {expected[1]}), got {tuple(actions.shape)}")
        if actions.shape[0] != batch_size:
            raise ValueError(f"{name} has batch size {actions.shape[0]}, but obs has {batch_size}")
        self._check_action_values(actions, name)
        return actions.to(th.float32)

    def _check_context(self, context: Any, batch_size: int) -> th.Tensor:
        if self.forward_model.context_dim == 0:
            raise ValueError("context was given, but the estimator was built with context_dim=0")
        context = self._as_tensor(context, "context")
        expected = (batch_size, self.forward_model.context_dim)
        if tuple(context.shape) != expected:
            raise ValueError(f"context must have shape {expected}, got {tuple(context.shape)}")
        return context.to(th.float32)

    def _check_heldout(self, heldout: Any, batch_size: int) -> th.Tensor:
        if not isinstance(heldout, th.Tensor) or heldout.dtype != th.bool or tuple(heldout.shape) != (batch_size,):
            shape = tuple(heldout.shape) if isinstance(heldout, th.Tensor) else type(heldout).__name__
            raise ValueError(f"heldout must be a bool tensor of shape ({batch_size},), got {shape}")
        return heldout.to(self.device)

    def _check_behaviour_actions(self, behaviour_actions: Any, batch_size: int) -> th.Tensor:
        behaviour = self._as_tensor(behaviour_actions, "behaviour_actions", allow_nan=True)
        expected = (batch_size, self.n_agents, self.action_dim)
        if tuple(behaviour.shape) != expected:
            raise ValueError(f"behaviour_actions must have shape {expected}, got {tuple(behaviour.shape)}")
        # NaN marks a state-independent behaviour; every other value must be a valid action.
        self._check_action_values(behaviour[behaviour.isfinite()], "behaviour_actions")
        return behaviour.to(th.float32)

    def _check_action_pool(self, action_pool: Any) -> th.Tensor:
        pool = self._as_tensor(action_pool, "action_pool")
        if pool.dim() == 3:
            valid = tuple(pool.shape[1:]) == (self.n_agents, self.action_dim)
        else:
            valid = pool.dim() == 2 and pool.shape[1] == self.action_dim
        if not valid or pool.shape[0] < 1:
            raise ValueError(
                f"action_pool must have shape (P, {self.n_agents}, {self.action_dim}) or (P, {self.action_dim}) "
                f"with P >= 1, got {tuple(pool.shape)}"
            )
        self._check_action_values(pool, "action_pool")
        return pool.to(th.float32)

    def _check_action_values(self, actions: th.Tensor, name: str) -> None:
        if actions.numel() == 0:
            return
        if self.action_type == "box":
            if actions.abs().max().item() > 1.0 + _ACTION_TOLERANCE:
                largest = actions.abs().max().item()
                raise ValueError(f"{name} must lie in [-1, 1] (rescaled Box actions), got values up to {largest:.4g}")
        elif (actions.min().item() < -_ACTION_TOLERANCE) or not th.allclose(
            actions.sum(dim=-1), th.ones((), device=actions.device, dtype=actions.dtype), atol=math.sqrt(_ACTION_TOLERANCE)
        ):
            raise ValueError(f"{name} must be one-hot (or relaxed one-hot) vectors over {self.action_dim} categories")
