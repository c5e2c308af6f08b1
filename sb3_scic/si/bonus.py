"""Social influence (SI) as a per-agent bonus: Jaques et al., ICML 2019, the model-of-other-agents variant.

"Social Influence as Intrinsic Motivation for Multi-Agent Deep Reinforcement Learning",
https://arxiv.org/abs/1810.08647. Agent i is rewarded for how much its action changes what the other agents
do next:

    c^i_t = sum_{j != i} KL( p(a^j_{t+1} | s_t, a_t) || (1/K) sum_k p(a^j_{t+1} | s_t, a_t with a^i_t := a~_k) )

with counterfactual actions ``a~_k`` drawn from agent i's own action distribution at ``o^i_t`` and every
other agent's action kept at its stored value. ``p`` is the model of other agents (MOA): one network that
reads the global state (all observations) and the joint action and predicts every agent's next action,
a diagonal Gaussian for Box actions and a categorical for discrete ones, trained by maximum likelihood
on replay transitions.

Adaptations to MADDPG (documented in the README):

- Centralised training gives the MOA the true state and joint action, so no inference of the others'
  policies from one agent's view is needed (the paper's "centralised controller" setting, Section 4.1).
- MADDPG's Box actors are deterministic, so "agent i's action distribution" is its exploration
  distribution: ``clip(mu_i(o^i) + N(0, sigma_i^2), -1, 1)`` with the host's Gaussian exploration noise.
  Discrete actors sample from ``softmax(logits / temperature)``, which is what they explore with.
- Jaques et al. enumerate all counterfactual discrete actions weighted by the policy; with continuous
  actions the sum over the policy is a Monte-Carlo average over K samples.
- The KL from a Gaussian to a Gaussian mixture has no closed form: :func:`gaussian_to_mixture_kl` uses the
  same Durrieu et al. (2012) approximation as :mod:`sb3_scic.influence.gaussian_kl` (tested to agree with
  it); the categorical KL is exact.
"""

from __future__ import annotations

import inspect
import math
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th
from stable_baselines3.common.noise import NormalActionNoise, VectorizedActionNoise
from torch import nn
from torch.nn import functional as F

from sb3_scic.common.batched_mlp import make_activation
from sb3_scic.common.validation import Check, check_arguments, choice, integer, mapping, optional, real
from sb3_scic.influence import durrieu_mixture_kl, gaussian_log_self_overlap, logsumexp
from sb3_scic.influence.amortized import AmortizedInfluence
from sb3_scic.maddpg.buffers import MultiAgentReplayBuffer, MultiAgentReplayBufferSamples
from sb3_scic.maddpg.intrinsic_hook import IntrinsicRewardHook

if TYPE_CHECKING:
    from sb3_scic.maddpg.maddpg import MADDPG

# Bounds of the MOA's predicted log-variance: the stored next actions carry the exploration noise
# (std 0.1 by default, log-variance -4.6), so the floor sits well below it.
LOG_VAR_BOUNDS = (-10.0, 2.0)

#: How the sampled batch is scored: every transition with the full Monte-Carlo estimate (``"exact"``), or
#: through the amortised network trained on a fresh Monte-Carlo subsample at every update (``"amortized"``).
SCORING_MODES = ("amortized", "exact")

#: The keyword arguments of :class:`AmortizedInfluence` that ``amortized_kwargs`` may set; the team's sizes,
#: the device and the shared input come from the host.
AMORTIZER_OPTIONS: tuple[str, ...] = tuple(
    name
    for name in inspect.signature(AmortizedInfluence).parameters
    if name not in ("n_agents", "obs_dim", "input_dim", "device", "shared_input")
)

#: SI's settings of :class:`AmortizedInfluence` where they differ from its defaults (SCIC's), each replaced by
#: ``amortized_kwargs``'s value where it has one. SI's influence is a function of the whole state and joint
#: action and follows the actors and the MOA, which both move at every update: on PredatorPrey3 at the paper's
#: schedule, SCIC's settings (networks of (64, 64), 2 steps per update on a memory of 512 states, 12 scored
#: states) stayed below a correlation of 0.8 with fresh exact bonuses over the first 200 updates. A wider
#: network on a memory of the latest 64 updates' states, reading the sigma-point score among its inputs
#: (:meth:`SocialInfluenceReward.amortizer_inputs`), follows them at 0.99 with 4 steps per update
#: (``benchmarks/results/si_amortized_throughput.json``); 8 steps reach 0.995 (``si_amortized_train_steps.json``)
#: for twice the network's training time.
SI_AMORTIZER_DEFAULTS: dict[str, Any] = {
    "net_arch": (128, 128),
    "memory_size": 4096,
    "train_steps": 4,
    "learning_rate": 2e-3,
}


def gaussian_to_mixture_kl(mean: th.Tensor, var: th.Tensor, mix_mean: th.Tensor, mix_var: th.Tensor) -> th.Tensor:
    """
    ``KL(N(mean, var) || (1/K) sum_k N(mix_mean_k, mix_var_k))`` for diagonal Gaussians.

    The mean of the variational upper bound and the product-of-Gaussians lower bound of Durrieu, Thiran and
    Kelly (2012), the estimate :func:`sb3_scic.influence.gaussian_mixture_mutual_information` averages over
    components (see that module for why the mean of the bounds rather than either one). With ``f`` the single
    Gaussian the entropy terms cancel and

        0.5 * (log z_ff - log (1/K) sum_k exp(-KL(f || g_k)) - log (1/K) sum_k N(mu_f; mu_k, Sigma_f + Sigma_k))

    :param mean: ``(..., D)``
    :param var: ``(..., D)``, positive
    :param mix_mean: ``(..., K, D)``
    :param mix_var: ``(..., K, D)``, positive
    :return: ``(...)``, not clipped (the approximation can fall slightly below 0 where the truth is 0)
    """
    mean, var = mean.unsqueeze(-2), var.unsqueeze(-2)
    diff_sq = (mean - mix_mean).square()
    kl = 0.5 * (mix_var.log() - var.log() + (var + diff_sq) / mix_var - 1.0).sum(dim=-1)
    var_sum = var + mix_var
    log_overlap = -0.5 * ((diff_sq / var_sum) + var_sum.log() + math.log(2.0 * math.pi)).sum(dim=-1)
    return durrieu_mixture_kl(gaussian_log_self_overlap(var.squeeze(-2)), kl, log_overlap)


def categorical_to_mixture_kl(log_probs: th.Tensor, mix_log_probs: th.Tensor) -> th.Tensor:
    """
    Exact ``KL(p || (1/K) sum_k q_k)`` for categorical distributions given as log-probabilities.

    :param log_probs: ``(..., C)``
    :param mix_log_probs: ``(..., K, C)``
    :return: ``(...)``
    """
    log_mixture = logsumexp(mix_log_probs, dim=-2) - math.log(mix_log_probs.shape[-2])
    return (log_probs.exp() * (log_probs - log_mixture)).sum(dim=-1).clamp(min=0.0)


def next_actions_in_episode(buffer: MultiAgentReplayBuffer, flat_indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    The action stored at the following slot of the same episode, for every flat slot ``pos * n_envs + env``.

    A transition has a next action only if it did not end its episode (termination or truncation, both
    stored in ``buffer.dones``) and the following slot (modulo the ring) was written by the very next
    ``add`` call: a slot not yet written, or one the ring has overwritten since, belongs to another
    episode or to none.

    :param buffer: the replay buffer
    :param flat_indices: ``(B,)`` flat slots, as in :attr:`MultiAgentReplayBufferSamples.indices`
    :return: the next actions ``(B, *stored action shape)`` (garbage where invalid) and the ``(B,)`` validity mask
    """
    flat_indices = np.asarray(flat_indices)
    pos, env = flat_indices // buffer.n_envs, flat_indices % buffer.n_envs
    next_pos = (pos + 1) % buffer.buffer_size
    written_next = buffer.insertion_index[next_pos] == buffer.insertion_index[pos] + 1
    valid = written_next & (buffer.insertion_index[pos] >= 0) & (buffer.dones[pos, env] == 0)
    return buffer.actions[next_pos, env], valid


class NextActionModel(nn.Module):
    """
    The model of other agents: ``p(a^j_{t+1} | s_t, a_t)`` for every agent j from one MLP.

    :param n_agents: number of agents N
    :param obs_dim: per-agent observation size (the state is the N observations concatenated)
    :param action_dim: per-agent action size (the number of choices for discrete actions)
    :param discrete: categorical outputs (logits) instead of diagonal Gaussians
    :param net_arch: hidden layer sizes
    """

    def __init__(
        self, n_agents: int, obs_dim: int, action_dim: int, discrete: bool, net_arch: tuple[int, ...] = (64, 64)
    ) -> None:
        super().__init__()
        self.n_agents, self.action_dim, self.discrete = n_agents, action_dim, discrete
        layers: list[nn.Module] = []
        size = n_agents * (obs_dim + action_dim)
        for hidden in net_arch:
            # In place: each ReLU acts on a fresh Linear output (or counterfactual sum) that nothing else reads,
            # and at B x K = 65,536 rows per agent the allocation it saves is a fifth of the scoring's time.
            layers += [nn.Linear(size, hidden), make_activation(nn.ReLU)]
            size = hidden
        per_agent = action_dim if discrete else 2 * action_dim
        layers.append(nn.Linear(size, n_agents * per_agent))
        self.net = nn.Sequential(*layers)

    def forward(self, obs: th.Tensor, joint_actions: th.Tensor) -> tuple[th.Tensor, th.Tensor | None]:
        """
        :param obs: ``(..., N, obs_dim)``
        :param joint_actions: ``(..., N, action_dim)`` (one-hot for discrete actions)
        :return: log-probabilities ``(..., N, C)`` and ``None`` (discrete), or means and variances ``(..., N, A)``
        """
        x = th.cat([obs.flatten(start_dim=-2), joint_actions.flatten(start_dim=-2)], dim=-1)
        return self._distribution(self.net(x))

    def forward_counterfactual(
        self, obs: th.Tensor, joint_actions: th.Tensor, agent: int, counterfactuals: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """
        :meth:`forward` with ``agent``'s action replaced by each of K counterfactuals, the others kept.

        The same function as calling :meth:`forward` on the K modified joint actions, computed without
        repeating the state: the first layer is linear, so its pre-activation is the factual one plus the
        change in ``agent``'s input block, ``W_agent (a~ - a_agent)``.

        :param obs: ``(B, N, obs_dim)``
        :param joint_actions: ``(B, N, action_dim)``
        :param agent: the agent whose action is replaced
        :param counterfactuals: ``(B, K, action_dim)``
        :return: as :meth:`forward`, shaped ``(B, K, N, ...)``
        """
        first = self.net[0]
        assert isinstance(first, nn.Linear)
        x = th.cat([obs.flatten(start_dim=-2), joint_actions.flatten(start_dim=-2)], dim=-1)
        offset = obs.shape[-2] * obs.shape[-1] + agent * self.action_dim
        weight = first.weight[:, offset : offset + self.action_dim]  # (H, A)
        change = (counterfactuals - joint_actions[:, agent].unsqueeze(1)) @ weight.T  # (B, K, H)
        return self._distribution(self.net[1:](first(x).unsqueeze(1) + change))

    def forward_counterfactual_all(
        self, obs: th.Tensor, joint_actions: th.Tensor, counterfactuals: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """
        :meth:`forward_counterfactual` for every agent in one pass: agent i's action replaced by each of its K
        counterfactuals, the others kept.

        :param obs: ``(B, N, obs_dim)``
        :param joint_actions: ``(B, N, action_dim)``
        :param counterfactuals: ``(B, N, K, action_dim)``, agent i's in ``[:, i]``
        :return: as :meth:`forward`, shaped ``(B, N_i, K, N_j, ...)``
        """
        first = self.net[0]
        assert isinstance(first, nn.Linear)
        n = joint_actions.shape[1]
        start = obs.shape[-2] * obs.shape[-1]
        weight = first.weight[:, start : start + n * self.action_dim].unflatten(1, (n, self.action_dim))  # (H, N, A)
        change = th.einsum("bika,hia->bikh", counterfactuals - joint_actions.unsqueeze(2), weight)
        x = th.cat([obs.flatten(start_dim=-2), joint_actions.flatten(start_dim=-2)], dim=-1)
        return self._distribution(self.net[1:](first(x)[:, None, None] + change))

    def _distribution(self, out: th.Tensor) -> tuple[th.Tensor, th.Tensor | None]:
        out = out.unflatten(-1, (self.n_agents, -1))
        if self.discrete:
            return F.log_softmax(out, dim=-1), None
        mean, log_var = out.chunk(2, dim=-1)
        return th.tanh(mean), log_var.clamp(*LOG_VAR_BOUNDS).exp()

    def log_likelihood(self, obs: th.Tensor, joint_actions: th.Tensor, next_actions: th.Tensor) -> th.Tensor:
        """
        ``log p(a_{t+1} | s_t, a_t)`` per agent.

        :param next_actions: ``(B, N, A)`` in [-1, 1], or ``(B, N)`` indices
        :return: ``(B, N)``
        """
        first, var = self(obs, joint_actions)
        if var is None:
            return first.gather(-1, next_actions.long().unsqueeze(-1)).squeeze(-1)
        return -0.5 * ((next_actions - first).square() / var + var.log() + math.log(2.0 * math.pi)).sum(dim=-1)


# The arguments of SocialInfluenceReward, each checked before any network is built.
_ARGUMENT_CHECKS: dict[str, Check] = {
    "alpha": real(low=0.0),
    "n_samples": integer(minimum=1),
    "learning_rate": real(low=0.0, low_open=True),
    "model_updates_per_step": integer(minimum=0),
    "bonus_warmup_steps": integer(minimum=0),
    "seed": optional(integer()),
    "scoring": choice(SCORING_MODES),
    # A check correlates the network with the scores over states and ordered pairs: two states at least.
    "amortized_states": integer(minimum=2),
    "amortized_lead_steps": integer(minimum=0),
    "amortized_kwargs": optional(mapping()),
}

#: The checks of the arguments that :class:`sb3_scic.SIMADDPG` takes under the same name or with a ``moa_``
#: prefix, keyed by SIMADDPG's names (the zoo runs them on YAML values, also when ``-i`` skips the constructor).
SIMADDPG_ARGUMENT_CHECKS: dict[str, Check] = {
    # seed is MADDPG's own argument, checked by MADDPG; the MOA's two are renamed.
    **{
        name: check
        for name, check in _ARGUMENT_CHECKS.items()
        if name not in ("learning_rate", "model_updates_per_step", "seed")
    },
    "moa_learning_rate": _ARGUMENT_CHECKS["learning_rate"],
    "moa_updates_per_step": _ARGUMENT_CHECKS["model_updates_per_step"],
}


def check_amortized_kwargs(amortized_kwargs: dict[str, Any] | None) -> None:
    """
    Refuse keys of ``amortized_kwargs`` that :class:`AmortizedInfluence` does not take or that SI sets itself.

    :param amortized_kwargs: the argument (``None``: nothing given)
    :raises ValueError: naming ``amortized_kwargs`` and the keys
    """
    unknown = sorted(set(amortized_kwargs or {}) - set(AMORTIZER_OPTIONS))
    if unknown:
        raise ValueError(
            f"amortized_kwargs got unknown or reserved key(s) {unknown}; the options of AmortizedInfluence it may "
            f"set are {list(AMORTIZER_OPTIONS)} (SI sets n_agents, obs_dim, input_dim and device from the team)"
        )


class SocialInfluenceReward(IntrinsicRewardHook):
    """
    Social influence (Jaques et al. 2019, MOA variant) as a per-agent bonus for MADDPG.

    On every gradient step of the host the MOA is trained on the batch's transitions that have a next action
    in the same episode (:func:`next_actions_in_episode`), and agent i's reward becomes
    ``r^i + alpha * c^i`` with ``c^i`` from :meth:`influence`.

    ``c^{ij}_t`` is a function of the state and the sampled joint action ``(s_t, a_t)`` (the MOA reads both, the
    counterfactuals are drawn at ``o^i_t``), with the MOA and the actors as they are at the update. With
    ``scoring="amortized"`` a regression network (:class:`sb3_scic.influence.amortized.AmortizedInfluence`, the
    one SCIC uses, with ``shared_input``: one network with ``N - 1`` outputs per source agent) reads ``(s_t, a_t)``,
    the offset of every stored action from the centre of its agent's current counterfactual distribution and,
    for Box actions, a sigma-point quadrature of the score (:meth:`amortizer_inputs`), and predicts ``c^{ij}_t``
    for every ordered pair. At every update from
    ``bonus_warmup_steps - amortized_lead_steps`` environment steps on, ``amortized_states`` transitions of the
    batch are scored exactly twice, each time with its own draw of the K counterfactual actions (the exact
    score is a Monte-Carlo average over those draws, deterministic given the MOA, the actors and the draw, so
    two draws are two independent evaluations and their disagreement is the estimate's own noise). The network
    is checked against both before it is trained on them: its correlation with them (over states and ordered
    pairs, averaged over the two) must reach the two evaluations' correlation with each other minus
    ``correlation_margin``, and its mean prediction must be within ``mean_tolerance`` of their mean (plus
    the gap between their means), both averaged over recent checks (:attr:`AmortizedInfluence.validated`).
    With K = 64 the two evaluations agree almost perfectly (correlation above 0.999 on Predator-Prey), so the
    yardstick is then an absolute bar, a correlation of about 0.95 and the mean within 10 %; with few
    counterfactuals it loosens as the exact score itself gets noisier.
    The draws of the subsample, of the two evaluations and of the network's training come from a stream of
    their own, so an amortised hook that is never validated gives the bonus of ``scoring="exact"`` bit for bit.
    While validated, the bonus of the whole batch is the network's prediction; otherwise every transition is
    scored exactly. ``"exact"`` (the default) scores every transition at every update and trains no network.

    :param alpha: weight of the bonus (0.01, as SCIC's alpha in the SCIC paper)
    :param n_samples: counterfactual actions K per agent and state (64, SCIC's K)
    :param net_arch: hidden layers of the MOA
    :param learning_rate: Adam learning rate of the MOA (the host's 1e-3)
    :param model_updates_per_step: MOA training steps per gradient step of the host
    :param bonus_warmup_steps: environment steps before the bonus is added (the MOA trains meanwhile)
    :param seed: seed of the MOA's initialisation and of the counterfactual draws (defaults to the host's)
    :param scoring: ``"exact"`` or ``"amortized"`` (see above)
    :param amortized_states: transitions of each batch scored exactly (twice) for the amortised network
    :param amortized_lead_steps: the amortised network is checked and trained from this many environment steps
        before the bonus starts (``bonus_warmup_steps`` counts environment steps, so this does too), so that it
        can be validated by then
    :param amortized_kwargs: further keyword arguments of :class:`AmortizedInfluence` (``net_arch``,
        ``learning_rate``, ``memory_size``, ``batch_size``, ``train_steps``, ``correlation_margin``,
        ``mean_tolerance``, ``check_rate``, ``min_checks``); unless given there, ``net_arch``, ``memory_size``,
        ``train_steps`` and ``learning_rate`` are those of :data:`SI_AMORTIZER_DEFAULTS`
    """

    def __init__(
        self,
        alpha: float = 0.01,
        n_samples: int = 64,
        net_arch: tuple[int, ...] | list[int] = (64, 64),
        learning_rate: float = 1e-3,
        model_updates_per_step: int = 1,
        bonus_warmup_steps: int = 0,
        seed: int | None = None,
        scoring: str = "exact",
        amortized_states: int = 64,
        amortized_lead_steps: int = 6250,
        amortized_kwargs: dict[str, Any] | None = None,
    ) -> None:
        check_arguments(_ARGUMENT_CHECKS, locals())
        if isinstance(net_arch, (str, bytes)) or not isinstance(net_arch, (tuple, list)) or not net_arch:
            raise ValueError(f"net_arch must be a non-empty list of positive layer sizes, got {net_arch!r}")
        for k, size in enumerate(net_arch):
            integer(minimum=1)(f"net_arch[{k}]", size)
        check_amortized_kwargs(amortized_kwargs)
        self.alpha = alpha
        self.n_samples = n_samples
        self.net_arch = tuple(int(h) for h in net_arch)
        self.learning_rate = learning_rate
        self.model_updates_per_step = model_updates_per_step
        self.bonus_warmup_steps = bonus_warmup_steps
        self.seed = seed
        self.scoring = scoring
        self.amortized_states = amortized_states
        self.amortized_lead_steps = amortized_lead_steps
        self.amortized_kwargs = dict(amortized_kwargs or {})
        self.next_action_model: NextActionModel | None = None
        self.optimizer: th.optim.Optimizer | None = None
        self.generator: th.Generator | None = None
        self.amortizer: AmortizedInfluence | None = None
        # The amortised network's own stream (subsample, its two evaluations' counterfactuals, its training
        # draws), so that the exact path's counterfactual draws are those of scoring="exact".
        self.amortizer_generator: th.Generator | None = None
        #: How the latest bonus was scored under ``scoring="amortized"``: ``"amortized"`` (the validated network)
        #: or ``"exact"`` (every transition); ``None`` under ``scoring="exact"``, which has the one path only.
        self.last_scoring: str | None = None

    def attach(self, model: MADDPG) -> None:
        spec = model.spec
        if self.next_action_model is not None:
            built = self.next_action_model
            if (built.n_agents, built.action_dim, built.discrete) != (spec.n_agents, spec.action_dim, spec.discrete):
                raise ValueError("the SI model of other agents was built for another team; use a new SocialInfluenceReward")
            return
        seed = self.seed if self.seed is not None else model.seed
        # A private random stream, so that the host's own draws (and with alpha = 0 its whole training)
        # are those of plain MADDPG.
        with th.random.fork_rng(devices=[]):
            if seed is not None:
                th.manual_seed(seed)
            self.next_action_model = NextActionModel(
                spec.n_agents, spec.obs_dim, spec.action_dim, spec.discrete, self.net_arch
            ).to(model.device)
        self.optimizer = th.optim.Adam(self.next_action_model.parameters(), lr=self.learning_rate)
        self.generator = th.Generator(device=model.device)
        if seed is not None:
            self.generator.manual_seed(seed)
        else:
            self.generator.seed()
        if self.scoring == "amortized":
            self.amortizer = self.build_amortizer(model, seed)
            self.amortizer_generator = th.Generator(device=model.device)
            if seed is not None:
                self.amortizer_generator.manual_seed(seed + 2)
            else:
                self.amortizer_generator.seed()

    def build_amortizer(self, model: MADDPG, seed: int | None) -> AmortizedInfluence:
        """
        Create the amortised influence network for the model's team (``scoring="amortized"``).

        :param model: the host (team sizes, device)
        :param seed: the hook's seed; the network is initialised from ``seed + 1`` (so that its initialisation
            differs from the MOA's) without touching the global random stream
        """
        spec = model.spec
        input_dim = spec.n_agents * (spec.obs_dim + 2 * spec.action_dim)
        if not spec.discrete:
            input_dim += spec.n_agents * (spec.n_agents - 1)  # the sigma-point influence of every ordered pair
        with th.random.fork_rng(devices=[]):
            if seed is not None:
                th.manual_seed(seed + 1)
            return AmortizedInfluence(
                spec.n_agents,
                input_dim,
                input_dim,
                device=model.device,
                shared_input=True,
                **{**SI_AMORTIZER_DEFAULTS, **self.amortized_kwargs},
            )

    def amortizer_active(self, model: MADDPG) -> bool:
        """
        Whether the amortised network is checked and trained at this update (its lead before the bonus, and after).

        :param model: the host (its environment step count)
        """
        start = self.bonus_warmup_steps - self.amortized_lead_steps
        return self.alpha > 0 and self.amortizer is not None and model.num_timesteps >= start

    def amortizer_inputs(self, obs: th.Tensor, actions: th.Tensor, model: MADDPG) -> th.Tensor:
        """
        The amortised network's input: one row per transition, read for every source agent.

        ``c^{ij}_t`` reads the whole ``(s_t, a_t)`` (the MOA's input), and the counterfactuals are centred on the
        current actor's action at ``o^i_t``: the stored action of a replayed transition was taken by an older
        policy (or at random), and how far it lies from that centre sets much of the KL (their squared distance
        and agent i's exact bonus correlated at 0.56 to 0.83 on PredatorPrey3). The actors change at every update, so
        the row holds that offset, ``a^i_t - mu_i(o^i_t)`` for every agent (discrete actions: the one-hot choice
        minus the sampling probabilities), rather than leaving the network to track the actors. The MOA reads
        its input unnormalised, and so does the network.

        :param obs: ``(B, N, obs_dim)``
        :param actions: ``(B, N, action_dim)`` in the critic's format
        :param model: the host (current actors)
        :return: ``(B, N * (obs_dim + 2 * action_dim))``, and for Box actions ``N (N - 1)`` further columns, the
            ``log1p`` of :meth:`sigma_point_influence` for every ordered pair (row-major, ``j != i``): a cheap
            approximation of the target that follows the MOA and the actors as they train
        """
        policy = model.policy
        with th.no_grad():
            centre = policy.actor(obs)
            if model.spec.discrete:
                centre = F.softmax(centre / policy.gumbel_temperature, dim=-1)
        offset = actions - centre
        columns = [obs.flatten(start_dim=1), actions.flatten(start_dim=1), offset.flatten(start_dim=1)]
        if not model.spec.discrete:
            n = model.spec.n_agents
            off_diagonal = ~th.eye(n, dtype=th.bool, device=obs.device)
            columns.append(th.log1p(self.sigma_point_influence(obs, actions, model, centre)[:, off_diagonal]))
        return th.cat(columns, dim=-1)

    # --- the hook ------------------------------------------------------------------------------------

    def reward_bonus(self, replay_data: MultiAgentReplayBufferSamples, model: MADDPG) -> th.Tensor | None:
        assert self.next_action_model is not None, "attach() the hook to a model first"
        actions = model.policy.critic_actions(replay_data.actions)
        for _ in range(self.model_updates_per_step):
            nll = self.train_step(replay_data, actions, model)
            if nll is not None:
                model.logger.record("si/moa_nll", nll)
        if self.scoring == "amortized" and self.amortizer_active(model):
            self._train_amortizer(replay_data.observations, actions, model)
        if model.num_timesteps < self.bonus_warmup_steps or self.alpha == 0:
            return None
        amortized = False
        if self.scoring == "amortized":
            assert self.amortizer is not None
            amortized = self.amortizer.validated
            model.logger.record("si/amortized_bonus", float(amortized))
            self.last_scoring = "amortized" if amortized else "exact"
        with th.no_grad():
            if amortized:
                assert self.amortizer is not None
                influence = self.amortizer(self.amortizer_inputs(replay_data.observations, actions, model))
            else:
                influence = self.influence(replay_data.observations, actions, model)
        matrix = influence.mean(dim=0).cpu().numpy()
        model.logger.record("si/influence_mean", float(matrix.sum(axis=1).mean()))
        for i in range(matrix.shape[0]):
            model.logger.record(f"si/intrinsic_reward_agent_{i}", float(matrix[i].sum()))
        return self.alpha * influence.sum(dim=2)

    def train_step(self, replay_data: MultiAgentReplayBufferSamples, actions: th.Tensor, model: MADDPG) -> float | None:
        """
        One maximum-likelihood step of the MOA on the batch's transitions that have a next action.

        :param replay_data: the sampled batch
        :param actions: its actions in the critic's format (one-hot for discrete)
        :param model: the host (its replay buffer holds the next actions)
        :return: the mean negative log-likelihood per agent, or ``None`` when no transition had a next action
        """
        assert self.next_action_model is not None and self.optimizer is not None
        buffer = model.replay_buffer
        next_actions, valid = next_actions_in_episode(buffer, replay_data.indices.cpu().numpy())
        if not valid.any():
            return None
        n = model.spec.n_agents
        targets = buffer.to_torch(next_actions[valid]).reshape(int(valid.sum()), n, -1)
        if model.spec.discrete:
            targets = targets.squeeze(-1)
        mask = th.as_tensor(valid, device=actions.device)
        loss = -self.next_action_model.log_likelihood(replay_data.observations[mask], actions[mask], targets).mean()
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return float(loss.detach()) / n

    def _train_amortizer(self, obs: th.Tensor, actions: th.Tensor, model: MADDPG) -> None:
        """
        Score a subsample exactly twice, check the amortised network against it, then train the network on it.

        :param obs: the batch's observations ``(B, N, obs_dim)``
        :param actions: its joint actions in the critic's format
        :param model: the host (current actors and exploration noise, logger)
        """
        assert self.amortizer is not None and self.amortizer_generator is not None
        amortizer, generator = self.amortizer, self.amortizer_generator
        count = min(self.amortized_states, obs.shape[0])
        subset = th.randperm(obs.shape[0], generator=generator, device=obs.device)[:count]
        scored_obs, scored_actions = obs[subset], actions[subset]
        with th.no_grad():
            # Two independent draws of the counterfactuals: how well the two scores agree with each other is
            # the yardstick of the network.
            scores, other_scores = (
                self.influence(
                    scored_obs,
                    scored_actions,
                    model,
                    counterfactuals=self.counterfactual_actions(scored_obs, model, generator=generator),
                )
                for _ in range(2)
            )
        inputs = self.amortizer_inputs(scored_obs, scored_actions, model)
        # Held out: the network has not been trained on these scores yet.
        for key, value in amortizer.check(inputs, scores, other_scores).items():
            model.logger.record(f"si/amortized_{key}", value)
        # Their mean is a target with half the Monte-Carlo variance of either.
        amortizer.remember(inputs, 0.5 * (scores + other_scores))
        loss = amortizer.train_on_memory(_unchanged, n_newest=count, generator=generator)
        model.logger.record("si/amortized_loss", loss)

    def counterfactual_actions(self, obs: th.Tensor, model: MADDPG, generator: th.Generator | None = None) -> th.Tensor:
        """
        K actions per agent drawn from its exploration distribution at its own observation.

        :param obs: ``(B, N, obs_dim)``
        :param model: the host (current actors, exploration noise)
        :param generator: the random stream of the draws; the hook's own (``generator``) when ``None``
        :return: ``(B, N, K, action_dim)`` in the critic's format (one-hot for discrete actions)
        """
        generator = generator if generator is not None else self.generator
        assert generator is not None
        policy = model.policy
        with th.no_grad():
            logits = policy.actor(obs)  # (B, N, A): tanh means for Box actions, logits for discrete ones
        shape = (obs.shape[0], obs.shape[1], self.n_samples, logits.shape[-1])
        if model.spec.discrete:
            probs = F.softmax(logits / policy.gumbel_temperature, dim=-1)
            flat = probs.repeat_interleave(self.n_samples, dim=1).reshape(-1, shape[-1])
            choices = th.multinomial(flat, 1, generator=generator).reshape(shape[:-1])
            return F.one_hot(choices, shape[-1]).float()
        noise = th.randn(shape, generator=generator, device=obs.device) * exploration_sigma(model).unsqueeze(1)
        return (logits.unsqueeze(2) + noise).clamp(-1.0, 1.0)

    def sigma_point_actions(self, obs: th.Tensor, model: MADDPG, centre: th.Tensor | None = None) -> th.Tensor:
        """
        ``2 * action_dim`` deterministic counterfactual actions per agent with the moments of the random ones (Box).

        Agent i's counterfactuals are ``clip(mu_i(o^i) + N(0, sigma^2), -1, 1)``; the points
        ``m +/- sqrt(A) s e_d`` (``m``, ``s^2`` that clipped distribution's mean and variance per dimension,
        :func:`clipped_normal_moments`; ``e_d`` the unit vectors), equally weighted, have that mean and that
        diagonal covariance, the symmetric sigma points of the unscented transform. Points past a bound are
        clipped to it, as the random ones are.

        :param obs: ``(B, N, obs_dim)``
        :param model: the host (current actors, exploration noise)
        :param centre: the actors' outputs at ``obs`` when the caller has them (``None``: computed here)
        :return: ``(B, N, 2 * action_dim, action_dim)``
        """
        if centre is None:
            with th.no_grad():
                centre = model.policy.actor(obs)  # (B, N, A)
        mean, var = clipped_normal_moments(centre, exploration_sigma(model).expand_as(centre))
        action_dim = centre.shape[-1]
        eye = th.eye(action_dim, device=obs.device)
        directions = th.cat([eye, -eye]) * math.sqrt(action_dim)  # (2A, A)
        return (mean.unsqueeze(2) + directions * var.sqrt().unsqueeze(2)).clamp(-1.0, 1.0)

    def sigma_point_influence(
        self, obs: th.Tensor, actions: th.Tensor, model: MADDPG, centre: th.Tensor | None = None
    ) -> th.Tensor:
        """
        :meth:`influence` with the ``2 * action_dim`` sigma points (:meth:`sigma_point_actions`) in place of the K
        random counterfactuals: a deterministic quadrature of the same expectation, one of the amortised
        network's inputs.

        It costs ``2 A / K`` of the exact score (1/16 with A = 2, K = 64), computed for all source agents in one
        pass, and follows the MOA and the actors as they train, which the network alone would have to track. It
        is not the exact score (the mixture over four points is not the mixture over the counterfactual
        distribution); the network learns what is left and is checked against exact scores.

        :param obs: ``(B, N, obs_dim)``
        :param actions: ``(B, N, action_dim)`` in [-1, 1]
        :param model: the host
        :param centre: the actors' outputs at ``obs`` when the caller has them (see :meth:`sigma_point_actions`)
        :return: ``(B, N, N)`` nats, zero diagonal
        """
        assert self.next_action_model is not None
        with th.no_grad():
            factual_mean, factual_var = self.next_action_model(obs, actions)  # (B, N_j, A)
            mean, var = self.next_action_model.forward_counterfactual_all(
                obs, actions, self.sigma_point_actions(obs, model, centre)
            )  # (B, N_i, P, N_j, A)
            assert factual_var is not None and var is not None
            kl = gaussian_to_mixture_kl(
                factual_mean.unsqueeze(1), factual_var.unsqueeze(1), mean.transpose(2, 3), var.transpose(2, 3)
            ).clamp(min=0.0)  # (B, N_i, N_j)
        return kl * (1.0 - th.eye(actions.shape[1], device=obs.device))

    def influence(
        self, obs: th.Tensor, actions: th.Tensor, model: MADDPG, counterfactuals: th.Tensor | None = None
    ) -> th.Tensor:
        """
        The social influence of every agent on every other, in nats.

        :param obs: ``(B, N, obs_dim)``
        :param actions: ``(B, N, action_dim)`` joint actions in the critic's format
        :param model: the host
        :param counterfactuals: ``(B, N, K, action_dim)`` counterfactual actions of each agent; drawn with
            :meth:`counterfactual_actions` when ``None``
        :return: ``(B, N, N)`` with ``[b, i, j]`` the KL of agent i's influence on agent j; zero diagonal
        """
        assert self.next_action_model is not None
        if counterfactuals is None:
            counterfactuals = self.counterfactual_actions(obs, model)
        n = counterfactuals.shape[1]
        factual_first, factual_var = self.next_action_model(obs, actions)  # (B, N_j, A)
        rows = []
        for i in range(n):
            cf_first, cf_var = self.next_action_model.forward_counterfactual(obs, actions, i, counterfactuals[:, i])
            if factual_var is None:
                rows.append(categorical_to_mixture_kl(factual_first, cf_first.transpose(1, 2)))
            else:
                assert cf_var is not None
                kl = gaussian_to_mixture_kl(factual_first, factual_var, cf_first.transpose(1, 2), cf_var.transpose(1, 2))
                rows.append(kl.clamp(min=0.0))
        kl = th.stack(rows, dim=1)  # (B, N_i, N_j)
        return kl * (1.0 - th.eye(n, device=obs.device))


def clipped_normal_moments(mean: th.Tensor, std: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """
    Mean and variance of ``clip(X, -1, 1)`` for ``X ~ N(mean, std^2)``, elementwise (a censored normal).

    The counterfactual actions of Box agents are ``clip(mu_i(o^i) + N(0, sigma^2), -1, 1)``
    (:meth:`SocialInfluenceReward.counterfactual_actions`); near the bounds the clip moves their mean and
    shrinks their spread.

    :param mean: the normal's mean
    :param std: its standard deviation, positive
    :return: the clipped variable's mean and variance, shaped as the broadcast of the inputs
    """
    normal = th.distributions.Normal(0.0, 1.0)
    low, high = (-1.0 - mean) / std, (1.0 - mean) / std
    cdf_low, cdf_high = normal.cdf(low), normal.cdf(high)
    pdf_low, pdf_high = normal.log_prob(low).exp(), normal.log_prob(high).exp()
    inside = cdf_high - cdf_low
    first = -cdf_low + (1.0 - cdf_high) + mean * inside + std * (pdf_low - pdf_high)
    # E[X^2 1{-1 < X < 1}] = (mean^2 + std^2) P(inside) + std ((mean - 1) phi(low) - (mean + 1) phi(high)).
    second = cdf_low + (1.0 - cdf_high) + (mean.square() + std.square()) * inside
    second = second + std * ((mean - 1.0) * pdf_low - (mean + 1.0) * pdf_high)
    return first, (second - first.square()).clamp(min=0.0)


def _unchanged(inputs: th.Tensor) -> th.Tensor:
    """The amortised network's input normalisation: none (the MOA reads the state and actions as they are)."""
    return inputs


def exploration_sigma(model: MADDPG) -> th.Tensor:
    """
    The per-agent, per-dimension std of the host's Gaussian exploration noise, ``(N, A)``.

    The host's :class:`NormalActionNoise` (its own, or one given as ``action_noise``) sets it; any other
    noise (Ornstein-Uhlenbeck, ...) has no fixed per-step distribution, so ``exploration_std`` stands in.
    """
    noise: Any = model.action_noise
    if isinstance(noise, VectorizedActionNoise):
        noise = noise.base_noise
    shape = (model.spec.n_agents, model.spec.action_dim)
    if isinstance(noise, NormalActionNoise):
        sigma = np.array(np.broadcast_to(np.asarray(noise._sigma, dtype=np.float32), shape))
    else:
        sigma = np.full(shape, model.exploration_std, dtype=np.float32)
    return th.as_tensor(sigma, device=model.device)
