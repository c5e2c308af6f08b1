"""PMIC's release protocol: its update schedule, its decaying Ornstein-Uhlenbeck noise and its team critic."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from cooperative_games import SumToTargetGame
from test_maddpg_train import hand_made_batch, member_forward

import sb3_scic  # noqa: F401  (registers the env ids)
from sb3_scic.maddpg import MADDPG, DecayingOrnsteinUhlenbeckNoise
from sb3_scic.zoo import joint_action_noise

CONFIG_DIR = Path(__file__).resolve().parent.parent / "zoo_configs"


def protocol_model(env: gym.Env, **kwargs: object) -> MADDPG:
    """MADDPG with the protocol's settings of zoo_configs/maddpg_pmic_protocol.yml, smaller where a test needs it."""
    shape = env.action_space.shape
    assert shape is not None
    settings: dict[str, object] = dict(
        learning_rate=1e-4,
        critic_learning_rate=1e-3,
        batch_size=1024,
        learning_starts=1024,
        random_warmup=False,
        train_freq=100,
        gradient_steps=1,
        action_noise=DecayingOrnsteinUhlenbeckNoise(np.zeros(shape)),
        others_actions="current",
        actor_regularization=0.0,
        policy_kwargs=dict(net_arch=[64, 64], critic="team"),
        seed=0,
        device="cpu",
    )
    settings.update(kwargs)
    return MADDPG("MlpPolicy", env, **settings)  # type: ignore[arg-type]


def test_updates_come_at_the_release_steps(monkeypatch: pytest.MonkeyPatch) -> None:
    # run_maxminMADDPG.py: one update at an episode end when total_timesteps >= 1024 and % 100 == 0.
    model = protocol_model(gym.make("sb3_scic/PredatorPrey3-v0"), batch_size=64)
    steps_at_update: list[int] = []
    original = model.train

    def spy(gradient_steps: int, batch_size: int = 100) -> None:
        steps_at_update.append(model.num_timesteps)
        original(gradient_steps, batch_size)

    monkeypatch.setattr(model, "train", spy)
    model.learn(2500)
    assert steps_at_update == list(range(1100, 2501, 100))
    assert len(steps_at_update) == 15
    assert model._n_updates == 15
    # Every update falls on an episode end: 25-step episodes, 100 of them in 2500 steps.
    assert all(step % 25 == 0 for step in steps_at_update)
    noise = model.action_noise
    assert isinstance(noise, DecayingOrnsteinUhlenbeckNoise)
    assert noise.episodes == 100


def test_no_random_warmup_acts_with_the_actors_from_the_first_step() -> None:
    env = gym.make("sb3_scic/PredatorPrey3-v0")
    shape = env.action_space.shape
    assert shape is not None
    silent = DecayingOrnsteinUhlenbeckNoise(np.zeros(shape), initial_scale=0.0)
    model = protocol_model(env, action_noise=silent, batch_size=64)
    model.learn(100)
    # No update happened yet (learning_starts 1024), so the stored actions are the initial actors' outputs.
    assert model._n_updates == 0
    stored_obs = th.as_tensor(model.replay_buffer.observations[:100, 0])
    stored_actions = th.as_tensor(model.replay_buffer.actions[:100, 0]).reshape(100, 3, 2)
    with th.no_grad():
        expected = model.policy.actor(stored_obs)
    th.testing.assert_close(stored_actions, expected)
    # With SB3's warm-up the same steps are uniform draws, which the actors do not produce.
    warm = protocol_model(gym.make("sb3_scic/PredatorPrey3-v0"), action_noise=silent, batch_size=64, random_warmup=True)
    warm.learn(100)
    with th.no_grad():
        actors = warm.policy.actor(th.as_tensor(warm.replay_buffer.observations[:100, 0]))
    assert not th.allclose(th.as_tensor(warm.replay_buffer.actions[:100, 0]).reshape(100, 3, 2), actors)


@pytest.mark.parametrize("episodes", [0, 1, 7, 12_500, 24_999, 25_000, 30_000])
def test_noise_scale_decays_linearly_over_episodes(episodes: int) -> None:
    noise = DecayingOrnsteinUhlenbeckNoise(np.zeros((3, 2)))
    for _ in range(episodes):
        noise()
        noise.reset()
    assert noise.episodes == episodes
    assert noise.scale == pytest.approx(0.3 * max(0.0, 1.0 - episodes / 25_000), abs=1e-15)


def test_reset_without_steps_counts_no_episode() -> None:
    # SB3 resets the noise at the start of every learn(): at an episode boundary that must not count.
    noise = DecayingOrnsteinUhlenbeckNoise(np.zeros((3, 2)))
    noise.reset()
    noise()
    noise.reset()
    noise.reset()
    assert noise.episodes == 1


def test_shared_process_follows_theta_and_sigma_on_a_fixed_seed() -> None:
    theta, sigma, scale = 0.15, 0.2, 0.3
    noise = DecayingOrnsteinUhlenbeckNoise(np.zeros((3, 2)), sigma=sigma, theta=theta, initial_scale=scale)
    np.random.seed(11)
    values = [noise() for _ in range(4)]
    # The release's OUNoise: one 2-D process, advanced once per agent call, in agent order.
    np.random.seed(11)
    x = np.zeros(2)
    expected = []
    for _ in range(4):
        step = []
        for _agent in range(3):
            x = x + theta * (0.0 - x) + sigma * np.random.randn(2)
            step.append(scale * x)
        expected.append(np.stack(step))
    # Bit for bit: one draw of all agents' innovations per call is the stream of one draw per agent call.
    np.testing.assert_array_equal(np.stack(values), np.stack(expected))
    noise.reset()
    np.testing.assert_array_equal(noise.state, np.zeros((3, 2)))


def test_independent_processes_follow_theta_and_sigma() -> None:
    noise = DecayingOrnsteinUhlenbeckNoise(np.zeros((2, 2)), sigma=0.5, theta=0.25, initial_scale=1.0, shared_process=False)
    np.random.seed(5)
    first, second = noise(), noise()
    np.random.seed(5)
    d1, d2 = np.random.normal(size=(2, 2)), np.random.normal(size=(2, 2))
    x1 = 0.5 * d1
    np.testing.assert_allclose(first, x1)
    np.testing.assert_allclose(second, x1 - 0.25 * x1 + 0.5 * d2)


def test_noise_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="decay_episodes"):
        DecayingOrnsteinUhlenbeckNoise(np.zeros((3, 2)), decay_episodes=0)
    with pytest.raises(ValueError, match="joint action shape"):
        DecayingOrnsteinUhlenbeckNoise(np.zeros(2))
    with pytest.raises(ValueError, match="equal across agents"):
        DecayingOrnsteinUhlenbeckNoise(np.zeros((2, 2)), sigma=np.array([[0.1, 0.1], [0.2, 0.2]]))


def test_zoo_builds_the_release_noise() -> None:
    noise = joint_action_noise("decaying-ornstein-uhlenbeck", 0.2, (3, 2))
    assert isinstance(noise, DecayingOrnsteinUhlenbeckNoise)
    assert (noise.initial_scale, noise.decay_episodes, noise.shared_process) == (0.3, 25_000, True)
    with pytest.raises(ValueError, match="unknown noise_type 'pink'"):
        joint_action_noise("pink", 0.2, (3, 2))


def test_team_critic_has_one_target_per_transition_from_agent_0s_reward() -> None:
    model = MADDPG(
        "MlpPolicy", SumToTargetGame(), gamma=0.9, seed=1, learning_starts=0, policy_kwargs=dict(critic="team")
    )
    for p in model.policy.actor_target.parameters():
        p.data.normal_()
    for p in model.policy.critic_target.parameters():
        p.data.normal_()
    batch = hand_made_batch(2, 2, 1)
    rewards = model.policy.critic_rewards(batch.rewards)
    th.testing.assert_close(rewards, batch.rewards[:, :1])
    bonus = th.tensor([[1.0, 3.0]]).expand(7, 2)
    th.testing.assert_close(model.policy.critic_rewards(batch.rewards, bonus), batch.rewards[:, :1] + 2.0)
    targets = model.compute_target_q(batch, rewards)
    next_obs = batch.next_observations
    next_actions = th.stack(
        [th.tanh(member_forward(model.policy.actor_target.mlp, i, next_obs[:, i])) for i in range(2)], dim=1
    )
    joint = th.cat([next_obs.flatten(1), next_actions.flatten(1)], dim=1)
    expected = batch.rewards[:, :1] + 0.9 * (1 - batch.dones) * member_forward(model.policy.critic_target.mlp, 0, joint)
    assert targets.shape == (7, 1)
    th.testing.assert_close(targets, expected, rtol=1e-5, atol=1e-5)
    assert model.policy.critic.mlp.n_members == 1


def test_every_actor_learns_through_the_team_critic_with_the_current_actions() -> None:
    model = MADDPG(
        "MlpPolicy",
        SumToTargetGame(),
        seed=2,
        learning_starts=0,
        others_actions="current",
        actor_regularization=0.0,
        policy_kwargs=dict(critic="team"),
    )
    batch = hand_made_batch(2, 2, 1)
    actor = model.policy.actor
    loss, per_agent = model._actor_loss(batch, batch.actions)
    ours = th.autograd.grad(loss, list(actor.parameters()))
    # The release's actor loss: one evaluation of the team critic on every agent's current action.
    obs = batch.observations
    release_loss = -model.policy.critic(obs, actor(obs)).mean()
    release = th.autograd.grad(release_loss, list(actor.parameters()))
    for mine, theirs in zip(ours, release, strict=True):
        th.testing.assert_close(mine, theirs, rtol=1e-5, atol=1e-7)
    # Both actors get a gradient: each one's action enters the critic.
    weight_grad = ours[0]
    assert all(weight_grad[i].abs().sum() > 0 for i in range(2))
    assert per_agent.shape == (2,)


def test_team_critic_refuses_shared_critic_parameters() -> None:
    with pytest.raises(ValueError, match="critic='team' is one network already"):
        MADDPG("MlpPolicy", SumToTargetGame(), policy_kwargs=dict(critic="team", share_critic_parameters=True))
    with pytest.raises(ValueError, match="critic"):
        MADDPG("MlpPolicy", SumToTargetGame(), policy_kwargs=dict(critic="shared"))


def test_team_critic_model_round_trips(tmp_path: Path) -> None:
    model = protocol_model(gym.make("sb3_scic/Line3-v0"), batch_size=32, learning_starts=100)
    model.learn(300)
    model.save(tmp_path / "team.zip")
    loaded = MADDPG.load(tmp_path / "team.zip", device="cpu")
    assert loaded.policy.critic_layout == "team"
    assert loaded.policy.critic.n_outputs == 1
    for name, tensor in model.policy.state_dict().items():
        th.testing.assert_close(loaded.policy.state_dict()[name], tensor, rtol=0, atol=0)
    noise = loaded.action_noise
    assert isinstance(noise, DecayingOrnsteinUhlenbeckNoise)
    assert noise.episodes == 12
