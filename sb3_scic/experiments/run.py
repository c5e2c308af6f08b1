"""One run of a grid: the zoo's config and model, greedy evaluations, checkpoints that resume exactly.

A run is trained in chunks of ``checkpoint_freq`` env steps (one Ray Tune iteration each); the greedy policy
is evaluated every ``eval_freq`` steps on the same evaluation seeds. After every chunk the run writes a
checkpoint into its own folder (``checkpoints/<env steps>/``): the model, the filled part of its replay buffer,
the training env (its random generators, current observations and open episodes), every random generator of
the process and of the model's intrinsic-reward module, and the logs so far. A run resumed from it trains bit
for bit as a run that was never stopped: the same training episodes and the same evaluation rows.

A finished run keeps ``final_model.zip``, its CSVs and its last checkpoint without the replay buffer (unless
``keep_replay_buffer``); ``run.json`` says ``finished`` only once all of these are written.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import inspect
import io
import json
import math
import pickle
import random
import shutil
import time
import types
import warnings
from collections import deque
from pathlib import Path
from typing import Any

import cloudpickle
import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
from stable_baselines3.common.vec_env import VecEnvWrapper

from sb3_scic.algorithms import ALGORITHMS
from sb3_scic.common.atomic_files import atomic_write
from sb3_scic.common.evaluation import greedy_returns
from sb3_scic.experiments.grids import RunSpec
from sb3_scic.experiments.methods import METHODS
from sb3_scic.scic.bonus_accounting import BONUS_FIELDS, BonusAccounting
from sb3_scic.zoo.cli import zoo_session
from sb3_scic.zoo.experiment_manager import MultiAgentExperimentManager

EVALUATION_FIELDS = ("timesteps", "mean_return", "std_return", "train_mean_return", "wall_time_s")
EPISODE_FIELDS = ("timesteps", "return", "length", "wall_time_s")
#: Training episodes averaged in ``train_mean_return``: PMIC's release reports the training return averaged over
#: the last 1000 episodes, so this is the figure comparable with its curves.
TRAIN_MEAN_EPISODES = 1000
#: Checkpoints kept per run: the newest, and one before it in case the newest is damaged.
CHECKPOINTS_KEPT = 2
# Written last into a checkpoint folder: a folder without it was cut off while being written.
COMPLETE_MARKER = "complete"


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """
    How every run of a grid is evaluated and checkpointed.

    :param eval_freq: env steps between greedy evaluations
    :param checkpoint_freq: env steps between checkpoints, a multiple of ``eval_freq`` (each writes the model
        and the filled part of the replay buffer)
    :param eval_seed: seed of the first evaluation episode (apart from every training seed); episode k of an
        evaluation is reset with ``eval_seed + k`` (the number of episodes is the run's, see ``RunSpec``)
    :param hyperparams: overrides of the zoo config for every run (``--hyperparams``), e.g. a smaller
        ``batch_size`` for tests
    :param method_hyperparams: overrides of the zoo config for one method's runs, ``{method: {key: value}}``
    :param keep_replay_buffer: a finished run keeps its replay buffer, so that a later call with more
        ``--timesteps`` can extend it exactly (otherwise it is deleted: about 0.4 GB per million
        Predator-Prey 3 transitions)
    """

    eval_freq: int = 5_000
    checkpoint_freq: int = 20_000
    eval_seed: int = 1_000_000
    hyperparams: dict[str, Any] = dataclasses.field(default_factory=dict)
    method_hyperparams: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    keep_replay_buffer: bool = False

    def __post_init__(self) -> None:
        for name in ("eval_freq", "checkpoint_freq"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.checkpoint_freq % self.eval_freq != 0:
            raise ValueError(
                f"checkpoint_freq ({self.checkpoint_freq}) must be a multiple of eval_freq ({self.eval_freq}), "
                "so that a checkpoint never falls between an evaluation and the steps it covers"
            )

    def hyperparams_for(self, method: str) -> dict[str, Any]:
        """The overrides of one method's zoo config: ``hyperparams``, then that method's own."""
        return {**self.hyperparams, **self.method_hyperparams.get(method, {})}

    def record(self) -> dict[str, Any]:
        """What a finished run must have been trained with to be reused: everything but ``keep_replay_buffer``."""
        values = dataclasses.asdict(self)
        values.pop("keep_replay_buffer")
        return values


def write_csv(path: Path, fields: tuple[str, ...], rows: list[dict[str, float]]) -> None:
    """Write rows to a CSV atomically."""
    lines = [",".join(fields)] + [",".join(repr(float(row[field])) for field in fields) for row in rows]
    atomic_write(path, lambda tmp: tmp.write_text("\n".join(lines) + "\n"))


def read_csv(path: Path) -> list[dict[str, float]]:
    """Read a CSV written by :func:`write_csv`."""
    with path.open() as f:
        return [{key: float(value) for key, value in row.items()} for row in csv.DictReader(f)]


class RunLogger(BaseCallback):
    """
    Record training episodes and evaluate the greedy policy every ``eval_freq`` env steps.

    :param run: the run whose rows are appended to
    """

    def __init__(self, run: ExperimentRun) -> None:
        super().__init__()
        self.run = run

    def _on_step(self) -> bool:
        # The run's own step count: env steps of the joint game, whatever the model counts.
        timesteps = self.run.timesteps
        for episode_return, length in self.run.finished_episodes(self.locals.get("infos", [])):
            self.run.episode_rows.append(
                {"timesteps": timesteps, "return": episode_return, "length": length, "wall_time_s": self.run.wall_time()}
            )
        if timesteps % self.run.settings.eval_freq == 0 or timesteps == self.run.total_timesteps:
            self.run.evaluate()
        return True


class ExperimentRun:
    """
    A run of the grid, set up exactly as ``python -m sb3_scic.train`` would set it up.

    The zoo config is read and preprocessed by :class:`~sb3_scic.zoo.MultiAgentExperimentManager` (rl_zoo3's
    own ``read_hyperparameters``, ``_preprocess_hyperparams``, ``create_envs`` and action-noise handling), and
    the resolved config is written as rl_zoo3 writes it (``config.yml``, ``args.yml``).

    :param spec: which run
    :param run_dir: its output folder (config, CSVs, TensorBoard logs, final model)
    :param settings: evaluation and checkpoint settings shared by the grid
    """

    def __init__(self, spec: RunSpec, run_dir: Path, settings: RunSettings) -> None:
        method = METHODS[spec.method]
        reason = method.missing_reason()
        if reason is not None:
            raise ValueError(f"method {spec.method!r} cannot run: {reason}")
        if method.algo is None:
            raise ValueError(f"method {spec.method!r} is not a zoo algorithm: open it with sb3_scic.experiments.create_run")
        self.spec = spec
        self.run_dir = run_dir
        self.settings = settings
        self.algo_class: type[OffPolicyAlgorithm] = ALGORITHMS[method.algo]
        run_dir.mkdir(parents=True, exist_ok=True)
        hyperparams = {**settings.hyperparams_for(spec.method), **spec.hyperparams()}
        args = argparse.Namespace(**spec.to_dict(), **dataclasses.asdict(settings))
        with zoo_session():
            manager = MultiAgentExperimentManager(
                args,
                method.algo,
                spec.task,
                log_folder=str(run_dir / "zoo"),
                n_timesteps=spec.timesteps or 0,
                hyperparams=hyperparams,
                seed=spec.seed,
                verbose=0,
                device="cpu",
                config=str(method.config_path()),
            )
            unprocessed, saved_hyperparams = manager.read_hyperparameters()
            processed, _, self.zoo_callbacks, _ = manager._preprocess_hyperparams(unprocessed)
            self.env = manager.create_envs(manager.n_envs, no_log=True)
            self.hyperparams = manager._preprocess_action_noise(processed, saved_hyperparams, self.env)
            manager.params_path = str(run_dir)
            manager._save_config(saved_hyperparams)
        self.total_timesteps = int(manager.n_timesteps)
        self.eval_env = gym.make(spec.task, **manager.eval_env_kwargs)
        self.model: OffPolicyAlgorithm = self.algo_class(
            env=self.env,
            tensorboard_log=str(run_dir / "tensorboard"),
            seed=spec.seed,
            verbose=0,
            device="cpu",
            **self.hyperparams,
        )
        self.start()

    def start(self) -> None:
        """Check the chunks against the model's schedule, start the logs and evaluate at step 0."""
        self._check_chunks()
        self.eval_rows: list[dict[str, float]] = []
        self.episode_rows: list[dict[str, float]] = []
        self.bonus_rows: list[dict[str, float]] = []
        self.elapsed_before = 0.0
        self.started = time.time()
        self.evaluate()

    def _check_chunks(self) -> None:
        # SB3 collects whole train_freq periods, so a chunk that is not a multiple of one would overshoot.
        train_freq = self.model.train_freq
        assert isinstance(train_freq, TrainFreq)  # SB3 converts it in _setup_model
        if train_freq.unit != TrainFrequencyUnit.STEP:
            return
        period = self.train_period(train_freq.frequency)
        for name, value in (("checkpoint_freq", self.settings.checkpoint_freq), ("timesteps", self.total_timesteps)):
            if value % period != 0:
                raise ValueError(
                    f"{name} ({value}) must be a multiple of train_freq * n_envs ({period}) of {self.spec.run_id}"
                )

    def train_period(self, frequency: int) -> int:
        """
        Env steps of one rollout of ``frequency`` vector-env steps (SB3 collects whole rollouts).

        :param frequency: the model's step-unit ``train_freq``
        :return: env steps per rollout
        """
        return frequency * self.model.n_envs

    @property
    def timesteps(self) -> int:
        """Env steps done."""
        return int(self.model.num_timesteps)

    def finished_episodes(self, infos: list[dict[str, Any]]) -> list[tuple[float, int]]:
        """
        The training episodes that ended at this step, from the infos of the vector env's ``Monitor``.

        :param infos: the infos of one vector-env step
        :return: ``(return, length)`` of each episode that ended
        """
        return [(info["episode"]["r"], info["episode"]["l"]) for info in infos if "episode" in info]

    def greedy_returns(self) -> np.ndarray:
        """Returns of the greedy policy on the evaluation episodes, episode k reset with ``eval_seed + k``."""
        return greedy_returns(self.model, self.eval_env, self.spec.n_eval_episodes, seed=self.settings.eval_seed)

    def learn(self, timesteps: int, callback: list[BaseCallback]) -> None:
        """
        Train for more env steps, going on from the steps done.

        :param timesteps: env steps to add
        :param callback: the callbacks of the chunk
        """
        self.model.learn(timesteps, callback=callback, reset_num_timesteps=False, tb_log_name="tb")

    @property
    def finished(self) -> bool:
        """Whether all env steps are done."""
        return self.timesteps >= self.total_timesteps

    def wall_time(self) -> float:
        """Seconds of training so far, over all sessions of the run."""
        return self.elapsed_before + time.time() - self.started

    def evaluate(self) -> None:
        """
        Append one row of greedy returns on the fixed evaluation seeds, with the training-mean return beside it,
        and for a model with a bonus accounting (SCIC) one row of ``bonus.csv``.
        """
        returns = self.greedy_returns()
        recent = [row["return"] for row in self.episode_rows[-TRAIN_MEAN_EPISODES:]]
        self.eval_rows.append(
            {
                "timesteps": self.timesteps,
                "mean_return": float(returns.mean()),
                "std_return": float(returns.std()),
                "train_mean_return": float(np.mean(recent)) if recent else math.nan,
                "wall_time_s": self.wall_time(),
            }
        )
        accounting = self.bonus_accounting()
        if accounting is not None:
            self.bonus_rows.append({"timesteps": float(self.timesteps), **accounting.pop_interval()})

    def bonus_accounting(self) -> BonusAccounting | None:
        """The bonus accounting of the model's intrinsic reward (SCIC), ``None`` for a model without one."""
        accounting = getattr(getattr(self.model, "intrinsic_reward", None), "accounting", None)
        return accounting if isinstance(accounting, BonusAccounting) else None

    def train_chunk(self) -> dict[str, Any]:
        """
        Train up to the next checkpoint (or the end), write the CSVs and a checkpoint; at the end, finish the run.

        :return: the latest values, for Ray Tune's results (``done`` ends the trial)
        """
        target = min(
            self.total_timesteps, (self.timesteps // self.settings.checkpoint_freq + 1) * self.settings.checkpoint_freq
        )
        if target > self.timesteps:
            self.learn(target - self.timesteps, [RunLogger(self), *self.zoo_callbacks])
        if self.timesteps != target:
            raise RuntimeError(f"{self.spec.run_id}: trained to {self.timesteps} env steps instead of {target}")
        self.write_logs()
        self.save(self.checkpoint_dir(self.timesteps))
        if self.finished:
            self.finish()
        return {
            "env_steps": self.timesteps,
            "eval_return": self.eval_rows[-1]["mean_return"],
            "episodes": len(self.episode_rows),
            "done": self.finished,
        }

    def finish(self) -> None:
        """Write the final model, then ``run.json`` with ``finished``, then drop what a finished run does not need."""
        atomic_write(self.run_dir / "final_model.zip", self.model.save)
        self.write_record(finished=True)
        checkpoints = complete_checkpoints(self.run_dir)
        for older in checkpoints[:-1]:
            shutil.rmtree(older, ignore_errors=True)
        if not self.settings.keep_replay_buffer:
            (checkpoints[-1] / "replay_buffer.pkl").unlink(missing_ok=True)

    def checkpoint_dir(self, timesteps: int) -> Path:
        """The folder of the checkpoint at ``timesteps`` env steps."""
        return self.run_dir / "checkpoints" / f"{timesteps:010d}"

    def write_logs(self) -> None:
        """Write the evaluation, episode and bonus CSVs of the run folder, and ``run.json`` (not yet finished)."""
        write_csv(self.run_dir / "evaluations.csv", EVALUATION_FIELDS, self.eval_rows)
        write_csv(self.run_dir / "episodes.csv", EPISODE_FIELDS, self.episode_rows)
        if self.bonus_rows:
            write_csv(self.run_dir / "bonus.csv", BONUS_FIELDS, self.bonus_rows)
        self.write_record(finished=False)

    def write_record(self, finished: bool) -> None:
        """Write ``run.json``: the spec, the settings and how far the run is."""
        record = {
            **self.spec.to_dict(),
            "run_id": self.spec.run_id,
            "group": self.spec.group,
            "total_timesteps": self.total_timesteps,
            "env_steps": self.timesteps,
            "finished": finished,
            "buffer_size": self.model.buffer_size,
            "settings": self.settings.record(),
        }
        atomic_write(self.run_dir / "run.json", lambda tmp: tmp.write_text(json.dumps(record, indent=2)))

    def save(self, checkpoint_dir: Path) -> None:
        """
        Write a checkpoint: model, filled replay buffer, training env, random generators and logs; the
        ``complete`` marker last, then drop all but the newest :data:`CHECKPOINTS_KEPT` complete checkpoints.

        :param checkpoint_dir: its folder (created)
        """
        shutil.rmtree(checkpoint_dir, ignore_errors=True)
        checkpoint_dir.mkdir(parents=True)
        state = {
            "python_rng": random.getstate(),
            "numpy_rng": np.random.get_state(),
            "torch_rng": th.get_rng_state(),
            "module_generators": generator_states(self.model),
            # The bonus of the update after an evaluation point belongs to the next bonus.csv row.
            "bonus_accounting": dict(vars(accounting)) if (accounting := self.bonus_accounting()) else None,
            "env": dump_env_state(self.env),
            "action_space_rng": self.model.action_space.np_random.bit_generator.state,
            # SB3's load() drops these (so that learn() resets the env); the resumed env is the saved one.
            "last_obs": self.model._last_obs,
            "last_original_obs": self.model._last_original_obs,
            "last_episode_starts": self.model._last_episode_starts,
            "eval_rows": self.eval_rows,
            "episode_rows": self.episode_rows,
            "bonus_rows": self.bonus_rows,
            "ep_info_buffer": list(self.model.ep_info_buffer or []),
            "ep_success_buffer": list(self.model.ep_success_buffer or []),
            "episode_num": self.model._episode_num,
            "wall_time_s": self.wall_time(),
        }
        atomic_write(checkpoint_dir / "model.zip", self.model.save)
        atomic_write(checkpoint_dir / "replay_buffer.pkl", lambda tmp: save_filled_buffer(self.model.replay_buffer, tmp))
        atomic_write(checkpoint_dir / "state.pkl", lambda tmp: tmp.write_bytes(pickle.dumps(state)))
        atomic_write(checkpoint_dir / COMPLETE_MARKER, lambda tmp: tmp.write_text(str(self.timesteps)))
        for older in complete_checkpoints(self.run_dir)[:-CHECKPOINTS_KEPT]:
            shutil.rmtree(older, ignore_errors=True)

    def load(self, checkpoint_dir: Path) -> None:
        """
        Continue from a checkpoint written by :meth:`save`.

        :param checkpoint_dir: the folder
        :raises FileNotFoundError: when the checkpoint has no replay buffer (a finished run's, pruned)
        """
        buffer_path = checkpoint_dir / "replay_buffer.pkl"
        if not buffer_path.is_file():
            raise FileNotFoundError(
                f"{checkpoint_dir} has no replay buffer (a finished run keeps it only with --keep-replay-buffer), "
                "so the run cannot continue exactly from it"
            )
        with (checkpoint_dir / "state.pkl").open("rb") as f:
            state = pickle.load(f)
        replay_buffer = load_filled_buffer(buffer_path)
        self.env.close()
        self.env = pickle.loads(state["env"])
        self.model = self.algo_class.load(checkpoint_dir / "model.zip", env=self.env, device="cpu")
        self.model.replay_buffer = replay_buffer
        replay_buffer.device = self.model.device
        random.setstate(state["python_rng"])
        np.random.set_state(state["numpy_rng"])
        th.set_rng_state(state["torch_rng"])
        set_generator_states(self.model, state["module_generators"])
        accounting = self.bonus_accounting()
        if accounting is not None and state["bonus_accounting"] is not None:
            vars(accounting).update(state["bonus_accounting"])
        self.model.action_space.np_random.bit_generator.state = state["action_space_rng"]
        self.model._last_obs = state["last_obs"]
        self.model._last_original_obs = state["last_original_obs"]
        self.model._last_episode_starts = state["last_episode_starts"]
        self.eval_rows = state["eval_rows"]
        self.episode_rows = state["episode_rows"]
        self.bonus_rows = state["bonus_rows"]
        self.model._episode_num = state["episode_num"]
        # SB3's learn(reset_num_timesteps=False) keeps existing buffers: the logged ep_rew_mean goes on.
        self.model.ep_info_buffer = deque(state["ep_info_buffer"], maxlen=self.model._stats_window_size)
        self.model.ep_success_buffer = deque(state["ep_success_buffer"], maxlen=self.model._stats_window_size)
        self.elapsed_before, self.started = state["wall_time_s"], time.time()

    def resume(self) -> Path | None:
        """
        Continue from the newest checkpoint that loads, falling back to the one before it when it is damaged.

        :return: the checkpoint resumed from, ``None`` when the run has none (it starts from step 0)
        :raises RuntimeError: when checkpoints exist but none loads, naming each and why
        """
        failures = []
        for checkpoint in reversed(complete_checkpoints(self.run_dir)):
            try:
                self.load(checkpoint)
            except Exception as error:  # a damaged or truncated file of any kind: try the older one
                failures.append(f"{checkpoint}: {type(error).__name__}: {error}")
                continue
            if failures:
                warnings.warn(f"{self.spec.run_id}: resumed from the older checkpoint {checkpoint}; " + "; ".join(failures))
            return checkpoint
        if failures:
            raise RuntimeError(
                f"{self.spec.run_id}: no checkpoint loads ({'; '.join(failures)}); delete {self.run_dir} to train it "
                "again from step 0"
            )
        return None


class _StatePickler(cloudpickle.Pickler):
    """
    A pickler that keeps the state of objects that pickle by their constructor arguments.

    mpe2's and PettingZoo's envs are ``EzPickle`` and this project's task envs rebuild themselves from their id:
    pickled, they record how they were made, and unpickled they are made again, at reset, with a fresh world
    and random generator. PettingZoo's wrappers forward unknown attributes to what they wrap, ``__setstate__``
    included, so pickle cannot restore their own state. A checkpoint needs the env as it is (positions,
    velocities, random state, step count), so every object of the env packages is pickled by its attributes.
    Their pygame drawing surface and font (``SimpleEnv.screen``, ``game_font``) cannot be pickled and hold
    nothing the next frame does not redraw: they are made again, blank, of the same size.
    """

    def reducer_override(self, obj: Any) -> Any:
        if type(obj).__module__.startswith("pygame"):
            if hasattr(obj, "get_size"):  # a Surface
                return type(obj), (obj.get_size(),)
            if hasattr(obj, "path") and hasattr(obj, "size"):  # a freetype Font
                return _freetype_font, (obj.path, obj.size)
        if isinstance(obj, VecEnvWrapper):
            # Its table of class members holds the class's ABC data, which cannot be pickled; it is rebuilt.
            state = {key: value for key, value in vars(obj).items() if key != "class_attributes"}
            return _new_instance, (type(obj),), state, None, None, _set_wrapper_attributes
        if _is_env_object(obj):
            return _new_instance, (type(obj),), dict(vars(obj)), None, None, _set_attributes
        return super().reducer_override(obj)


#: Packages whose env objects are pickled by their attributes (see :class:`_StatePickler`).
ENV_PACKAGES = ("sb3_scic.wrappers", "pettingzoo", "mpe2", "supersuit", "gymnasium")


def _is_env_object(obj: Any) -> bool:
    """Whether ``obj`` is an instance (not a class or module) of a class from :data:`ENV_PACKAGES`."""
    if isinstance(obj, (type, types.ModuleType)) or not hasattr(obj, "__dict__"):
        return False
    return type(obj).__module__.split(".")[0] in ENV_PACKAGES or type(obj).__module__.startswith(ENV_PACKAGES)


def _freetype_font(path: str, size: Any) -> Any:
    import pygame.freetype

    pygame.freetype.init()  # as mpe2's SimpleEnv does before it makes its font
    return pygame.freetype.Font(path, size)


def _new_instance(cls: type[Any]) -> Any:
    return object.__new__(cls)


def _set_attributes(obj: Any, state: dict[str, Any]) -> None:
    vars(obj).update(state)


def _set_wrapper_attributes(obj: Any, state: dict[str, Any]) -> None:
    vars(obj).update(state)
    obj.class_attributes = dict(inspect.getmembers(type(obj)))


def dump_env_state(env: Any) -> bytes:
    """The training env as it is now, its wrapped mpe2 worlds and random generators included, as bytes."""
    buffer = io.BytesIO()
    _StatePickler(buffer, protocol=pickle.HIGHEST_PROTOCOL).dump(env)
    return buffer.getvalue()


def complete_checkpoints(run_dir: Path) -> list[Path]:
    """A run's checkpoint folders with their ``complete`` marker, oldest first."""
    folder = run_dir / "checkpoints"
    if not folder.is_dir():
        return []
    return sorted(path for path in folder.iterdir() if (path / COMPLETE_MARKER).is_file())


def save_filled_buffer(buffer: Any, path: Path) -> None:
    """
    Pickle a replay buffer with only its filled slots: SB3 pre-allocates ``buffer_size`` slots (0.4 GB for a
    million Predator-Prey 3 transitions) and pickles them all, written or not.

    Every array whose first axis is the buffer's slot axis is cut to the slots written so far; the value of the
    first unwritten slot (the same in every unwritten one: never written) is kept to refill the rest on load.

    :param buffer: an SB3 ``ReplayBuffer`` (or subclass)
    :param path: the file
    """
    filled = buffer.buffer_size if buffer.full else buffer.pos
    state = dict(buffer.__dict__)
    padding = {}
    for key, value in buffer.__dict__.items():
        per_slot = isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == buffer.buffer_size
        if per_slot and filled < buffer.buffer_size:
            state[key] = value[:filled].copy()
            padding[key] = (value.shape, value.dtype, value[filled].copy())
    with path.open("wb") as f:
        pickle.dump({"class": type(buffer), "state": state, "padding": padding}, f, protocol=pickle.HIGHEST_PROTOCOL)


def load_filled_buffer(path: Path) -> Any:
    """Inverse of :func:`save_filled_buffer`: the buffer with every slot, unwritten ones as they were."""
    with path.open("rb") as f:
        saved = pickle.load(f)
    state = saved["state"]
    for key, (shape, dtype, fill) in saved["padding"].items():
        full = np.empty(shape, dtype=dtype)
        full[...] = fill
        full[: len(state[key])] = state[key]
        state[key] = full
    buffer = object.__new__(saved["class"])
    buffer.__dict__.update(state)
    return buffer


def generator_states(model: Any) -> dict[str, th.Tensor | None]:
    """
    The state of every ``torch.Generator`` held by the model's intrinsic-reward module and its networks.

    They are not part of any ``state_dict``, so a model saved and loaded would restart their streams; a resumed
    run needs them where they were.

    :param model: the algorithm
    :return: ``{attribute path: generator state}`` (``None`` for a generator not created yet)
    """
    return {path: None if generator is None else generator.get_state() for path, generator in _generators(model)}


def set_generator_states(model: Any, states: dict[str, th.Tensor | None]) -> None:
    """Restore the generators recorded by :func:`generator_states` (creating those created since)."""
    found = dict(_generators(model))
    for path, generator_state in states.items():
        owner_path, _, attribute = path.rpartition(".")
        owner = _resolve(model, owner_path)
        if generator_state is None:
            setattr(owner, attribute, None)
            continue
        generator = found.get(path)
        if generator is None:
            generator = th.Generator()
            setattr(owner, attribute, generator)
        generator.set_state(generator_state)


def _resolve(root: Any, path: str) -> Any:
    for name in path.split(".") if path else []:
        root = getattr(root, name)
    return root


def _generators(model: Any) -> list[tuple[str, th.Generator | None]]:
    hook = getattr(model, "intrinsic_reward", None)
    if hook is None:
        return []
    found: list[tuple[str, th.Generator | None]] = []
    owners: list[tuple[str, Any]] = [("intrinsic_reward", hook)]
    for name, value in vars(hook).items():
        if isinstance(value, th.nn.Module):
            for sub, module in value.named_modules():
                owners.append((f"intrinsic_reward.{name}" + (f".{sub}" if sub else ""), module))
    for prefix, owner in owners:
        for name, value in vars(owner).items():
            if isinstance(value, th.Generator) or (value is None and "generator" in name):
                found.append((f"{prefix}.{name}", value))
    return found
