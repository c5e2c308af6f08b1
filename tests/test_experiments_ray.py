"""A small grid end to end on a local Ray instance: trained, reported, and not trained again on a re-run."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest

from sb3_scic.experiments.__main__ import main
from sb3_scic.experiments.grids import RunSpec, custom_grid, expand
from sb3_scic.experiments.run import RunSettings, read_csv
from sb3_scic.experiments.tune_runner import GridTrainable, run_dir, run_grid

SETTINGS = RunSettings(
    eval_freq=100,
    checkpoint_freq=200,
    hyperparams={"batch_size": 32, "learning_starts": 100, "buffer_size": 2_000, "train_freq": 100},
)


def trainable_config(spec: RunSpec, out: Path) -> dict:
    return {"spec": {**spec.to_dict(), "run_id": spec.run_id}, "settings": dataclasses.asdict(SETTINGS), "out": str(out)}


@pytest.fixture
def local_trainable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> type[GridTrainable]:
    """The trainable outside a Tune run; its log folder (``~/ray_results`` by default) goes to tmp_path."""
    import ray.tune.trainable.trainable as trainable_module

    monkeypatch.setattr(trainable_module, "DEFAULT_STORAGE_PATH", str(tmp_path / "ray_results"))
    return GridTrainable


@pytest.mark.parametrize("method", ["maddpg", "independent"])
def test_trainable_resumes_from_its_runs_checkpoint(tmp_path: Path, local_trainable: type[GridTrainable], method: str) -> None:
    # A new trial of the same run (a re-run of the grid) continues from the checkpoint in the run's own folder,
    # without Tune's. The independent learners count the same joint env steps.
    spec = RunSpec("quick", "sb3_scic/Navigation3-v0", method, 1, timesteps=400, eval_episodes=2)
    config = trainable_config(spec, tmp_path)
    trainable = local_trainable(config=config)
    assert trainable.train()["env_steps"] == 200
    trainable.stop()
    resumed = local_trainable(config=config)
    assert resumed.run.timesteps == 200
    result = resumed.train()
    assert result["env_steps"] == 400 and result["done"]
    assert [row["timesteps"] for row in read_csv(run_dir(tmp_path, spec) / "evaluations.csv")] == [0, 100, 200, 300, 400]
    assert len(read_csv(run_dir(tmp_path, spec) / "episodes.csv")) == 16


def test_trainable_failure_leaves_its_traceback(tmp_path: Path, local_trainable: type[GridTrainable]) -> None:
    spec = RunSpec("quick", "sb3_scic/Navigation3-v0", "maddpg", 0, timesteps=150, eval_episodes=2)
    with pytest.raises(ValueError, match="train_freq"):
        local_trainable(config=trainable_config(spec, tmp_path))
    error = (run_dir(tmp_path, spec) / "error.txt").read_text()
    assert error.startswith("Traceback") and "must be a multiple of train_freq" in error


@pytest.mark.slow
def test_two_run_grid_on_local_ray(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    grid = custom_grid("two", ["Navigation3", "PredatorPrey3"], ["maddpg", "scic_maddpg"], seeds=1, timesteps=400)
    runs = [run for run in expand(grid, eval_episodes=2) if run.task.endswith("Navigation3-v0")]
    # 150 steps is not a multiple of train_freq (100): this run fails at setup, and must not stop the others.
    broken = RunSpec("two", "sb3_scic/PredatorPrey3-v0", "maddpg", 0, timesteps=150, eval_episodes=2)
    try:
        report = run_grid(grid, [*runs, broken], tmp_path, SETTINGS, missing={"si_maddpg": "absent"}, num_cpus=2, verbose=0)
        assert report.finished == sorted(run.run_id for run in runs)
        assert list(report.failed) == [broken.run_id]
        assert "must be a multiple of train_freq" in report.failed[broken.run_id]
        assert "Traceback" in report.failed[broken.run_id]
        before = {}
        for run in runs:
            folder = run_dir(tmp_path, run)
            assert [row["timesteps"] for row in read_csv(folder / "evaluations.csv")] == [0, 100, 200, 300, 400]
            assert len(read_csv(folder / "episodes.csv")) == 16
            assert {"config.yml", "final_model.zip", "run.json", "tensorboard"} <= {p.name for p in folder.iterdir()}
            before[run.run_id] = (folder / "final_model.zip").stat().st_mtime_ns, (folder / "episodes.csv").read_text()
        record = json.loads((tmp_path / "runs" / "two" / "grid.json").read_text())
        assert record["missing"] == {"si_maddpg": "absent"}
        assert record["grid"]["reference"] == "MADDPG" and len(record["code"]["commit"] or "x" * 40) == 40

        # The same grid again, Tune's folder deleted to free disk: finished runs are not trained again.
        shutil.rmtree(tmp_path / "tune")
        again = run_grid(grid, [*runs, broken], tmp_path, SETTINGS, missing={"si_maddpg": "absent"}, num_cpus=2, verbose=0)
        assert again.skipped == report.finished and list(again.failed) == [broken.run_id]
        for run in runs:
            folder = run_dir(tmp_path, run)
            assert ((folder / "final_model.zip").stat().st_mtime_ns, (folder / "episodes.csv").read_text()) == before[
                run.run_id
            ]
    finally:
        ray.shutdown()

    # The figures and the table from what the grid wrote.
    assert main(["plot", "--out", str(tmp_path), "--reps", "50"]) == 0
    assert (tmp_path / "figures" / "two_table.md").is_file()
