"""The held-out gains of benchmarks/action_pathway_diagnosis.py: recorded actions against shuffled and same-state ones."""

from __future__ import annotations

import pytest
import torch as th

from benchmarks.action_pathway_diagnosis import heldout_gains, summary
from sb3_scic.influence import CausalInfluenceEstimator


def data(n: int = 400) -> tuple[th.Tensor, ...]:
    generator = th.Generator().manual_seed(0)
    obs = th.rand(n, 3, 4, generator=generator)
    behaviour = th.rand(n, 3, 2, generator=generator) * 1.6 - 0.8
    actions = (behaviour + 0.1 * th.randn(n, 3, 2, generator=generator)).clamp(-1, 1)
    return obs, actions, th.rand(n, 3, 4, generator=generator), behaviour


def estimator() -> CausalInfluenceEstimator:
    return CausalInfluenceEstimator(3, 4, 2, estimator="gaussian_kl", seed=0, device="cpu", forward_model_net_arch=(8,))


def test_a_model_blind_to_the_action_gains_nothing_from_it():
    blind = estimator()
    with th.no_grad():
        blind.forward_model.action_layer.weight.zero_()
    gains = heldout_gains(blind, data(), noise=0.1, seed=0, inside=None)
    assert list(gains) == ["0->1", "0->2", "1->0", "1->2", "2->0", "2->1"]
    for entry in gains.values():
        assert entry["shuffled"]["mean"] == 0.0 and entry["same_state"]["mean"] == 0.0


def test_same_state_draws_are_the_behaviour_action_plus_fresh_noise():
    obs, actions, next_obs, behaviour = data()
    model = estimator()
    # Without exploration noise a same-state draw is the recorded action itself: no gain, unlike a shuffled one.
    gains = heldout_gains(model, (obs, behaviour, next_obs, behaviour), noise=0.0, seed=0, inside=None)
    for entry in gains.values():
        assert entry["same_state"]["mean"] == 0.0
        assert entry["shuffled"]["mean"] != 0.0
    # With the view split, each side's gains cover its own transitions.
    inside = th.zeros(len(obs), 3, 3, dtype=th.bool)
    inside[:100, 0, 1] = True
    split = heldout_gains(model, (obs, actions, next_obs, behaviour), noise=0.1, seed=0, inside=inside)
    assert split["0->1"]["inside"]["shuffled"]["n"] == 100 and split["0->1"]["outside"]["shuffled"]["n"] == 300
    assert split["1->0"]["inside"]["shuffled"] is None  # never inside: fewer than two transitions


def test_summary_is_the_mean_and_its_standard_error():
    assert summary(th.tensor([1.0, 3.0])) == pytest.approx({"mean": 2.0, "se": 1.0, "n": 2})
    assert summary(th.tensor([1.0])) is None
