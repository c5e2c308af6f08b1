"""Our runs placed against the release's seed range, on synthetic curves with known answers."""

from __future__ import annotations

import json
import pathlib

import numpy as np

from benchmarks.pmic_parity import main, placement, value_at


def test_value_is_the_last_one_logged_at_or_before_the_step() -> None:
    steps, values = np.array([250, 500, 750]), np.array([1.0, 2.0, 3.0])
    assert value_at(steps, values, 600) == 2.0
    assert value_at(steps, values, 750) == 3.0
    assert value_at(steps, values, 751) is None  # the curve does not reach it


def test_each_run_is_below_inside_or_above_the_release_range() -> None:
    steps = np.arange(0, 2_000_001, 250_000)
    release = {"MADDPG": {1: (steps, np.full(len(steps), 4.0)), 2: (steps, np.full(len(steps), 6.0))}}
    ours = {
        "MADDPG": {
            0: (steps, np.full(len(steps), 3.0)),
            1: (steps, np.full(len(steps), 5.0)),
            2: (steps[:4], np.full(4, 9.0)),  # reaches 750k only
        }
    }
    rows = placement(release, ours)
    at_500k = {row["our_seed"]: row["where"] for row in rows if row["step"] == 500_000}
    assert at_500k == {0: "below", 1: "inside", 2: "above"}
    assert {row["step"] for row in rows if row["our_seed"] == 2} == {500_000, 750_000}
    assert all((row["release_min"], row["release_max"], row["release_seeds"]) == (4.0, 6.0, 2) for row in rows)
    assert len(rows) == 7 + 7 + 2  # 500k..2M is 7 steps


def test_swap_runs_are_placed_against_the_release_range_and_kept_apart_from_ours(tmp_path: pathlib.Path) -> None:
    header = "step,data_reward,run,seed,max_adv_c,min_adv_c\n"
    release = tmp_path / "release.csv"
    release.write_text(header + "".join(f"{s},{v},r{seed},{seed},0.0,0.0\n" for seed, v in ((1, 4.0), (2, 6.0))
                                        for s in range(250_000, 1_000_001, 250_000)))
    swap = tmp_path / "swap.csv"
    swap.write_text(header + "".join(f"{s},{7.0 if s < 1_000_000 else 5.0},w1,1,0.0,0.0\n"
                                     for s in range(250_000, 1_000_001, 250_000)))
    grid = tmp_path / "runs"
    run = grid / "PredatorPrey3_maddpg_pmic_protocol_seed0"
    run.mkdir(parents=True)
    (run / "evaluations.csv").write_text(
        "timesteps,mean_return,std_return,train_mean_return,wall_time_s\n"
        + "".join(f"{s},1.0,0.0,3.0,1.0\n" for s in range(20_000, 1_000_001, 20_000))
    )
    main(["--release", str(release), "--grid", str(grid), "--swap", str(swap), "--out", str(tmp_path / "out")])
    summary = json.loads((tmp_path / "out" / "parity.json").read_text())
    assert [(row["step"], row["where"]) for row in summary["swap_placement"]] == [
        (500_000, "above"), (750_000, "above"), (1_000_000, "inside")
    ]
    assert {row["where"] for row in summary["placement"]} == {"below"}  # ours, not mixed with the swap
    assert summary["swap_runs_last_step"] == {"MADDPG": {"1": 1_000_000}}
    assert summary["command"].endswith(f"--swap {swap.as_posix()}")
    assert (tmp_path / "out" / "parity.png").stat().st_size > 0


def test_reverse_runs_are_read_from_a_grid_folder_and_placed_apart(tmp_path: pathlib.Path) -> None:
    header = "step,data_reward,run,seed,max_adv_c,min_adv_c\n"
    release = tmp_path / "release.csv"
    release.write_text(header + "".join(f"{s},{v},r{seed},{seed},0.0,0.0\n" for seed, v in ((1, 4.0), (2, 6.0))
                                        for s in range(250_000, 1_000_001, 250_000)))  # fmt: skip

    def grid_folder(name: str, value_of: dict[int, float]) -> pathlib.Path:
        for seed, value in value_of.items():
            run = tmp_path / name / f"PredatorPrey3_maddpg_pmic_protocol_seed{seed}"
            run.mkdir(parents=True)
            (run / "evaluations.csv").write_text(
                "timesteps,mean_return,std_return,train_mean_return,wall_time_s\n"
                + "".join(f"{s},1.0,0.0,{value},1.0\n" for s in range(20_000, 1_000_001, 20_000))
            )
        return tmp_path / name

    grid, reverse = grid_folder("grid", {0: 9.0}), grid_folder("reverse", {0: 5.0, 1: 3.0})
    main(["--release", str(release), "--grid", str(grid), "--reverse", str(reverse), "--out", str(tmp_path / "out")])
    summary = json.loads((tmp_path / "out" / "parity.json").read_text())
    placed = {(row["our_seed"], row["step"]): row["where"] for row in summary["reverse_placement"]}
    assert placed == {(0, 500_000): "inside", (0, 750_000): "inside", (0, 1_000_000): "inside",
                      (1, 500_000): "below", (1, 750_000): "below", (1, 1_000_000): "below"}  # fmt: skip
    assert {row["where"] for row in summary["placement"]} == {"above"}
    assert summary["reverse_runs_last_step"] == {"MADDPG": {"0": 1_000_000, "1": 1_000_000}}
    assert "swap_placement" not in summary and summary["command"].endswith(f"--reverse {reverse.as_posix()}")


def test_own_generator_reverse_runs_are_placed_apart_from_the_global_ones(tmp_path: pathlib.Path) -> None:
    header = "step,data_reward,run,seed,max_adv_c,min_adv_c\n"
    release = tmp_path / "release.csv"
    release.write_text(header + "".join(f"{s},{v},r{seed},{seed},0.0,0.0\n" for seed, v in ((1, 4.0), (2, 6.0))
                                        for s in range(250_000, 1_000_001, 250_000)))  # fmt: skip

    def grid_folder(name: str, value: float, last: int) -> pathlib.Path:
        run = tmp_path / name / "PredatorPrey3_maddpg_pmic_protocol_seed0"
        run.mkdir(parents=True)
        (run / "evaluations.csv").write_text(
            "timesteps,mean_return,std_return,train_mean_return,wall_time_s\n"
            + "".join(f"{s},1.0,0.0,{value},1.0\n" for s in range(20_000, last + 1, 20_000))
        )
        return tmp_path / name

    grid, reverse = grid_folder("grid", 5.0, 1_000_000), grid_folder("rev", 3.0, 1_000_000)
    own = grid_folder("own", 7.0, 760_000)
    main(["--release", str(release), "--grid", str(grid), "--reverse", str(reverse), "--reverse-own", str(own),
          "--out", str(tmp_path / "out")])  # fmt: skip
    summary = json.loads((tmp_path / "out" / "parity.json").read_text())
    placed = {(row["step"], row["where"]) for row in summary["reverse_own_placement"]}
    assert placed == {(500_000, "above"), (750_000, "above")}
    assert {row["where"] for row in summary["reverse_placement"]} == {"below"}
    assert summary["reverse_own_runs_last_step"] == {"MADDPG": {"0": 760_000}}
    assert summary["command"].endswith(f"--reverse {reverse.as_posix()} --reverse-own {own.as_posix()}")
