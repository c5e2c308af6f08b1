"""The check that a resumed release run logs what an uninterrupted one logs (benchmarks/pmic_release_resume_check.py)."""

from __future__ import annotations

import math
import pathlib
import time

from torch.utils.tensorboard import SummaryWriter

from benchmarks.pmic_release_resume_check import compare, read_scalars


def write_run(folder: pathlib.Path, points: dict[str, list[tuple[int, float]]]) -> None:
    writer = SummaryWriter(log_dir=str(folder))
    for tag, values in points.items():
        for step, value in values:
            writer.add_scalar(tag, value, step)
    writer.close()


def test_a_resumed_run_is_read_across_its_event_files(tmp_path: pathlib.Path):
    run = tmp_path / "tensorboard" / "PMIC_1_0.01_0.1_env_7"
    write_run(run, {"data/reward": [(250, 1.0), (500, 2.0), (750, 3.0)]})
    time.sleep(1.1)  # event files are named by the second they were opened in
    write_run(run, {"data/reward": [(750, 3.5), (1000, 4.0)]})  # the resumed process logs 750 again
    assert read_scalars(tmp_path / "tensorboard") == {
        ("data/reward", 250): 1.0, ("data/reward", 500): 2.0, ("data/reward", 750): 3.5, ("data/reward", 1000): 4.0
    }


def test_any_differing_value_is_reported_and_nan_equals_nan():
    first = {("data/reward", 250): 1.0, ("data/process_Q", 250): math.nan, ("data/reward", 500): 2.0}
    assert compare(first, dict(first))["differing_points"] == 0
    result = compare(first, {**first, ("data/reward", 500): 2.0000001, ("data/reward", 750): 9.0})
    assert result["common_points"] == 3 and result["differing_points"] == 1
    assert result["differing"] == [{"tag": "data/reward", "step": 500, "first": 2.0, "second": 2.0000001}]
    assert result["tags"]["data/reward"] == {"points": 2, "last_step": 500}
