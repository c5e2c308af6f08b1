"""Checks of a grid's runs made before anything trains, so that a bad option costs no compute.

Each run is checked against its method's zoo config entry for its task: the overrides it gets must be
arguments of its algorithm, and its env steps, evaluation and checkpoint periods must be whole episodes of
every copy of the game (SB3 collects whole episodes with ``train_freq: [1, "episode"]``, so a run of 510 steps
would train to 525 and then fail).
"""

from __future__ import annotations

from typing import Any

from sb3_scic.algorithms import ALGORITHMS
from sb3_scic.experiments.grids import RunSpec
from sb3_scic.experiments.independent_run import ACCEPTED as INDEPENDENT_ACCEPTED
from sb3_scic.experiments.independent_run import read_task_entry
from sb3_scic.experiments.methods import METHODS
from sb3_scic.experiments.run import RunSettings
from sb3_scic.zoo.experiment_manager import SET_BY_ZOO, accepted_hyperparameters

# Keys of a zoo config entry that rl_zoo3 reads itself rather than passing to the algorithm.
ZOO_KEYS = frozenset(
    {"n_timesteps", "n_envs", "env_kwargs", "policy", "env_wrapper", "callback", "frame_stack", "normalize",
     "noise_type", "noise_std", "vec_env_wrapper", "eval_env_wrapper"}
)  # fmt: skip
#: Episode length of the tasks unless a config's ``env_kwargs.max_cycles`` says otherwise (the paper's 25).
DEFAULT_EPISODE_LENGTH = 25


def accepted_keys(method: str) -> set[str] | None:
    """The zoo-config keys a method's runs accept (``None``: any)."""
    algo = METHODS[method].algo
    if algo is None:
        return set(INDEPENDENT_ACCEPTED) | ZOO_KEYS
    accepted = accepted_hyperparameters(ALGORITHMS[algo])
    return None if accepted is None else (accepted - set(SET_BY_ZOO)) | ZOO_KEYS


def check_overrides(run: RunSpec, overrides: dict[str, Any]) -> None:
    """
    :raises ValueError: naming the method and the keys its algorithm does not take
    """
    accepted = accepted_keys(run.method)
    unknown = sorted(set(overrides) - accepted) if accepted is not None else []
    if unknown:
        raise ValueError(
            f"hyperparameter(s) {unknown} are not arguments of method {run.method!r}; give them to the methods that "
            f"take them with --method-hyperparams METHOD=JSON"
        )


def episode_steps(run: RunSpec, entry: dict[str, Any], overrides: dict[str, Any]) -> int:
    """Env steps of one episode of every copy of the game: ``max_cycles * n_envs``."""
    env_kwargs = {**(entry.get("env_kwargs") or {}), **(overrides.get("env_kwargs") or {})}
    n_envs = int(overrides.get("n_envs", entry.get("n_envs", 1)))
    return int(env_kwargs.get("max_cycles", DEFAULT_EPISODE_LENGTH)) * n_envs


def check_runs(runs: list[RunSpec], settings: RunSettings) -> None:
    """
    Check every run of a grid before anything trains.

    :param runs: the runs (of methods this checkout has)
    :param settings: the grid's settings
    :raises ValueError: for the first run that cannot train as asked, naming it and the option
    """
    for run in runs:
        config = METHODS[run.method].config_path()
        if config is None:
            continue  # reported as missing
        overrides = {**settings.hyperparams_for(run.method), **run.hyperparams()}
        check_overrides(run, overrides)
        entry = read_task_entry(config, run.task)
        period = episode_steps(run, entry, overrides)
        timesteps = run.timesteps if run.timesteps is not None else int(overrides.get("n_timesteps", entry["n_timesteps"]))
        for name, value in (
            ("--timesteps", timesteps),
            ("--eval-freq", settings.eval_freq),
            ("--checkpoint-freq", settings.checkpoint_freq),
        ):
            if value % period != 0:
                raise ValueError(
                    f"{name} ({value}) must be a multiple of the episode of {run.run_id} ({period} env steps: "
                    "max_cycles x n_envs), because whole episodes are collected"
                )
