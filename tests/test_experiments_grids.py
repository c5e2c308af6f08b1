"""Grid expansion: the runs behind each figure, and methods that are missing reported as such."""

from __future__ import annotations

import importlib.util

import pytest

from sb3_scic.algorithms import ALGORITHMS
from sb3_scic.experiments.grids import ALPHAS, GRIDS, PAPER_TASKS, QUICK_TIMESTEPS, RunSpec, expand_grid, split_available
from sb3_scic.experiments.methods import METHODS


@pytest.mark.parametrize(
    ("grid", "n_runs"),
    [
        ("paper", 8 * 5 * 5),  # 8 tasks x (SCIC, PMIC, SI, MADDPG, independent) x 5 seeds
        ("ablation", 1 * 3 * 5),  # PredatorPrey5 x (SCIC, SCIC w/o intervention, MADDPG) x 5 seeds
        ("alpha", 1 * 5 * 5),  # PredatorPrey5 x 5 alphas x 5 seeds
        ("quick", 2 * 5 * 3),  # (PredatorPrey3, Navigation3) x (MADDPG, SCIC, SI, PMIC, independent) x 3 seeds
    ],
)
def test_grid_counts(grid: str, n_runs: int) -> None:
    runs = expand_grid(grid)
    assert len(runs) == n_runs
    assert len({run.run_id for run in runs}) == n_runs  # every run has its own folder


def test_paper_grid_is_figure_4() -> None:
    runs = expand_grid("paper", seeds=2)
    assert {run.task for run in runs} == set(PAPER_TASKS)
    assert len(PAPER_TASKS) == 8
    assert {run.method for run in runs} == {"scic_maddpg", "pmic_maddpg", "si_maddpg", "maddpg", "independent"}
    assert {run.seed for run in runs} == {0, 1}
    # The zoo config's n_timesteps (1e6 / 2e6) unless --timesteps is given; no alpha override.
    assert all(run.timesteps is None and run.alpha is None and run.hyperparams() == {} for run in runs)


def test_ablation_and_alpha_grids_are_figure_5() -> None:
    ablation = expand_grid("ablation", seeds=1)
    assert {run.task for run in ablation} == {"sb3_scic/PredatorPrey5-v0"}
    assert [run.method for run in ablation] == ["scic_maddpg", "scic_no_intervention", "maddpg"]
    assert METHODS["scic_no_intervention"].config == "scic_maddpg_no_intervention.yml"
    alpha = expand_grid("alpha", seeds=1, timesteps=1000)
    assert [run.hyperparams() for run in alpha] == [{"alpha": a} for a in (0, 0.001, 0.01, 0.1, 0.5)]
    assert ALPHAS == (0.0, 0.001, 0.01, 0.1, 0.5)
    assert {run.method for run in alpha} == {"scic_maddpg"} and {run.timesteps for run in alpha} == {1000}
    assert [run.group for run in alpha] == [f"SCIC-MADDPG, alpha={a}" for a in ("0", "0.001", "0.01", "0.1", "0.5")]
    assert GRIDS["alpha"].reference() == "SCIC-MADDPG, alpha=0"  # no bonus


def test_quick_grid_defaults() -> None:
    runs = expand_grid("quick")
    assert {run.timesteps for run in runs} == {QUICK_TIMESTEPS}
    assert {run.seed for run in runs} == {0, 1, 2}
    assert GRIDS["quick"].tasks == ("sb3_scic/PredatorPrey3-v0", "sb3_scic/Navigation3-v0")


def test_run_spec_round_trip() -> None:
    spec = RunSpec("alpha", "sb3_scic/PredatorPrey5-v0", "scic_maddpg", 3, timesteps=100, alpha=0.1)
    assert RunSpec.from_dict({**spec.to_dict(), "run_id": spec.run_id}) == spec
    assert spec.run_id == "PredatorPrey5_scic_maddpg_alpha0.1_seed3"


def test_missing_methods_are_reported_not_dropped(monkeypatch: pytest.MonkeyPatch) -> None:
    runs = expand_grid("quick", seeds=1)
    available, missing = split_available(runs)
    # Whatever this checkout has: a method is runnable exactly when its algorithm (or, outside the zoo, its
    # module) and config exist.
    for name in {run.method for run in runs}:
        method = METHODS[name]
        trainer = method.algo in ALGORITHMS if method.module is None else importlib.util.find_spec(method.module[0])
        present = bool(trainer) and method.config_path() is not None
        assert (name not in missing) == present
    assert {run.method for run in available} | set(missing) == {run.method for run in runs}
    monkeypatch.delitem(ALGORITHMS, "maddpg")
    available, missing = split_available(runs)
    assert "maddpg" in missing and "'maddpg'" in missing["maddpg"]
    assert "maddpg" not in {run.method for run in available}


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"name": "figure4"}, "grid"),
        ({"name": "quick", "seeds": 0}, "seeds"),
        ({"name": "quick", "timesteps": -5}, "timesteps"),
    ],
)
def test_bad_grid_arguments(kwargs: dict, argument: str) -> None:
    with pytest.raises(ValueError, match=argument):
        expand_grid(**kwargs)


def test_checkpoints_fit_the_default_schedule() -> None:
    from sb3_scic.experiments.run import RunSettings

    for grid in GRIDS.values():
        # Checkpoints fall on evaluations, and the quick runs end on one.
        assert grid.checkpoint_freq % RunSettings.eval_freq == 0
    assert QUICK_TIMESTEPS % GRIDS["quick"].checkpoint_freq == 0


def test_influence_grid_is_the_study() -> None:
    from sb3_scic.experiments.grids import INFLUENCE_ALPHA

    runs = expand_grid("influence")
    assert len(runs) == 5 * (4 + 3)
    arms = sorted({(run.task, run.method, run.alpha, run.timesteps, run.n_eval_episodes) for run in runs}, key=str)
    pp3, line3 = "sb3_scic/PredatorPrey3-v0", "sb3_scic/Line3-v0"
    assert arms == sorted(
        [
            (pp3, "maddpg", None, 1_000_000, 100),
            (pp3, "scic_maddpg", 0.01, 1_000_000, 100),
            (pp3, "scic_maddpg", INFLUENCE_ALPHA, 1_000_000, 100),
            (pp3, "scic_literal", 0.01, 1_000_000, 100),
            (line3, "maddpg", None, 300_000, 10),
            (line3, "scic_maddpg", INFLUENCE_ALPHA, 300_000, 10),
            (line3, "scic_literal", 0.01, 300_000, 10),
        ],
        key=str,
    )
    assert {run.seed for run in runs} == {0, 1, 2, 3, 4}
    assert GRIDS["influence"].reference() == "MADDPG"


def test_pmic_protocol_grid_is_the_regime_study() -> None:
    from sb3_scic.experiments.grids import PMIC_PROTOCOL_ALPHA

    runs = expand_grid("pmic_protocol")
    pp3 = "sb3_scic/PredatorPrey3-v0"
    assert sorted((run.task, run.method, run.alpha, run.seed, run.timesteps, run.n_eval_episodes) for run in runs) == sorted(
        (pp3, method, alpha, seed, 2_000_000, 100)
        for method, alpha in [
            ("maddpg_pmic_protocol", None),
            ("pmic_maddpg_pmic_protocol", None),
            ("scic_maddpg_pmic_protocol", 0.01),
            ("scic_maddpg_pmic_protocol", PMIC_PROTOCOL_ALPHA),
        ]
        for seed in range(5)
    )
    assert PMIC_PROTOCOL_ALPHA == 0.1
    grid = GRIDS["pmic_protocol"]
    assert grid.reference() == "MADDPG (PMIC protocol)"
    assert (grid.eval_freq, grid.checkpoint_freq) == (20_000, 100_000)
    # Every run is longer than its 1e6-transition buffer (see the full-buffer resume tests).
    assert all(run.hyperparams() == ({} if run.alpha is None else {"alpha": run.alpha}) for run in runs)


def test_grid_eval_freq_is_the_default_of_the_run_command() -> None:
    from sb3_scic.experiments.__main__ import _parser, run_settings

    args = _parser().parse_args(["run", "--grid", "pmic_protocol"])
    assert run_settings(GRIDS["pmic_protocol"], args).eval_freq == 20_000
    assert run_settings(GRIDS["influence"], args).eval_freq == 5_000
    args = _parser().parse_args(["run", "--grid", "pmic_protocol", "--eval-freq", "10000"])
    assert run_settings(GRIDS["pmic_protocol"], args).eval_freq == 10_000


def test_quick_grid_scic_gets_a_bonus_within_its_steps() -> None:
    scic = next(run for run in expand_grid("quick") if run.method == "scic_maddpg")
    # 50k steps after a 25,600-step warm-up leave 976 updates: the bonus must start well before that.
    assert scic.hyperparams()["bonus_warmup_updates"] < 976 - 100


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"tasks": ["PredatorPrey9"], "methods": ["maddpg"]}, "unknown task 'PredatorPrey9'; the tasks are"),
        ({"tasks": ["Line3"], "methods": ["scic"]}, "unknown method 'scic'; the methods are"),
        ({"tasks": ["Line3"], "methods": ["maddpg"], "alphas": [0.1]}, "alphas apply to the SCIC methods"),
        ({"tasks": ["Line3"], "methods": ["scic_maddpg"], "alphas": [-1.0]}, "alphas must be finite numbers >= 0"),
        ({"tasks": ["Line3"], "methods": ["maddpg"], "timesteps": 2.5}, "timesteps must be a positive integer"),
        ({"tasks": ["Line3"], "methods": ["maddpg"], "seeds": 0}, "seeds must be a positive integer"),
        ({"tasks": [], "methods": ["maddpg"]}, "needs --tasks and --methods"),
    ],
)
def test_custom_grid_names_each_bad_value(kwargs: dict, message: str) -> None:
    from sb3_scic.experiments.grids import custom_grid

    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        custom_grid("mine", **kwargs)
    with pytest.raises(ValueError, match="predefined grid 'quick'"):
        custom_grid("quick", ["Line3"], ["maddpg"])


def test_grid_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from sb3_scic.experiments.grids import expand, grid_from_file

    path = tmp_path / "g.yml"
    path.write_text(
        "name: pp3\nseeds: 2\narms:\n  - {tasks: [PredatorPrey3], methods: [maddpg], timesteps: 2e5}\n"
        "  - {tasks: PredatorPrey3, methods: [scic_maddpg], alphas: [0.01, 1.0], timesteps: 2e5}\n"
    )
    grid = grid_from_file(path)
    runs = expand(grid)
    assert [(run.method, run.alpha, run.seed) for run in runs] == [
        ("maddpg", None, 0), ("maddpg", None, 1), ("scic_maddpg", 0.01, 0), ("scic_maddpg", 0.01, 1),
        ("scic_maddpg", 1.0, 0), ("scic_maddpg", 1.0, 1),
    ]  # fmt: skip
    assert {run.timesteps for run in runs} == {200_000} and grid.reference() == "MADDPG"
    path.write_text("name: x\narms:\n  - {tasks: [Line3], methods: [maddpg], steps: 10}\n")
    with pytest.raises(ValueError, match=r"arm 0: unknown key\(s\) \['steps'\]; the keys are"):
        grid_from_file(path)
    path.write_text("name: x\nseed: 3\narms: []\n")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['seed'\]"):
        grid_from_file(path)
