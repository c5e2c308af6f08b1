"""MADDPG's update rule, checked against an independent per-agent computation."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from cooperative_games import MatchingGame, SumToTargetGame
from gymnasium import spaces
from torch.nn import functional as F

from sb3_scic.common.batched_mlp import BatchedMLP, clip_grad_norm_per_member_
from sb3_scic.maddpg import MADDPG, MultiAgentReplayBufferSamples
from sb3_scic.maddpg.maddpg import OTHERS_ACTIONS


def member_forward(mlp: BatchedMLP, member: int, x: th.Tensor) -> th.Tensor:
    """Evaluate one member of a BatchedMLP with plain F.linear calls (no batching)."""
    linears = [m for m in mlp.layers if hasattr(m, "weight")]
    for k, layer in enumerate(linears):
        x = F.linear(x, layer.weight[member].T, layer.bias[member, 0])
        if k < len(linears) - 1:
            x = F.relu(x)
    return x


def hand_made_batch(n_agents: int, obs_dim: int, act_dim: int, batch: int = 7) -> MultiAgentReplayBufferSamples:
    gen = th.Generator().manual_seed(3)
    return MultiAgentReplayBufferSamples(
        observations=th.randn(batch, n_agents, obs_dim, generator=gen),
        actions=th.rand(batch, n_agents, act_dim, generator=gen) * 2 - 1,
        next_observations=th.randn(batch, n_agents, obs_dim, generator=gen),
        dones=th.tensor([[0.0], [1.0], [0.0], [1.0], [0.0], [0.0], [1.0]])[:batch],
        rewards=th.randn(batch, n_agents, generator=gen),
        indices=th.arange(batch),
    )


def test_critic_targets_match_formula() -> None:
    model = MADDPG("MlpPolicy", SumToTargetGame(), gamma=0.9, seed=1, learning_starts=0)
    # Make the target networks differ from the online ones so a mix-up would show.
    for p in model.policy.actor_target.parameters():
        p.data.normal_()
    for p in model.policy.critic_target.parameters():
        p.data.normal_()
    batch = hand_made_batch(2, 2, 1)
    rewards = batch.rewards + th.tensor([0.25, -0.5])  # distinct per agent, as with a bonus
    targets = model.compute_target_q(batch, rewards)

    next_obs = batch.next_observations
    next_actions = th.stack(
        [th.tanh(member_forward(model.policy.actor_target.mlp, i, next_obs[:, i])) for i in range(2)], dim=1
    )
    joint = th.cat([next_obs.flatten(1), next_actions.flatten(1)], dim=1)
    expected = th.stack(
        [rewards[:, i] + 0.9 * (1 - batch.dones[:, 0]) * member_forward(model.policy.critic_target.mlp, i, joint)[:, 0]
         for i in range(2)],
        dim=1,
    )
    assert targets.shape == (7, 2)
    th.testing.assert_close(targets, expected, rtol=1e-4, atol=1e-4)
    # Terminal transitions are exactly the reward.
    done = batch.dones[:, 0] == 1
    th.testing.assert_close(targets[done], rewards[done])


def test_actor_loss_uses_own_action_in_own_slot_only() -> None:
    model = MADDPG("MlpPolicy", SumToTargetGame(), seed=2, learning_starts=0, actor_regularization=0.0)
    batch = hand_made_batch(2, 2, 1)
    loss, per_agent = model._actor_loss(batch, batch.actions)
    obs = batch.observations
    own = th.stack([th.tanh(member_forward(model.policy.actor.mlp, i, obs[:, i])) for i in range(2)], dim=1)
    expected = []
    for i in range(2):
        joint_actions = batch.actions.clone()
        joint_actions[:, i] = own[:, i]
        joint = th.cat([obs.flatten(1), joint_actions.flatten(1)], dim=1)
        expected.append(-member_forward(model.policy.critic.mlp, i, joint).mean())
    th.testing.assert_close(per_agent, th.stack(expected).detach())
    th.testing.assert_close(loss.detach(), th.stack(expected).sum().detach())


def test_actor_gradient_reaches_only_own_actor() -> None:
    """Critic j's value must not move actor i: each actor's gradient comes from its own critic."""
    model = MADDPG("MlpPolicy", SumToTargetGame(), seed=2, learning_starts=0, actor_regularization=0.0)
    batch = hand_made_batch(2, 2, 1)
    obs = batch.observations
    own, _ = model.policy.policy_actions(obs)
    eye = th.eye(2).view(2, 1, 2, 1)
    per_critic = eye * own.unsqueeze(0) + (1 - eye) * batch.actions.unsqueeze(0)
    q = model.policy.critic.forward_per_critic(obs, per_critic)
    (-q[:, 1].mean()).backward()  # only critic 1's objective
    grads = model.policy.actor.mlp.layers[0].weight.grad
    assert grads is not None
    assert th.all(grads[0] == 0) and grads[1].abs().sum() > 0


class ThreeAgentGame(SumToTargetGame):
    """Only the spaces matter here (the model is never stepped): three agents, Box or MultiDiscrete actions."""

    def __init__(self, discrete: bool) -> None:
        super().__init__()
        self.observation_space = spaces.Box(-np.inf, np.inf, (3, 2), np.float32)
        self.action_space = spaces.MultiDiscrete([4, 4, 4]) if discrete else spaces.Box(-1.0, 1.0, (3, 2), np.float32)


@pytest.mark.parametrize("share_critic_parameters", [False, True])
@pytest.mark.parametrize("discrete", [False, True])
@pytest.mark.parametrize("others_actions", OTHERS_ACTIONS)
def test_actor_loss_of_one_agent_leaves_the_other_actors_untouched(
    others_actions: str, discrete: bool, share_critic_parameters: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """
    Actor i's loss, ``-Q_i`` with mu_i(o_i) in slot i, must not move actor j != i: with ``"current"`` the
    others' actions come from their actors but as constants, with ``"buffer"`` from the batch. The actors are
    stacked (one weight tensor with an agent axis), so the other agents' slices of every gradient must be 0.
    """
    model = MADDPG(
        "MlpPolicy",
        ThreeAgentGame(discrete),
        seed=4,
        learning_starts=0,
        others_actions=others_actions,
        # The regulariser of agent j acts on actor j by design; without it the loss is the critics' term alone.
        actor_regularization=0.0,
        policy_kwargs=dict(share_critic_parameters=share_critic_parameters),
    )
    gen = th.Generator().manual_seed(5)
    obs = th.randn(16, 3, 2, generator=gen)
    stored = th.randint(0, 4, (16, 3), generator=gen).float() if discrete else th.rand(16, 3, 2, generator=gen) * 2 - 1
    batch = MultiAgentReplayBufferSamples(obs, stored, obs.flip(0), th.zeros(16, 1), th.zeros(16, 3), th.arange(16))
    batch_actions = model.policy.critic_actions(batch.actions)
    critic = model.policy.critic
    per_critic = critic.forward_per_critic
    for i in range(3):
        # Critic i alone: the summed loss is then actor i's loss (a zero weight passes an exactly zero gradient).
        keep = F.one_hot(th.tensor(i), 3).float()
        monkeypatch.setattr(critic, "forward_per_critic", lambda o, a, keep=keep: per_critic(o, a) * keep)
        model.policy.actor.zero_grad(set_to_none=True)
        loss, _ = model._actor_loss(batch, batch_actions)
        loss.backward()
        others = [j for j in range(3) if j != i]
        for name, param in model.policy.actor.named_parameters():
            assert param.grad is not None and param.grad.shape[0] == 3, name
            assert th.count_nonzero(param.grad[others]) == 0, f"actor {i}'s loss reached {name} of agents {others}"
        assert model.policy.actor.mlp.layers[0].weight.grad[i].abs().sum() > 0


def test_discrete_critic_actions_are_one_hot() -> None:
    model = MADDPG("MlpPolicy", MatchingGame(), seed=0, learning_starts=0)
    stored = th.tensor([[0.0, 4.0], [3.0, 1.0]])
    one_hot = model.policy.critic_actions(stored)
    assert one_hot.shape == (2, 2, 5)
    assert th.equal(one_hot.argmax(-1), stored.long())
    assert th.equal(one_hot.sum(-1), th.ones(2, 2))
    actions, logits = model.policy.policy_actions(th.randn(6, 2, 5))
    # Straight-through Gumbel-softmax: exactly one-hot forward.
    assert th.equal(actions.sum(-1), th.ones(6, 2)) and set(actions.unique().tolist()) <= {0.0, 1.0}
    assert logits.shape == (6, 2, 5)


def test_per_member_gradient_clipping() -> None:
    mlp = BatchedMLP(3, 4, 2, [8])
    x = th.randn(3, 5, 4)
    scale = th.tensor([100.0, 1e-3, 10.0]).view(3, 1, 1)
    (mlp(x) * scale).sum().backward()
    params = list(mlp.parameters())
    before = [p.grad.clone() for p in params]
    norms = clip_grad_norm_per_member_(params, 0.5, 3)
    from sb3_scic.common.batched_mlp import member_grad_norms

    after = member_grad_norms(params, 3)
    for m in range(3):
        if norms[m] > 0.5:
            assert after[m] == pytest.approx(0.5, rel=1e-4)
        else:  # a member below the limit is left exactly as it was
            assert all(th.equal(p.grad[m], b[m]) for p, b in zip(params, before, strict=True))
    assert norms[1] < 0.5 < norms[0]


def test_bonus_from_hook_enters_the_targets() -> None:
    from sb3_scic.maddpg import IntrinsicRewardHook

    class ConstantBonus(IntrinsicRewardHook):
        def __init__(self) -> None:
            self.attached_to: MADDPG | None = None
            self.calls = 0

        def attach(self, model: MADDPG) -> None:
            self.attached_to = model

        def reward_bonus(self, replay_data: MultiAgentReplayBufferSamples, model: MADDPG) -> th.Tensor:
            self.calls += 1
            return th.tensor([1.0, -1.0]).expand_as(replay_data.rewards)

    hook = ConstantBonus()
    model = MADDPG(
        "MlpPolicy", SumToTargetGame(), seed=0, learning_starts=32, batch_size=16, train_freq=8, intrinsic_reward=hook
    )
    assert hook.attached_to is model
    captured: list[th.Tensor] = []
    original = model.compute_target_q

    def spy(replay_data: MultiAgentReplayBufferSamples, rewards: th.Tensor) -> th.Tensor:
        captured.append(rewards - replay_data.rewards)
        return original(replay_data, rewards)

    model.compute_target_q = spy  # type: ignore[method-assign]
    model.learn(64)
    assert hook.calls == model._n_updates > 0
    assert all(th.allclose(c, th.tensor([1.0, -1.0]).expand_as(c)) for c in captured)
    assert model.logger.name_to_value["train/intrinsic_bonus_agent_0"] == pytest.approx(1.0)


def test_log_keys_per_agent() -> None:
    model = MADDPG("MlpPolicy", SumToTargetGame(), seed=0, learning_starts=16, batch_size=8, train_freq=4)
    model.learn(40)
    values = model.logger.name_to_value
    for key in ("critic_loss", "actor_loss", "q_mean"):
        assert np.isfinite(values[f"train/{key}_agent_0"]) and np.isfinite(values[f"train/{key}_agent_1"])


def test_logged_critic_loss_is_each_agents_own_batch_mean(monkeypatch: pytest.MonkeyPatch) -> None:
    """Critic i's loss is the batch mean of its own squared TD error: reduced over the batch, one per agent."""
    model = MADDPG("MlpPolicy", SumToTargetGame(), seed=6, learning_starts=0, batch_size=7)
    model.learn(1)  # sets up the logger and the progress that train() reads
    batch = hand_made_batch(2, 2, 1)
    monkeypatch.setattr(model.replay_buffer, "sample", lambda batch_size, env=None: batch)
    with th.no_grad():  # before the update, as train() computes them
        targets = model.compute_target_q(batch, batch.rewards)
        critic_losses = (model.policy.critic(batch.observations, batch.actions) - targets).square().mean(dim=0)
    model.train(gradient_steps=1, batch_size=7)
    values = model.logger.name_to_value
    for i in range(2):
        assert values[f"train/critic_loss_agent_{i}"] == pytest.approx(float(critic_losses[i]), rel=1e-5)
    assert "train/critic_loss_agent_2" not in values
    assert values["train/critic_loss"] == pytest.approx(float(critic_losses.mean()), rel=1e-5)
