"""MADDPGPolicy.predict's short path gives SB3's actions bit for bit, and is the path taken."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.policies import BasePolicy

from sb3_scic import MADDPG
from sb3_scic.maddpg.policies import MADDPGPolicy, MultiAgentActor
from tests.cooperative_games import SumToTargetGame


def _policy(**policy_kwargs: object) -> MADDPGPolicy:
    model = MADDPG("MlpPolicy", SumToTargetGame(), seed=3, learning_starts=0, policy_kwargs=policy_kwargs)
    return model.policy


def _observations(policy: MADDPGPolicy, *batch: int) -> np.ndarray:
    shape = (*batch, *policy.observation_space.shape)
    return np.random.default_rng(7).normal(scale=3.0, size=shape).astype(np.float32)


@pytest.mark.parametrize("share", [False, True])
@pytest.mark.parametrize("batch", [(), (1,), (5,)])
def test_short_path_equals_sb3_predict(share: bool, batch: tuple[int, ...]) -> None:
    policy = _policy(share_actor_parameters=share)
    obs = _observations(policy, *batch)
    for deterministic in (False, True):
        fast, _ = policy.predict(obs, deterministic=deterministic)
        reference, _ = BasePolicy.predict(policy, obs, deterministic=deterministic)
        assert fast.shape == reference.shape == (*batch, *policy.action_space.shape)
        assert fast.dtype == reference.dtype
        np.testing.assert_array_equal(fast, reference)


def test_short_path_skips_sb3_conversion_and_other_inputs_do_not(monkeypatch: pytest.MonkeyPatch) -> None:
    policy = _policy()
    obs = _observations(policy, 2)
    expected, _ = BasePolicy.predict(policy, obs)

    def refuse(observation: object) -> None:
        raise AssertionError("SB3's obs_to_tensor was called")

    monkeypatch.setattr(policy, "obs_to_tensor", refuse)
    np.testing.assert_array_equal(policy.predict(obs)[0], expected)
    # float64 arrays and lists take SB3's own path, which converts them.
    for other in (obs.astype(np.float64), obs.tolist()):
        with pytest.raises(AssertionError, match="obs_to_tensor"):
            policy.predict(other)  # type: ignore[arg-type]


def test_act_equals_forward_and_runs_no_hooks() -> None:
    actor = _policy().actor
    obs = th.as_tensor(_observations(_policy(), 4))
    calls: list[int] = []
    actor.mlp.layers[0].register_forward_hook(lambda *args: calls.append(1))
    with th.no_grad():
        forward = actor(obs)
        assert calls == [1]
        np.testing.assert_array_equal(actor.act(obs).numpy(), forward.numpy())
    assert calls == [1]


def test_a_subclass_actor_keeps_its_own_forward(monkeypatch: pytest.MonkeyPatch) -> None:
    class ShiftedActor(MultiAgentActor):
        def forward(self, obs: th.Tensor) -> th.Tensor:
            return super().forward(obs) * 0.5

    policy = _policy()
    shifted = ShiftedActor(policy.spec.n_agents, policy.spec.obs_dim, policy.spec.action_dim, [64, 64])
    shifted.load_state_dict(policy.actor.state_dict())
    obs = _observations(policy, 1)
    plain, _ = policy.predict(obs, deterministic=True)
    monkeypatch.setattr(policy, "actor", shifted)
    halved, _ = policy.predict(obs, deterministic=True)
    np.testing.assert_allclose(halved, 0.5 * plain, rtol=1e-6)


def test_moving_the_policy_forgets_its_device() -> None:
    policy = _policy()
    policy.predict(_observations(policy, 1))
    assert policy._parameters_on_cpu is True
    policy.to("cpu")
    assert policy._parameters_on_cpu is None
