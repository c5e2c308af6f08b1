"""SI's amortised scoring: the network gives the bonus only while validated, and the exact score otherwise.

``SocialInfluenceReward(scoring="amortized")`` scores a few transitions of each batch exactly (twice, with
independent counterfactual draws), checks :class:`sb3_scic.influence.amortized.AmortizedInfluence` against
them and trains it on them; these tests pin down that the bonus comes from the network only while it is
validated, that a never-validated run is the exact run bit for bit, that a validated network is close to the
exact bonus on a simple task, that the network travels with the model's ``.zip``, and that bad settings are
named.
"""

from __future__ import annotations

import argparse
import pathlib
from typing import Any

import pytest
import torch as th
from cooperative_games import SumToTargetGame
from rl_zoo3.utils import ALGOS
from torch import nn

from sb3_scic import SIMADDPG
from sb3_scic.influence.amortized import AmortizedInfluence
from sb3_scic.si import SocialInfluenceReward
from sb3_scic.si.bonus import clipped_normal_moments
from sb3_scic.zoo import MultiAgentExperimentManager, zoo_session

CONFIG = pathlib.Path(__file__).resolve().parent.parent / "zoo_configs" / "si_maddpg.yml"
FAST = dict(learning_starts=40, batch_size=32, train_freq=5, seed=3)


class FollowsAgentZero(nn.Module):
    """A known model of other agents: agent 1's next action is ``N(0.5 a^0, 0.1^2)``, agent 0's ``N(0, 0.1^2)``."""

    n_agents, action_dim, discrete = 2, 1, False

    def forward(self, obs: th.Tensor, joint_actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        mean = th.zeros_like(joint_actions)
        mean[..., 1, :] = 0.5 * joint_actions[..., 0, :]
        return mean, th.full_like(mean, 0.01)

    def forward_counterfactual(
        self, obs: th.Tensor, joint_actions: th.Tensor, agent: int, counterfactuals: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        joint = joint_actions.unsqueeze(1).repeat(1, counterfactuals.shape[1], 1, 1)
        joint[:, :, agent] = counterfactuals
        return self(obs.unsqueeze(1).expand(-1, counterfactuals.shape[1], -1, -1), joint)

    def forward_counterfactual_all(
        self, obs: th.Tensor, joint_actions: th.Tensor, counterfactuals: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        per_agent = [self.forward_counterfactual(obs, joint_actions, i, counterfactuals[:, i]) for i in range(self.n_agents)]
        means, variances = zip(*per_agent, strict=True)
        return th.stack(means, dim=1), th.stack(variances, dim=1)


class CountedInfluence:
    """Wraps ``hook.influence``, counting the transitions it scores."""

    def __init__(self, hook: SocialInfluenceReward) -> None:
        self.influence = hook.influence
        self.rows_scored = 0

    def __call__(self, obs: th.Tensor, actions: th.Tensor, model: Any, counterfactuals: th.Tensor | None = None) -> th.Tensor:
        self.rows_scored += obs.shape[0]
        return self.influence(obs, actions, model, counterfactuals=counterfactuals)


def known_moa_model(**kwargs: Any) -> tuple[SIMADDPG, SocialInfluenceReward]:
    """A filled buffer and a hook whose MOA is :class:`FollowsAgentZero` (not trained): stationary scores."""
    settings: dict[str, Any] = dict(
        scoring="amortized", alpha=1.0, n_samples=64, exploration_std=0.3, moa_updates_per_step=0,
        amortized_states=32, amortized_lead_steps=0,
        amortized_kwargs=dict(min_checks=10, memory_size=2048, train_steps=8, learning_rate=3e-3),
    )
    settings.update(kwargs)
    model = SIMADDPG("MlpPolicy", SumToTargetGame(horizon=5), **{**FAST, "learning_starts": 500}, **settings)
    model.learn(500)  # random warm-up only: fills the buffer and sets up the logger, no update
    hook = model.intrinsic_reward
    hook.next_action_model = FollowsAgentZero()  # type: ignore[assignment]
    return model, hook


def exact_bonus(hook: SocialInfluenceReward, batch: Any, model: SIMADDPG) -> th.Tensor:
    """The exact path's bonus on a batch, with the hook's own counterfactual stream."""
    with th.no_grad():
        return hook.alpha * hook.influence(batch.observations, model.policy.critic_actions(batch.actions), model).sum(dim=2)


def test_amortised_bonus_only_while_validated(monkeypatch: pytest.MonkeyPatch) -> None:
    model, hook = known_moa_model()
    counted = CountedInfluence(hook)
    monkeypatch.setattr(hook, "influence", counted)
    assert hook.amortizer is not None
    for update in range(100):
        batch = model.replay_buffer.sample(64)
        validated_before = hook.amortizer.validated
        rows_before = counted.rows_scored
        hook.reward_bonus(batch, model)
        validated = hook.amortizer.validated
        # The check of this update runs before the bonus: the bonus follows the network's state after it.
        assert hook.last_scoring == ("amortized" if validated else "exact")
        # Every update scores the subsample twice; the whole batch only while the network is not validated.
        assert counted.rows_scored - rows_before == 2 * 32 + (0 if validated else 64)
        if update < 9:
            assert not validated and not validated_before  # fewer than min_checks checks
    assert hook.amortizer.validated, "the network never validated on stationary scores"
    # Validated: the bonus is the network's prediction.
    batch = model.replay_buffer.sample(64)
    bonus = hook.reward_bonus(batch, model)
    assert bonus is not None and hook.last_scoring == "amortized"
    actions = model.policy.critic_actions(batch.actions)
    with th.no_grad():
        prediction = hook.amortizer(hook.amortizer_inputs(batch.observations, actions, model)).sum(dim=2)
    assert th.equal(bonus, hook.alpha * prediction)
    # No longer validated: the next bonus is the exact one again, on the same batch and counterfactual draws.
    monkeypatch.setattr(AmortizedInfluence, "validated", property(lambda self: False))
    state = hook.generator.get_state()  # type: ignore[union-attr]
    bonus = hook.reward_bonus(batch, model)
    assert bonus is not None and hook.last_scoring == "exact"
    hook.generator.set_state(state)  # type: ignore[union-attr]
    assert th.equal(bonus, exact_bonus(hook, batch, model))


def recorded_run(scoring: str, monkeypatch: pytest.MonkeyPatch, **kwargs: Any) -> tuple[SIMADDPG, list[th.Tensor]]:
    """A short SI run that records the bonus of every update."""
    model = SIMADDPG("MlpPolicy", SumToTargetGame(horizon=5), alpha=0.5, n_samples=8, scoring=scoring, **FAST, **kwargs)
    bonuses: list[th.Tensor] = []
    hook = model.intrinsic_reward
    original = hook.reward_bonus

    def recorded(replay_data: Any, host: Any) -> th.Tensor | None:
        bonus = original(replay_data, host)
        assert bonus is not None
        bonuses.append(bonus.clone())
        return bonus

    monkeypatch.setattr(hook, "reward_bonus", recorded)
    model.learn(40 + 100)
    return model, bonuses


@pytest.mark.parametrize("how", ["impossible_check", "check_forced_to_fail"])
def test_never_validated_network_leaves_the_exact_bonus_on_every_update(how: str, monkeypatch: pytest.MonkeyPatch) -> None:
    exact_model, exact_bonuses = recorded_run("exact", monkeypatch)
    if how == "impossible_check":
        # More checks than the run has updates: the network is trained but can never be validated.
        amortized_model, amortized_bonuses = recorded_run(
            "amortized", monkeypatch, amortized_kwargs=dict(min_checks=10**9)
        )
    else:
        monkeypatch.setattr(AmortizedInfluence, "validated", property(lambda self: False))
        amortized_model, amortized_bonuses = recorded_run("amortized", monkeypatch)
    hook = amortized_model.intrinsic_reward
    assert hook.amortizer is not None and int(hook.amortizer.check_count) == 20  # trained at every update
    assert hook.last_scoring == "exact" and exact_model.intrinsic_reward.last_scoring is None
    # The same bonus on every update (the amortised network draws from a stream of its own), so the same run.
    assert len(amortized_bonuses) == len(exact_bonuses) == 20
    for exact, amortized in zip(exact_bonuses, amortized_bonuses, strict=True):
        assert th.equal(exact, amortized)
    for key, value in exact_model.policy.state_dict().items():
        assert th.equal(value, amortized_model.policy.state_dict()[key]), key


def test_validated_bonus_is_close_to_the_exact_one_on_a_simple_task() -> None:
    model, hook = known_moa_model()
    assert hook.amortizer is not None
    for _ in range(100):
        hook.reward_bonus(model.replay_buffer.sample(64), model)
    assert hook.amortizer.validated and hook.last_scoring == "amortized"
    # Fresh transitions the network has not been trained on.
    batch = model.replay_buffer.sample(512)
    actions = model.policy.critic_actions(batch.actions)
    with th.no_grad():
        amortized = hook.amortizer(hook.amortizer_inputs(batch.observations, actions, model))
    exact = exact_bonus(hook, batch, model)
    amortized_bonus = hook.alpha * amortized.sum(dim=2)
    assert float(exact.mean()) > 0.1  # a clear influence of agent 0 on agent 1 to be learned
    # Stated tolerance: correlation >= 0.95, mean within 10 %, mean absolute error <= 20 % of the mean bonus.
    assert float(th.corrcoef(th.stack([amortized_bonus[:, 0], exact[:, 0]]))[0, 1]) >= 0.95
    assert float(amortized_bonus.mean() / exact.mean()) == pytest.approx(1.0, abs=0.1)
    assert float((amortized_bonus - exact).abs().mean()) <= 0.2 * float(exact.mean())
    # Agent 1 has no influence (the known model ignores its action): exactly 0, and the network's is small.
    assert float(exact[:, 1].abs().max()) < 1e-6
    assert float(amortized_bonus[:, 1].mean()) < 0.05 * float(exact[:, 0].mean())


def test_the_network_starts_with_its_lead_before_the_bonus() -> None:
    # Bonus from step 100, the network from step 100 - 40 = 60: updates at steps 45, 50, 55 train nothing.
    model = SIMADDPG("MlpPolicy", SumToTargetGame(horizon=5), n_samples=8, scoring="amortized",
                     bonus_warmup_steps=100, amortized_lead_steps=40, **FAST)
    model.learn(55)
    hook = model.intrinsic_reward
    assert hook.amortizer is not None and int(hook.amortizer.check_count) == 0 and hook.last_scoring is None
    model.learn(40, reset_num_timesteps=False)  # to step 95: 8 updates (60 .. 95) before the bonus
    assert int(hook.amortizer.check_count) == 8 and hook.last_scoring is None
    model.learn(5, reset_num_timesteps=False)  # the update at step 100 adds the bonus
    assert int(hook.amortizer.check_count) == 9 and hook.last_scoring == "exact"
    # alpha = 0: no bonus, so no network either.
    model = SIMADDPG("MlpPolicy", SumToTargetGame(horizon=5), alpha=0.0, n_samples=8, scoring="amortized", **FAST)
    model.learn(100)
    assert model.intrinsic_reward.amortizer is not None and int(model.intrinsic_reward.amortizer.check_count) == 0


def test_zip_round_trip_restores_the_network_and_its_checks(tmp_path: pathlib.Path) -> None:
    model = SIMADDPG("MlpPolicy", SumToTargetGame(horizon=5), alpha=0.1, n_samples=8, scoring="amortized",
                     amortized_states=8, amortized_kwargs=dict(memory_size=64), **FAST)
    model.learn(120)
    model.save(tmp_path / "si.zip")
    loaded = SIMADDPG.load(tmp_path / "si.zip", env=model.get_env())
    assert loaded.scoring == "amortized" and loaded.amortized_kwargs == dict(memory_size=64)
    saved, restored = model.intrinsic_reward.amortizer, loaded.intrinsic_reward.amortizer
    assert saved is not None and restored is not None
    assert int(saved.memory_filled) > 0 and int(saved.check_count) == 16
    for key, value in saved.state_dict().items():
        assert th.equal(value, restored.state_dict()[key]), key
    moments = [opt.state_dict()["state"][0]["exp_avg_sq"] for opt in (saved.optimizer, restored.optimizer)]
    assert th.equal(*moments)
    # The exact path saves no network.
    exact = SIMADDPG("MlpPolicy", SumToTargetGame(horizon=5), n_samples=8, **FAST)
    assert exact.intrinsic_reward.amortizer is None
    assert not any("amortizer" in name for name in exact._get_torch_save_params()[0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(scoring="fast"), r"scoring must be one of \('amortized', 'exact'\), got 'fast'"),
        (dict(amortized_states=1), "amortized_states must be >= 2"),
        (dict(amortized_states=4.0), "amortized_states must be an integer"),
        (dict(amortized_lead_steps=-1), "amortized_lead_steps must be >= 0"),
        (dict(amortized_kwargs=[("memory_size", 8)]), "amortized_kwargs must be a dict"),
        (dict(amortized_kwargs=dict(obs_dim=4)), r"amortized_kwargs got unknown or reserved key\(s\) \['obs_dim'\]"),
        (dict(amortized_kwargs=dict(memroy_size=8)), r"amortized_kwargs got unknown or reserved key\(s\) \['memroy_size'\]"),
        (dict(scoring="amortized", amortized_kwargs=dict(memory_size=0)), "memory_size must be a positive integer"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SIMADDPG("MlpPolicy", SumToTargetGame(), **kwargs)


@pytest.mark.parametrize(
    ("custom", "match"),
    [
        ({"scoring": "amortised"}, "scoring must be one of"),
        ({"amortized_states": 0}, "amortized_states must be >= 2"),
    ],
)
def test_zoo_names_a_bad_scoring_setting_with_its_file(custom: dict[str, Any], match: str, tmp_path: pathlib.Path) -> None:
    manager = MultiAgentExperimentManager(
        argparse.Namespace(), "si_maddpg", "sb3_scic/Navigation3-v0", str(tmp_path), hyperparams=custom,
        config=str(CONFIG), seed=0, verbose=0,
    )
    with zoo_session():
        assert ALGOS["si_maddpg"] is SIMADDPG
        with pytest.raises(ValueError, match=rf"si_maddpg\.yml.*{match}"):
            manager.check_hyperparameters(custom)


def test_zoo_yaml_scoring_builds_the_amortised_hook(tmp_path: pathlib.Path) -> None:
    # As rl_zoo3's setup_experiment builds the model, minus the log folders (tests/test_zoo_configs.py).
    custom = {"scoring": "amortized", "amortized_states": 16, "amortized_kwargs": {"memory_size": 256},
              "buffer_size": 1000}
    manager = MultiAgentExperimentManager(
        argparse.Namespace(), "si_maddpg", "sb3_scic/Navigation3-v0", str(tmp_path), hyperparams=custom,
        config=str(CONFIG), seed=0, verbose=0,
    )
    with zoo_session():
        hyperparams, saved = manager.read_hyperparameters()
        hyperparams, manager.env_wrapper, manager.callbacks, manager.vec_env_wrapper = manager._preprocess_hyperparams(
            hyperparams
        )
        env = manager.create_envs(manager.n_envs, no_log=True)
        hyperparams = manager._preprocess_action_noise(hyperparams, saved, env)
        model = ALGOS["si_maddpg"](env=env, seed=0, verbose=0, device="cpu", **hyperparams)
    assert isinstance(model, SIMADDPG)
    hook = model.intrinsic_reward
    assert (hook.scoring, hook.amortized_states) == ("amortized", 16)
    assert hook.amortizer is not None and hook.amortizer.memory_size == 256
    env.close()


@pytest.mark.parametrize(("mean", "std"), [(0.0, 0.1), (0.95, 0.1), (-0.98, 0.2), (1.5, 0.2), (0.3, 2.0)])
def test_clipped_normal_moments_match_numerical_integration(mean: float, std: float) -> None:
    # The clipped variable puts the tails' mass on -1 and 1 and keeps the density in between.
    grid = th.linspace(-1.0, 1.0, 200_001, dtype=th.float64)
    normal = th.distributions.Normal(th.tensor(mean, dtype=th.float64), th.tensor(std, dtype=th.float64))
    density = normal.log_prob(grid).exp()
    tails = normal.cdf(th.tensor(-1.0, dtype=th.float64)), 1.0 - normal.cdf(th.tensor(1.0, dtype=th.float64))
    first = th.trapezoid(grid * density, grid) - tails[0] + tails[1]
    second = th.trapezoid(grid.square() * density, grid) + tails[0] + tails[1]
    got_mean, got_var = clipped_normal_moments(th.tensor(mean, dtype=th.float64), th.tensor(std, dtype=th.float64))
    assert float(got_mean) == pytest.approx(float(first), abs=1e-7)
    assert float(got_var) == pytest.approx(float(second - first.square()), abs=1e-7)


@pytest.mark.parametrize(("exploration_std", "min_correlation", "mean_tolerance"), [(0.3, 0.9, 0.15), (0.05, 0.99, 0.02)])
def test_sigma_points_have_the_counterfactuals_moments_and_score_close_to_the_exact_path(
    exploration_std: float, min_correlation: float, mean_tolerance: float
) -> None:
    model, hook = known_moa_model(exploration_std=exploration_std)
    batch = model.replay_buffer.sample(256)
    actions = model.policy.critic_actions(batch.actions)
    points = hook.sigma_point_actions(batch.observations, model)
    assert points.shape == (256, 2, 2, 1)
    # Two equally weighted points per action dimension: the clipped counterfactuals' mean and variance.
    with th.no_grad():
        centre = model.policy.actor(batch.observations)
    mean, var = clipped_normal_moments(centre, th.full_like(centre, exploration_std))
    inside = (points.abs() < 1.0).all(dim=2)  # neither point clipped at a bound
    assert bool(inside.any())
    assert th.allclose(points.mean(dim=2)[inside], mean[inside], atol=1e-6)
    assert th.allclose(points.var(dim=2, unbiased=False)[inside], var[inside], atol=1e-6)
    # The quadrature is the exact path's formula on those points. It is not the Monte-Carlo score: two points
    # stand for the whole counterfactual distribution, which is coarse where the MOA's response to it spreads
    # wider than its own variance (std 0.3: 0.15 against 0.1) and close where it is narrow (std 0.05).
    quadrature = hook.sigma_point_influence(batch.observations, actions, model)
    looped = hook.influence(batch.observations, actions, model, counterfactuals=points)
    assert th.allclose(quadrature, looped, rtol=1e-5, atol=1e-7)
    exact = hook.influence(batch.observations, actions, model)
    assert float(th.corrcoef(th.stack([quadrature[:, 0, 1], exact[:, 0, 1]]))[0, 1]) > min_correlation
    assert float(quadrature[:, 0, 1].mean() / exact[:, 0, 1].mean()) == pytest.approx(1.0, abs=mean_tolerance)
    # The amortised network reads it: log1p of every ordered pair after the state, actions and offsets.
    inputs = hook.amortizer_inputs(batch.observations, actions, model)
    assert inputs.shape[1] == 2 * (model.spec.obs_dim + 2 * 1) + 2
    assert th.equal(inputs[:, -2:], th.log1p(quadrature[:, [0, 1], [1, 0]]))
