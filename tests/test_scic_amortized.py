"""The amortised influence network: it learns a known CI, checks itself against fresh scores, and falls back.

``AmortizedInfluence`` replaces the full Monte-Carlo score of every sampled transition by a network
trained on fresh scores of a subsample; these tests pin down what it may and may not do: learn a
known function of agent i's observation, keep the newest scores, refuse to serve the bonus until it
agrees with fresh scores as well as they agree with each other, and travel with the model's ``.zip``.
"""

from __future__ import annotations

import pathlib

import pytest
import torch as th
from cooperative_games import SumToTargetGame

from sb3_scic import MADDPG, SCICMADDPG
from sb3_scic.influence.amortized import AmortizedInfluence
from sb3_scic.scic import SCICConfig, SCICIntrinsicReward

N_AGENTS, OBS_DIM = 3, 4


def known_influence(obs: th.Tensor) -> th.Tensor:
    """``ci[b, i, j] = (j + 1) * |obs[b, i, 0]|`` off the diagonal: a function of agent i's observation only."""
    n = obs.shape[1]
    ci = obs[:, :, :1].abs() * th.arange(1, n + 1, dtype=th.float32).view(1, 1, n)
    return ci * (1 - th.eye(n))


def identity(obs: th.Tensor) -> th.Tensor:
    return obs


def make_amortizer(**kwargs: object) -> AmortizedInfluence:
    th.manual_seed(0)
    return AmortizedInfluence(N_AGENTS, OBS_DIM, OBS_DIM, **kwargs)  # type: ignore[arg-type]


def test_output_has_the_influence_layout() -> None:
    amortizer = make_amortizer()
    ci = amortizer(th.randn(7, N_AGENTS, OBS_DIM))
    assert ci.shape == (7, N_AGENTS, N_AGENTS)
    assert th.all(ci.diagonal(dim1=1, dim2=2) == 0) and th.all(ci >= 0)
    # off_diagonal keeps exactly the entries j != i, in the order j = 0..N-1 without i.
    full = th.arange(N_AGENTS * N_AGENTS, dtype=th.float32).view(1, N_AGENTS, N_AGENTS)
    assert amortizer.off_diagonal(full)[0].tolist() == [[1, 2], [3, 5], [6, 7]]


def test_learns_a_known_influence_and_validates_it() -> None:
    amortizer = make_amortizer(memory_size=2048, batch_size=256, train_steps=4, learning_rate=3e-3)
    generator = th.Generator().manual_seed(1)
    held_out = th.randn(64, N_AGENTS, OBS_DIM, generator=generator)

    @th.no_grad()
    def correlation_with_truth() -> float:
        off = [amortizer.off_diagonal(ci).flatten() for ci in (amortizer(held_out), known_influence(held_out))]
        return float(th.corrcoef(th.stack(off))[0, 1])

    untrained = correlation_with_truth()
    for _ in range(300):
        obs = th.randn(16, N_AGENTS, OBS_DIM, generator=generator)
        scores = known_influence(obs)
        # Two "evaluations" with independent noise, as two Monte-Carlo scores would have.
        noisy = [scores + 0.1 * th.randn(scores.shape, generator=generator) * (1 - th.eye(N_AGENTS)) for _ in range(2)]
        check = amortizer.check(obs, noisy[0], noisy[1])
        amortizer.remember(obs, 0.5 * (noisy[0] + noisy[1]))
        amortizer.train_on_memory(identity, n_newest=16, generator=generator)
    prediction, truth = amortizer(held_out).detach(), known_influence(held_out)
    assert untrained < 0.5 < 0.97 < correlation_with_truth()
    assert float(prediction.sum() / truth.sum()) == pytest.approx(1.0, abs=0.05)
    # A network that fits the noiseless function agrees with noisy scores better than they agree with each other.
    assert check["correlation"] > check["between_correlation"]
    assert amortizer.validated


def test_not_validated_while_it_disagrees_with_fresh_scores() -> None:
    amortizer = make_amortizer(min_checks=5)
    generator = th.Generator().manual_seed(2)
    for _ in range(30):
        obs = th.randn(16, N_AGENTS, OBS_DIM, generator=generator)
        # Nearly noiseless scores that the untrained network cannot match.
        scores = known_influence(obs)
        amortizer.check(obs, scores, scores + 1e-3 * th.rand(scores.shape, generator=generator))
    assert int(amortizer.check_count) == 30 and not amortizer.validated
    between, with_scores, _, _, _ = amortizer.check_average.tolist()
    assert between > 0.99 and with_scores < between - amortizer.correlation_margin


def test_not_validated_when_the_mean_is_off() -> None:
    amortizer = make_amortizer(min_checks=3)
    obs = th.randn(16, N_AGENTS, OBS_DIM)
    exact = amortizer(obs)  # scores equal to the prediction: perfect correlation...
    for _ in range(5):
        amortizer.check(obs, exact, exact)
    assert amortizer.validated
    for _ in range(40):
        amortizer.check(obs, 1.5 * exact, 1.5 * exact)  # ...but the scores are now 50 % larger
    assert not amortizer.validated


def test_memory_keeps_the_newest_scores() -> None:
    amortizer = make_amortizer(memory_size=8)
    for start in range(0, 12, 3):  # 12 states in chunks of 3: 4 overwrite the oldest
        obs = th.arange(start, start + 3, dtype=th.float32).view(3, 1, 1).expand(3, N_AGENTS, OBS_DIM).contiguous()
        amortizer.remember(obs, known_influence(obs))
    assert int(amortizer.memory_filled) == 8 and int(amortizer.memory_position) == 4
    assert sorted(amortizer.memory_obs[:, 0, 0].tolist()) == [float(v) for v in range(4, 12)]
    th.testing.assert_close(amortizer.memory_scores, amortizer.off_diagonal(known_influence(amortizer.memory_obs)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(memory_size=0), "memory_size must be a positive integer"),
        (dict(train_steps=1.5), "train_steps must be a positive integer"),
        (dict(learning_rate=float("nan")), "learning_rate must be in"),
        (dict(mean_tolerance=0.0), "mean_tolerance must be in"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make_amortizer(**kwargs)


# --- inside SCIC ----------------------------------------------------------------------------------------


class KnownInfluence:
    """Stands in for ``estimator.influence``: the known CI plus independent noise per call, counting rows."""

    def __init__(self, noise: float = 0.05) -> None:
        self.noise = noise
        self.rows_scored = 0
        self.generator = th.Generator().manual_seed(3)

    def __call__(self, obs: th.Tensor, action_pool: th.Tensor | None = None) -> th.Tensor:
        self.rows_scored += obs.shape[0]
        ci = known_influence(obs)
        noise = self.noise * th.randn(ci.shape, generator=self.generator) * (1 - th.eye(obs.shape[1]))
        return (ci + noise).clamp(min=0.0)


def make_hooked_model(**config: object) -> tuple[MADDPG, SCICIntrinsicReward, KnownInfluence]:
    settings = dict(mi_estimator="gaussian_kl", n_samples=8, alpha=1.0,
                    estimator_kwargs=dict(forward_model_net_arch=(16,)), **config)
    hook = SCICIntrinsicReward(SCICConfig(**settings))  # type: ignore[arg-type]
    model = MADDPG("MlpPolicy", SumToTargetGame(), intrinsic_reward=hook, learning_starts=64, batch_size=64,
                   train_freq=1, seed=0)
    known = KnownInfluence()
    assert hook.estimator is not None
    hook.estimator.influence = known  # type: ignore[method-assign]
    return model, hook, known


def test_scic_scores_only_the_subsample_once_the_network_is_validated() -> None:
    model, hook, known = make_hooked_model(bonus_warmup_updates=100, amortized_lead_updates=100, amortized_states=16)
    model.learn(64 + 300)
    assert hook.n_estimator_updates == 300 and hook.last_scoring == "amortized"
    rows_before = known.rows_scored
    batch = model.replay_buffer.sample(64)
    bonus = hook.reward_bonus(batch, model)
    # One validated update costs two evaluations of 16 states, not the 64 of the batch.
    assert known.rows_scored - rows_before == 2 * 16 and hook.last_scoring == "amortized"
    assert bonus is not None
    expected = known_influence(batch.observations).sum(dim=2)
    assert th.corrcoef(th.stack([bonus.flatten(), expected.flatten()]))[0, 1] > 0.95
    assert float(bonus.mean() / expected.mean()) == pytest.approx(1.0, abs=0.1)


def test_scic_scores_everything_until_the_network_is_validated() -> None:
    # The bonus starts at the 5th update, long before the network can have passed its 20 checks.
    model, hook, known = make_hooked_model(bonus_warmup_updates=5, amortized_lead_updates=0, amortized_states=16)
    model.learn(64 + 5)
    assert hook.n_estimator_updates == 5 and hook.last_scoring == "exact"
    assert known.rows_scored == 64 + 2 * 16  # only the 5th update: every row, plus the subsample twice
    # Before the lead window the network is not even trained: nothing is scored at all.
    model, hook, known = make_hooked_model(bonus_warmup_updates=50, amortized_lead_updates=10)
    model.learn(64 + 39)
    assert known.rows_scored == 0 and hook.amortizer is not None and int(hook.amortizer.memory_filled) == 0


def test_zip_round_trip_restores_the_network_and_its_checks(tmp_path: pathlib.Path) -> None:
    model = SCICMADDPG("MlpPolicy", SumToTargetGame(), alpha=0.1, mi_estimator="gaussian_kl", n_samples=8,
                       bonus_warmup_updates=10, amortized_lead_updates=10, learning_starts=40, batch_size=16,
                       train_freq=5, seed=3)
    model.learn(100)
    model.save(tmp_path / "scic.zip")
    loaded = SCICMADDPG.load(tmp_path / "scic.zip", env=model.get_env())
    saved, restored = model.intrinsic_reward.amortizer, loaded.intrinsic_reward.amortizer
    assert saved is not None and restored is not None and int(saved.memory_filled) > 0
    for key, value in saved.state_dict().items():
        assert th.equal(value, restored.state_dict()[key]), key
    moments = [opt.state_dict()["state"][0]["exp_avg_sq"] for opt in (saved.optimizer, restored.optimizer)]
    assert th.equal(*moments)
