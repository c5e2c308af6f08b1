"""The influence heat maps: binning by relative position on constructed data, and the command end to end."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
import torch as th

from sb3_scic import SCICMADDPG
from sb3_scic.scic.influence_map import bin_by_relative_position, collect_situations, main, summarize


def localized_influence(n_steps: int = 4000, radius: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Three agents at random positions; CI^{01} = 2 when agent 1 is within radius of agent 0, else 0."""
    rng = np.random.default_rng(0)
    positions = rng.uniform(-1, 1, (n_steps, 3, 2))
    ci = np.zeros((n_steps, 3, 3))
    ci[:, 0, 1] = 2.0 * (np.linalg.norm(positions[:, 1] - positions[:, 0], axis=1) <= radius)
    return ci, positions


def test_bins_put_the_influence_where_it_is() -> None:
    ci, positions = localized_influence()
    means, counts = bin_by_relative_position(ci, positions, extent=1.5, bins=6)  # bin width 0.5
    assert counts[0, 1].sum() == pytest.approx(np.sum(np.all(np.abs(positions[:, 1] - positions[:, 0]) < 1.5, axis=1)))
    # The four bins around the origin lie inside the radius (their corners at distance <= 0.5 * sqrt(2)
    # only partly): their means are well above the far bins, which are 0.
    assert np.nanmin(means[0, 1, 2:4, 2:4]) > 1.0
    assert np.nanmax(means[0, 1, [0, -1], :]) == 0.0 and np.nanmax(means[0, 1, :, [0, -1]]) == 0.0
    assert np.all(np.isnan(means[0, 0])) and np.nanmax(means[1, 0]) == 0.0
    # Rows are y: move agent 1 only up from agent 0 and the mass lands in the upper rows.
    up = np.zeros_like(positions)
    up[:, 1, 1] = 1.2
    _, up_counts = bin_by_relative_position(ci, up, extent=1.5, bins=6)
    assert up_counts[0, 1, 5, 3] == len(up) and up_counts[0, 1].sum() == len(up)


def test_summary_separates_inside_and_outside_the_view() -> None:
    ci, positions = localized_influence()
    summary = summarize(ci, positions, view_radius=0.5)
    pair = summary["pairs"]["0->1"]
    assert pair["mean_inside_view"] == pytest.approx(2.0) and pair["mean_outside_view"] == 0.0
    assert pair["corr_with_distance"] < -0.3
    assert summary["pairs"]["1->0"]["corr_with_distance"] is None  # constant 0
    assert len(summary["pairs"]) == 6


def test_command_scores_visited_states_with_the_models_estimator(tmp_path: pathlib.Path) -> None:
    env_id = "sb3_scic/PredatorPrey3-v0"
    model = SCICMADDPG("MlpPolicy", env_id, learning_starts=25, batch_size=16, train_freq=25, n_samples=4, buffer_size=500,
                       mi_estimator="gaussian_kl", bonus_warmup_updates=0, seed=0)
    model.learn(75)
    model.save(tmp_path / "scic.zip")
    main([str(tmp_path / "scic.zip"), "--env", env_id, "--out", str(tmp_path / "maps"), "--steps", "40", "--bins", "4"])
    assert (tmp_path / "maps" / "PredatorPrey3-v0.png").stat().st_size > 0
    summary = json.loads((tmp_path / "maps" / "PredatorPrey3-v0.json").read_text())
    assert summary["view_radius"] == 0.25 and summary["estimator_updates"] == 2
    # The same states scored again by the (deterministic) closed-form estimator give the same means.
    obs, positions, _ = collect_situations(model, env_id, 40, seed=0, random_actions=False)
    estimator = model.intrinsic_reward.estimator
    assert estimator is not None
    estimator._generator = None  # the candidates the freshly loaded estimator drew
    ci = estimator.influence(th.as_tensor(obs)).numpy()
    assert positions.shape == (40, 3, 2)
    for i, j in [(0, 1), (2, 0)]:
        assert summary["pairs"][f"{i}->{j}"]["mean"] == pytest.approx(float(ci[:, i, j].mean()), rel=1e-4)
