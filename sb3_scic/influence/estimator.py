"""Situation-dependent causal influence ``CI^{ij} = I(S^j_{t+1}; A^i_t | S^i_t = s^i_t)`` between agents.

The estimator follows SCIC (Du et al., AAAI 2024): a Gaussian forward model ``p(s^j_{t+1} | s^i_t, a^i_t)``
is learned for every ordered pair ``(i, j)``; agent ``i``'s action is intervened on with ``K``
candidates drawn from a full-support distribution (uniform over the action space); the marginal
``p(s^j_{t+1} | s^i_t)`` is the Monte-Carlo mixture over the candidates; the conditional mutual
information is then estimated either with MINE (the paper) or in closed form from the Gaussians.

Nothing here assumes a particular environment or anything about what the observation dimensions
mean; the host decides what ``next_obs`` is and may select part of it with ``target_slice``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_scic.common.chunking import chunk_elements
from sb3_scic.influence.action_validation import HeldoutActionValidation
from sb3_scic.influence.forward_model import PairwiseGaussianForwardModel, Prediction
from sb3_scic.influence.gaussian_kl import gaussian_mixture_mutual_information
from sb3_scic.influence.mine import (
    PairwiseStatisticsNetwork,
    corrected_dv_loss,
    donsker_varadhan_bound,
    update_log_moving_average,
)
from sb3_scic.influence.numerics import log_mean_exp, logsumexp

ESTIMATORS = ("mine", "gaussian_kl")
INTERVENTIONS = ("uniform", "buffer")
ACTION_TYPES = ("box", "discrete")

# Tolerance on the [-1, 1] action bounds and on one-hot sums (float32 round-off from the host).
_ACTION_TOLERANCE = 1e-4
# Residual features of the statistics networks are clipped to [-10, 10]: beyond that a target is simply
# implausible under the prediction, and unbounded inputs would make the first layer diverge.
_RESIDUAL_CLIP = 10.0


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


def _check_optional_sizes(**sizes: int | None) -> None:
    for name, size in sizes.items():
        if size is not None and size < 1:
            raise ValueError(f"{name} must be positive or None, got {size}")


def _check_flag(name: str, value: Any) -> None:
    # A YAML string such as 'false' would be truthy: refused here rather than silently read as True.
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be True or False, got {value!r}")


class CausalInfluenceEstimator(nn.Module):
    """
    Situation-dependent causal influence between agents, from SCIC:
    "Situation-Dependent Causal Influence-Based Cooperative Multi-agent Reinforcement Learning"
    (Du et al., AAAI 2024, https://arxiv.org/abs/2312.09539).

    ``influence(obs)[b, i, j]`` estimates ``CI^{ij} = I(S^j_{t+1}; A^i_t | S^i_t = obs[b, i])``: how much
    agent ``i``'s action, in the situation agent ``i`` observes, changes what agent ``j`` sees next.
    ``train_step`` fits the pairwise forward models (Gaussian negative log-likelihood on replay
    transitions) and, for ``estimator="mine"``, the statistics networks (Donsker-Varadhan bound).

    All networks, the normalisation statistics and the MINE moving average are submodules or buffers,
    so ``state_dict()`` holds the whole estimator; the optimizers are the attributes
    ``forward_model_optimizer`` and ``statistics_optimizer`` (``None`` for ``"gaussian_kl"``).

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
    :param forward_model_net_arch: Hidden layer sizes of each pairwise forward model.
    :param statistics_net_arch: Hidden layer sizes of each pairwise MINE statistics network.
    :param activation_fn: Activation function of all networks.
    :param forward_model_learning_rate: Adam learning rate of the forward models.
    :param forward_model_weight_decay: Decoupled weight decay (AdamW: each step shrinks the weights by
        ``learning_rate * forward_model_weight_decay``) of the forward models' action-input weights; the
        rest of the forward models is not decayed. A plug-in estimate of the mutual information reads
        every dependence of the fitted model on the action as influence, and fitted on a finite sample
        without decay the models keep accidental action dependence: on random-action PredatorPrey3
        data with the actions replaced by independent noise they kept 27 % of the recorded-action CI,
        and Line3 (true CI 0) reported 1.3 times PredatorPrey3's, while the held-out likelihood with
        shuffled actions was no worse than with the recorded ones. The paper is silent; 3.0 is the
        value of 1, 3, 10 with the lowest Line3 ratio (``benchmarks/spurious_influence.py``); ``0``
        (with ``heldout_fraction=0``) gives plain Adam, the behaviour before this option. With
        ``heldout_fraction > 0`` this is each pair's smallest decay, where it starts.
    :param heldout_fraction: Fraction of transitions that the forward models are not fitted to: whole groups
        given by the host (``train_step``'s ``heldout``; SCIC holds out blocks of 100 consecutive insertions into
        its buffer), else chosen by a fixed hash of each transition's values, so that a replayed transition is
        always held out or never. On them, every
        ``decay_validation_interval`` steps, the recorded actions' likelihood is compared with shuffled
        actions'; a pair whose action pathway does not predict held-out transitions better by more than one
        standard error has its action weight decay raised (by 1.25), any other has it lowered, within
        ``[forward_model_weight_decay, max_forward_model_weight_decay]``
        (``sb3_scic.influence.action_validation``). Without it the models keep action dependences fitted to
        the training transitions only: on random-action Line3 (true CI 0) ``gaussian_kl`` reported 0.0046 nats,
        67 % of PredatorPrey3's, after 2000 updates on 20k transitions, and 0.0004 (7 %) with it, holding out
        whole episodes, while PredatorPrey3's CI inside the view went from 0.224 to 0.190 nats
        (``benchmarks/spurious_influence.py``).
        It tests whether an action dependence holds on new transitions, not whether it is causal: a
        dependence through a common cause (see ``context_dim``) passes it. ``0`` gives the fixed decay, the
        behaviour before this option (and of models saved before it).
    :param heldout_size: Number of the newest distinct held-out transitions kept for validation.
    :param decay_validation_interval: Number of ``train_step`` calls between validations.
    :param max_forward_model_weight_decay: Largest action weight decay the validation may set.
    :param statistics_learning_rate: Adam learning rate of the statistics networks.
    :param forward_model_batch_size: Number of transitions of each training batch on which the forward models
        take their gradient step (a random subset; the normalisation statistics still see the whole batch);
        the whole batch if ``None``.
    :param mine_batch_size: Number of states of each training batch on which the statistics networks
        are trained (each with ``n_samples`` candidates); the whole batch if ``None``.
    :param mine_moving_average_rate: Weight of the current batch in MINE's moving average of the
        denominator ``E[exp T]``.
    :param statistics_residual_features: The statistics networks also read, for every sample, where its
        target lies under the forward model's prediction for the sample's own action: the standardised
        residual of every target dimension and, with ``point_mass_at_zero``, the log-probability of its
        "is zero" flag (both clipped to ``[-10, 10]``). ``T`` stays a function of ``(s^i, a^i, s'^j)``
        trained on the Donsker-Varadhan bound; the features only give it the coordinates in which the
        optimum ``log p(s' | s, a) / p(s' | s)`` is simple. Without them the networks learn an influence
        that exists in few states far too slowly: on random-action PredatorPrey3 data, after 2000 updates,
        MINE reported 0.004 nats inside the view without them and 0.091 with them, against 0.22 with
        ``"gaussian_kl"`` (``benchmarks/spurious_influence.py``). ``False`` gives the plain statistics network of the
        paper's MINE.
    :param min_std: Floor of the forward models' standard deviation, in normalised target units. It
        bounds how sharp a prediction can be, hence the influence reported for deterministic dynamics.
    :param max_std: Ceiling of the forward models' standard deviation, in normalised target units.
    :param clip_obs: Normalised observations and targets are clipped to ``[-clip_obs, clip_obs]``.
    :param point_mass_at_zero: The forward models give every target dimension a learned probability of
        being exactly zero (slots of entities out of view, padding) next to the Gaussian of its non-zero
        values, and normalise with the statistics of non-zero values. A plain Gaussian on such slots
        invents influence (see ``sb3_scic.influence.forward_model``); ``False`` restores plain Gaussians.
    :param clip_at_zero: Default of :meth:`influence`'s ``clip_at_zero``: whether each state's estimate is
        clipped at 0 from below. ``False``: the plain Monte-Carlo value, unbiased where the true CI is 0
        (see :meth:`influence`); ``True`` is the paper's estimator read literally (a mutual information
        is non-negative).
    :param chunk_size: ``influence`` scores, and the statistics networks are trained on, this many
        states at a time (``N (N - 1) * chunk_size * K`` samples per chunk). ``None`` picks it from the
        device: each hidden tensor holds about half a million numbers on CPU (fastest there) and about
        128 million elsewhere.
    :param context_dim: Size of a per-transition context that the forward models read while they are fitted
        (``train_step``'s ``context``), ``0`` for none. Influence is always scored at context 0. SCIC gives the
        age of each transition in the replay buffer, 0 for the newest: a buffer mixes the transitions of many
        behaviour policies (the random warm-up, then each policy of training), and which one acted shows in
        agent ``i``'s action and in agent ``j``'s next observation alike. Fitted without it, the forward models
        read that common cause as an effect of ``a^i``; with it, they are asked for the newest policy's
        transitions, where ``a^i`` varies given ``s^i`` only by exploration noise. Measured with
        ``gaussian_kl`` on PredatorPrey3 data of two policies of one run mixed (``benchmarks/behaviour_context.py``).
    :param seed: Seed of the generator used for candidate actions, forward-model samples, MINE
        permutations and subsamples, and of the network initialisation; the global generator if ``None``.
        Moving the estimator to another device restarts the sampling stream from ``seed`` there.
    :param device: Device of the estimator (``"auto"``: CUDA if available).
    """

    mine_log_moving_average: th.Tensor
    mine_moving_average_initialized: th.Tensor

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
        forward_model_net_arch: Sequence[int] = (64, 64),
        statistics_net_arch: Sequence[int] = (64, 64),
        activation_fn: type[nn.Module] = nn.ReLU,
        forward_model_learning_rate: float = 1e-3,
        forward_model_weight_decay: float = 3.0,
        heldout_fraction: float = 0.1,
        heldout_size: int = 8192,
        decay_validation_interval: int = 50,
        max_forward_model_weight_decay: float = 100.0,
        statistics_learning_rate: float = 1e-3,
        forward_model_batch_size: int | None = None,
        mine_batch_size: int | None = 128,
        mine_moving_average_rate: float = 0.01,
        statistics_residual_features: bool = True,
        min_std: float = 1e-2,
        max_std: float = 10.0,
        clip_obs: float = 10.0,
        point_mass_at_zero: bool = True,
        clip_at_zero: bool = False,
        chunk_size: int | None = None,
        context_dim: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
    ) -> None:
        super().__init__()
        if estimator not in ESTIMATORS:
            raise ValueError(f"Unknown estimator {estimator!r}: expected one of {ESTIMATORS}")
        if intervention not in INTERVENTIONS:
            raise ValueError(f"Unknown intervention {intervention!r}: expected one of {INTERVENTIONS}")
        if action_type not in ACTION_TYPES:
            raise ValueError(f"Unknown action_type {action_type!r}: expected one of {ACTION_TYPES}")
        if n_agents < 2:
            raise ValueError(f"n_agents must be at least 2 (influence is between agents), got {n_agents}")
        if obs_dim < 1:
            raise ValueError(f"obs_dim must be positive, got {obs_dim}")
        if action_dim < 1 or (action_type == "discrete" and action_dim < 2):
            raise ValueError(f"action_dim must be positive (at least 2 categories if discrete), got {action_dim}")
        if n_samples < 2:
            raise ValueError(f"n_samples must be at least 2 (the marginal is a mixture of candidates), got {n_samples}")
        _check_optional_sizes(
            forward_model_batch_size=forward_model_batch_size, mine_batch_size=mine_batch_size, chunk_size=chunk_size
        )
        _check_flag("clip_at_zero", clip_at_zero)
        if not 0.0 < mine_moving_average_rate <= 1.0:
            raise ValueError(f"mine_moving_average_rate must be in (0, 1], got {mine_moving_average_rate}")
        if not forward_model_weight_decay >= 0.0:  # also rejects NaN
            raise ValueError(f"forward_model_weight_decay must be non-negative, got {forward_model_weight_decay}")
        if heldout_fraction != 0.0 and not forward_model_learning_rate * max_forward_model_weight_decay < 1.0:
            raise ValueError(
                "forward_model_learning_rate * max_forward_model_weight_decay must be below 1 (each step shrinks the "
                f"action weights by that factor), got {forward_model_learning_rate} * {max_forward_model_weight_decay}"
            )

        self.n_agents = n_agents
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.n_samples = n_samples
        self.estimator = estimator
        self.intervention = intervention
        self.action_type = action_type
        self.target_indices = _resolve_target_indices(target_slice, obs_dim)
        self.forward_model_batch_size = forward_model_batch_size
        self.mine_batch_size = mine_batch_size
        self.mine_moving_average_rate = mine_moving_average_rate
        self.chunk_size = chunk_size
        self.clip_at_zero = clip_at_zero
        self.statistics_residual_features = statistics_residual_features
        # The statistics network sees joint and marginal samples at once: twice the candidates.
        widths = [*forward_model_net_arch, *(2 * width for width in statistics_net_arch if estimator == "mine")]
        self._elements_per_state = n_agents * (n_agents - 1) * n_samples * max(widths, default=1)
        self.seed = seed
        self._generator: th.Generator | None = None

        with th.random.fork_rng(devices=[], enabled=seed is not None):
            if seed is not None:
                th.manual_seed(seed)
            self.forward_model = PairwiseGaussianForwardModel(
                n_agents,
                obs_dim,
                action_dim,
                self.target_indices,
                net_arch=forward_model_net_arch,
                activation_fn=activation_fn,
                min_std=min_std,
                max_std=max_std,
                clip_obs=clip_obs,
                point_mass_at_zero=point_mass_at_zero,
                context_dim=context_dim,
            )
            self.n_pairs = self.forward_model.n_pairs
            self.statistics_network: PairwiseStatisticsNetwork | None = None
            if estimator == "mine":
                self.statistics_network = PairwiseStatisticsNetwork(
                    self.n_pairs,
                    self.forward_model.input_dim,
                    action_dim,
                    # A sampled target is given as its normalised value and, with an atom, its "is zero" flag.
                    (2 if point_mass_at_zero else 1) * len(self.target_indices),
                    net_arch=statistics_net_arch,
                    activation_fn=activation_fn,
                    residual_dim=(2 if point_mass_at_zero else 1) * len(self.target_indices)
                    if statistics_residual_features
                    else 0,
                )
        self.action_validation: HeldoutActionValidation | None = None
        if heldout_fraction != 0.0:
            self.action_validation = HeldoutActionValidation(
                self.n_pairs,
                n_agents * (2 * obs_dim + action_dim),
                heldout_fraction,
                heldout_size,
                decay_validation_interval,
                forward_model_weight_decay,
                max_forward_model_weight_decay,
            )
        self.register_buffer("mine_log_moving_average", th.zeros(self.n_pairs))
        self.register_buffer("mine_moving_average_initialized", th.zeros((), dtype=th.bool))

        self.to(_resolve_device(device))
        self.forward_model_weight_decay = forward_model_weight_decay
        self.forward_model_optimizer = th.optim.Adam(self.forward_model.parameters(), lr=forward_model_learning_rate)
        self.statistics_optimizer: th.optim.Optimizer | None = None
        if self.statistics_network is not None:
            self.statistics_optimizer = th.optim.Adam(self.statistics_network.parameters(), lr=statistics_learning_rate)

    @property
    def device(self) -> th.device:
        """Device of the estimator's parameters."""
        return self.forward_model.state_layer.weight.device

    @property
    def states_per_chunk(self) -> int:
        """Number of states scored (or trained on) at a time: ``chunk_size``, or automatic for the device."""
        if self.chunk_size is not None:
            return self.chunk_size
        # The largest hidden tensor of a chunk, (M, b, K, width), within the shared budget.
        return max(1, chunk_elements(self.device) // self._elements_per_state)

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
    ) -> dict[str, float]:
        """
        One gradient step of the forward models and, for ``"mine"``, of the statistics networks.

        :param obs: Observations ``(B, N, obs_dim)``.
        :param actions: Actions ``(B, N, action_dim)``, in ``[-1, 1]`` (one-hot if discrete).
        :param next_obs: Next observations ``(B, N, obs_dim)``.
        :param action_pool: For ``intervention="buffer"``, the actions candidates are drawn from when
            training the statistics networks, ``(P, N, action_dim)`` or ``(P, action_dim)``; defaults to
            ``actions``, itself a sample of the replay buffer. Ignored for ``"uniform"``.
        :param context: Per-transition context ``(B, context_dim)`` of the forward models (see ``context_dim``);
            zeros if ``None``. The statistics networks are trained, like influence is scored, at context 0.
        :param heldout: With ``heldout_fraction > 0``, which transitions the forward models hold out for the
            validation of their action decay, ``(B,)`` bool; ``None``: a fixed hash of each transition's values
            decides. A host that knows how its transitions are grouped should hold out whole groups
            (:func:`sb3_scic.influence.action_validation.heldout_groups` of episode or buffer-block ids, as SCIC
            does): a fitted transition makes its held-out neighbours of the same episode predictable.
        :return: Scalars to log: ``forward_model_nll`` (mean over pairs, summed over target dimensions),
            ``forward_model_mse`` and ``forward_model_std`` (normalised units; absent when every transition of
            the batch is held out), with held-out validation ``forward_model_action_decay`` (mean over pairs)
            and, once validated, ``forward_model_heldout_action_gain`` (mean held-out NLL gain of the recorded
            over shuffled actions, nats), and for ``"mine"``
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
        if self.intervention == "buffer":
            action_pool = actions if action_pool is None else self._check_action_pool(action_pool)

        forward_model = self.forward_model
        forward_model.update_normalization(obs, forward_model.select_target(next_obs))
        info = self._train_forward_model(obs, actions, next_obs, context, heldout)
        if self.statistics_network is not None:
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
            can take below 0: clipping turns that noise into a positive bias wherever the true CI is near 0
            (on noise actions, MINE's mean per-state estimate is about 0 unclipped and 2.9e-4 nats clipped,
            ``benchmarks/spurious_influence.py --diagnose``), so averages (and regressions) of the
            estimate should use ``clip_at_zero=False``. ``None``: the estimator's ``clip_at_zero``.
        :return: ``(B, N, N)`` float tensor on the estimator's device whose entry ``[b, i, j]`` is
            ``CI^{ij} = I(S^j_{t+1}; A^i_t | S^i_t = obs[b, i])`` in nats, with a zero diagonal; non-negative
            with ``clip_at_zero``.
        """
        obs = self._check_obs(obs, "obs")
        if self.intervention == "buffer":
            if action_pool is None:
                raise ValueError("action_pool is required with intervention='buffer' (candidates come from it)")
            action_pool = self._check_action_pool(action_pool)
        if clip_at_zero is None:
            clip_at_zero = self.clip_at_zero
        batch_size = obs.shape[0]
        normalized_obs = self.forward_model.normalize_obs(obs)
        shift = self._sample_shift() if self.statistics_network is not None else 0
        chunk = self.states_per_chunk
        pair_values = [
            self._pair_influence(normalized_obs[start : start + chunk], action_pool, shift, clip_at_zero)
            for start in range(0, batch_size, chunk)
        ]
        flat = th.zeros(batch_size, self.n_agents * self.n_agents, device=self.device)
        if pair_values:
            pair_index = self.forward_model.source_agents * self.n_agents + self.forward_model.target_agents
            flat[:, pair_index] = th.cat(pair_values, dim=1).t()
        return flat.reshape(batch_size, self.n_agents, self.n_agents)

    def sample_candidate_actions(self, batch_size: int, action_pool: th.Tensor | None = None) -> th.Tensor:
        """
        Candidate actions of the intervention, ``K`` per agent and state.

        :param batch_size: Number of states ``B``.
        :param action_pool: Actions to draw from for ``intervention="buffer"`` (see :meth:`influence`).
        :return: ``(B, N, K, action_dim)`` candidates: uniform over ``[-1, 1]^action_dim`` (Box) or uniform
            one-hot categories (discrete), or drawn uniformly with replacement from ``action_pool``.
        """
        shape = (batch_size, self.n_agents, self.n_samples)
        generator = self._get_generator()
        if self.intervention == "buffer":
            if action_pool is None:
                raise ValueError("action_pool is required with intervention='buffer' (candidates come from it)")
            pool = action_pool.to(self.device, th.float32)
            indices = th.randint(pool.shape[0], shape, generator=generator, device=self.device)
            if pool.dim() == 2:
                return pool[indices]
            agents = th.arange(self.n_agents, device=self.device).view(1, -1, 1)
            return pool[indices, agents]
        if self.action_type == "discrete":
            categories = th.randint(self.action_dim, shape, generator=generator, device=self.device)
            return nn.functional.one_hot(categories, self.action_dim).to(th.float32)
        return th.rand(*shape, self.action_dim, generator=generator, device=self.device) * 2.0 - 1.0

    # --- estimation ----------------------------------------------------------------------------------
    def _pair_influence(
        self, normalized_obs: th.Tensor, action_pool: th.Tensor | None, shift: int, clip_at_zero: bool
    ) -> th.Tensor:
        """Per-pair influence ``(M, b)`` of a chunk of normalised observations ``(b, N, obs_dim)``."""
        forward_model = self.forward_model
        pair_obs = forward_model.by_source(normalized_obs)
        pair_actions = forward_model.by_source(self.sample_candidate_actions(normalized_obs.shape[0], action_pool))
        prediction = forward_model(pair_obs, pair_actions)
        if self.statistics_network is None:
            mean, var, zero_logit = prediction
            return gaussian_mixture_mutual_information(mean, var, zero_logit, clip_at_zero=clip_at_zero)
        samples = self._sample_targets(prediction)
        residuals = self._residual_features(prediction, samples, shift)
        t_joint, t_marginal = self.statistics_network(pair_obs, pair_actions, samples, shift, residuals)
        bound = donsker_varadhan_bound(t_joint, t_marginal, dim=-1)
        return bound.clamp(min=0.0) if clip_at_zero else bound

    def _train_forward_model(
        self,
        obs: th.Tensor,
        actions: th.Tensor,
        next_obs: th.Tensor,
        context: th.Tensor | None,
        heldout: th.Tensor | None = None,
    ) -> dict[str, float]:
        """One gradient step of the forward models on the transitions not held out; the decay validation."""
        forward_model = self.forward_model
        validation = self.action_validation
        info: dict[str, float] = {}
        if validation is not None:
            if heldout is None:
                key = validation.membership_key(obs, actions, next_obs)
                heldout = key < validation.heldout_fraction
                key = key[heldout]
            else:  # the key then only identifies the held-out transitions (no duplicates kept)
                key = validation.membership_key(obs[heldout], actions[heldout], next_obs[heldout])
            if context is None:
                context = th.zeros(obs.shape[0], forward_model.context_dim, device=obs.device)
            validation.add(key, obs[heldout], actions[heldout], next_obs[heldout], context[heldout])
            kept = ~heldout
            obs, actions, next_obs, context = obs[kept], actions[kept], next_obs[kept], context[kept]
        batch_size = obs.shape[0]
        if batch_size > 0:
            if self.forward_model_batch_size is not None and batch_size > self.forward_model_batch_size:
                subset = self._random_subset(batch_size, self.forward_model_batch_size)
                obs, actions, next_obs = obs[subset], actions[subset], next_obs[subset]
                context = None if context is None else context[subset]
            nll, squared_error, std = forward_model.negative_log_likelihood(obs, actions, next_obs, context)
            # Pairs have separate parameters: summing keeps each pair's gradient independent of N.
            self.forward_model_optimizer.zero_grad(set_to_none=True)
            nll.sum().backward()
            self._decay_action_weights()
            self.forward_model_optimizer.step()
            info.update(
                forward_model_nll=nll.mean().item(),
                forward_model_mse=squared_error.mean().item(),
                forward_model_std=std.mean().item(),
            )
        if validation is not None:
            validation.step(forward_model, self._get_generator())
            info["forward_model_action_decay"] = validation.action_weight_decay.mean().item()
            if validation.last_gain is not None:
                info["forward_model_heldout_action_gain"] = validation.last_gain.mean().item()
        return info

    @th.no_grad()
    def _decay_action_weights(self) -> None:
        # Decoupled weight decay (as AdamW: shrink by lr * decay, then the Adam step) of the action
        # input's weights only: a dependence on the action that the data keep renewing survives it, one
        # fitted to a few samples fades. Decaying the state pathway as well would also smooth where an
        # influence starts and stops (the radius of tests/test_influence_ground_truth.py blurs). Done
        # by hand so that the optimizer stays one plain Adam group, whose saved state older models share.
        learning_rate = self.forward_model_optimizer.param_groups[0]["lr"]
        if self.action_validation is not None:
            shrink = 1.0 - learning_rate * self.action_validation.action_weight_decay
            self.forward_model.action_layer.weight.mul_(shrink.view(-1, 1, 1))
        elif self.forward_model_weight_decay > 0.0:
            self.forward_model.action_layer.weight.mul_(1.0 - learning_rate * self.forward_model_weight_decay)

    def _train_statistics_network(self, obs: th.Tensor, action_pool: th.Tensor | None) -> dict[str, float]:
        assert self.statistics_network is not None and self.statistics_optimizer is not None
        batch_size = obs.shape[0]
        if self.mine_batch_size is not None and batch_size > self.mine_batch_size:
            obs = obs[self._random_subset(batch_size, self.mine_batch_size)]
            batch_size = self.mine_batch_size
        forward_model = self.forward_model
        pair_obs = forward_model.by_source(forward_model.normalize_obs(obs))
        pair_actions = forward_model.by_source(self.sample_candidate_actions(batch_size, action_pool))
        shift = self._sample_shift()
        initialized = bool(self.mine_moving_average_initialized.item())
        log_denominator = self.mine_log_moving_average.clone()

        # The loss is a mean over states, so it is accumulated chunk by chunk (the gradient of the
        # sum equals that of the whole batch): small temporaries are much faster on CPU than one
        # (M, B, 2K, width) tensor, and memory stays bounded for any mine_batch_size.
        self.statistics_optimizer.zero_grad(set_to_none=True)
        loss_sum = 0.0
        joint_mean = th.zeros(self.n_pairs, device=self.device)
        log_marginal_parts = []
        chunk = self.states_per_chunk
        for start in range(0, batch_size, chunk):
            chunk_obs = pair_obs[:, start : start + chunk]
            chunk_actions = pair_actions[:, start : start + chunk]
            weight = chunk_obs.shape[1] / batch_size
            with th.no_grad():
                prediction = forward_model(chunk_obs, chunk_actions)
                samples = self._sample_targets(prediction)
                residuals = self._residual_features(prediction, samples, shift)
            t_joint, t_marginal = self.statistics_network(chunk_obs, chunk_actions, samples, shift, residuals)
            if not initialized and start == 0:
                # No moving average yet: the first chunk's own denominator stands in for it.
                log_denominator = log_mean_exp(t_marginal.detach(), dim=(1, 2))
            loss = corrected_dv_loss(t_joint, t_marginal, log_denominator).sum() * weight
            loss.backward()
            loss_sum += loss.item()
            joint_mean += t_joint.detach().mean(dim=(1, 2)) * weight
            log_marginal_parts.append(log_mean_exp(t_marginal.detach(), dim=(1, 2)) + math.log(weight))
        self.statistics_optimizer.step()

        log_marginal = logsumexp(th.stack(log_marginal_parts), dim=0)
        self.mine_log_moving_average.copy_(
            update_log_moving_average(self.mine_log_moving_average, log_marginal, self.mine_moving_average_rate, initialized)
        )
        self.mine_moving_average_initialized.fill_(True)
        return {
            "mine_bound": (joint_mean - log_marginal).mean().item(),
            "mine_loss": loss_sum / self.n_pairs,
            "mine_log_moving_average": self.mine_log_moving_average.mean().item(),
        }

    def _sample_targets(self, prediction: Prediction) -> th.Tensor:
        """Targets drawn from the forward model, as the statistics network reads them: ``(M, b, K, D or 2 D)``."""
        mean, var, zero_logit = prediction
        generator = self._get_generator()
        noise = th.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        value = noise.mul_(var.sqrt()).add_(mean)
        if zero_logit is None:
            return value
        uniform = th.rand(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        is_zero = (uniform < th.sigmoid(zero_logit)).to(mean.dtype)
        return th.cat([value.mul_(1.0 - is_zero), is_zero], dim=-1)

    def _residual_features(self, prediction: Prediction, samples: th.Tensor, shift: int) -> tuple[th.Tensor, th.Tensor] | None:
        """
        Where each joint and marginal sample's target lies under the prediction for the sample's action.

        :param prediction: Forward-model prediction for the candidates ``(M, b, K, D)``.
        :param samples: Targets drawn from it (:meth:`_sample_targets`).
        :param shift: The marginal samples' shift (see ``PairwiseStatisticsNetwork.forward``).
        :return: ``None`` without residual features, else the features of the joint and of the marginal
            samples, each ``(M, b, K, D)`` or, with the atom, ``(M, b, K, 2 D)``.
        """
        if not self.statistics_residual_features:
            return None
        mean, var, zero_logit = prediction
        std = var.sqrt()

        def features(targets: th.Tensor) -> th.Tensor:
            if zero_logit is None:
                return ((targets - mean) / std).clamp_(-_RESIDUAL_CLIP, _RESIDUAL_CLIP)
            value, is_zero = targets.split(mean.shape[-1], dim=-1)
            # A zero target has no Gaussian residual; its flag's log-probability says how likely it was.
            residual = ((value - mean) / std).mul_(1.0 - is_zero).clamp_(-_RESIDUAL_CLIP, _RESIDUAL_CLIP)
            flag_log_prob = th.where(is_zero.bool(), F.logsigmoid(zero_logit), F.logsigmoid(-zero_logit))
            return th.cat([residual, flag_log_prob.clamp_(min=-_RESIDUAL_CLIP)], dim=-1)

        return features(samples), features(samples.roll(shift, dims=2))

    def _random_subset(self, batch_size: int, size: int) -> th.Tensor:
        """Indices of ``size`` distinct rows out of ``batch_size``, from the estimator's generator."""
        return th.randperm(batch_size, generator=self._get_generator(), device=self.device)[:size]

    def _sample_shift(self) -> int:
        # A cyclic shift by 1..K-1 is a derangement: each candidate meets a target generated from another,
        # independent one. Candidates are i.i.d., so one shift can serve a whole call (one device sync).
        return int(th.randint(1, self.n_samples, (1,), generator=self._get_generator(), device=self.device).item())

    def _get_generator(self) -> th.Generator | None:
        if self.seed is None:
            return None
        if self._generator is None or self._generator.device != self.device:
            self._generator = th.Generator(device=self.device)
            self._generator.manual_seed(self.seed)
        return self._generator

    # --- input checks --------------------------------------------------------------------------------
    def _as_tensor(self, value: Any, name: str) -> th.Tensor:
        if isinstance(value, np.ndarray):
            value = th.as_tensor(value)
        if not isinstance(value, th.Tensor):
            raise ValueError(f"{name} must be a torch.Tensor, got {type(value).__name__}")
        if not (value.is_floating_point() or value.dtype in (th.bool, th.uint8, th.int8, th.int16, th.int32, th.int64)):
            raise ValueError(f"{name} must hold real numbers, got dtype {value.dtype}")
        value = value.to(self.device, th.float32 if not value.is_floating_point() else value.dtype)
        if not th.isfinite(value).all():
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
