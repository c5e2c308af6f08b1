"""Model and replay-buffer files: atomic saves, damaged files and wrong classes named, one unpickling per load."""

from __future__ import annotations

import os
import pathlib
import pickle
from typing import Any, ClassVar

import numpy as np
import pytest
import torch as th
from cooperative_games import SumToTargetGame
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise

from sb3_scic import MADDPG, SCICMADDPG
from sb3_scic.common.atomic_files import DamagedFileError

FAST: dict[str, Any] = {"learning_starts": 8, "batch_size": 4, "train_freq": 4, "buffer_size": 100, "seed": 0}


def first_weight(model: MADDPG) -> th.Tensor:
    return next(model.policy.actor.parameters()).detach().clone()


def test_cross_class_load_names_both_classes(tmp_path: pathlib.Path) -> None:
    MADDPG("MlpPolicy", SumToTargetGame(), **FAST).save(tmp_path / "maddpg.zip")
    SCICMADDPG("MlpPolicy", SumToTargetGame(), **FAST).save(tmp_path / "scic.zip")
    with pytest.raises(ValueError, match=r"maddpg\.zip was saved by MADDPG, so SCICMADDPG\.load cannot read it"):
        SCICMADDPG.load(tmp_path / "maddpg.zip")
    with pytest.raises(ValueError, match=r"scic\.zip was saved by SCICMADDPG, so MADDPG\.load cannot read it"):
        MADDPG.load(tmp_path / "scic.zip", env=SumToTargetGame())


@pytest.mark.parametrize("damage", ["empty", "truncated", "flipped_byte"])
def test_damaged_model_file_is_named_with_the_reason(damage: str, tmp_path: pathlib.Path) -> None:
    path = tmp_path / "model.zip"
    MADDPG("MlpPolicy", SumToTargetGame(), **FAST).save(path)
    content = path.read_bytes()
    if damage == "empty":
        content = b""
    elif damage == "truncated":
        content = content[: len(content) // 2]
    else:
        # A byte inside the first member's compressed data: the archive still opens, its CRC does not match.
        middle = len(content) // 3
        content = content[:middle] + bytes([content[middle] ^ 0xFF]) + content[middle + 1 :]
    path.write_bytes(content)
    with pytest.raises(DamagedFileError, match=r"model\.zip (cannot be read|is damaged)"):
        MADDPG.load(path)


def test_damaged_replay_buffer_is_named(tmp_path: pathlib.Path) -> None:
    model = MADDPG("MlpPolicy", SumToTargetGame(), **FAST)
    model.learn(12)
    path = tmp_path / "replay_buffer.pkl"
    model.save_replay_buffer(path)
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(DamagedFileError, match=r"replay_buffer\.pkl cannot be unpickled \((EOFError|UnpicklingError)"):
        model.load_replay_buffer(path)


def test_replay_buffer_of_another_n_envs_is_refused(tmp_path: pathlib.Path) -> None:
    model = MADDPG("MlpPolicy", make_vec_env(SumToTargetGame, n_envs=2, seed=0), **FAST)
    model.learn(16)
    model.save_replay_buffer(tmp_path / "buffer")  # .pkl added, as SB3 does
    one_env = MADDPG("MlpPolicy", SumToTargetGame(), **FAST)
    with pytest.raises(ValueError, match=r"saved with n_envs=2 but this model runs 1 envs"):
        one_env.load_replay_buffer(tmp_path / "buffer.pkl")
    two_envs = MADDPG("MlpPolicy", make_vec_env(SumToTargetGame, n_envs=2, seed=1), **FAST)
    two_envs.load_replay_buffer(tmp_path / "buffer")
    assert two_envs.replay_buffer.pos == model.replay_buffer.pos == 8
    assert np.array_equal(two_envs.replay_buffer.observations, model.replay_buffer.observations)


class CountingNoise(NormalActionNoise):
    """Action noise that counts how often it is unpickled."""

    unpickled: ClassVar[int] = 0

    def __setstate__(self, state: dict[str, Any]) -> None:
        type(self).unpickled += 1
        self.__dict__.update(state)


def test_load_with_env_unpickles_the_saved_objects_once(tmp_path: pathlib.Path) -> None:
    noise = CountingNoise(np.zeros((2, 1)), np.full((2, 1), 0.2))
    MADDPG("MlpPolicy", SumToTargetGame(), action_noise=noise, **FAST).save(tmp_path / "m.zip")
    CountingNoise.unpickled = 0
    loaded = MADDPG.load(tmp_path / "m.zip", env=SumToTargetGame())
    assert CountingNoise.unpickled == 1
    assert isinstance(loaded.action_noise, CountingNoise)


def test_save_interrupted_midway_keeps_the_previous_file(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "model.zip"
    model = MADDPG("MlpPolicy", SumToTargetGame(), **FAST)
    model.save(path)
    before = path.read_bytes()
    model.learn(12)

    real_save = th.save

    def interrupted(obj: Any, f: Any, *args: Any, **kwargs: Any) -> None:
        real_save(obj, f, *args, **kwargs)
        raise KeyboardInterrupt  # Ctrl-C after the first member is written

    monkeypatch.setattr(th, "save", interrupted)
    with pytest.raises(KeyboardInterrupt):
        model.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["model.zip"]  # the partial file is removed
    assert MADDPG.load(path).num_timesteps == 0


def test_saved_files_get_the_mode_of_an_ordinary_open(tmp_path: pathlib.Path) -> None:
    model = MADDPG("MlpPolicy", SumToTargetGame(), **FAST)
    model.save(tmp_path / "m")
    model.save_replay_buffer(tmp_path / "b")
    with open(tmp_path / "plain", "wb") as f:
        pickle.dump(0, f)
    mode = (tmp_path / "plain").stat().st_mode
    assert (tmp_path / "m.zip").stat().st_mode == mode
    assert (tmp_path / "b.pkl").stat().st_mode == mode
    assert sorted(os.listdir(tmp_path)) == ["b.pkl", "m.zip", "plain"]


def test_checkpoint_callback_saves_through_the_atomic_path(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # rl_zoo3's --save-freq is SB3's CheckpointCallback, which calls model.save / save_replay_buffer.
    from stable_baselines3.common.callbacks import CheckpointCallback

    import sb3_scic.maddpg.maddpg as maddpg_module

    written: list[str] = []
    real = maddpg_module.atomic_path

    def spy(path: Any, suffix: str) -> Any:
        written.append(pathlib.Path(path).name)
        return real(path, suffix)

    monkeypatch.setattr(maddpg_module, "atomic_path", spy)
    model = MADDPG("MlpPolicy", SumToTargetGame(), **FAST)
    model.learn(16, callback=CheckpointCallback(8, str(tmp_path), save_replay_buffer=True))
    assert written == [
        "rl_model_8_steps.zip", "rl_model_replay_buffer_8_steps.pkl",
        "rl_model_16_steps.zip", "rl_model_replay_buffer_16_steps.pkl",
    ]
    assert sorted(os.listdir(tmp_path)) == sorted(written)
    assert MADDPG.load(tmp_path / "rl_model_16_steps.zip").num_timesteps == 16
