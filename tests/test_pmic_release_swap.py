"""The release-interface adapter of ``benchmarks.pmic_release_swap`` steps our PredatorPrey3 as the release's env would."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.pmic_release_swap import ReleaseInterfaceEnv, StepLimitReached
from sb3_scic.wrappers import learner_parallel_env


def test_release_rows_drive_our_env_as_forces(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ReleaseInterfaceEnv, "seed", 5)
    monkeypatch.setattr(ReleaseInterfaceEnv, "max_steps", 0)
    adapter = ReleaseInterfaceEnv("world", "reset_callback", "reward_callback")  # the release's arguments: ignored
    reference = learner_parallel_env("sb3_scic/PredatorPrey3-v0")
    agents = reference.possible_agents
    assert adapter.n == 3 and [space.shape for space in adapter.observation_space] == [(16,)] * 3
    assert adapter.unwrapped is adapter
    obs = adapter.reset()
    expected, _ = reference.reset(seed=5)
    assert all(o.dtype == np.float64 for o in obs)
    np.testing.assert_array_equal(np.stack(obs), np.stack([expected[a] for a in agents]))
    rng = np.random.default_rng(0)
    for _ in range(25):
        # The release's loop sends [0, a_x, 0, a_y, 0]; with random values in the other slots a reduction that
        # reads them wrongly moves the predators elsewhere.
        forces = rng.uniform(-1, 1, (3, 2))
        spare = rng.uniform(0, 1, (3, 3))
        rows = np.stack([spare[:, 0], forces[:, 0] + spare[:, 1], spare[:, 1], forces[:, 1] + spare[:, 2], spare[:, 2]], 1)
        obs, rewards, dones, _ = adapter.step(rows)
        expected, expected_rewards, *_ = reference.step({a: forces[i].astype(np.float32) for i, a in enumerate(agents)})
        np.testing.assert_allclose(np.stack(obs), np.stack([expected[a] for a in agents]), atol=1e-6)
        assert rewards == [expected_rewards[a] for a in agents] and dones == [False] * 3
    with pytest.raises(ValueError, match="action_n"):
        adapter.step(np.zeros((3, 2)))


def test_reset_stops_the_run_at_the_step_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ReleaseInterfaceEnv, "max_steps", 50)
    adapter = ReleaseInterfaceEnv()
    for _ in range(2):
        adapter.reset()
        for _ in range(25):
            adapter.step(np.zeros((3, 5)))
    with pytest.raises(StepLimitReached):
        adapter.reset()
