"""SCIC's intrinsic reward: the causal influence an agent's action has on the other agents."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th

from sb3_scic.common.validation import (
    Check,
    boolean,
    check_arguments,
    choice,
    integer,
    mapping,
    optional,
    real,
)
from sb3_scic.influence import ESTIMATORS, INTERVENTIONS, CausalInfluenceEstimator
from sb3_scic.influence.action_validation import heldout_groups
from sb3_scic.influence.amortized import AmortizedInfluence
from sb3_scic.maddpg.buffers import MultiAgentReplayBuffer, MultiAgentReplayBufferSamples
from sb3_scic.maddpg.intrinsic_hook import IntrinsicRewardHook
from sb3_scic.scic.bonus_accounting import BonusAccounting, ViewGeometry, account_batch

if TYPE_CHECKING:
    from sb3_scic.maddpg.maddpg import MADDPG


# Training batch sizes of the estimator's networks, from the host's batch of 1024 at the paper's schedule
# (the paper gives neither). Training is most of SCIC's cost once scoring is amortised; the measurements
# behind these values are in README.md ("Speed") and benchmarks/results/train_throughput.json.
# Forward models: transitions per gradient step (the normalisation statistics see the whole batch).
DEFAULT_FORWARD_MODEL_BATCH_SIZE = 256
# MINE statistics networks: states per gradient step, each with K candidates (16 * 64 joint samples per pair).
DEFAULT_MINE_BATCH_SIZE = 16
# The forward models hold out whole blocks of this many consecutive insertions into the replay buffer (four
# 25-step episodes of one env) for the validation of their action decay, not single transitions: a
# transition they are fitted to makes its held-out neighbours of the same episode predictable.
HELDOUT_BLOCK = 100

#: How the sampled batch is scored: every transition with the full Monte-Carlo estimate, or through the
#: amortised network trained on a fresh Monte-Carlo subsample at every update.
SCORING_MODES = ("amortized", "exact")


@dataclasses.dataclass(frozen=True)
class EstimatorPreset:
    """
    One setting of the six switches by which SCIC's estimator here differs from the paper's method section.

    :param estimator_kwargs: arguments of :class:`sb3_scic.influence.CausalInfluenceEstimator` that the preset sets
    :param behaviour_context: the value of :attr:`SCICConfig.behaviour_context` that the preset gives when that
        field is ``None``
    """

    estimator_kwargs: dict[str, Any]
    behaviour_context: bool


#: The values of :attr:`SCICConfig.estimator_preset`. ``"faithful"`` (the default) is this project's estimator, whose
#: values are the defaults of :class:`CausalInfluenceEstimator` and of ``behaviour_context``; ``"literal"`` is the
#: method section of the SCIC paper as written (Gaussian forward models fitted by maximum likelihood on the replay
#: buffer, the statistics network ``T(s^i, a^i, s'^j)`` of MINE, each state's CI a mutual information, so >= 0).
#: Everything else (candidates, batch sizes, warm-up, amortised scoring) is the same under both. A preset only
#: sets defaults: a switch given explicitly (a key of ``estimator_kwargs``, or ``behaviour_context`` other than
#: ``None``) wins over it, so ``estimator_preset="literal", estimator_kwargs={"point_mass_at_zero": True}`` is
#: the literal estimator with one correction put back. The switches, faithful / literal, and why they differ
#: (measurements on random-action data of ``benchmarks/spurious_influence.py`` unless said otherwise; README.md,
#: "What SCIC's bonus measures", gives the tables):
#:
#: - ``point_mass_at_zero`` True / False: the paper assumes a normal transition distribution. Out-of-view slots
#:   are exactly 0, and a Gaussian there puts its variance at the floor and reads tiny action-independent
#:   wiggles of its mean as influence (``sb3_scic.influence.forward_model``): with the actions of
#:   PredatorPrey3 replaced by independent noise (true CI 0), plain Gaussians kept 78 % of the CI (``gaussian_kl``).
#: - ``forward_model_weight_decay`` 3.0 / 0.0: the paper names no regularisation of the forward models. Without
#:   the decay of their action weights the noise actions kept 27 % of the recorded-action CI and Line3 (true CI 0)
#:   reported 1.3 times PredatorPrey3's.
#: - ``heldout_fraction`` 0.1 / 0.0: each pair's decay is chosen on transitions held out of the fit (not in the
#:   paper; ``0`` keeps the fixed decay, here 0, so plain Adam). With one fixed decay Line3 still reported
#:   0.0046 nats with ``gaussian_kl``, 67 % of PredatorPrey3's, and 0.0004 (7 %) with the validation, while
#:   PredatorPrey3's CI inside the view went from 0.224 to 0.190 nats.
#: - ``statistics_residual_features`` True / False: the paper's ``T`` reads ``(s^i, a^i, s'^j)`` only. Without the
#:   residuals under the forward model, MINE found 0.004 nats inside PredatorPrey3's view radius after 2000
#:   updates, 0.091 with them, against 0.22 with ``gaussian_kl``.
#: - ``clip_at_zero`` False / True: a mutual information is non-negative, so the paper's CI read literally is
#:   clipped state by state. Clipping turns Monte-Carlo noise into a positive bias wherever the true CI is 0:
#:   with noise actions MINE's per-state estimate averages -8e-6 nats unclipped and 2.9e-4 clipped, a third of
#:   the recorded-action mean (``--diagnose``). It applies to every CI the bonus uses: the exact scores and the
#:   amortised network's targets (whose output is non-negative either way).
#: - ``behaviour_context`` True / False (``context_dim`` 1 / 0): the paper fits the forward models on the buffer
#:   as it is, a mixture of every behaviour policy, and which policy acted is a common cause of ``a^i`` and
#:   ``s^j_{t+1}``. Mixing two policies of one PredatorPrey3 run multiplied the CI outside the view by 23
#:   (``gaussian_kl``, 0.0025 to 0.059 nats) to 31 (MINE); the age took it back to 0.0016
#:   (``benchmarks/behaviour_context.py``).
ESTIMATOR_PRESETS: dict[str, EstimatorPreset] = {
    "faithful": EstimatorPreset(
        estimator_kwargs={
            "point_mass_at_zero": True,
            "forward_model_weight_decay": 3.0,
            "heldout_fraction": 0.1,
            "statistics_residual_features": True,
            "clip_at_zero": False,
        },
        behaviour_context=True,
    ),
    "literal": EstimatorPreset(
        estimator_kwargs={
            "point_mass_at_zero": False,
            "forward_model_weight_decay": 0.0,
            "heldout_fraction": 0.0,
            "statistics_residual_features": False,
            "clip_at_zero": True,
        },
        behaviour_context=False,
    ),
}


# One check per field of SCICConfig, run when a config is built (so before any network exists).
_CONFIG_CHECKS: dict[str, Check] = {
    "alpha": real(low=0.0),
    "n_samples": integer(minimum=2),
    "mi_estimator": choice(ESTIMATORS),
    "intervention": choice(INTERVENTIONS),
    "estimator_kwargs": optional(mapping()),
    "estimator_updates_per_step": integer(minimum=0),
    "bonus_warmup_updates": integer(minimum=0),
    "scoring": choice(SCORING_MODES),
    "amortized_states": integer(minimum=2),
    "amortized_lead_updates": integer(minimum=0),
    "amortized_kwargs": optional(mapping()),
    "behaviour_context": optional(boolean()),
    "bonus_clip": optional(real(low=0.0, low_open=True)),
    "significance_threshold": real(low=0.0),
    "estimator_preset": choice(tuple(ESTIMATOR_PRESETS)),
}


@dataclasses.dataclass(frozen=True)
class SCICConfig:
    """
    The arguments of SCIC's intrinsic reward, defined here once for :class:`SCICIntrinsicReward`,
    :class:`sb3_scic.SCICMADDPG` (which takes each field as a keyword argument) and
    :class:`sb3_scic.SCICRewardCallback`.

    Agent i's reward becomes ``r_ex^i + alpha * sum_{j != i} CI^{ij}(s_t)`` (SCIC, Du et al., AAAI 2024,
    Algorithm 1), with ``CI^{ij}`` scored on every sampled transition by the estimator as it is at that update.
    With the default ``estimator_preset="faithful"`` per-state estimates are not clipped at 0: a clip would turn
    Monte-Carlo noise into a positive bonus wherever the true influence is 0, so a single transition's bonus can
    be slightly negative while its expectation is not (``bonus_clip`` clips it to ``[0, bonus_clip]``);
    ``estimator_preset="literal"`` clips every per-state CI at 0, as the paper's definition reads.

    :param alpha: weight of the intrinsic reward (0.01 in the paper)
    :param n_samples: candidate actions K per state for the intervention (64 in the paper)
    :param mi_estimator: how the conditional mutual information is estimated: ``"mine"`` (the paper) or
        ``"gaussian_kl"`` (closed-form Gaussian-mixture KL); the estimator object itself is the hook's
        ``estimator`` attribute
    :param intervention: ``"uniform"`` (the paper) or ``"buffer"`` (the "SCIC w/o intervention" ablation,
        candidates taken from the sampled batch's stored actions)
    :param estimator_kwargs: further keyword arguments of :class:`sb3_scic.influence.CausalInfluenceEstimator`;
        unless given there, ``forward_model_batch_size`` is :data:`DEFAULT_FORWARD_MODEL_BATCH_SIZE`,
        ``mine_batch_size`` :data:`DEFAULT_MINE_BATCH_SIZE`, and the switches of ``estimator_preset`` are the
        preset's; a value given here wins over the preset's
    :param estimator_updates_per_step: estimator training steps per gradient step of the host (the first on
        the host's batch, the others on fresh samples)
    :param bonus_warmup_updates: estimator training steps before any bonus is added (until then the bonus is
        0 and the batch is not scored), so that an untrained estimator rewards nothing. The paper does not
        give one; 1000 steps of batch 1024 bring the forward models' NLL close to its plateau on the tasks
    :param scoring: ``"amortized"``: at every update ``amortized_states`` states of the batch are scored twice
        with the full Monte-Carlo estimate by the current estimator, a network ``c(s^i)`` per agent is checked
        against those held-out scores (``scic/amortized_correlation`` against the two evaluations' own
        ``scic/amortized_between_correlation``, and ``scic/amortized_mean_ratio``) and trained on them and a
        short memory of recent scores; the bonus of the whole batch is the network's prediction while,
        averaged over recent checks, it agrees with fresh scores about as well as two evaluations agree
        with each other and its mean is within 10 % (plus the two evaluations' own gap), and the full
        Monte-Carlo score of every transition
        otherwise (``scic/amortized_bonus`` says which)
        (:class:`sb3_scic.influence.amortized.AmortizedInfluence`). ``"exact"``: every sampled transition
        is always scored with the full Monte-Carlo estimate (Algorithm 1 to the letter, about
        ``batch_size / (2 amortized_states)`` times the scoring cost). Both meet the freshness contract
        tested in ``tests/test_scic.py``
    :param amortized_states: states of each batch scored with the full estimate for the amortised network
    :param amortized_lead_updates: the amortised network starts training this many estimator updates before
        the bonus starts, so that it has learned the scores by then
    :param amortized_kwargs: further keyword arguments of :class:`AmortizedInfluence` (``net_arch``,
        ``learning_rate``, ``memory_size``, ``batch_size``, ``train_steps``)
    :param behaviour_context: the forward models are fitted with each transition's age in the replay buffer
        (0 for the newest, 1 for the oldest it holds) as a context, and influence is scored for age 0, the
        current policy. The buffer mixes the transitions of every behaviour policy since the random warm-up;
        without the age, which policy acted is a common cause of ``a^i`` and of ``s^j_{t+1}`` that the
        models read as influence (``context_dim`` of :class:`sb3_scic.influence.CausalInfluenceEstimator`).
        The paper does not say; ``False`` fits the models on the transitions alone. ``None`` (the default) is
        the preset's value: ``True`` for ``"faithful"``, ``False`` for ``"literal"``
    :param bonus_clip: clip each agent's bonus (after alpha) to ``[0, bonus_clip]``; ``None``: no clipping
    :param significance_threshold: CI (in nats) above which a state counts as "significant" for a pair,
        for the logged share of significant states
    :param estimator_preset: ``"faithful"`` (this project's estimator) or ``"literal"`` (the paper's method
        section as written): the six switches of :data:`ESTIMATOR_PRESETS`, documented there one by one, that
        ``estimator_kwargs`` and ``behaviour_context`` do not set explicitly
    """

    alpha: float = 0.01
    n_samples: int = 64
    mi_estimator: str = "mine"
    intervention: str = "uniform"
    estimator_kwargs: dict[str, Any] | None = None
    estimator_updates_per_step: int = 1
    bonus_warmup_updates: int = 1000
    scoring: str = "amortized"
    amortized_states: int = 12
    amortized_lead_updates: int = 250
    amortized_kwargs: dict[str, Any] | None = None
    behaviour_context: bool | None = None
    bonus_clip: float | None = None
    significance_threshold: float = 0.1
    # Last, so that a config built with positional arguments keeps its meaning.
    estimator_preset: str = "faithful"

    @classmethod
    def from_kwargs(cls, owner: str, kwargs: dict[str, Any]) -> SCICConfig:
        """
        Build the config from keyword arguments, naming any that is not a SCIC argument.

        :param owner: who received them (for the error message)
        :param kwargs: field names and values
        """
        unknown = sorted(set(kwargs) - set(SCIC_ARGUMENTS))
        if unknown:
            raise ValueError(f"{owner} got unknown argument(s) {unknown}; the SCIC arguments are {list(SCIC_ARGUMENTS)}")
        return cls(**kwargs)

    def __post_init__(self) -> None:
        check_arguments(_CONFIG_CHECKS, vars(self))

    @property
    def preset(self) -> EstimatorPreset:
        """The switches of ``estimator_preset`` (an entry of :data:`ESTIMATOR_PRESETS`)."""
        return ESTIMATOR_PRESETS[self.estimator_preset]

    @property
    def uses_behaviour_context(self) -> bool:
        """Whether the forward models read each transition's age: ``behaviour_context``, else the preset's."""
        return self.preset.behaviour_context if self.behaviour_context is None else self.behaviour_context

    @property
    def uses_behaviour_actions(self) -> bool:
        """
        Whether the held-out validation draws same-state actions (``action_validation_reference="same_state"``
        with ``heldout_fraction > 0``), so the replay buffer must keep each transition's behaviour action.
        """
        kwargs = self.resolved_estimator_kwargs()  # every preset sets heldout_fraction
        return kwargs.get("action_validation_reference") == "same_state" and kwargs["heldout_fraction"] > 0

    def resolved_estimator_kwargs(self) -> dict[str, Any]:
        """
        The keyword arguments of :class:`CausalInfluenceEstimator` that this config gives, besides the team, the
        candidates, the estimator, the intervention, the seed and the device: the batch sizes, the preset's
        switches and the behaviour context, each replaced by ``estimator_kwargs``'s value where it has one.
        """
        return {
            "forward_model_batch_size": DEFAULT_FORWARD_MODEL_BATCH_SIZE,
            "mine_batch_size": DEFAULT_MINE_BATCH_SIZE,
            **self.preset.estimator_kwargs,
            "context_dim": 1 if self.uses_behaviour_context else 0,
            **(self.estimator_kwargs or {}),
        }


#: The names of :class:`SCICConfig`'s fields: the SCIC keyword arguments of SCICMADDPG and the callback.
SCIC_ARGUMENTS: tuple[str, ...] = tuple(field.name for field in dataclasses.fields(SCICConfig))


class SCICIntrinsicReward(IntrinsicRewardHook):
    """
    Situation-dependent causal influence as a per-agent bonus (SCIC, Du et al., AAAI 2024).

    On every gradient step of the host algorithm the estimator is trained on the sampled batch, then every
    transition of that batch is scored by the estimator as it is now (Algorithm 1 of the paper) and agent
    i's reward becomes ``r_ex^i + alpha * sum_{j != i} CI^{ij}(s_t)``, with
    ``CI^{ij}(s) = I(S^j_{t+1}; A^i_t | S^i_t = s^i)`` from :class:`CausalInfluenceEstimator`. Nothing is
    cached between updates: a score computed by older models would no longer be the paper's quantity.

    :param config: the SCIC arguments (see :class:`SCICConfig`); defaults if ``None``
    :param seed: seed of the estimator (defaults to the host's seed)
    """

    def __init__(self, config: SCICConfig | None = None, seed: int | None = None) -> None:
        self.config = config if config is not None else SCICConfig()
        self.seed = seed
        self.estimator: CausalInfluenceEstimator | None = None
        self.amortizer: AmortizedInfluence | None = None
        self._generator: th.Generator | None = None
        #: How the latest bonus was scored: "amortized" (the validated network) or "exact" (every transition).
        self.last_scoring: str | None = None
        # A tensor so that SCICMADDPG saves it beside the estimator's weights: after a load, the
        # warm-up continues from where it was instead of starting again.
        self.estimator_updates = th.zeros((), dtype=th.int64)
        #: Sums of the bonus / extrinsic accounting since a grid run's last evaluation point (``bonus.csv``).
        self.accounting = BonusAccounting()
        self._geometry: ViewGeometry | None = None
        self._geometry_read = False

    @property
    def n_estimator_updates(self) -> int:
        """Estimator training steps so far."""
        return int(self.estimator_updates)

    @property
    def bonus_active(self) -> bool:
        """Whether the bonus is added (the warm-up is over and ``alpha > 0``)."""
        return self.config.alpha > 0 and self.n_estimator_updates >= self.config.bonus_warmup_updates

    @property
    def amortizer_active(self) -> bool:
        """Whether the amortised network is trained at this update (its lead before the bonus, and after)."""
        config = self.config
        start = config.bonus_warmup_updates - config.amortized_lead_updates
        return config.alpha > 0 and self.amortizer is not None and self.n_estimator_updates >= start

    def estimator_arguments(self, model: MADDPG) -> dict[str, Any]:
        """Every keyword argument :meth:`build_estimator` gives :class:`CausalInfluenceEstimator` for the model's team."""
        spec = model.spec
        config = self.config
        own = {"n_agents", "obs_dim", "action_dim", "n_samples", "estimator", "intervention", "action_type", "seed", "device"}
        clashing = sorted(own & set(config.estimator_kwargs or {}))
        if clashing:
            raise ValueError(
                f"estimator_kwargs may not set {clashing}: SCIC sets them from its own arguments and the model "
                "(n_samples, mi_estimator, intervention, the model's seed and device)"
            )
        return {
            "n_agents": spec.n_agents,
            "obs_dim": spec.obs_dim,
            "action_dim": spec.action_dim,
            "n_samples": config.n_samples,
            "estimator": config.mi_estimator,
            "intervention": config.intervention,
            "action_type": "discrete" if spec.discrete else "box",
            "seed": self._seed(model),
            "device": model.device,
            **config.resolved_estimator_kwargs(),
        }

    def build_estimator(self, model: MADDPG) -> CausalInfluenceEstimator:
        """Create the estimator for the model's team (called on attach when none exists yet)."""
        return CausalInfluenceEstimator(**self.estimator_arguments(model))

    def build_amortizer(self, estimator: CausalInfluenceEstimator) -> AmortizedInfluence:
        """Create the amortised influence network for the estimator's team (``scoring="amortized"``)."""
        # Seeded like the estimator (offset so the two initialisations differ), without touching the global stream.
        with th.random.fork_rng(devices=[], enabled=estimator.seed is not None):
            if estimator.seed is not None:
                th.manual_seed(estimator.seed + 1)
            return AmortizedInfluence(
                estimator.n_agents,
                estimator.obs_dim,
                estimator.forward_model.input_dim,
                device=estimator.device,
                **(self.config.amortized_kwargs or {}),
            )

    def _seed(self, model: MADDPG) -> int | None:
        return self.seed if self.seed is not None else model.seed

    def attach(self, model: MADDPG) -> None:
        if self.estimator is None:
            self.estimator = self.build_estimator(model)
        else:
            built_for = (self.estimator.n_agents, self.estimator.obs_dim, self.estimator.action_dim)
            team = (model.spec.n_agents, model.spec.obs_dim, model.spec.action_dim)
            if built_for != team:
                raise ValueError(
                    f"the SCIC estimator was built for (n_agents, obs_dim, action_dim) = {built_for}, the model has {team}"
                )
        if self.config.scoring == "amortized" and self.amortizer is None:
            self.amortizer = self.build_amortizer(self.estimator)
        seed = self._seed(model)
        if seed is not None and self._generator is None:
            self._generator = th.Generator(device=self.estimator.device).manual_seed(seed + 2)

    # --- the hook ------------------------------------------------------------------------------------

    def reward_bonus(self, replay_data: MultiAgentReplayBufferSamples, model: MADDPG) -> th.Tensor | None:
        assert self.estimator is not None, "attach() the hook to a model first"
        config = self.config
        buffer_pool = config.intervention == "buffer"
        actions = model.policy.critic_actions(replay_data.actions)
        logs: dict[str, float] = {}
        for k in range(config.estimator_updates_per_step):
            batch = replay_data
            if k > 0:
                batch = model.replay_buffer.sample(replay_data.observations.shape[0], env=model._vec_normalize_env)
            acts = actions if k == 0 else model.policy.critic_actions(batch.actions)
            inserted = self._insertion_of(batch, model)
            logs = self.estimator.train_step(
                batch.observations,
                acts,
                batch.next_observations,
                action_pool=acts if buffer_pool else None,
                context=self._behaviour_context(inserted, model),
                heldout=self._heldout(inserted),
                behaviour_actions=batch.behaviour_actions,
            )
            self.estimator_updates += 1
        for key, value in logs.items():
            model.logger.record(f"scic/{key}", value)
        model.logger.record("scic/bonus_active", float(self.bonus_active))
        pool = actions if buffer_pool else None
        if config.scoring == "amortized" and self.amortizer_active:
            self._train_amortizer(replay_data.observations, pool, model)
        if not self.bonus_active:
            return None
        amortized = config.scoring == "amortized" and self.amortizer is not None and self.amortizer.validated
        model.logger.record("scic/amortized_bonus", float(amortized))
        self.last_scoring = "amortized" if amortized else "exact"
        if amortized:
            assert self.amortizer is not None
            with th.no_grad():
                ci = self.amortizer(self.estimator.forward_model.normalize_obs(replay_data.observations))
        else:
            ci = self.estimator.influence(replay_data.observations, action_pool=pool)
        self._log_influence(ci, model)
        # The diagonal of ci is 0, so the row sum is the sum over j != i.
        bonus = config.alpha * ci.sum(dim=2).to(replay_data.rewards.device)
        if config.bonus_clip is not None:
            bonus = bonus.clamp(0.0, config.bonus_clip)
        self._account(bonus, ci, replay_data, model)
        return bonus

    def view_geometry(self, model: MADDPG) -> ViewGeometry | None:
        """The view radius of the model's task (``None`` off Predator-Prey), read once from its env."""
        if not self._geometry_read and model.env is not None:
            try:
                radius = model.env.get_attr("view_radius", indices=0)[0]
            except AttributeError:  # an env of another kind: no view split
                radius = None
            self._geometry = None if radius is None else ViewGeometry(float(radius))
            self._geometry_read = True
        return self._geometry

    def _account(self, bonus: th.Tensor, ci: th.Tensor, replay_data: MultiAgentReplayBufferSamples, model: MADDPG) -> None:
        """Log the bonus next to the extrinsic reward, and the CI inside and outside the view radius."""
        account = account_batch(bonus, replay_data.rewards, ci, replay_data.observations, self.view_geometry(model))
        self.accounting.add(account)
        model.logger.record("scic/bonus_per_step", account.bonus_per_step)
        model.logger.record("scic/extrinsic_per_step", account.extrinsic_per_step)
        model.logger.record("scic/bonus_to_extrinsic", account.bonus_to_extrinsic)
        if account.n_inside or account.n_outside:
            model.logger.record("scic/ci_inside_view", account.ci_inside_view)
            model.logger.record("scic/ci_outside_view", account.ci_outside_view)

    def _insertion_of(self, batch: MultiAgentReplayBufferSamples, model: MADDPG) -> np.ndarray | None:
        """When each sampled transition was written into the buffer, if the buffer records it (one host sync)."""
        assert self.estimator is not None
        if self.estimator.forward_model.context_dim == 0 and self.estimator.action_validation is None:
            return None
        buffer = model.replay_buffer
        if not isinstance(buffer, MultiAgentReplayBuffer):
            return None
        return buffer.insertion_of(batch.indices.cpu().numpy())

    def _heldout(self, inserted: np.ndarray | None) -> th.Tensor | None:
        """Transitions the forward models hold out for validation: whole blocks of the buffer's insertion order."""
        assert self.estimator is not None
        validation = self.estimator.action_validation
        if validation is None or inserted is None:
            return None  # the estimator's own hash of each transition decides
        block = th.as_tensor(inserted // HELDOUT_BLOCK)
        return heldout_groups(block, validation.heldout_fraction).to(self.estimator.device)

    def _behaviour_context(self, inserted: np.ndarray | None, model: MADDPG) -> th.Tensor | None:
        """Age of each transition in the buffer, ``(B, 1)``: 0 for the newest, 1 for the oldest it holds."""
        assert self.estimator is not None
        if self.estimator.forward_model.context_dim == 0:
            return None
        buffer = model.replay_buffer
        if inserted is None or not isinstance(buffer, MultiAgentReplayBuffer):
            raise ValueError(
                f"behaviour_context needs the model's MultiAgentReplayBuffer (it records when each slot was "
                f"written), got {type(buffer).__name__}; pass behaviour_context=False"
            )
        span = max(1, min(buffer.n_added, buffer.buffer_size) - 1)
        age = (buffer.n_added - 1 - inserted) / span
        return th.as_tensor(age, dtype=th.float32, device=self.estimator.device).unsqueeze(1)

    def _train_amortizer(self, obs: th.Tensor, action_pool: th.Tensor | None, model: MADDPG) -> None:
        """Score a subsample with the current estimator, check the network against it, then train on it."""
        assert self.estimator is not None and self.amortizer is not None
        estimator, amortizer = self.estimator, self.amortizer
        obs = obs.to(estimator.device)
        count = min(self.config.amortized_states, obs.shape[0])
        subset = th.randperm(obs.shape[0], generator=self._generator, device=obs.device)[:count]
        scored_obs = obs[subset]
        # Two independent evaluations: how well they agree with each other is the yardstick of the network.
        scores = estimator.influence(scored_obs, action_pool=action_pool)
        other_scores = estimator.influence(scored_obs, action_pool=action_pool)
        # Held out: the network has not seen these scores yet.
        checked = amortizer.check(estimator.forward_model.normalize_obs(scored_obs), scores, other_scores)
        for key, value in checked.items():
            model.logger.record(f"scic/amortized_{key}", value)
        # Their mean is a target with half the Monte-Carlo variance of either.
        amortizer.remember(scored_obs, 0.5 * (scores + other_scores))
        loss = amortizer.train_on_memory(estimator.forward_model.normalize_obs, n_newest=count, generator=self._generator)
        model.logger.record("scic/amortized_loss", loss)

    def _log_influence(self, ci: th.Tensor, model: MADDPG) -> None:
        n = ci.shape[1]
        off_diagonal = ~th.eye(n, dtype=th.bool, device=ci.device)
        significant = (ci > self.config.significance_threshold).float().mean(dim=0)
        # One transfer to the host for every logged number.
        matrix, significant_share = th.stack([ci.mean(dim=0), significant]).cpu().numpy()
        mask = off_diagonal.cpu().numpy()
        model.logger.record("scic/ci_mean", float(matrix[mask].mean()))
        model.logger.record("scic/significant_share", float(significant_share[mask].mean()))
        for i in range(n):
            model.logger.record(f"scic/intrinsic_reward_agent_{i}", float(matrix[i].sum()))
            for j in range(n):
                if i != j:
                    model.logger.record(f"scic/ci_{i}_{j}", float(matrix[i, j]))
