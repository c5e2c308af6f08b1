"""SI-MADDPG: the social-influence bonus on constructed cases, next actions within episodes, argument checks.

alpha = 0, a nonzero alpha and the ``.zip`` round trip are tested for every method in test_algorithms.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th
from cooperative_games import MatchingGame, SumToTargetGame
from stable_baselines3.common.noise import NormalActionNoise
from torch import nn

from sb3_scic import SIMADDPG
from sb3_scic.influence import gaussian_mixture_mutual_information
from sb3_scic.maddpg.buffers import MultiAgentReplayBuffer
from sb3_scic.si.bonus import (
    NextActionModel,
    SocialInfluenceReward,
    categorical_to_mixture_kl,
    gaussian_to_mixture_kl,
    next_actions_in_episode,
)

FAST = dict(learning_starts=40, batch_size=16, train_freq=10, seed=3)


def replaced_joint_actions(joint_actions: th.Tensor, agent: int, counterfactuals: th.Tensor) -> th.Tensor:
    """``(B, K, N, A)`` joint actions with ``agent``'s action replaced by each counterfactual: the plain path."""
    joint = joint_actions.unsqueeze(1).repeat(1, counterfactuals.shape[1], 1, 1)
    joint[:, :, agent] = counterfactuals
    return joint


class KnownModel(nn.Module):
    """A hand-written model of other agents, scored on counterfactuals by the plain path."""

    def forward_counterfactual(
        self, obs: th.Tensor, joint_actions: th.Tensor, agent: int, counterfactuals: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor | None]:
        states = obs.unsqueeze(1).expand(obs.shape[0], counterfactuals.shape[1], *obs.shape[1:])
        return self(states, replaced_joint_actions(joint_actions, agent, counterfactuals))


class CopyWhenFlagged(KnownModel):
    """A known model of other agents: agent 1's next action is agent 0's action where obs[0, 0] > 0, else 0."""

    n_agents, action_dim, discrete = 2, 1, False

    def forward(self, obs: th.Tensor, joint_actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        flag = (obs[..., 0, 0] > 0).float().unsqueeze(-1)
        mean = th.zeros_like(joint_actions)
        mean[..., 1, :] = flag * joint_actions[..., 0, :]
        return mean, th.full_like(mean, 0.01)


def model_with_known_moa(exploration_std: float = 0.3) -> tuple[SIMADDPG, SocialInfluenceReward]:
    model = SIMADDPG("MlpPolicy", SumToTargetGame(), exploration_std=exploration_std, n_samples=32, **FAST)
    hook = model.intrinsic_reward
    hook.next_action_model = CopyWhenFlagged()  # type: ignore[assignment]
    return model, hook


def flagged_batch(flags: list[float]) -> tuple[th.Tensor, th.Tensor]:
    obs = th.zeros(len(flags), 2, 2)
    obs[:, 0, 0] = th.tensor(flags)
    actions = th.full((len(flags), 2, 1), 0.2)
    return obs, actions


def test_bonus_is_positive_exactly_where_the_other_agent_follows() -> None:
    model, hook = model_with_known_moa()
    obs, actions = flagged_batch([1.0, -1.0, 1.0, -1.0])
    influence = hook.influence(obs, actions, model)
    flagged = obs[:, 0, 0] > 0
    # Agent 0 on agent 1: large where agent 1 follows (counterfactual spread 0.3 against a predictive std
    # of 0.1), and exactly 0 elsewhere (every counterfactual predicts the same next action).
    assert bool((influence[flagged, 0, 1] > 0.5).all())
    th.testing.assert_close(influence[~flagged, 0, 1], th.zeros(2), atol=1e-6, rtol=0)
    # Agent 1 never influences agent 0 and nobody influences itself.
    assert th.equal(influence[:, 1, 0], th.zeros(4))
    assert th.equal(influence.diagonal(dim1=1, dim2=2), th.zeros(4, 2))


def test_bonus_is_alpha_times_the_influence_each_agent_exerts(monkeypatch: pytest.MonkeyPatch) -> None:
    model = SIMADDPG("MlpPolicy", SumToTargetGame(horizon=5), alpha=0.5, n_samples=8, **FAST)
    model.learn(60)  # fills the buffer and sets up the logger
    hook = model.intrinsic_reward
    batch = model.replay_buffer.sample(16)
    # A known influence with [b, 0, 1] != [b, 1, 0], so that a row sum and a column sum differ.
    known = th.rand(16, 2, 2, generator=th.Generator().manual_seed(0)) * (1 - th.eye(2))
    monkeypatch.setattr(hook, "influence", lambda obs, actions, model: known)
    bonus = hook.reward_bonus(batch, model)
    assert bonus is not None
    th.testing.assert_close(bonus, 0.5 * known.sum(dim=2))
    # Agent 0 is rewarded for its influence on agent 1 ([b, 0, 1]), not for the influence it receives.
    th.testing.assert_close(bonus[:, 0], 0.5 * known[:, 0, 1])


class CategoricalCopyWhenFlagged(KnownModel):
    """Discrete version: agent 1's next choice is (nearly surely) agent 0's where obs[0, 0] > 0, uniform elsewhere."""

    n_agents, action_dim, discrete = 2, 5, True

    def forward(self, obs: th.Tensor, joint_actions: th.Tensor) -> tuple[th.Tensor, None]:
        flag = (obs[..., 0, 0] > 0).float()[..., None, None]
        logits = th.zeros_like(joint_actions)
        logits[..., 1, :] = 20.0 * joint_actions[..., 0, :]
        return th.log_softmax(flag * logits, dim=-1), None


def test_discrete_bonus_is_positive_exactly_where_the_other_agent_follows() -> None:
    model = SIMADDPG("MlpPolicy", MatchingGame(), n_samples=64, **FAST)
    hook = model.intrinsic_reward
    hook.next_action_model = CategoricalCopyWhenFlagged()  # type: ignore[assignment]
    obs = th.zeros(4, 2, 5)
    obs[:, :, 2] = 1.0
    obs[:, 0, 0] = th.tensor([1.0, -1.0, 1.0, -1.0])
    actions = th.nn.functional.one_hot(th.tensor([[3, 0]] * 4), 5).float()
    with th.no_grad():
        counterfactuals = hook.counterfactual_actions(obs, model)
        influence = hook.influence(obs, actions, model, counterfactuals=counterfactuals)
    # Exact: KL(delta_3 || mixture of the deltas of agent 0's counterfactual choices) = -log(share of 3s).
    share = counterfactuals[0, 0, :, 3].mean()
    assert float(influence[0, 0, 1]) == pytest.approx(float(-th.log(share)), rel=1e-3)
    assert float(influence[0, 0, 1]) > 0.1
    th.testing.assert_close(influence[1::2, 0, 1], th.zeros(2), atol=1e-6, rtol=0)
    assert th.equal(influence[:, 1, 0], th.zeros(4))


def test_bonus_is_the_mean_of_durrieus_bounds_which_hold_the_monte_carlo_kl() -> None:
    model, hook = model_with_known_moa()
    obs, actions = flagged_batch([1.0])
    counterfactuals = hook.counterfactual_actions(obs, model)
    with th.no_grad():
        estimate = float(hook.influence(obs, actions, model, counterfactuals=counterfactuals)[0, 0, 1])
    # f = N(0.2, 0.01) (agent 1 follows the factual 0.2), g = (1/K) sum_k N(a~_k, 0.01).
    centres, var = counterfactuals[0, 0, :, 0].double(), 0.01
    log_k = math.log(len(centres))
    entropy = 0.5 * math.log(2 * math.pi * math.e * var)
    pair_kl = (0.2 - centres) ** 2 / (2 * var)
    upper = -0.5 * math.log(4 * math.pi * var) + entropy - float(th.logsumexp(-pair_kl, 0) - log_k)
    log_overlap = -0.5 * ((0.2 - centres) ** 2 / (2 * var) + math.log(2 * math.pi * 2 * var))
    lower = -entropy - float(th.logsumexp(log_overlap, 0) - log_k)
    assert estimate == pytest.approx(0.5 * (upper + lower), rel=1e-4)
    x = (0.2 + 0.1 * th.randn(200_000, generator=th.Generator().manual_seed(0))).double()
    log_f = -0.5 * ((x - 0.2) ** 2 / var)
    log_g = th.logsumexp(-0.5 * (x[:, None] - centres[None]) ** 2 / var, dim=1) - log_k
    monte_carlo = float((log_f - log_g).mean())
    assert lower - 0.01 <= monte_carlo <= upper + 0.01
    assert monte_carlo > 0.3  # a clear influence, with the counterfactuals spread over 0.3


@pytest.mark.parametrize("discrete", [False, True])
def test_counterfactual_forward_equals_forward_on_the_replaced_joint_actions(discrete: bool) -> None:
    th.manual_seed(0)
    model = NextActionModel(3, 4, 5, discrete=discrete)
    obs, actions, counterfactuals = th.randn(6, 3, 4), th.randn(6, 3, 5), th.randn(6, 7, 5)
    states = obs.unsqueeze(1).expand(6, 7, 3, 4)
    for agent in range(3):
        fast = model.forward_counterfactual(obs, actions, agent, counterfactuals)
        plain = model(states, replaced_joint_actions(actions, agent, counterfactuals))
        for a, b in zip(fast, plain, strict=True):
            if b is None:
                assert a is None
            else:
                th.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_counterfactual_forward_of_every_agent_in_one_pass_equals_the_per_agent_forward() -> None:
    th.manual_seed(0)
    model = NextActionModel(3, 4, 5, discrete=False)
    obs, actions, counterfactuals = th.randn(6, 3, 4), th.randn(6, 3, 5), th.randn(6, 3, 7, 5)
    mean, var = model.forward_counterfactual_all(obs, actions, counterfactuals)
    assert mean.shape == var.shape == (6, 3, 7, 3, 5)
    for agent in range(3):
        # Agent i's counterfactuals replace agent i's action only (a mixed-up weight block or agent breaks this).
        replaced = replaced_joint_actions(actions, agent, counterfactuals[:, agent])
        per_agent = model(obs.unsqueeze(1).expand(6, 7, 3, 4), replaced)
        th.testing.assert_close(mean[:, agent], per_agent[0], rtol=1e-5, atol=1e-6)
        th.testing.assert_close(var[:, agent], per_agent[1], rtol=1e-5, atol=1e-6)


def test_gaussian_mixture_kl_agrees_with_the_influence_package() -> None:
    gen = th.Generator().manual_seed(1)
    mean = 2.0 * th.randn(5, 6, 3, generator=gen)
    var = 0.1 + th.rand(5, 6, 3, generator=gen)
    # The package averages KL(N_k || mixture of all K) over k.
    rows = gaussian_to_mixture_kl(mean, var, mean.unsqueeze(1).expand(5, 6, 6, 3), var.unsqueeze(1).expand(5, 6, 6, 3))
    th.testing.assert_close(rows.mean(dim=1), gaussian_mixture_mutual_information(mean, var), rtol=1e-4, atol=1e-5)


def test_categorical_kl_to_mixture_is_exact() -> None:
    p = th.tensor([0.7, 0.2, 0.1])
    q = th.tensor([[0.1, 0.1, 0.8], [0.5, 0.25, 0.25]])
    mixture = q.mean(dim=0)
    expected = float((p * (p / mixture).log()).sum())
    assert float(categorical_to_mixture_kl(p.log(), q.log())) == pytest.approx(expected, rel=1e-6)


def test_learned_model_of_other_agents_finds_the_dependence() -> None:
    """Episodes of 4 steps: agent 1 repeats agent 0's last action in flagged episodes, acts at random otherwise."""
    model = SIMADDPG("MlpPolicy", SumToTargetGame(), exploration_std=0.5, n_samples=32, moa_learning_rate=3e-3, **FAST)
    buffer, rng = model.replay_buffer, np.random.default_rng(0)
    for _ in range(150):
        flag = rng.choice([-1.0, 1.0])
        obs = np.zeros((1, 2, 2), np.float32)
        obs[0, :, 0] = flag
        previous = rng.uniform(-1, 1)
        for t in range(4):
            own = rng.uniform(-1, 1)
            other = previous if flag > 0 and t > 0 else rng.uniform(-1, 1)
            action = np.array([[[own], [other]]], np.float32)
            buffer.add(obs, obs, action, np.zeros(1), np.array([t == 3]), [{"agent_rewards": np.zeros(2)}])
            previous = own
    hook = model.intrinsic_reward
    th.manual_seed(0)
    for _ in range(600):
        batch = buffer.sample(128)
        hook.train_step(batch, batch.actions, model)
    obs, actions = flagged_batch([1.0] * 8 + [-1.0] * 8)
    with th.no_grad():
        influence = hook.influence(obs, actions, model)
    dependent, independent = influence[:8, 0, 1], influence[8:, 0, 1]
    assert float(dependent.min()) > 0.2
    assert float(independent.max()) < 0.1 * float(dependent.mean())
    assert float(influence[:, 1, 0].max()) < 0.1 * float(dependent.mean())


def test_counterfactuals_follow_each_agents_exploration_distribution() -> None:
    sigma = np.array([[0.05], [0.2]], np.float32)
    noise = NormalActionNoise(np.zeros((2, 1)), sigma)
    model = SIMADDPG("MlpPolicy", SumToTargetGame(), action_noise=noise, n_samples=20_000, **FAST)
    obs = th.tensor([[[0.3, 1.0], [0.3, -1.0]]])
    samples = model.intrinsic_reward.counterfactual_actions(obs, model)[0, :, :, 0]  # (N, K)
    with th.no_grad():
        means = model.policy.actor(obs)[0, :, 0]
    assert bool((means.abs() < 0.4).all())  # far enough from the bounds for clipping not to matter
    th.testing.assert_close(samples.mean(dim=1), means, atol=0.01, rtol=0)
    th.testing.assert_close(samples.std(dim=1), th.tensor([0.05, 0.2]), atol=0.01, rtol=0)


def test_discrete_counterfactuals_follow_the_softmax_policy() -> None:
    model = SIMADDPG("MlpPolicy", MatchingGame(), n_samples=20_000, policy_kwargs=dict(gumbel_temperature=2.0), **FAST)
    obs = th.zeros(1, 2, 5)
    obs[:, :, 1] = 1.0
    samples = model.intrinsic_reward.counterfactual_actions(obs, model)[0]  # (N, K, 5) one-hot
    with th.no_grad():
        probs = th.softmax(model.policy.actor(obs)[0] / 2.0, dim=-1)
    assert th.equal(samples.sum(dim=-1), th.ones(2, 20_000))
    th.testing.assert_close(samples.mean(dim=1), probs, atol=0.015, rtol=0)


def test_next_actions_never_cross_episode_ends_or_the_ring() -> None:
    # SB3 splits buffer_size between the envs: 5 slots per env.
    buffer = MultiAgentReplayBuffer(10, SumToTargetGame().observation_space, SumToTargetGame().action_space, n_envs=2)
    obs = np.zeros((2, 2, 2), np.float32)
    # Env 0 ends an episode at steps 2 and 5, env 1 is truncated (timeout) at step 3; 7 adds wrap the ring of 5.
    for step in range(7):
        action = np.full((2, 2, 1), step, np.float32)
        action[1] += 100
        done = np.array([step in (2, 5), step == 3])
        infos = [{}, {"TimeLimit.truncated": step == 3}]
        buffer.add(obs, obs, action, np.zeros(2), done, infos)
    # The ring now holds steps 5, 6 (slots 0, 1) and 2, 3, 4 (slots 2, 3, 4); slot 2 is the next write.
    flat = np.arange(10)
    next_actions, valid = next_actions_in_episode(buffer, flat)
    pos, env = flat // 2, flat % 2
    step_of_slot = np.array([5, 6, 2, 3, 4])[pos]
    ended = np.where(env == 0, np.isin(step_of_slot, (2, 5)), step_of_slot == 3)
    latest = step_of_slot == 6  # the following slot holds step 2, written long before
    np.testing.assert_array_equal(valid, ~ended & ~latest)
    expected = step_of_slot + 1 + 100 * env
    np.testing.assert_array_equal(next_actions[valid, 0], expected[valid])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(alpha=-0.1), "alpha"),
        (dict(alpha=math.nan), "alpha must be a finite number"),
        (dict(n_samples=0), "n_samples"),
        (dict(n_samples=8.0), r"n_samples must be an integer, got 8\.0"),
        (dict(moa_net_arch=[64, 0]), r"net_arch\[1\] must be >= 1"),
        (dict(moa_net_arch=[]), "net_arch"),
        (dict(moa_learning_rate=0.0), "learning_rate"),
        (dict(moa_updates_per_step=-1), "model_updates_per_step"),
        (dict(bonus_warmup_steps=-5), "bonus_warmup_steps"),
        (dict(alpah=0.1), "alpah"),
        (dict(intrinsic_reward=None), "intrinsic_reward"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        SIMADDPG("MlpPolicy", SumToTargetGame(), **kwargs)
