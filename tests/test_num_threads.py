"""Every command-line entry point runs torch with 1 thread unless ``--num-threads N`` says otherwise."""

from __future__ import annotations

import runpy
import sys
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import rl_zoo3.enjoy
import rl_zoo3.train
import torch as th

import sb3_scic.baselines.train
import sb3_scic.enjoy
import sb3_scic.experiments.__main__ as experiments_cli
import sb3_scic.quickstart
import sb3_scic.record_video
import sb3_scic.train
from sb3_scic.common.threads import num_threads_option, torch_threads

# A count no entry point sets by itself: the conftest's 1 would hide an entry point that sets nothing.
CALLER_THREADS = 3


class Reached(Exception):
    """Raised by the stand-ins of the work behind an entry point, once the thread count is recorded."""


@pytest.fixture
def caller_threads() -> Iterator[None]:
    previous = th.get_num_threads()
    th.set_num_threads(CALLER_THREADS)
    yield
    th.set_num_threads(previous)


def _recorder(seen: dict[str, Any]) -> Callable[..., None]:
    def record(*args: Any, **kwargs: Any) -> None:
        seen["threads"] = th.get_num_threads()
        seen["argv"] = list(sys.argv)
        seen["kwargs"] = kwargs
        raise Reached

    return record


def _zoo_train(monkeypatch: pytest.MonkeyPatch, seen: dict[str, Any], flags: list[str], tmp_path: Path) -> None:
    monkeypatch.setattr(rl_zoo3.train, "train", _recorder(seen))
    sb3_scic.train.main(["--algo", "maddpg", "--env", "sb3_scic/Line3-v0", "-f", str(tmp_path), *flags])


def _zoo_enjoy(monkeypatch: pytest.MonkeyPatch, seen: dict[str, Any], flags: list[str], tmp_path: Path) -> None:
    monkeypatch.setattr(rl_zoo3.enjoy, "enjoy", _recorder(seen))
    sb3_scic.enjoy.main(["--algo", "maddpg", "--env", "sb3_scic/Line3-v0", "-f", str(tmp_path), *flags])


def _zoo_record_video(monkeypatch: pytest.MonkeyPatch, seen: dict[str, Any], flags: list[str], tmp_path: Path) -> None:
    monkeypatch.setattr(runpy, "run_module", _recorder(seen))
    sb3_scic.record_video.main(["--algo", "maddpg", "--env", "sb3_scic/Line3-v0", "-f", str(tmp_path), *flags])


def _experiments(monkeypatch: pytest.MonkeyPatch, seen: dict[str, Any], flags: list[str], tmp_path: Path) -> None:
    import sb3_scic.experiments.tune_runner as tune_runner

    monkeypatch.setattr(tune_runner, "run_grid", _recorder(seen))
    experiments_cli.main(["run", "--grid", "quick", "--out", str(tmp_path), *flags])


def _baselines(monkeypatch: pytest.MonkeyPatch, seen: dict[str, Any], flags: list[str], tmp_path: Path) -> None:
    monkeypatch.setattr(sb3_scic.baselines.train, "train_independent", _recorder(seen))
    sb3_scic.baselines.train.main(["--env", "sb3_scic/Line3-v0", "-f", str(tmp_path), "--verbose", "0", *flags])


def _quickstart(monkeypatch: pytest.MonkeyPatch, seen: dict[str, Any], flags: list[str], tmp_path: Path) -> None:
    monkeypatch.setattr(sb3_scic.quickstart, "summarize_run", _recorder(seen))
    sb3_scic.quickstart.main(["--algo", "maddpg", "--env", "sb3_scic/Line3-v0", "-f", str(tmp_path), *flags])


ENTRY_POINTS = {
    "sb3_scic.train": _zoo_train,
    "sb3_scic.enjoy": _zoo_enjoy,
    "sb3_scic.record_video": _zoo_record_video,
    "sb3_scic.experiments": _experiments,
    "sb3_scic.baselines.train": _baselines,
    "sb3_scic.quickstart": _quickstart,
}


@pytest.mark.parametrize("flags, expected", [([], 1), (["--num-threads", "2"], 2)], ids=["default", "two"])
@pytest.mark.parametrize("entry_point", list(ENTRY_POINTS))
def test_entry_point_runs_with_one_thread_unless_told_and_restores_the_callers(
    entry_point: str, flags: list[str], expected: int, caller_threads: None, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    seen: dict[str, Any] = {}
    with pytest.raises(Reached):
        ENTRY_POINTS[entry_point](monkeypatch, seen, flags, tmp_path)
    assert seen["threads"] == expected
    assert th.get_num_threads() == CALLER_THREADS  # an in-process call leaves the caller's torch as it was


def test_record_video_hands_rl_zoo3_a_command_line_without_num_threads(
    caller_threads: None, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    # rl_zoo3's record_video parser has no --num-threads and would exit on it.
    seen: dict[str, Any] = {}
    with pytest.raises(Reached):
        _zoo_record_video(monkeypatch, seen, ["--num-threads", "2", "-n", "5"], tmp_path)
    assert seen["argv"][1:] == ["--algo", "maddpg", "--env", "sb3_scic/Line3-v0", "-f", str(tmp_path), "-n", "5"]


def test_zoo_train_still_gives_rl_zoo3_the_option() -> None:
    assert num_threads_option(["--algo", "maddpg", "--num-threads", "2", "-n", "10"]) == (2, ["--algo", "maddpg", "-n", "10"])
    assert num_threads_option(["--algo", "maddpg"]) == (1, ["--algo", "maddpg"])


def test_baselines_keep_the_threads_spelling(caller_threads: None, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    seen: dict[str, Any] = {}
    with pytest.raises(Reached):
        _baselines(monkeypatch, seen, ["--threads", "2"], tmp_path)
    assert seen["threads"] == 2


def test_experiments_hand_the_count_to_the_grid(caller_threads: None, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    seen: dict[str, Any] = {}
    with pytest.raises(Reached):
        _experiments(monkeypatch, seen, ["--num-threads", "2"], tmp_path)
    assert seen["kwargs"]["num_threads"] == 2


def test_grid_trials_run_with_the_count_and_hold_as_many_cpus(
    caller_threads: None, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import sb3_scic.experiments.tune_runner as tune_runner
    from sb3_scic.experiments.run import RunSettings

    captured: dict[str, Any] = {}

    def with_resources(trainable: Any, resources: dict[str, Any]) -> Any:
        captured["resources"] = resources
        return trainable

    class Tuner:
        def __init__(self, trainable: Any, param_space: dict[str, Any], **kwargs: Any) -> None:
            captured["param_space"] = param_space

        def fit(self) -> None:
            return None

    monkeypatch.setattr(tune_runner.tune, "with_resources", with_resources)
    monkeypatch.setattr(tune_runner.tune, "Tuner", Tuner)
    tune_runner._fit("g", [], tmp_path, RunSettings(), None, 0, num_threads=2)
    assert captured["resources"] == {"cpu": 2}
    assert captured["param_space"]["num_threads"] == 2

    # The trial's setup sets the count it is given (1 when the config has none).
    stub_run = types.SimpleNamespace(resume=lambda: None)
    monkeypatch.setattr(tune_runner, "create_run", lambda *args: stub_run)
    spec = types.SimpleNamespace(grid="g", run_id="r")
    monkeypatch.setattr(tune_runner.RunSpec, "from_dict", staticmethod(lambda values: spec))
    trial = types.SimpleNamespace(_guarded=lambda call: call())
    config = {"spec": {}, "out": str(tmp_path), "settings": {}}
    for given, expected in (({"num_threads": 2}, 2), ({}, 1)):
        th.set_num_threads(CALLER_THREADS)
        tune_runner.GridTrainable.setup(trial, {**config, **given})  # type: ignore[arg-type]
        assert th.get_num_threads() == expected


@pytest.mark.parametrize("value", ["0", "-2", "two"])
def test_a_bad_count_is_an_error_naming_the_option(value: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        num_threads_option(["--num-threads", value])
    assert "--num-threads" in capsys.readouterr().err


def test_minus_one_keeps_torchs_setting(caller_threads: None) -> None:
    assert num_threads_option(["--num-threads", "-1"])[0] == -1
    with torch_threads(-1):
        assert th.get_num_threads() == CALLER_THREADS
    with pytest.raises(ValueError, match="num_threads"), torch_threads(0):
        pass
