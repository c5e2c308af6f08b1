"""Seeding makes MADDPG runs repeatable."""

from __future__ import annotations

import pytest
import torch as th
from cooperative_games import MatchingGame, SumToTargetGame

from sb3_scic.maddpg import MADDPG


@pytest.mark.parametrize("env_cls", [SumToTargetGame, MatchingGame])
def test_same_seed_same_parameters(env_cls: type) -> None:
    def run(seed: int) -> list[th.Tensor]:
        model = MADDPG("MlpPolicy", env_cls(), learning_starts=50, batch_size=32, train_freq=10, seed=seed)
        model.learn(300)
        return [p.detach().clone() for p in model.policy.parameters()]

    first, second, other = run(4), run(4), run(5)
    assert all(th.equal(a, b) for a, b in zip(first, second, strict=True))
    assert not all(th.equal(a, b) for a, b in zip(first, other, strict=True))
