"""PMIC's mutual-information bonuses: Li et al., ICML 2022, on MADDPG's intrinsic-reward hook.

"PMIC: Improving Multi-Agent Reinforcement Learning with Progressive Mutual Information Collaboration",
https://arxiv.org/abs/2203.08553, release https://github.com/yeshenpy/PMIC. A dual buffer separates the
transitions of superior episodes from those of inferior ones; the mutual information between the global
state and the joint action is estimated from below on superior data and from above (CLUB) on inferior
data, and both estimates enter every critic's target:

    y = r + gamma * (1 - done) * Q'(s', mu'(s')) + c_max * I_lower(s, a) - c_min * I_upper(s, a)

What follows PMIC's release (``algorithms/mpe_new_maxminMADDPG.py``, ``run_maxminMADDPG.py``,
``ma_utils.py``, ``run.sh``):

- the lower bound is the Jensen-Shannon estimator the release uses (``NEW_MINE`` with ``measure="JSD"``):
  one leaky-ReLU embedding of 32 units for the state and one for the joint action, a bilinear score, and
  the other samples of the batch as the product-of-marginals pairs;
- CLUB (Cheng et al. 2020) with a Gaussian ``q(a | s)`` of 32 hidden units and a tanh-bounded log-variance;
- both trained with Adam at 1e-4, one step each per gradient step, on batches of the host's size, the
  lower bound on superior and CLUB on inferior transitions, and only once the superior store holds 500
  transitions (before that the critics train without the bonus);
- stores of 1,000 transitions each: the superior one keeps the highest-return transitions (the release
  sorts it by return and overwrites from the lowest), the inferior one is first-in first-out;
- an episode is superior when its return exceeds the worst stored superior episode and the mean return
  of the last 1,000 episodes (used from the tenth episode on);
- c_max = 0.01 and c_min = 0.1: the release's ``run.sh`` (its argparse defaults are 0, PMIC off).

Where this adaptation differs from the release (also in the README):

- the release has one critic for the shared team reward; here every agent's critic gets the same bonus;
- its episode return is the sum of the agents' rewards, here the team-mean reward summed over the episode
  (the project's return); the release's floor of -500 for an empty superior store is left out: with no
  stored superior episode and no running mean yet, an episode is superior;
- the running mean is taken over the episodes before the one being classified;
- episodes are read from the replay buffer as they complete (so several parallel envs work), and the two
  stores are saved in the model's ``.zip`` with the networks and their optimizers;
- the release leaves its optional actor-side MI losses off (``max_mi_c = min_mi_c = 0``); so does this.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_scic.common.validation import Check, check_arguments, integer, optional, real
from sb3_scic.maddpg.buffers import MultiAgentReplayBuffer, MultiAgentReplayBufferSamples
from sb3_scic.maddpg.intrinsic_hook import IntrinsicRewardHook

if TYPE_CHECKING:
    from sb3_scic.maddpg.maddpg import MADDPG

SUPERIOR, INFERIOR = "superior", "inferior"

# The arguments of PMIC's modules (DualEpisodeBuffer and PMICIntrinsicReward), each checked before anything is built.
_ARGUMENT_CHECKS: dict[str, Check] = {
    "c_max": real(low=0.0),
    "c_min": real(low=0.0),
    "capacity": integer(minimum=1),
    "min_superior": integer(minimum=1),
    "mean_window": integer(minimum=1),
    "min_episodes_for_mean": integer(minimum=1),
    "learning_rate": real(low=0.0, low_open=True),
    "embedding_dim": integer(minimum=1),
    "club_hidden_size": integer(minimum=2),
    "seed": optional(integer()),
}


class DualEpisodeBuffer(nn.Module):
    """
    PMIC's dual buffer of (state, joint action) pairs, kept as module buffers so that it is saved with the model.

    :param state_dim: size of the global state
    :param action_dim: size of the joint action
    :param capacity: transitions per store (1,000 in PMIC's release)
    :param mean_window: episodes in the running mean of returns (1,000 in the release)
    :param min_episodes_for_mean: episodes before the running mean is used as a threshold (10 in the release)
    """

    superior_states: th.Tensor
    superior_actions: th.Tensor
    superior_returns: th.Tensor
    n_superior: th.Tensor
    inferior_states: th.Tensor
    inferior_actions: th.Tensor
    inferior_returns: th.Tensor
    n_inferior: th.Tensor
    inferior_next: th.Tensor
    recent_returns: th.Tensor
    n_episodes: th.Tensor

    def __init__(
        self, state_dim: int, action_dim: int, capacity: int = 1000, mean_window: int = 1000, min_episodes_for_mean: int = 10
    ) -> None:
        super().__init__()
        check_arguments(_ARGUMENT_CHECKS, locals())
        self.capacity, self.mean_window, self.min_episodes_for_mean = capacity, mean_window, min_episodes_for_mean
        for store in (SUPERIOR, INFERIOR):
            self.register_buffer(f"{store}_states", th.zeros(capacity, state_dim))
            self.register_buffer(f"{store}_actions", th.zeros(capacity, action_dim))
            self.register_buffer(f"{store}_returns", th.zeros(capacity, dtype=th.float64))
            self.register_buffer(f"n_{store}", th.zeros((), dtype=th.long))
        self.register_buffer("inferior_next", th.zeros((), dtype=th.long))
        self.register_buffer("recent_returns", th.zeros(mean_window, dtype=th.float64))
        self.register_buffer("n_episodes", th.zeros((), dtype=th.long))

    def size(self, store: str) -> int:
        """Transitions held in ``"superior"`` or ``"inferior"``."""
        return int(getattr(self, f"n_{store}"))

    def running_mean(self) -> float | None:
        """Mean return of the last ``mean_window`` episodes, once ``min_episodes_for_mean`` have been seen."""
        n = int(self.n_episodes)
        if n < self.min_episodes_for_mean:
            return None
        return float(self.recent_returns[: min(n, self.mean_window)].mean())

    def threshold(self) -> float | None:
        """The return an episode must exceed to be superior (``None``: no reference yet, any episode is)."""
        references = []
        if self.size(SUPERIOR) > 0:
            references.append(float(self.superior_returns[: self.size(SUPERIOR)].min()))
        mean = self.running_mean()
        if mean is not None:
            references.append(mean)
        return max(references) if references else None

    def add_episode(self, states: th.Tensor, actions: th.Tensor, episode_return: float) -> bool:
        """
        Sort one finished episode into a store and count its return in the running mean.

        :param states: ``(T, state_dim)``
        :param actions: ``(T, action_dim)``
        :param episode_return: its return
        :return: whether it was superior
        """
        threshold = self.threshold()
        superior = threshold is None or episode_return > threshold
        if superior:
            self._add_superior(states, actions, episode_return)
        else:
            self._add_inferior(states, actions, episode_return)
        self.recent_returns[int(self.n_episodes) % self.mean_window] = episode_return
        self.n_episodes += 1
        return superior

    def _add_superior(self, states: th.Tensor, actions: th.Tensor, episode_return: float) -> None:
        # Keep the highest-return transitions; on ties the stored ones stay (they came first).
        n = self.size(SUPERIOR)
        returns = th.cat([self.superior_returns[:n], th.full((len(states),), episode_return, dtype=th.float64)])
        keep = th.sort(returns, descending=True, stable=True).indices[: self.capacity]
        all_states = th.cat([self.superior_states[:n], states.to(self.superior_states)])
        all_actions = th.cat([self.superior_actions[:n], actions.to(self.superior_actions)])
        kept = len(keep)
        self.superior_states[:kept] = all_states[keep.to(all_states.device)]
        self.superior_actions[:kept] = all_actions[keep.to(all_actions.device)]
        self.superior_returns[:kept] = returns[keep]
        self.n_superior.fill_(kept)

    def _add_inferior(self, states: th.Tensor, actions: th.Tensor, episode_return: float) -> None:
        for t in range(len(states)):
            slot = int(self.inferior_next)
            self.inferior_states[slot] = states[t]
            self.inferior_actions[slot] = actions[t]
            self.inferior_returns[slot] = episode_return
            self.inferior_next.fill_((slot + 1) % self.capacity)
        self.n_inferior.fill_(min(self.capacity, self.size(INFERIOR) + len(states)))

    def sample(self, store: str, batch_size: int, rng: np.random.Generator) -> tuple[th.Tensor, th.Tensor]:
        """
        Uniformly sample ``batch_size`` (state, joint action) pairs, with replacement, from one store.

        :return: ``(batch, state_dim)``, ``(batch, action_dim)``
        """
        n = self.size(store)
        if n == 0:
            raise ValueError(f"the {store} store is empty")
        index = th.as_tensor(rng.integers(0, n, size=batch_size), device=self.superior_states.device)
        return getattr(self, f"{store}_states")[index], getattr(self, f"{store}_actions")[index]


class EpisodeReader:
    """
    Reads the transitions written to a replay buffer since the last call and returns the episodes they finish.

    Episodes are told apart per env by the buffer's ``dones`` (termination or truncation); an episode's
    return is the team-mean reward summed over its steps. A partly read episode waits for its end.
    """

    def __init__(self) -> None:
        self.buffer_id: int | None = None
        self.next_add = 0
        self.pending: dict[int, list[tuple[np.ndarray, np.ndarray, float]]] = {}

    def finished_episodes(self, buffer: MultiAgentReplayBuffer) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """
        :param buffer: the host's replay buffer
        :return: ``(observations (T, N, obs_dim), stored actions (T, ...), return)`` per finished episode
        """
        if self.buffer_id != id(buffer):
            # A new buffer (fresh start, or load_replay_buffer): start from what it will write next.
            self.buffer_id, self.next_add, self.pending = id(buffer), buffer.n_added, {}
        first = max(self.next_add, buffer.n_added - buffer.buffer_size)
        finished = []
        for add in range(first, buffer.n_added):
            pos = add % buffer.buffer_size
            for env in range(buffer.n_envs):
                step = (buffer.observations[pos, env], buffer.actions[pos, env], float(buffer.agent_rewards[pos, env].mean()))
                self.pending.setdefault(env, []).append(step)
                if buffer.dones[pos, env]:
                    steps = self.pending.pop(env)
                    finished.append(
                        (np.stack([s[0] for s in steps]), np.stack([s[1] for s in steps]), float(sum(s[2] for s in steps)))
                    )
        self.next_add = buffer.n_added
        return finished


class JSDMutualInformationBound(nn.Module):
    """
    Per-sample Jensen-Shannon lower bound on the MI between the state and the joint action (Hjelm et al. 2019).

    The architecture of PMIC's ``NEW_MINE``: ``T(s, a) = e_a(a) . e_s(s)`` with one leaky-ReLU layer each.
    For sample i, ``bound_i = (log 2 - softplus(-T(s_i, a_i))) - mean_{j != i} (softplus(T(s_j, a_i)) - log 2)``:
    the batch's other states stand for the product of the marginals. It estimates (twice) the
    Jensen-Shannon divergence between the joint and the product of marginals, which is at most ``2 log 2``.

    :param state_dim: size of the state
    :param action_dim: size of the joint action
    :param embedding_dim: size of the two embeddings (32 in the release)
    """

    def __init__(self, state_dim: int, action_dim: int, embedding_dim: int = 32) -> None:
        super().__init__()
        self.state_embedding = nn.Linear(state_dim, embedding_dim)
        self.action_embedding = nn.Linear(action_dim, embedding_dim)

    def forward(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param states: ``(B, state_dim)``, ``B >= 2``
        :param actions: ``(B, action_dim)``
        :return: ``(B,)`` per-sample bounds
        """
        scores = F.leaky_relu(self.action_embedding(actions)) @ F.leaky_relu(self.state_embedding(states)).T
        n = scores.shape[0]
        if n < 2:
            raise ValueError(f"the JSD bound needs at least 2 samples (the others are the negatives), got {n}")
        positive = math.log(2.0) - F.softplus(-scores.diagonal())
        off_diagonal = 1.0 - th.eye(n, device=scores.device)
        negative = ((F.softplus(scores) - math.log(2.0)) * off_diagonal).sum(dim=1) / (n - 1)
        return positive - negative


class CLUBUpperBound(nn.Module):
    """
    Per-sample CLUB upper bound on the MI between the state and the joint action (Cheng et al., ICML 2020).

    ``bound_i = log q(a_i | s_i) - mean_j log q(a_j | s_i)`` with a diagonal Gaussian ``q`` (the normaliser
    cancels); ``q`` is fitted by maximum likelihood. The architecture of PMIC's ``CLUB``: a mean network and
    a tanh-bounded log-variance network, each with one hidden layer of ``hidden_size // 2`` units.

    :param state_dim: size of the state
    :param action_dim: size of the joint action
    :param hidden_size: 64 in the release
    """

    def __init__(self, state_dim: int, action_dim: int, hidden_size: int = 64) -> None:
        super().__init__()
        hidden = max(1, hidden_size // 2)
        self.mean = nn.Sequential(nn.Linear(state_dim, hidden), nn.ReLU(), nn.Linear(hidden, action_dim))
        self.log_var = nn.Sequential(nn.Linear(state_dim, hidden), nn.ReLU(), nn.Linear(hidden, action_dim), nn.Tanh())

    def log_likelihood(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """Mean ``log q(a | s)`` over the batch (the loss of ``q`` is its negative)."""
        mean, log_var = self.mean(states), self.log_var(states)
        return (-0.5 * ((actions - mean).square() / log_var.exp() + log_var + math.log(2.0 * math.pi))).sum(dim=-1).mean()

    def forward(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param states: ``(B, state_dim)``
        :param actions: ``(B, action_dim)``
        :return: ``(B,)`` per-sample bounds
        """
        mean, inv_var = self.mean(states), (-self.log_var(states)).exp()
        positive = -0.5 * ((actions - mean).square() * inv_var).sum(dim=-1)
        # mean_j (a_j - mu_i)^2 = mean_j a_j^2 - 2 mu_i mean_j a_j + mu_i^2, without the (B, B, D) tensor.
        second_moment = actions.square().mean(dim=0) - 2.0 * mean * actions.mean(dim=0) + mean.square()
        negative = -0.5 * (second_moment * inv_var).sum(dim=-1)
        return positive - negative


class PMICIntrinsicReward(IntrinsicRewardHook):
    """
    PMIC's critic-target bonus ``c_max * I_lower(s, a) - c_min * I_upper(s, a)`` for every agent.

    :param c_max: weight of the MI lower bound (superior data; 0.01 in PMIC's run.sh)
    :param c_min: weight of the CLUB upper bound (inferior data; 0.1 in PMIC's run.sh)
    :param capacity: transitions per store of the dual buffer (1,000)
    :param min_superior: superior transitions before the bounds are trained and the bonus applied (500)
    :param mean_window: episodes in the running mean of returns (1,000)
    :param min_episodes_for_mean: episodes before the running mean is a threshold (10)
    :param learning_rate: Adam learning rate of both bounds (1e-4)
    :param embedding_dim: embedding size of the lower bound (32)
    :param club_hidden_size: hidden size of CLUB (64, i.e. 32 units per network)
    :param seed: seed of the networks' initialisation and of the dual-buffer sampling (defaults to the host's)
    """

    def __init__(
        self,
        c_max: float = 0.01,
        c_min: float = 0.1,
        capacity: int = 1000,
        min_superior: int = 500,
        mean_window: int = 1000,
        min_episodes_for_mean: int = 10,
        learning_rate: float = 1e-4,
        embedding_dim: int = 32,
        club_hidden_size: int = 64,
        seed: int | None = None,
    ) -> None:
        check_arguments(_ARGUMENT_CHECKS, locals())
        if min_superior > capacity:
            raise ValueError(f"min_superior must be at most capacity={capacity}, got {min_superior}")
        self.c_max, self.c_min = c_max, c_min
        self.capacity, self.min_superior = capacity, min_superior
        self.mean_window, self.min_episodes_for_mean = mean_window, min_episodes_for_mean
        self.learning_rate = learning_rate
        self.embedding_dim, self.club_hidden_size = embedding_dim, club_hidden_size
        self.seed = seed
        self.dual_buffer: DualEpisodeBuffer | None = None
        self.lower_bound: JSDMutualInformationBound | None = None
        self.upper_bound: CLUBUpperBound | None = None
        self.lower_bound_optimizer: th.optim.Optimizer | None = None
        self.upper_bound_optimizer: th.optim.Optimizer | None = None
        self.reader = EpisodeReader()
        self.rng = np.random.default_rng(seed)

    def attach(self, model: MADDPG) -> None:
        spec = model.spec
        state_dim, action_dim = spec.n_agents * spec.obs_dim, spec.n_agents * spec.action_dim
        if self.lower_bound is not None:
            if (
                self.lower_bound.state_embedding.in_features != state_dim
                or self.lower_bound.action_embedding.in_features != action_dim
            ):
                raise ValueError("the PMIC networks were built for another team; use a new PMICIntrinsicReward")
            return
        seed = self.seed if self.seed is not None else model.seed
        self.rng = np.random.default_rng(seed)
        # A private random stream for the initialisation, so that the host's own draws are those of MADDPG.
        with th.random.fork_rng(devices=[]):
            if seed is not None:
                th.manual_seed(seed)
            self.lower_bound = JSDMutualInformationBound(state_dim, action_dim, self.embedding_dim).to(model.device)
            self.upper_bound = CLUBUpperBound(state_dim, action_dim, self.club_hidden_size).to(model.device)
        self.dual_buffer = DualEpisodeBuffer(
            state_dim, action_dim, self.capacity, self.mean_window, self.min_episodes_for_mean
        ).to(model.device)
        self.lower_bound_optimizer = th.optim.Adam(self.lower_bound.parameters(), lr=self.learning_rate)
        self.upper_bound_optimizer = th.optim.Adam(self.upper_bound.parameters(), lr=self.learning_rate)

    @property
    def active(self) -> bool:
        """Whether the superior store is large enough for the bounds to be trained and used."""
        return self.dual_buffer is not None and self.dual_buffer.size(SUPERIOR) >= self.min_superior

    # --- the hook ------------------------------------------------------------------------------------

    def reward_bonus(self, replay_data: MultiAgentReplayBufferSamples, model: MADDPG) -> th.Tensor | None:
        assert self.dual_buffer is not None, "attach() the hook to a model first"
        if self.c_max == 0 and self.c_min == 0:
            return None  # plain MADDPG, as the release with both weights at 0
        self.collect_episodes(model)
        model.logger.record("pmic/superior_size", self.dual_buffer.size(SUPERIOR))
        model.logger.record("pmic/inferior_size", self.dual_buffer.size(INFERIOR))
        if not self.active:
            return None
        self.train_bounds(model, replay_data.observations.shape[0])
        states = replay_data.observations.flatten(start_dim=1)
        actions = model.policy.critic_actions(replay_data.actions).flatten(start_dim=1)
        bonus = self.bonus(states, actions)
        return bonus.unsqueeze(1).expand_as(replay_data.rewards)

    def bonus(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        ``c_max * I_lower - c_min * I_upper`` per sample, with the current networks.

        :param states: ``(B, state_dim)``
        :param actions: ``(B, action_dim)``
        :return: ``(B,)``
        """
        assert self.lower_bound is not None and self.upper_bound is not None
        bonus = th.zeros(states.shape[0], device=states.device)
        with th.no_grad():
            if self.c_max > 0:
                bonus = bonus + self.c_max * self.lower_bound(states, actions)
            if self.c_min > 0:
                bonus = bonus - self.c_min * self.upper_bound(states, actions)
        return bonus

    def collect_episodes(self, model: MADDPG) -> None:
        """Sort the episodes finished since the last call into the dual buffer."""
        assert self.dual_buffer is not None
        device = self.dual_buffer.superior_states.device
        for obs, stored_actions, episode_return in self.reader.finished_episodes(model.replay_buffer):
            states = th.as_tensor(obs, device=device).flatten(start_dim=1)
            actions = model.policy.critic_actions(th.as_tensor(stored_actions, device=device))
            self.dual_buffer.add_episode(states, actions.reshape(len(states), -1), episode_return)

    def train_bounds(self, model: MADDPG, batch_size: int) -> None:
        """One step of the lower bound on superior data and one of CLUB on inferior data (each if its weight is > 0)."""
        assert self.dual_buffer is not None and self.lower_bound is not None and self.upper_bound is not None
        assert self.lower_bound_optimizer is not None and self.upper_bound_optimizer is not None
        if self.c_max > 0:
            states, actions = self.dual_buffer.sample(SUPERIOR, max(batch_size, 2), self.rng)
            bound = self.lower_bound(self._normalize(states, model), actions).mean()
            self.lower_bound_optimizer.zero_grad()
            (-bound).backward()
            self.lower_bound_optimizer.step()
            model.logger.record("pmic/lower_bound_superior", float(bound.detach()))
        if self.c_min > 0 and self.dual_buffer.size(INFERIOR) > 0:
            states, actions = self.dual_buffer.sample(INFERIOR, batch_size, self.rng)
            log_likelihood = self.upper_bound.log_likelihood(self._normalize(states, model), actions)
            self.upper_bound_optimizer.zero_grad()
            (-log_likelihood).backward()
            self.upper_bound_optimizer.step()
            model.logger.record("pmic/club_log_likelihood", float(log_likelihood.detach()))

    @staticmethod
    def _normalize(states: th.Tensor, model: MADDPG) -> th.Tensor:
        """The stores hold raw observations; the host's batches are VecNormalize-d when it uses VecNormalize."""
        env = model._vec_normalize_env
        if env is None:
            return states
        spec = model.spec
        raw = states.reshape(-1, spec.n_agents, spec.obs_dim).cpu().numpy()
        return th.as_tensor(env.normalize_obs(raw), device=states.device, dtype=states.dtype).flatten(start_dim=1)
