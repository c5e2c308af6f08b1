"""Held-out validation against same-state draws of the behaviour policy (``action_validation_reference="same_state"``).

On a policy's data the recorded action ``pi(s^i) + noise`` carries ``pi(s^i)``, a summary of ``s^i``. Compared with
shuffled actions (from other states) a model that reads that summary off its action input "predicts better", its
action pathway passes the validation, and the uniform intervention reads the pathway as influence. Compared with
another draw at the same state, ``pi(s^i)`` plus another transition's noise, only an effect of the noise part of the
action counts.
"""

from __future__ import annotations

import io
import pathlib

import numpy as np
import pytest
import torch as th
from test_influence_linear_gaussian import exact_mutual_information

from sb3_scic import MADDPG, SCICMADDPG
from sb3_scic.experiments.run import load_filled_buffer, save_filled_buffer
from sb3_scic.influence import CausalInfluenceEstimator
from sb3_scic.influence.action_validation import same_state_actions
from sb3_scic.maddpg.buffers import MultiAgentReplayBuffer

SMALL = dict(forward_model_net_arch=(32, 32), n_samples=16, device="cpu")
# A fixed non-linear policy of each agent's own 2-d state.
POLICY_WEIGHTS = th.tensor([[2.0, -1.5], [1.0, 2.5]])
SIGMA = 0.1  # the next observations' noise in the task where the action acts


def decoded_task(n: int, seed: int) -> tuple[th.Tensor, ...]:
    """
    Each agent acts ``tanh(W s) + 0.1 noise``; each agent's next observation is the *other* agent's ``tanh(W s)``
    plus noise. Given ``s^i``, ``s^j_{t+1}`` does not depend on ``a^i``: the true CI is 0, but ``a^i`` is a noisy
    copy of the mean of ``s^j_{t+1}``, which a model can read off the action instead of computing it from ``s^i``.
    """
    generator = th.Generator().manual_seed(seed)
    obs = th.rand(n, 2, 2, generator=generator) * 2 - 1
    behaviour = th.tanh(obs @ POLICY_WEIGHTS.T)
    actions = (behaviour + 0.1 * th.randn(n, 2, 2, generator=generator)).clamp(-1, 1)
    next_obs = behaviour.flip(1) + 0.05 * th.randn(n, 2, 2, generator=generator)
    return obs, actions, next_obs, behaviour


def acting_task(n: int, seed: int) -> tuple[th.Tensor, ...]:
    """
    Agent 0 acts ``0.5 tanh(W s) + 0.5 noise`` and its action moves agent 1: ``s^1_{t+1} = a^0 + SIGMA noise``, so
    ``CI^{01} = 2 I(A + SIGMA Z; A)`` under the uniform intervention (two independent dimensions); agent 1's action
    moves nothing (``CI^{10} = 0``).
    """
    generator = th.Generator().manual_seed(seed)
    obs = th.rand(n, 2, 2, generator=generator) * 2 - 1
    behaviour = 0.5 * th.tanh(obs @ POLICY_WEIGHTS.T)
    actions = (behaviour + 0.5 * th.randn(n, 2, 2, generator=generator)).clamp(-1, 1)
    next_obs = th.empty(n, 2, 2)
    next_obs[:, 1] = actions[:, 0] + SIGMA * th.randn(n, 2, generator=generator)
    next_obs[:, 0] = obs[:, 0] + SIGMA * th.randn(n, 2, generator=generator)
    return obs, actions, next_obs, behaviour


def trained(data: tuple[th.Tensor, ...], reference: str, n_steps: int = 1000, **kwargs) -> CausalInfluenceEstimator:
    estimator = CausalInfluenceEstimator(
        2, 2, 2, estimator="gaussian_kl", seed=0, action_validation_reference=reference, **{**SMALL, **kwargs}
    )
    obs, actions, next_obs, behaviour = data
    generator = th.Generator().manual_seed(0)
    for _ in range(n_steps):
        index = th.randint(len(obs), (256,), generator=generator)
        estimator.train_step(obs[index], actions[index], next_obs[index], behaviour_actions=behaviour[index])
    return estimator


def test_same_state_draws_keep_the_behaviour_action_and_redraw_the_noise():
    generator = th.Generator().manual_seed(0)
    behaviour = th.rand(400, 3, 2, generator=generator) * 1.2 - 0.6
    actions = (behaviour + 0.1 * th.randn(400, 3, 2, generator=generator)).clamp(-1, 1)
    behaviour[300:] = float("nan")  # uniform warm-up transitions
    actions[300:] = th.rand(100, 3, 2, generator=generator) * 2 - 1
    reference = same_state_actions(actions, behaviour, th.Generator().manual_seed(1))
    assert reference.shape == actions.shape and reference.abs().max() <= 1.0
    noise, drawn_noise = actions[:300] - behaviour[:300], reference[:300] - behaviour[:300]
    for agent in range(3):
        # Each agent's noise is a permutation of the policy transitions' noise (nothing was clipped here) ...
        th.testing.assert_close(drawn_noise[:, agent].sort(dim=0).values, noise[:, agent].sort(dim=0).values)
        # ... and a warm-up transition gets another warm-up action, whole.
        th.testing.assert_close(reference[300:, agent].sort(dim=0).values, actions[300:, agent].sort(dim=0).values)
    assert (drawn_noise != noise).any(dim=-1).float().mean() > 0.95  # redrawn, not kept
    # Clipped at the action bounds.
    edge = same_state_actions(th.tensor([[[1.0]], [[-0.5]]]), th.tensor([[[0.9]], [[-0.9]]]), th.Generator().manual_seed(0))
    assert edge.abs().max() <= 1.0


def test_shuffled_validation_reads_a_decoded_action_as_influence_and_same_state_does_not():
    data, states = decoded_task(8000, 0), decoded_task(1000, 1)[0]
    shuffled, same_state = trained(data, "shuffled"), trained(data, "same_state")
    ci_shuffled, ci_same_state = shuffled.influence(states), same_state.influence(states)
    off_diagonal = ~th.eye(2, dtype=th.bool)
    # Measured: 0.59 / 0.66 nats against 0.0008 / 0.0005 (true CI 0).
    assert ci_shuffled[:, off_diagonal].mean(dim=0).min() > 0.2
    assert ci_same_state[:, off_diagonal].mean(dim=0).max() < 0.005
    assert shuffled.action_validation is not None and same_state.action_validation is not None
    th.testing.assert_close(shuffled.action_validation.action_weight_decay, th.full((2,), 3.0))  # kept at the base
    # Raised at most of the 20 validations (a gain of 0 passes one standard error about one time in six).
    assert (same_state.action_validation.action_weight_decay >= 3.0 * 1.25**10).all()


def test_same_state_validation_keeps_an_influence_through_the_noise():
    data, states = acting_task(8000, 0), acting_task(1000, 1)[0]
    estimator = trained(data, "same_state", n_samples=64)
    ci = estimator.influence(states)
    exact = 2 * exact_mutual_information(gain=1.0, sigma=SIGMA)
    # Measured: 3.31 nats against the exact 3.33; agent 1's action moves nothing.
    assert ci[:, 0, 1].mean().item() == pytest.approx(exact, rel=0.2)
    assert ci[:, 1, 0].mean().item() < 0.01


def test_the_significance_threshold_decides_which_pathways_pass():
    data = acting_task(4000, 0)
    lenient = trained(data, "same_state", n_steps=300, decay_validation_interval=25)
    strict = trained(data, "same_state", n_steps=300, decay_validation_interval=25, decay_validation_significance=1e6)
    assert lenient.action_validation is not None and strict.action_validation is not None
    # Agent 0's action moves agent 1: its pathway passes every validation unless the threshold is out of reach.
    assert lenient.action_validation.action_weight_decay[0] == 3.0
    assert strict.action_validation.action_weight_decay[0] == pytest.approx(3.0 * 1.25**12)
    with pytest.raises(ValueError, match="significance"):
        CausalInfluenceEstimator(2, 2, 2, decay_validation_significance=-1.0, **SMALL)


def test_same_state_validation_needs_behaviour_actions():
    obs, actions, next_obs, behaviour = decoded_task(64, 0)
    estimator = CausalInfluenceEstimator(2, 2, 2, estimator="gaussian_kl", action_validation_reference="same_state", **SMALL)
    with pytest.raises(ValueError, match="needs behaviour_actions"):
        estimator.train_step(obs, actions, next_obs)
    with pytest.raises(ValueError, match=r"behaviour_actions must have shape \(64, 2, 2\)"):
        estimator.train_step(obs, actions, next_obs, behaviour_actions=behaviour[:, :1])
    with pytest.raises(ValueError, match="behaviour_actions must lie in"):
        estimator.train_step(obs, actions, next_obs, behaviour_actions=behaviour * 3)
    with pytest.raises(ValueError, match="reference"):
        CausalInfluenceEstimator(2, 2, 2, action_validation_reference="recorded", **SMALL)


def maddpg(store_behaviour_actions: bool, **kwargs) -> MADDPG:
    return MADDPG(
        "MlpPolicy",
        "sb3_scic/Navigation3-v0",
        learning_starts=50,
        batch_size=32,
        train_freq=25,
        seed=0,
        replay_buffer_kwargs={"store_behaviour_actions": store_behaviour_actions},
        **kwargs,
    )


def test_the_buffer_keeps_the_action_before_its_noise_and_training_is_unchanged():
    # One after the other: building a model seeds NumPy's global generator, which the noise draws from.
    plain = maddpg(False)
    plain.learn(200)
    recording = maddpg(True)
    recording.learn(200)
    buffer = recording.replay_buffer
    assert isinstance(buffer, MultiAgentReplayBuffer) and buffer.behaviour_actions is not None
    # Collecting the behaviour actions draws nothing: the same transitions and the same trained actors.
    np.testing.assert_array_equal(buffer.actions[:200], plain.replay_buffer.actions[:200])
    for name, value in plain.policy.state_dict().items():
        th.testing.assert_close(recording.policy.state_dict()[name], value)
    behaviour = buffer.behaviour_actions[:200, 0]
    assert np.isnan(behaviour[:50]).all()  # the uniform warm-up
    assert np.isfinite(behaviour[50:]).all()
    # After it, the recorded action is the behaviour action plus the Gaussian noise (std 0.1), clipped.
    actions = buffer.actions[50:200, 0].reshape(150, 3, 2)
    noise = actions - behaviour[50:]
    inside = np.abs(actions) < 1
    assert 0.08 < noise[inside].std() < 0.12 and abs(noise[inside].mean()) < 0.01
    batch = buffer.sample(64)
    assert batch.behaviour_actions is not None and batch.behaviour_actions.shape == batch.actions.shape
    assert plain.replay_buffer.sample(4).behaviour_actions is None


def test_the_behaviour_action_is_the_actors_noise_free_action():
    model = maddpg(True, random_warmup=False)
    model.learn(60)  # one rollout of 75 steps by the initial actors (train_freq 25), then one update
    buffer = model.replay_buffer
    assert buffer.behaviour_actions is not None and buffer.pos == 75
    initial, _ = maddpg(True, random_warmup=False).predict(buffer.observations[:75, 0], deterministic=True)
    np.testing.assert_allclose(buffer.behaviour_actions[:75, 0], initial, rtol=0, atol=1e-6)
    updated, _ = model.predict(buffer.observations[:75, 0], deterministic=True)
    assert not np.allclose(buffer.behaviour_actions[:75, 0], updated)  # the update changed the actors


def test_behaviour_actions_round_trip_through_save_load_and_checkpoints(tmp_path: pathlib.Path):
    model = maddpg(True)
    model.learn(120)
    buffer = model.replay_buffer
    assert buffer.behaviour_actions is not None
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other = maddpg(True)
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    np.testing.assert_array_equal(other.replay_buffer.behaviour_actions, buffer.behaviour_actions)
    # A run's checkpoint keeps the filled slots only and refills the rest on load.
    save_filled_buffer(buffer, tmp_path / "filled.pkl")
    restored = load_filled_buffer(tmp_path / "filled.pkl")
    np.testing.assert_array_equal(restored.behaviour_actions, buffer.behaviour_actions)
    assert restored.behaviour_actions.shape == (buffer.buffer_size, 1, 3, 2)
    # And through a file-like object.
    stream = io.BytesIO()
    model.save_replay_buffer(stream)
    stream.seek(0)
    streamed = maddpg(True)
    streamed.load_replay_buffer(stream)
    assert stream.tell() > 0
    np.testing.assert_array_equal(streamed.replay_buffer.behaviour_actions, buffer.behaviour_actions)


def test_the_buffer_refuses_behaviour_actions_it_cannot_keep():
    buffer = maddpg(False).replay_buffer
    with pytest.raises(ValueError, match="store_behaviour_actions=True"):
        buffer.stage_behaviour_actions(np.zeros((1, 3, 2)))
    recording = maddpg(True).replay_buffer
    with pytest.raises(ValueError, match=r"shape \(1, 3, 2\)"):
        recording.stage_behaviour_actions(np.zeros((3, 2)))


def test_scic_keeps_behaviour_actions_only_for_same_state_validation(tmp_path: pathlib.Path):
    small = {"forward_model_net_arch": (16,), "statistics_net_arch": (16,)}
    common = dict(n_samples=8, bonus_warmup_updates=2, learning_starts=40, batch_size=16, train_freq=10, seed=3)
    same_state = {**small, "action_validation_reference": "same_state"}
    model = SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", estimator_kwargs=same_state, **common)
    assert model.replay_buffer.behaviour_actions is not None
    model.learn(120)
    validation = model.intrinsic_reward.estimator.action_validation
    assert validation is not None and validation.heldout is not None
    assert len(validation.heldout) == 6  # key, obs, actions, next_obs, context, behaviour actions
    model.save(tmp_path / "model.zip")
    loaded = SCICMADDPG.load(tmp_path / "model.zip")
    assert loaded.replay_buffer.behaviour_actions is not None
    default = SCICMADDPG("MlpPolicy", "sb3_scic/Navigation3-v0", estimator_kwargs=small, **common)
    assert default.replay_buffer.behaviour_actions is None
