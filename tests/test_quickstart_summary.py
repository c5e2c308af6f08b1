"""The closing summary of scripts/quickstart.sh: paths that exist, SCIC's logged bonus share, the greedy return."""

from __future__ import annotations

import math
import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from torch.utils.tensorboard import SummaryWriter

import sb3_scic  # noqa: F401  (registers the env ids)
from sb3_scic import SCICMADDPG
from sb3_scic import train as zoo_train
from sb3_scic.quickstart import BonusShare, bonus_share, read_scalars, summarize_run, tensorboard_run

# Navigation: a dense extrinsic reward, so its magnitude is never 0 (Predator-Prey's is until a first capture).
ENV_ID = "sb3_scic/Navigation3-v0"
# A few seconds of training: 12 updates of batch 32, SB3 logging every 4 episodes (100 steps). The literal
# preset clips each state's CI at 0, so the bonus of an estimator this young is >= 0 (the default's
# unclipped Monte-Carlo estimate may average below 0 where nothing has been learnt yet).
TINY = [
    "learning_starts:100", "batch_size:32", "train_freq:25", "n_samples:8", "buffer_size:2000", "estimator_preset:'literal'"
]  # fmt: skip
STEPS = 400


def _train(folder: Path, warmup: int) -> None:
    zoo_train.main([
        "--algo", "scic_maddpg", "--env", ENV_ID, "-f", str(folder / "logs"), "-tb", str(folder / "tb"), "--seed", "0",
        "-n", str(STEPS), "--eval-freq", "-1", "--verbose", "0",
        "--hyperparams", *TINY, f"bonus_warmup_updates:{warmup}", "amortized_lead_updates:1",
    ])  # fmt: skip


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One tiny SCIC run whose bonus starts after 2 updates, one whose warm-up outlasts the run."""
    folders = {"on": tmp_path_factory.mktemp("bonus_on"), "off": tmp_path_factory.mktemp("bonus_off")}
    _train(folders["on"], warmup=2)
    _train(folders["off"], warmup=1000)
    return folders


def test_bonus_share_sums_the_active_dumps_over_the_extrinsic_magnitude(tmp_path: Path) -> None:
    # A hand-written log: the bonus is off at step 100, on at 200 and 300.
    writer = SummaryWriter(str(tmp_path))
    for step, active, bonus, extrinsic in ((100, 0.0, None, None), (200, 1.0, 0.25, -1.0), (300, 1.0, 0.5, -2.0)):
        writer.add_scalar("scic/bonus_active", active, step)
        if bonus is not None:
            writer.add_scalar("scic/bonus_per_step", bonus, step)
            writer.add_scalar("scic/extrinsic_per_step", extrinsic, step)
    writer.close()
    share = bonus_share(read_scalars(tmp_path))
    assert share == BonusShare(logged_updates=3, active_updates=2, first_active_step=200, last_step=300,
                               bonus_sum=0.75, abs_extrinsic_sum=3.0)  # fmt: skip
    assert share.share == 0.25 and share.active_fraction == 2 / 3
    assert share.bonus_per_step == 0.375 and share.abs_extrinsic_per_step == 1.5


def test_the_tensorboard_folder_is_the_one_written_when_the_model_was_saved(tmp_path: Path) -> None:
    # rl_zoo3's run 1 may log to SB3's SCICMADDPG_2 (and the other way round): the times decide, not the numbers.
    folders = {name: tmp_path / "tb" / "sb3_scic-Navigation3-v0" / name for name in ("SCICMADDPG_1", "SCICMADDPG_2")}
    for (name, folder), written in zip(folders.items(), (1_000.0, 2_000.0), strict=True):
        folder.mkdir(parents=True)
        events = folder / f"events.out.tfevents.{name}"
        events.write_bytes(b"")
        os.utime(events, (written, written))
    model = tmp_path / "model.zip"
    model.write_bytes(b"")
    for saved, expected in ((1_001.0, "SCICMADDPG_1"), (2_001.0, "SCICMADDPG_2")):
        os.utime(model, (saved, saved))
        assert tensorboard_run(tmp_path / "tb", ENV_ID, model) == folders[expected]
    assert tensorboard_run(tmp_path / "no_tb", ENV_ID, model) is None


def test_no_scic_log_is_no_bonus() -> None:
    share = bonus_share({"train/actor_loss": [(100, 1.0)]})
    assert share.logged_updates == 0 and not share.active and share.share == 0.0


def test_active_bonus_has_a_positive_share_and_the_paths_exist(runs: dict[str, Path]) -> None:
    summary = summarize_run(runs["on"] / "logs", "scic_maddpg", ENV_ID, n_episodes=2)
    bonus = summary.bonus
    assert bonus is not None and bonus.active
    assert bonus.share > 0 and math.isfinite(bonus.share)
    assert bonus.first_active_step is not None and bonus.first_active_step <= STEPS
    assert summary.timesteps == STEPS
    assert summary.tensorboard is not None and summary.tensorboard.parent == runs["on"] / "tb" / "sb3_scic-Navigation3-v0"
    assert summary.model == runs["on"] / "logs" / "scic_maddpg" / "sb3_scic-Navigation3-v0_1" / "sb3_scic-Navigation3-v0.zip"
    text = "\n".join(summary.lines())
    for path in summary.paths():
        assert path.exists(), path
        assert str(path) in text
    assert "SCIC bonus:     active" in text


def test_bonus_off_reads_as_not_active_with_share_zero(runs: dict[str, Path]) -> None:
    summary = summarize_run(runs["off"] / "logs", "scic_maddpg", ENV_ID, n_episodes=1)
    bonus = summary.bonus
    assert bonus is not None and bonus.logged_updates > 0
    assert not bonus.active and bonus.share == 0.0 and bonus.first_active_step is None
    assert "not active: share 0" in "\n".join(summary.lines())


def test_greedy_return_is_the_team_mean_reward_summed_over_each_episode(runs: dict[str, Path]) -> None:
    summary = summarize_run(runs["on"] / "logs", "scic_maddpg", ENV_ID, n_episodes=2, eval_seed=5)
    model = SCICMADDPG.load(summary.model, buffer_size=1, device="cpu")
    env = gym.make(ENV_ID)
    expected = []
    for seed in (5, 6):
        obs, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            obs, _, terminated, truncated, info = env.step(model.predict(obs, deterministic=True)[0])
            total += float(np.mean(info["agent_rewards"]))
            done = terminated or truncated
        expected.append(total)
    np.testing.assert_allclose(summary.greedy_returns, expected, rtol=1e-6)


def test_a_missing_run_names_the_command_to_train_it(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"sb3_scic\.train"):
        summarize_run(tmp_path, "scic_maddpg", ENV_ID)
    with pytest.raises(ValueError, match="n_episodes"):
        summarize_run(tmp_path, "scic_maddpg", ENV_ID, n_episodes=0)
