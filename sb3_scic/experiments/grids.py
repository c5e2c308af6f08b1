"""The grids of the study: the (task, method, seed[, alpha]) runs behind each figure of the paper.

- ``paper``: Figure 4 of Du et al. (AAAI 2024), SCIC-MADDPG, PMIC, SI and MADDPG (and the independent
  learners of this project) on Predator-Prey 3/4/5, Navigation 3/4/5 and Line 3/5;
- ``ablation``: Figure 5a, SCIC, SCIC w/o intervention and MADDPG on Predator-Prey 5;
- ``alpha``: Figure 5b, SCIC-MADDPG with alpha in {0, 0.001, 0.01, 0.1, 0.5} on Predator-Prey 5;
- ``quick``: Predator-Prey 3 and Navigation 3 with the four methods of Figure 4 and the independent learners,
  sized to finish on two CPU cores in about an hour;
- ``influence``: SCIC-MADDPG at the paper's and at a large alpha, the literal estimator and MADDPG on
  Predator-Prey 3 (where SCIC's definition says its bonus can act) and on Line 3 (where the true CI is 0);
- ``pmic_protocol``: MADDPG, PMIC-MADDPG and SCIC-MADDPG at the paper's and at a large alpha on Predator-Prey 3,
  all trained with PMIC's release protocol, the regime in which PMIC's paper measured its gain over MADDPG.

A user-defined grid is built from the command line (:func:`custom_grid`) or a YAML file (:func:`grid_from_file`).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import yaml

from sb3_scic.experiments.methods import (
    INDEPENDENT,
    MADDPG,
    MADDPG_PMIC_PROTOCOL,
    METHODS,
    PMIC,
    PMIC_PMIC_PROTOCOL,
    SCIC,
    SCIC_LITERAL,
    SCIC_NO_INTERVENTION,
    SCIC_PMIC_PROTOCOL,
    SI,
    Method,
)

PAPER_TASKS = tuple(
    f"sb3_scic/{name}-v0"
    for name in (
        "PredatorPrey3",
        "PredatorPrey4",
        "PredatorPrey5",
        "Navigation3",
        "Navigation4",
        "Navigation5",
        "Line3",
        "Line5",
    )
)
PAPER_METHODS = (SCIC, PMIC, SI, MADDPG, INDEPENDENT)
ALPHAS = (0.0, 0.001, 0.01, 0.1, 0.5)
QUICK_TASKS = ("sb3_scic/PredatorPrey3-v0", "sb3_scic/Navigation3-v0")

# Env steps per quick run: the 24 joint-method runs (MADDPG, SCIC-MADDPG, SI, PMIC x 2 tasks x 3 seeds) took
# 47 minutes at 50k steps, two at a time on the project's 2-core machine (benchmarks/results/quick_grid), and
# the 6 independent-learner runs train at about 0.8 times MADDPG's cost. Longer runs grow faster than
# linearly: SCIC-MADDPG starts scoring every batch after bonus_warmup_updates (1000 updates, about 50k steps
# with the zoo configs' 25,600-step warm-up), which costs about 15x MADDPG's time per step at N = 3.
QUICK_TIMESTEPS = 50_000


#: Greedy evaluation episodes per evaluation point, by task family. Predator-Prey's returns are sparse and
#: heavy-tailed (most greedy episodes score 0, a few over 100), so 10 episodes cannot separate methods there;
#: 100 cost 2,500 env steps per point. The dense distance rewards of Navigation and Line need fewer.
EVAL_EPISODES = {"PredatorPrey": 100, "Navigation": 10, "Line": 10}

# The influence study (issue "the study that answers it"): SCIC's bonus where the definition says it can act
# (Predator-Prey: CI positive only inside another agent's view radius) and where it cannot (Line: the true
# one-step CI is 0). INFLUENCE_ALPHA is the alpha at which the faithful bonus is 5-20 % of the extrinsic reward
# per step on Predator-Prey 3: at alpha 0.01 the bonus was 2.5e-4 of the extrinsic reward over env steps
# 150k-200k (benchmarks/results/bonus_share/PredatorPrey3_alpha0.01_seed0.json), so alpha 5 gives about 12 %,
# and less as the extrinsic reward grows with training.
INFLUENCE_ALPHA = 5.0
INFLUENCE_PREDATOR_PREY_STEPS = 1_000_000
INFLUENCE_LINE_STEPS = 300_000


# The study in PMIC's release protocol (zoo_configs/*_pmic_protocol.yml): MADDPG there is far weaker than under
# Algorithm 1 (PMIC's release logs about 7 at 1M steps in its metric, this project's Algorithm-1 MADDPG 46-54),
# and the intrinsic-reward papers measured their gains against that baseline. PMIC_PROTOCOL_ALPHA is chosen for
# a bonus of 5-20 % of the extrinsic reward at 500k steps, measured in this regime: the grid's SCIC-MADDPG run at
# alpha 0.01 (seed 0) had a bonus of 1.03, 0.95 and 0.70 % of the extrinsic reward per step at 460k, 480k and
# 500k (its bonus.csv; r_in about 0.07-0.10 nats per agent and step, 40 times the 2e-3 of Algorithm 1's
# PredatorPrey3 runs, while the extrinsic reward per step is 0.097). The bonus is linear in alpha for a fixed
# policy, so alpha 0.1 gives about 9 %. The runs' own bonus.csv files say what the share became.
PMIC_PROTOCOL_ALPHA = 0.1
PMIC_PROTOCOL_STEPS = 2_000_000
# 100 greedy episodes every 20k steps: 100 points per 2M-step run, 12.5 % more env steps than training alone.
PMIC_PROTOCOL_EVAL_FREQ = 20_000


def default_eval_episodes(task: str) -> int:
    """Greedy evaluation episodes per evaluation point for a task (:data:`EVAL_EPISODES`)."""
    name = task.split("/")[-1]
    for family, episodes in EVAL_EPISODES.items():
        if name.startswith(family):
            return episodes
    return 10


def resolve_task(name: str) -> str:
    """
    The env id of a task given as ``PredatorPrey3``, ``PredatorPrey3-v0`` or ``sb3_scic/PredatorPrey3-v0``.

    :raises ValueError: naming the valid tasks
    """
    candidate = name if "/" in name else f"sb3_scic/{name}"
    if not candidate.endswith("-v0"):
        candidate += "-v0"
    if candidate not in PAPER_TASKS:
        short = [task.split("/")[-1].removesuffix("-v0") for task in PAPER_TASKS]
        raise ValueError(f"unknown task {name!r}; the tasks are {short}")
    return candidate


def resolve_method(name: str) -> Method:
    """
    The method of a name of :data:`~sb3_scic.experiments.methods.METHODS`.

    :raises ValueError: naming the valid methods
    """
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; the methods are {sorted(METHODS)}")
    return METHODS[name]


def check_alpha(alpha: Any) -> float:
    """An alpha of a grid: a finite number >= 0."""
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not math.isfinite(alpha) or alpha < 0:
        raise ValueError(f"alphas must be finite numbers >= 0, got {alpha!r}")
    return float(alpha)


def check_steps(name: str, value: Any) -> int:
    """A count of env steps or seeds: a positive integer (``2e6`` is accepted, also as YAML's string, ``2.5`` is not)."""
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise ValueError(f"{name} must be a positive integer, got {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


@dataclasses.dataclass(frozen=True)
class Arm:
    """
    One block of a grid: some methods, each at some alphas, on some tasks, for a number of env steps.

    :param tasks: env ids
    :param methods: method names (keys of :data:`~sb3_scic.experiments.methods.METHODS`)
    :param alphas: SCIC's bonus weights (``(None,)``: the config's own); only for methods with a bonus
    :param timesteps: env steps per run (``None``: the zoo config's ``n_timesteps`` of each task)
    """

    tasks: tuple[str, ...]
    methods: tuple[str, ...]
    alphas: tuple[float | None, ...] = (None,)
    timesteps: int | None = None

    def __post_init__(self) -> None:
        if not self.tasks or not self.methods or not self.alphas:
            raise ValueError(f"a grid's arm needs tasks, methods and alphas, got {self}")
        for task in self.tasks:
            resolve_task(task)
        for method in self.methods:
            resolve_method(method)
        if any(alpha is not None for alpha in self.alphas):
            for alpha in self.alphas:
                check_alpha(alpha)
            without_bonus = [method for method in self.methods if method not in ALPHA_METHODS]
            if without_bonus:
                raise ValueError(f"alphas apply to the SCIC methods {sorted(ALPHA_METHODS)} only, not to {without_bonus}")
        if self.timesteps is not None:
            check_steps("timesteps", self.timesteps)


@dataclasses.dataclass(frozen=True)
class Grid:
    """
    A grid: the union of its arms, each run with seeds ``0 .. seeds-1``.

    :param name: its name on the command line and its folder under ``--out``
    :param arms: the blocks of (task, method, alpha, env steps)
    :param default_seeds: seeds when ``--seeds`` is not given
    :param checkpoint_freq: env steps between checkpoints when ``--checkpoint-freq`` is not given
    :param eval_freq: env steps between evaluations when ``--eval-freq`` is not given (``None``:
        :class:`~sb3_scic.experiments.run.RunSettings`' default)
    :param eval_episodes: greedy episodes per evaluation point (``None``: :func:`default_eval_episodes` per task)
    :param method_overrides: zoo-config overrides of one method's runs, ``{method: {key: value}}``
    """

    name: str
    arms: tuple[Arm, ...]
    default_seeds: int = 5
    checkpoint_freq: int = 100_000
    eval_freq: int | None = None
    eval_episodes: int | None = None
    method_overrides: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)

    @property
    def tasks(self) -> tuple[str, ...]:
        """The tasks of all arms, in order of first appearance."""
        return tuple(dict.fromkeys(task for arm in self.arms for task in arm.tasks))

    @property
    def methods(self) -> tuple[str, ...]:
        """The methods of all arms, in order of first appearance."""
        return tuple(dict.fromkeys(method for arm in self.arms for method in arm.methods))

    def groups(self) -> list[str]:
        """The groups compared, in the order of the figures' legends."""
        return list(
            dict.fromkeys(
                group_label(method, alpha) for arm in self.arms for method in arm.methods for alpha in arm.alphas
            )
        )

    def reference(self) -> str | None:
        """The group every other is compared with: MADDPG (in either protocol), or SCIC at alpha 0 in an alpha sweep."""
        groups = self.groups()
        for candidate in (
            group_label(MADDPG.name, None),
            group_label(MADDPG_PMIC_PROTOCOL.name, None),
            group_label(SCIC.name, 0.0),
        ):
            if candidate in groups:
                return candidate
        return None

    def definition(self) -> dict[str, Any]:
        """The grid as plain values, for ``grid.json``."""
        return {
            "name": self.name,
            "arms": [dataclasses.asdict(arm) for arm in self.arms],
            "tasks": list(self.tasks),
            "groups": self.groups(),
            "reference": self.reference(),
            "method_overrides": self.method_overrides,
        }


#: Methods whose bonus weight a grid may sweep (``alpha`` of their zoo config).
ALPHA_METHODS = frozenset({SCIC.name, SCIC_NO_INTERVENTION.name, SCIC_LITERAL.name, SCIC_PMIC_PROTOCOL.name})


def group_label(method: str, alpha: float | None) -> str:
    """What a run is compared as: the method's label, with the alpha when the grid sets one."""
    label = METHODS[method].label
    return label if alpha is None else f"{label}, alpha={alpha:g}"


def _single_arm(name: str, tasks: tuple[str, ...], methods: tuple[Method, ...], **kwargs: Any) -> Grid:
    arm_keys = {key: kwargs.pop(key) for key in ("alphas", "timesteps") if key in kwargs}
    return Grid(name, (Arm(tasks, tuple(method.name for method in methods), **arm_keys),), **kwargs)


GRIDS: dict[str, Grid] = {
    "paper": _single_arm("paper", PAPER_TASKS, PAPER_METHODS),
    "ablation": _single_arm("ablation", ("sb3_scic/PredatorPrey5-v0",), (SCIC, SCIC_NO_INTERVENTION, MADDPG)),
    "alpha": _single_arm("alpha", ("sb3_scic/PredatorPrey5-v0",), (SCIC,), alphas=ALPHAS),
    "quick": _single_arm(
        "quick",
        QUICK_TASKS,
        (MADDPG, SCIC, SI, PMIC, INDEPENDENT),
        default_seeds=3,
        timesteps=QUICK_TIMESTEPS,
        checkpoint_freq=25_000,
        # A preview of every mechanism: with the zoo configs' 25,600-step warm-up, 50k steps leave 976 updates,
        # fewer than SCIC's bonus_warmup_updates (1000), so without these overrides its runs would never get a
        # bonus. The paper-sized grids keep the configs' values.
        method_overrides={SCIC.name: {"bonus_warmup_updates": 300, "amortized_lead_updates": 100}},
    ),
    "influence": Grid(
        "influence",
        (
            Arm(("sb3_scic/PredatorPrey3-v0",), (MADDPG.name,), timesteps=INFLUENCE_PREDATOR_PREY_STEPS),
            Arm(("sb3_scic/PredatorPrey3-v0",), (SCIC.name,), (0.01, INFLUENCE_ALPHA), INFLUENCE_PREDATOR_PREY_STEPS),
            Arm(("sb3_scic/PredatorPrey3-v0",), (SCIC_LITERAL.name,), (0.01,), INFLUENCE_PREDATOR_PREY_STEPS),
            Arm(("sb3_scic/Line3-v0",), (MADDPG.name,), timesteps=INFLUENCE_LINE_STEPS),
            Arm(("sb3_scic/Line3-v0",), (SCIC.name,), (INFLUENCE_ALPHA,), INFLUENCE_LINE_STEPS),
            Arm(("sb3_scic/Line3-v0",), (SCIC_LITERAL.name,), (0.01,), INFLUENCE_LINE_STEPS),
        ),
        default_seeds=5,
        checkpoint_freq=50_000,
    ),
    "pmic_protocol": Grid(
        "pmic_protocol",
        (
            Arm(
                ("sb3_scic/PredatorPrey3-v0",),
                (MADDPG_PMIC_PROTOCOL.name, PMIC_PMIC_PROTOCOL.name),
                timesteps=PMIC_PROTOCOL_STEPS,
            ),
            Arm(
                ("sb3_scic/PredatorPrey3-v0",),
                (SCIC_PMIC_PROTOCOL.name,),
                (0.01, PMIC_PROTOCOL_ALPHA),
                PMIC_PROTOCOL_STEPS,
            ),
        ),
        default_seeds=5,
        checkpoint_freq=100_000,
        eval_freq=PMIC_PROTOCOL_EVAL_FREQ,
    ),
}


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """
    One run of a grid: a method trained on a task with a seed.

    :param grid: the grid's name
    :param task: the env id
    :param method: the method's name (a key of :data:`~sb3_scic.experiments.methods.METHODS`)
    :param seed: the training seed
    :param timesteps: env steps (``None``: the zoo config's ``n_timesteps``)
    :param alpha: SCIC's bonus weight, when the grid sets it
    :param eval_episodes: greedy episodes per evaluation point (``None``: :func:`default_eval_episodes`)
    :param overrides: zoo-config overrides the grid sets for this run's method
    """

    grid: str
    task: str
    method: str
    seed: int
    timesteps: int | None = None
    alpha: float | None = None
    eval_episodes: int | None = None
    overrides: dict[str, Any] | None = None

    @property
    def run_id(self) -> str:
        """A name unique within the grid, usable as a folder name."""
        name = f"{self.task.split('/')[-1].removesuffix('-v0')}_{self.method}"
        if self.alpha is not None:
            name += f"_alpha{self.alpha:g}"
        return f"{name}_seed{self.seed}"

    @property
    def group(self) -> str:
        """What the run is compared as (:func:`group_label`)."""
        return group_label(self.method, self.alpha)

    @property
    def n_eval_episodes(self) -> int:
        """Greedy episodes per evaluation point."""
        return default_eval_episodes(self.task) if self.eval_episodes is None else self.eval_episodes

    def hyperparams(self) -> dict[str, Any]:
        """The overrides of the zoo config (``--hyperparams``) this run adds."""
        return {**(self.overrides or {}), **({} if self.alpha is None else {"alpha": self.alpha})}

    def to_dict(self) -> dict[str, Any]:
        """The spec as plain values (for Ray Tune's param space and the run's record)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> RunSpec:
        """Inverse of :meth:`to_dict`."""
        return cls(**{field.name: values[field.name] for field in dataclasses.fields(cls)})


def expand(
    grid: Grid, seeds: int | None = None, timesteps: int | None = None, eval_episodes: int | None = None
) -> list[RunSpec]:
    """
    All runs of a grid, methods missing from this checkout included.

    :param grid: the grid
    :param seeds: number of seeds (``0 .. seeds-1``); ``None``: the grid's default
    :param timesteps: env steps of every run; ``None``: each arm's own
    :param eval_episodes: greedy episodes per evaluation point of every run; ``None``: the grid's, else per task
    :return: the runs, arm by arm, then task, method, alpha and seed
    """
    n_seeds = grid.default_seeds if seeds is None else check_steps("seeds", seeds)
    if timesteps is not None:
        check_steps("timesteps", timesteps)
    episodes = grid.eval_episodes if eval_episodes is None else check_steps("eval_episodes", eval_episodes)
    runs = [
        RunSpec(
            grid=grid.name,
            task=task,
            method=method,
            seed=seed,
            timesteps=arm.timesteps if timesteps is None else timesteps,
            alpha=alpha,
            eval_episodes=episodes,
            overrides=grid.method_overrides.get(method),
        )
        for arm in grid.arms
        for task in arm.tasks
        for method in arm.methods
        for alpha in arm.alphas
        for seed in range(n_seeds)
    ]
    duplicates = sorted({run.run_id for run in runs if sum(other.run_id == run.run_id for other in runs) > 1})
    if duplicates:
        raise ValueError(f"grid {grid.name!r} lists the same run twice: {duplicates}")
    return runs


def expand_grid(name: str, seeds: int | None = None, timesteps: int | None = None) -> list[RunSpec]:
    """
    All runs of a named grid, methods missing from this checkout included.

    :param name: a key of :data:`GRIDS`
    :param seeds: number of seeds (``0 .. seeds-1``); ``None``: the grid's default
    :param timesteps: env steps per run; ``None``: the grid's default
    :return: the runs
    """
    if name not in GRIDS:
        raise ValueError(f"grid must be one of {sorted(GRIDS)}, got {name!r}")
    return expand(GRIDS[name], seeds=seeds, timesteps=timesteps)


def custom_grid(
    name: str,
    tasks: list[str],
    methods: list[str],
    alphas: list[float] | None = None,
    seeds: int | None = None,
    timesteps: int | None = None,
    checkpoint_freq: int | None = None,
    eval_episodes: int | None = None,
    eval_freq: int | None = None,
) -> Grid:
    """
    A grid of one arm from the command line (``--tasks``, ``--methods``, ``--alphas``).

    :param name: the grid's name (its folder under ``--out``); not the name of a predefined grid
    :param tasks: task names (``PredatorPrey3`` or env ids)
    :param methods: method names
    :param alphas: SCIC's bonus weights (only for the SCIC methods); ``None``: each config's own
    :param seeds: default number of seeds
    :param timesteps: env steps per run (``None``: the zoo configs' ``n_timesteps``)
    :param checkpoint_freq: env steps between checkpoints
    :param eval_episodes: greedy episodes per evaluation point (``None``: per task)
    :param eval_freq: env steps between evaluations (``None``: ``--eval-freq``'s default)
    """
    if name in GRIDS:
        raise ValueError(f"a user-defined grid cannot be named like the predefined grid {name!r}; pass --name")
    if not name or not all(ch.isalnum() or ch in "-_." for ch in name):
        raise ValueError(f"a grid's name must be letters, digits, '-', '_' or '.', got {name!r}")
    if not tasks or not methods:
        raise ValueError("a user-defined grid needs --tasks and --methods")
    arm = Arm(
        tuple(resolve_task(task) for task in tasks),
        tuple(resolve_method(method).name for method in methods),
        tuple(alphas) if alphas else (None,),
        None if timesteps is None else check_steps("timesteps", timesteps),
    )
    return Grid(
        name,
        (arm,),
        default_seeds=5 if seeds is None else check_steps("seeds", seeds),
        checkpoint_freq=100_000 if checkpoint_freq is None else check_steps("checkpoint_freq", checkpoint_freq),
        eval_episodes=None if eval_episodes is None else check_steps("eval_episodes", eval_episodes),
        eval_freq=None if eval_freq is None else check_steps("eval_freq", eval_freq),
    )


GRID_FILE_KEYS = ("name", "seeds", "checkpoint_freq", "eval_freq", "eval_episodes", "arms")
ARM_KEYS = ("tasks", "methods", "alphas", "timesteps")


def grid_from_file(path: Path) -> Grid:
    """
    A grid from a YAML file (``--grid-file``)::

        name: pp3-alphas
        seeds: 3
        arms:
          - {tasks: [PredatorPrey3], methods: [maddpg], timesteps: 2e5}
          - {tasks: [PredatorPrey3], methods: [scic_maddpg], alphas: [0.01, 1.0], timesteps: 2e5}

    :param path: the file
    :raises ValueError: for an unknown key, task, method or a bad value, naming it
    """
    try:
        values = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ValueError(f"--grid-file {path} cannot be read: {error}") from error
    _check_mapping(values, GRID_FILE_KEYS, f"--grid-file {path}")
    arms_values = values.get("arms")
    if not isinstance(arms_values, list) or not arms_values:
        raise ValueError(f"--grid-file {path}: 'arms' must be a non-empty list of mappings with keys {list(ARM_KEYS)}")
    arms = []
    for index, arm in enumerate(arms_values):
        _check_mapping(arm, ARM_KEYS, f"--grid-file {path}: arm {index}")
        alphas = arm.get("alphas")
        timesteps = arm.get("timesteps")
        arms.append(
            Arm(
                tuple(resolve_task(str(task)) for task in _listed(arm, "tasks", path, index)),
                tuple(resolve_method(str(method)).name for method in _listed(arm, "methods", path, index)),
                tuple(alphas) if alphas else (None,),
                None if timesteps is None else check_steps("timesteps", timesteps),
            )
        )
    name = str(values.get("name", path.stem))
    base = custom_grid(
        name,
        [task for arm in arms for task in arm.tasks],
        [method for arm in arms for method in arm.methods],
        seeds=values.get("seeds"),
        checkpoint_freq=values.get("checkpoint_freq"),
        eval_episodes=values.get("eval_episodes"),
        eval_freq=values.get("eval_freq"),
    )
    return dataclasses.replace(base, arms=tuple(arms))


def _check_mapping(values: Any, keys: tuple[str, ...], where: str) -> None:
    if not isinstance(values, dict):
        raise ValueError(f"{where} must be a mapping with keys {list(keys)}")
    unknown = sorted(set(values) - set(keys))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; the keys are {list(keys)}")


def _listed(arm: dict[str, Any], key: str, path: Path, index: int) -> list[Any]:
    value = arm.get(key)
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value:
        raise ValueError(f"--grid-file {path}: arm {index} needs '{key}', a non-empty list")
    return value


def split_available(runs: list[RunSpec]) -> tuple[list[RunSpec], dict[str, str]]:
    """
    Separate the runs this checkout can train from those of missing methods.

    :param runs: runs of a grid
    :return: the runnable runs, and ``{method name: why it is missing}``
    """
    missing = {}
    for method in {run.method for run in runs}:
        reason = METHODS[method].missing_reason()
        if reason is not None:
            missing[method] = reason
    return [run for run in runs if run.method not in missing], missing
