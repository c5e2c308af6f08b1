"""The independent-learner baseline (:mod:`sb3_scic.baselines`) as a run of the grid.

The run trains through the baseline's own code path: ``make_independent_vec_env`` (one sub-env per learning
agent), ``IndependentTD3`` with its MADDPG-derived defaults and ``learn_joint``, and evaluates with
``independent_greedy_returns``, the joint env's greedy return. Everything the grid sees is counted in joint
env steps, as for the joint methods: the budget, the evaluation and checkpoint marks, the step of each
episode row. Checkpoints, logs and files are those of :class:`~sb3_scic.experiments.run.ExperimentRun`.

The budget (``n_timesteps``), the copies of the game (``n_envs``) and the task's keywords (``env_kwargs``)
come from the task's entry in ``zoo_configs/maddpg.yml``, so both methods train on the same task for as
long. The grid's ``--hyperparams`` are read in the joint methods' units and converted to agent transitions.
"""

from __future__ import annotations

import dataclasses
import inspect
import sys
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import BaseCallback

from sb3_scic.baselines import IndependentTD3, independent_greedy_returns, make_independent_vec_env
from sb3_scic.baselines.independent_td3 import EPISODE_LENGTH
from sb3_scic.common.atomic_files import atomic_write
from sb3_scic.experiments.grids import RunSpec
from sb3_scic.experiments.methods import INDEPENDENT, METHODS
from sb3_scic.experiments.run import ExperimentRun, RunSettings
from sb3_scic.zoo.experiment_manager import accepted_hyperparameters

# Hyperparameters counted in joint transitions by the joint methods and in agent transitions by IndependentTD3.
PER_AGENT_KEYS = ("buffer_size", "learning_starts", "gradient_steps")
# Keys of a zoo config entry that set up the run rather than the model.
RUN_KEYS = ("n_timesteps", "n_envs", "env_kwargs")
# What IndependentTD3 takes (its own and TD3's keywords), less what the run sets itself.
ACCEPTED = (accepted_hyperparameters(TD3) or set()) | (
    {name for name in inspect.signature(IndependentTD3).parameters if not name.startswith("_")} - {"env", "kwargs"}
)
ACCEPTED -= {"env", "seed", "device", "verbose", "tensorboard_log"}


def read_task_entry(config: Path, task: str) -> dict[str, Any]:
    """
    The task's entry of a zoo config file, read as rl_zoo3 reads it (``yaml.UnsafeLoader``, for ``!!float``).

    :param config: the YAML file
    :param task: the env id
    :return: the entry
    """
    entries = yaml.load(config.read_text(), Loader=yaml.UnsafeLoader)
    if not isinstance(entries, dict) or not isinstance(entries.get(task), dict):
        raise ValueError(f"{config} has no entry for task {task!r}")
    return dict(entries[task])


def independent_hyperparams(overrides: dict[str, Any], n_agents: int) -> dict[str, Any]:
    """
    Keyword arguments of :class:`~sb3_scic.baselines.IndependentTD3` from overrides in the joint methods' units.

    ``buffer_size``, ``learning_starts`` and ``gradient_steps`` count joint transitions (or one update of every
    agent) for the joint methods, so they are multiplied by ``n_agents``, as ``IndependentTD3``'s own defaults
    are; ``train_freq`` counts vector-env steps for both, and ``(n, "episode")`` becomes ``n * 25`` steps
    because SB3 allows episode units with one sub-env only. Keys left out keep ``IndependentTD3``'s defaults.

    :param overrides: the grid's ``--hyperparams`` (without the run keys ``n_timesteps``, ``n_envs``, ``env_kwargs``)
    :param n_agents: learning agents per game
    :return: the keyword arguments
    """
    unknown = sorted(set(overrides) - ACCEPTED)
    if unknown:
        raise ValueError(
            f"hyperparameter(s) {unknown} are not accepted by IndependentTD3 (method 'independent'); "
            f"its arguments are {sorted(ACCEPTED)}"
        )
    hyperparams = dict(overrides)
    for key in PER_AGENT_KEYS:
        value = hyperparams.get(key)
        if value is not None and value > 0:
            hyperparams[key] = int(value) * n_agents
    train_freq = hyperparams.get("train_freq")
    if isinstance(train_freq, (list, tuple)):
        frequency, unit = train_freq
        if unit not in ("step", "episode"):
            raise ValueError(f"train_freq unit must be 'step' or 'episode', got {unit!r}")
        hyperparams["train_freq"] = int(frequency) * (EPISODE_LENGTH if unit == "episode" else 1)
    return hyperparams


class IndependentRun(ExperimentRun):
    """
    A grid run of independent learners sharing one TD3 policy; steps, evaluations and episodes in joint env steps.

    :param spec: which run (its method is ``independent``)
    :param run_dir: its output folder (config, CSVs, TensorBoard logs, final model)
    :param settings: evaluation and checkpoint settings shared by the grid
    """

    def __init__(self, spec: RunSpec, run_dir: Path, settings: RunSettings) -> None:
        method = METHODS[spec.method]
        if method != INDEPENDENT:
            raise ValueError(f"IndependentRun trains method {INDEPENDENT.name!r}, got {spec.method!r}")
        reason = method.missing_reason()
        if reason is not None:
            raise ValueError(f"method {spec.method!r} cannot run: {reason}")
        config = method.config_path()
        assert config is not None  # missing_reason checks it
        self.spec = spec
        self.run_dir = run_dir
        self.settings = settings
        self.algo_class = IndependentTD3
        self.zoo_callbacks: list[BaseCallback] = []
        run_dir.mkdir(parents=True, exist_ok=True)
        overrides = {**settings.hyperparams, **spec.hyperparams()}
        entry = read_task_entry(config, spec.task)
        run_values = {key: overrides.pop(key, entry.get(key)) for key in RUN_KEYS}
        self.env_kwargs: dict[str, Any] = dict(run_values["env_kwargs"] or {})
        self.total_timesteps = int(spec.timesteps or run_values["n_timesteps"])
        self.env = make_independent_vec_env(
            spec.task, n_envs=int(run_values["n_envs"] or 1), seed=spec.seed, **self.env_kwargs
        )
        self.n_agents = int(self.env.n_agents)
        self.hyperparams = independent_hyperparams(overrides, self.n_agents)
        self.hyperparams["buffer_size"] = self.capped_buffer_size()
        self.model: IndependentTD3 = IndependentTD3(
            self.hyperparams.pop("policy", "MlpPolicy"),
            self.env,
            tensorboard_log=str(run_dir / "tensorboard"),
            seed=spec.seed,
            verbose=0,
            device="cpu",
            **self.hyperparams,
        )
        self.write_config(config, run_values)
        self.start()

    def write_config(self, config: Path, run_values: dict[str, Any]) -> None:
        """
        Write ``config.yml`` (the resolved model keywords and run keys), ``args.yml`` and ``command.txt``, as
        rl_zoo3 writes them for the joint methods, each file atomically.

        :param config: the zoo config the run keys were read from
        :param run_values: ``n_timesteps``, ``n_envs`` and ``env_kwargs`` as resolved
        """
        resolved = {
            **{key: getattr(self.model, key) for key in ("learning_rate", "buffer_size", "learning_starts", "batch_size")},
            **{key: getattr(self.model, key) for key in ("tau", "gamma", "gradient_steps", "policy_delay")},
            "train_freq": [self.model.train_freq.frequency, self.model.train_freq.unit.value],  # type: ignore[union-attr]
            "exploration_std": self.model.exploration_std,
            "n_agents": self.n_agents,
            "policy_kwargs": self.model.policy_kwargs,
            **run_values,
            "n_timesteps": self.total_timesteps,
            "source": str(config),
        }
        saved = OrderedDict(sorted(resolved.items()))
        atomic_write(self.run_dir / "config.yml", lambda tmp: tmp.write_text(yaml.dump(saved)))
        args = {**self.spec.to_dict(), **dataclasses.asdict(self.settings)}
        ordered_args = OrderedDict(sorted(args.items()))
        atomic_write(self.run_dir / "args.yml", lambda tmp: tmp.write_text(yaml.dump(ordered_args)))
        atomic_write(self.run_dir / "command.txt", lambda tmp: tmp.write_text(" ".join(sys.orig_argv)))

    def capped_buffer_size(self) -> int:
        """The replay buffer size in agent transitions, at most the run's ``total_timesteps * n_agents``."""
        configured = self.hyperparams.get("buffer_size", 1_000_000 * self.n_agents)
        return int(min(configured, self.total_timesteps * self.n_agents))

    def train_period(self, frequency: int) -> int:
        # One vector-env step is one joint step of every copy of the game.
        return frequency * self.model.n_envs // self.n_agents

    @property
    def timesteps(self) -> int:
        """Joint env steps done, summed over the copies of the game."""
        return int(self.model.joint_timesteps)

    def finished_episodes(self, infos: list[dict[str, Any]]) -> list[tuple[float, int]]:
        """
        The joint episodes that ended at this step: the return is the mean over a copy's agents of their own
        returns, i.e. the team-mean reward per step summed over the episode, as the joint env's ``Monitor``
        records it for the joint methods.

        :param infos: the infos of one vector-env step, sub-env ``k * n_agents + i`` being agent ``i`` of copy ``k``
        :return: ``(return, length)`` of each episode that ended
        """
        episodes = []
        for copy in range(len(infos) // self.n_agents):
            copy_infos = infos[copy * self.n_agents : (copy + 1) * self.n_agents]
            ended = [info["episode"] for info in copy_infos if "episode" in info]
            if not ended:
                continue
            if len(ended) != self.n_agents or len({episode["l"] for episode in ended}) != 1:
                raise RuntimeError(f"the agents of copy {copy} of {self.spec.run_id} did not end their episode together")
            episodes.append((float(np.mean([episode["r"] for episode in ended])), int(ended[0]["l"])))
        return episodes

    def greedy_returns(self) -> np.ndarray:
        return independent_greedy_returns(
            self.model, self.spec.task, self.spec.n_eval_episodes, self.settings.eval_seed, **self.env_kwargs
        )

    def learn(self, timesteps: int, callback: list[BaseCallback]) -> None:
        self.model.learn_joint(timesteps, callback=callback, reset_num_timesteps=False, tb_log_name="tb")


def create_run(spec: RunSpec, run_dir: Path, settings: RunSettings) -> ExperimentRun:
    """
    The run of a spec, for any method of the grid: zoo algorithms as :class:`ExperimentRun`, the independent
    learners as :class:`IndependentRun`.

    :param spec: which run
    :param run_dir: its output folder
    :param settings: evaluation and checkpoint settings shared by the grid
    :return: the run, evaluated once at step 0
    """
    if spec.method == INDEPENDENT.name:
        return IndependentRun(spec, run_dir, settings)
    return ExperimentRun(spec, run_dir, settings)
