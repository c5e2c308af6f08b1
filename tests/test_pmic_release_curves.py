"""``benchmarks.pmic_release_curves``: the release's tensorboard curves to CSV, and merging runs into one CSV."""

from __future__ import annotations

import csv
import pathlib

import pytest
from torch.utils.tensorboard import SummaryWriter

from benchmarks.pmic_release_curves import COLUMNS, main, parse_run_name

RUN = "PMIC_1_0.01_0.1_simple_tag_coop_partial_obs_3_agents_2"


def _write_run(folder: pathlib.Path, points: dict[int, float]) -> None:
    writer = SummaryWriter(str(folder / RUN))
    for step, value in points.items():
        writer.add_scalar("data/reward", value, step)
    writer.close()


def _read(path: pathlib.Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_run_name_gives_the_settings() -> None:
    info = parse_run_name(RUN)
    assert (info.seed, info.max_adv_c, info.min_adv_c, info.env_name) == (2, 0.01, 0.1, "simple_tag_coop_partial_obs_3_agents")


def test_merge_keeps_other_runs_and_replaces_the_runs_read(tmp_path: pathlib.Path) -> None:
    _write_run(tmp_path / "tb", {250: 1.0, 500: 2.0, 750: 3.0})
    out = tmp_path / "curves.csv"
    with out.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerow({"step": 250, "data_reward": 0.5, "run": "PMIC_1_0.0_0.0_x_1", "seed": 1, "max_adv_c": 0.0,
                         "min_adv_c": 0.0})  # fmt: skip
        writer.writerow({"step": 250, "data_reward": 9.0, "run": RUN, "seed": 2, "max_adv_c": 0.01, "min_adv_c": 0.1})
    main([str(tmp_path / "tb"), str(out), "--max-step", "500", "--merge"])
    rows = _read(out)
    assert [(row["run"], int(float(row["step"])), float(row["data_reward"])) for row in rows] == [
        ("PMIC_1_0.0_0.0_x_1", 250, 0.5),
        (RUN, 250, 1.0),
        (RUN, 500, 2.0),
    ]
    main([str(tmp_path / "tb"), str(out)])  # without --merge the CSV holds only the runs read
    assert {row["run"] for row in _read(out)} == {RUN}


def test_merge_into_a_csv_of_other_columns_is_an_error(tmp_path: pathlib.Path) -> None:
    _write_run(tmp_path / "tb", {250: 1.0})
    out = tmp_path / "curves.csv"
    out.write_text("step,value\n250,1.0\n")
    with pytest.raises(ValueError, match="expected"):
        main([str(tmp_path / "tb"), str(out), "--merge"])
