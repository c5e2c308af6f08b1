"""Held-out validation of the forward models' action pathway, which sets each pair's action weight decay.

A plug-in estimate of ``I(S^j_{t+1}; A^i_t | S^i_t)`` reads every dependence of the fitted forward model on
``a^i`` as influence. Fitted for many epochs on a finite replay sample, the models also learn dependences
that hold only on the transitions they were fitted to: on transitions the models have not seen, the recorded
actions then predict no better than shuffled ones. One weight decay for all pairs cannot tell that apart
from a real influence that exists in few states (a predator's action reaching another's view): a value that
removes the first removes the second.

So the decay of each pair is chosen the way a regularisation strength is chosen by cross-validation, only
online: a fixed fraction of transitions (whole episodes or buffer blocks where the host says which, see
:func:`heldout_groups`) is never trained on, and every ``interval`` updates the held-out
likelihood of the recorded actions is compared with that of shuffled ones. A pair whose action pathway
predicts held-out transitions better (mean gain above ``significance`` standard errors, 1 by default) has its
decay lowered, any other pair has it raised, by a constant factor, within ``[base, maximum]``.

Which actions the recorded ones are compared with decides what passes (:attr:`ActionValidationConfig.reference`).
Shuffled actions come from other states. On a policy's data the recorded action is ``pi(s^i) + noise``, so it
carries ``pi(s^i)``, a summary of ``s^i`` that a shuffled action lacks: a model that reads that summary off the
action input predicts held-out transitions better with the recorded action although the action moves nothing,
and the pathway passes. ``"same_state"`` compares with another draw of the behaviour distribution at the same
state, ``pi(s^i)`` plus another transition's exploration noise: the summary is then in both, and only an effect
of the noise part of the action, a causal effect of ``a^i`` at ``s^i``, makes the recorded action predict better.
It needs the behaviour policy's noise-free action of every transition.

It tests whether an action dependence holds on new transitions, not whether it is causal: a dependence
through a common cause (see :attr:`ForwardModelConfig.context_dim`) passes it.
"""

from __future__ import annotations

import dataclasses
import math

import torch as th
from torch import nn

from sb3_scic.common.validation import choice, integer, real
from sb3_scic.influence.config_checks import check_fields
from sb3_scic.influence.forward_model import PairwiseGaussianForwardModel

# Fixed seed of the membership hash: whether a transition is held out depends on its values only, so a
# transition replayed in later batches is always held out or never, and two estimators agree on it.
_MEMBERSHIP_SEED = 20240301
# Multiplicative step of the decay at each validation.
_DECAY_STEP = 1.25
# No validation on fewer held-out transitions than this (the standard error would be meaningless).
_MIN_HELDOUT = 256
#: The actions the validation compares the recorded ones with (:attr:`ActionValidationConfig.reference`).
REFERENCES = ("shuffled", "same_state")


@dataclasses.dataclass(frozen=True)
class ActionValidationConfig:
    """
    Settings of the held-out validation of the forward models' action weight decay.

    :param heldout_fraction: Fraction of transitions the forward models are not fitted to, in ``[0, 1)``: whole
        groups given by the host (``train_step``'s ``heldout``; SCIC holds out blocks of 100 consecutive
        insertions into its buffer), else chosen by a fixed hash of each transition's values, so that a
        replayed transition is always held out or never. ``0`` turns the validation off: every pair keeps the
        fixed :attr:`ForwardModelConfig.weight_decay` and the other fields are unused.
    :param heldout_size: Number of the newest distinct held-out transitions kept for validation.
    :param interval: Number of training steps between validations.
    :param max_decay: Largest action weight decay the validation may set; the smallest is
        :attr:`ForwardModelConfig.weight_decay`.
    :param reference: The actions the recorded ones are compared with. ``"shuffled"``: the actions of other
        held-out transitions. ``"same_state"``: a draw of the behaviour distribution at the transition's own
        state (:func:`same_state_actions`), which needs every transition's behaviour action (the policy's action
        before exploration noise, ``behaviour_actions`` of ``train_step``).
    :param significance: Number of standard errors by which a pair's mean held-out gain must exceed 0 for its
        decay to be lowered. The held-out set is fixed between validations and the gains are heavy-tailed, so a
        set whose mean gain sits above the threshold by chance keeps a pathway that has no effect: with
        same-state draws on one trained Line3 policy's data, 1 kept two of six pairs at the base decay (0.34 nats)
        where 2 raised all six to the maximum (0.008-0.023 nats; the first model of
        ``benchmarks/results/spurious_influence/policy_data_Line3_same_state*.json``, see docs/influence.md).
    """

    heldout_fraction: float = 0.1
    heldout_size: int = 8192
    interval: int = 50
    max_decay: float = 100.0
    reference: str = "shuffled"
    significance: float = 1.0

    def __post_init__(self) -> None:
        check_fields(
            self,
            {
                "heldout_fraction": real(low=0.0, high=1.0, high_open=True),
                "heldout_size": integer(minimum=_MIN_HELDOUT),
                "interval": integer(minimum=1),
                "max_decay": real(low=0.0, low_open=True),
                "reference": choice(REFERENCES),
                "significance": real(low=0.0),
            },
        )

    @property
    def enabled(self) -> bool:
        """Whether any transition is held out (``heldout_fraction > 0``)."""
        return self.heldout_fraction > 0.0


def heldout_groups(group: th.Tensor, fraction: float) -> th.Tensor:
    """
    Which groups of transitions to hold out, a fixed function of their integer ids.

    Transitions of one episode are alike (the same landmarks, nearby positions), so a forward model fitted to
    some of them predicts its held-out neighbours from memory, and an action dependence it memorised then
    looks as if it generalised. Holding out whole groups (episodes, or blocks of a replay buffer's insertion
    order) keeps the validation honest.

    :param group: ``(B,)`` integer group ids (for example ``insertion_index // block``).
    :param fraction: Fraction of groups held out, in ``(0, 1)``.
    :return: ``(B,)`` bool, true for the transitions of held-out groups.
    """
    # Knuth's multiplicative hash spreads consecutive ids uniformly over [0, 2^32).
    hashed = (group.to(th.int64) * 2654435761) % (1 << 32)
    return hashed.to(th.float64) / float(1 << 32) < fraction


def same_state_actions(actions: th.Tensor, behaviour_actions: th.Tensor, generator: th.Generator | None) -> th.Tensor:
    """
    For every transition, another draw of the action distribution it was taken from, at its own state.

    A transition acted by a policy (finite ``behaviour_actions``) gets its behaviour action plus the exploration
    noise of another such transition, ``clip(mu_b + (a_c - mu_c), -1, 1)`` for a random ``c``: the noise is read
    off as ``a - mu``, so any noise process (Gaussian, Ornstein-Uhlenbeck) is drawn from its own empirical
    marginal, and noise that was clipped at the action bounds stays clipped. A transition whose behaviour action
    is NaN was acted by a state-independent distribution (uniform warm-up actions): any other such transition's
    action is a draw at its state.

    :param actions: Recorded actions ``(B, N, action_dim)`` in ``[-1, 1]``.
    :param behaviour_actions: The behaviour policy's actions before noise ``(B, N, action_dim)``; NaN for the
        transitions of a state-independent behaviour (all of a transition's entries, or none).
    :param generator: Generator of the draws.
    :return: ``(B, N, action_dim)`` actions, each agent's noise drawn independently.
    """
    from_policy = behaviour_actions.isfinite().all(dim=-1)  # (B, N)
    noise = th.where(from_policy.unsqueeze(-1), actions - behaviour_actions, actions)
    reference = actions.clone()
    for agent in range(actions.shape[1]):
        for policy_rows in (True, False):
            members = (from_policy[:, agent] == policy_rows).nonzero().squeeze(1)
            if members.numel() == 0:
                continue
            donors = members[th.randperm(members.numel(), generator=generator, device=actions.device)]
            drawn = noise[donors, agent]
            if policy_rows:
                drawn = (behaviour_actions[members, agent] + drawn).clamp(-1.0, 1.0)
            reference[members, agent] = drawn
    return reference


def _first_occurrences(key: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """:return: the distinct values of ``key`` in order of first occurrence, and the indices of those."""
    unique, inverse = th.unique(key, return_inverse=True)
    first = th.full((unique.shape[0],), key.shape[0], dtype=th.long, device=key.device)
    first.scatter_reduce_(0, inverse, th.arange(key.shape[0], device=key.device), reduce="amin")
    first = first.sort().values
    return key[first], first


class HeldoutActionValidation(nn.Module):
    """
    Held-out transitions of the forward models and, from them, the action weight decay of every pair.

    Only ``action_weight_decay`` is part of ``state_dict()``; the held-out transitions (the newest
    ``heldout_size`` seen) are not saved and refill after loading.

    :param n_pairs: Number of ordered agent pairs ``M``.
    :param transition_dim: Number of values of one transition (observations, actions and next
        observations of all agents), the input of the membership hash.
    :param config: The settings; ``heldout_fraction`` must be positive.
    :param base_decay: Smallest decay, the one every pair starts with (the forward models'
        ``weight_decay``), in ``(0, config.max_decay]``.
    """

    action_weight_decay: th.Tensor
    membership_projection: th.Tensor

    def __init__(self, n_pairs: int, transition_dim: int, config: ActionValidationConfig, base_decay: float) -> None:
        super().__init__()
        if not config.enabled:
            raise ValueError("held-out validation needs ActionValidationConfig.heldout_fraction > 0, got 0")
        if not 0.0 < base_decay <= config.max_decay:  # also rejects NaN
            raise ValueError(
                "held-out validation needs 0 < ForwardModelConfig.weight_decay (forward_model_weight_decay) <= "
                f"ActionValidationConfig.max_decay (max_forward_model_weight_decay), got {base_decay} and "
                f"{config.max_decay} (heldout_fraction=0 gives one fixed decay, 0 included)"
            )
        self.config = config
        self.base_decay = base_decay
        generator = th.Generator().manual_seed(_MEMBERSHIP_SEED)
        projection = th.randn(transition_dim, generator=generator, dtype=th.float64)
        self.register_buffer("membership_projection", projection, persistent=False)
        self.register_buffer("action_weight_decay", th.full((n_pairs,), float(base_decay)))
        self.heldout: tuple[th.Tensor, ...] | None = None
        self.n_steps = 0
        self.last_gain: th.Tensor | None = None

    @property
    def heldout_fraction(self) -> float:
        """Fraction of transitions held out (:attr:`ActionValidationConfig.heldout_fraction`)."""
        return self.config.heldout_fraction

    def extra_repr(self) -> str:
        return (
            f"heldout_fraction={self.config.heldout_fraction}, heldout_size={self.config.heldout_size}, "
            f"interval={self.config.interval}, decay=[{self.base_decay}, {self.config.max_decay}]"
        )

    def membership_key(self, obs: th.Tensor, actions: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """
        :param obs: Observations ``(B, N, obs_dim)``.
        :param actions: Actions ``(B, N, action_dim)``.
        :param next_obs: Next observations ``(B, N, obs_dim)``.
        :return: ``(B,)`` float64 in ``[0, 1)``, a fixed function of each transition's values; a transition is
            held out when its key is below ``heldout_fraction``.
        """
        values = th.cat([obs.flatten(1), actions.flatten(1), next_obs.flatten(1)], dim=1).to(th.float64)
        # The fractional part of a scaled random projection is close to uniform for continuous data.
        return th.frac((values @ self.membership_projection).abs() * 1000.0)

    def is_heldout(self, obs: th.Tensor, actions: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """:return: ``(B,)`` bool, true for the transitions that are held out (see :meth:`membership_key`)."""
        return self.membership_key(obs, actions, next_obs) < self.config.heldout_fraction

    @property
    def needs_behaviour_actions(self) -> bool:
        """Whether the validation draws same-state actions, hence needs the transitions' behaviour actions."""
        return self.config.reference == "same_state"

    def hold_out(
        self,
        obs: th.Tensor,
        actions: th.Tensor,
        next_obs: th.Tensor,
        context: th.Tensor,
        heldout: th.Tensor | None,
        behaviour_actions: th.Tensor | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """
        Keep a batch's held-out transitions (:meth:`add`) and return the others, the ones to fit.

        :param obs: Observations ``(B, N, obs_dim)``.
        :param actions: Actions ``(B, N, action_dim)``.
        :param next_obs: Next observations ``(B, N, obs_dim)``.
        :param context: Per-transition context ``(B, context_dim)``.
        :param heldout: ``(B,)`` bool, which transitions the host holds out; ``None``: the membership hash decides.
        :param behaviour_actions: The behaviour policy's actions before noise ``(B, N, action_dim)`` (see
            :func:`same_state_actions`); required when :attr:`needs_behaviour_actions`, else unused.
        :return: ``obs``, ``actions``, ``next_obs`` and ``context`` of the transitions not held out.
        """
        if self.needs_behaviour_actions and behaviour_actions is None:
            raise ValueError(
                "ActionValidationConfig.reference='same_state' needs behaviour_actions (the behaviour policy's "
                "actions before exploration noise) for every training batch; a MADDPG replay buffer keeps them "
                "with replay_buffer_kwargs=dict(store_behaviour_actions=True)"
            )
        if heldout is None:
            key = self.membership_key(obs, actions, next_obs)
            heldout = key < self.config.heldout_fraction
            key = key[heldout]
        else:  # the key then only identifies the held-out transitions (no duplicates kept)
            key = self.membership_key(obs[heldout], actions[heldout], next_obs[heldout])
        kept_transitions = [obs[heldout], actions[heldout], next_obs[heldout], context[heldout]]
        if self.needs_behaviour_actions:
            assert behaviour_actions is not None
            kept_transitions.append(behaviour_actions[heldout])
        self.add(key, *kept_transitions)
        kept = ~heldout
        return obs[kept], actions[kept], next_obs[kept], context[kept]

    def add(self, key: th.Tensor, *transitions: th.Tensor) -> None:
        """
        Keep held-out transitions not kept yet, dropping the oldest beyond ``heldout_size``.

        A replay buffer hands the same transition over many times; kept twice, it would count as two
        independent samples and understate the standard error of the validation.

        :param key: ``(B,)`` membership keys of the transitions (:meth:`membership_key`), which identify them.
        :param transitions: Tensors with the same first dimension ``B`` (observations, actions, next
            observations, context and, for ``reference="same_state"``, behaviour actions).
        """
        if self.heldout is not None:
            new = ~th.isin(key, self.heldout[0].to(key.device))
            key, transitions = key[new], tuple(x[new] for x in transitions)
        # Within the batch too: the first of each repeated key.
        key, first = _first_occurrences(key)
        transitions = tuple(x[first] for x in transitions)
        if key.shape[0] == 0:
            return
        if self.heldout is None:
            self.heldout = tuple(x[-self.config.heldout_size :] for x in (key, *transitions))
        else:
            self.heldout = tuple(
                th.cat([kept.to(x.device), x])[-self.config.heldout_size :]
                for kept, x in zip(self.heldout, (key, *transitions), strict=True)
            )

    @th.no_grad()
    def step(self, forward_model: PairwiseGaussianForwardModel, generator: th.Generator | None) -> bool:
        """
        Count one training step and, every ``interval`` steps, validate and move every pair's decay.

        :param forward_model: The forward models being fitted.
        :param generator: Generator of the reference actions.
        :return: Whether a validation took place.
        """
        self.n_steps += 1
        if self.n_steps % self.config.interval != 0 or self.heldout is None or self.heldout[0].shape[0] < _MIN_HELDOUT:
            return False
        obs, actions, next_obs, context, *behaviour = (x.to(self.action_weight_decay.device) for x in self.heldout[1:])
        if self.needs_behaviour_actions:
            reference = same_state_actions(actions, behaviour[0], generator)
        else:
            reference = actions[th.randperm(obs.shape[0], generator=generator, device=obs.device)]
        recorded = forward_model.transition_negative_log_likelihood(obs, actions, next_obs, context)
        alternative = forward_model.transition_negative_log_likelihood(obs, reference, next_obs, context)
        gain = alternative - recorded  # (M, B): how much better the recorded action predicts
        mean = gain.mean(dim=1)
        standard_error = gain.std(dim=1) / math.sqrt(gain.shape[1])
        generalizes = mean > self.config.significance * standard_error
        decay = th.where(generalizes, self.action_weight_decay / _DECAY_STEP, self.action_weight_decay * _DECAY_STEP)
        self.action_weight_decay.copy_(decay.clamp(self.base_decay, self.config.max_decay))
        self.last_gain = mean
        return True
