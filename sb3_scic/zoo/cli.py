"""
What ``python -m sb3_scic.train`` / ``.enjoy`` / ``.record_video`` do around rl_zoo3's own entry points.

rl_zoo3 checks ``--algo`` against its ``ALGOS`` table while parsing the command line, before it imports
``--gym-packages``, so a third-party algorithm cannot come in through ``--gym-packages``: it has to be in
the table before rl_zoo3's ``train()`` starts. These helpers register the algorithms, import ``sb3_scic``
(the env ids), put the command line in ``sys.argv`` and undo all of it afterwards, so that the entry points
can also be called in-process (tests, notebooks) without leaving rl_zoo3 changed.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import rl_zoo3.train
import yaml
from huggingface_sb3 import EnvironmentName
from rl_zoo3.utils import get_latest_run_id

import sb3_scic  # registers the env ids
from sb3_scic.zoo.algos import ZOO_ALGOS, register_algos, restore_algos
from sb3_scic.zoo.experiment_manager import MultiAgentExperimentManager

# zoo_configs/ sits next to the package in a source checkout (it is not installed with the package).
CONFIG_DIRS = (Path(sb3_scic.__file__).resolve().parent.parent / "zoo_configs", Path("zoo_configs"))


@contextlib.contextmanager
def zoo_session(inference: bool = False) -> Iterator[None]:
    """
    Register this project's algorithms in rl_zoo3 and use :class:`MultiAgentExperimentManager` for
    training, for the duration of the block.

    :param inference: register the ``buffer_size=1`` loaders of ``enjoy`` / ``record_video``
    """
    previous = register_algos(inference=inference)
    # rl_zoo3's train() looks the manager class up in its module at call time.
    manager = rl_zoo3.train.ExperimentManager
    rl_zoo3.train.ExperimentManager = MultiAgentExperimentManager  # type: ignore[misc]
    try:
        yield
    finally:
        rl_zoo3.train.ExperimentManager = manager  # type: ignore[misc]
        restore_algos(previous)


@contextlib.contextmanager
def command_line(prog: str, argv: Sequence[str]) -> Iterator[None]:
    """
    Make ``sys.argv`` the given command line for the duration of the block (rl_zoo3 parses ``sys.argv``).

    :param prog: the program name (``sys.argv[0]``)
    :param argv: the arguments
    """
    saved = sys.argv
    sys.argv = [prog, *argv]
    try:
        yield
    finally:
        sys.argv = saved


def _pre_parse(argv: Sequence[str], *options: tuple[tuple[str, ...], dict[str, Any]]) -> argparse.Namespace:
    """Read a few of rl_zoo3's options ahead of it, leaving everything else (and errors) to rl_zoo3."""
    parser = argparse.ArgumentParser(add_help=False)
    for flags, kwargs in options:
        parser.add_argument(*flags, **kwargs)
    known, _ = parser.parse_known_args(list(argv))
    return known


def default_config(algo: str) -> Path | None:
    """
    The YAML that ``train`` reads when no ``-conf`` is given: ``zoo_configs/<algo>.yml``.

    :param algo: the ``--algo`` name
    :return: the file, or ``None`` if there is none
    """
    for folder in CONFIG_DIRS:
        path = folder / f"{algo}.yml"
        if path.is_file():
            return path
    return None


def with_default_config(argv: Sequence[str]) -> list[str]:
    """
    Add ``-conf zoo_configs/<algo>.yml`` for this project's algorithms when no ``-conf`` is given.

    Without it rl_zoo3 looks for ``rl_zoo3/hyperparams/<algo>.yml``, which does not exist for them.

    :param argv: the ``train`` command line
    :return: the command line to hand to rl_zoo3
    """
    known = _pre_parse(argv, (("--algo",), {"default": "ppo"}), (("-conf", "--conf-file"), {"default": None}))
    if known.conf_file is not None or known.algo not in ZOO_ALGOS:
        return list(argv)
    path = default_config(known.algo)
    if path is None:
        raise SystemExit(
            f"no -conf given and no zoo_configs/{known.algo}.yml found; pass -conf path/to/{known.algo}.yml"
        )
    return [*argv, "-conf", str(path)]


def check_optimize_dependencies(argv: Sequence[str]) -> None:
    """
    Fail at once, not after the whole search, when ``-optimize`` cannot write its report.

    rl_zoo3 writes the finished study with ``study.trials_dataframe()``, which needs pandas (an optional
    dependency of optuna and of rl_zoo3, in this project's ``zoo`` extra).

    :param argv: the ``train`` command line
    """
    known = _pre_parse(argv, (("-optimize", "--optimize-hyperparameters"), {"action": "store_true"}))
    if known.optimize_hyperparameters and importlib.util.find_spec("pandas") is None:
        raise SystemExit(
            "-optimize needs pandas (rl_zoo3 writes the study report with it): pip install pandas "
            "or pip install 'sb3-scic[zoo]'"
        )


def run_folder(folder: str, algo: str, env_id: str, exp_id: int) -> Path:
    """
    The run folder that rl_zoo3's ``enjoy`` / ``record_video`` pick for these options.

    :param folder: ``-f``, the log folder
    :param algo: ``--algo``
    :param env_id: ``--env``
    :param exp_id: ``--exp-id`` (0: the latest run, -1: no run subfolder)
    :return: ``<folder>/<algo>/<env name>_<exp_id>``
    """
    env_name = EnvironmentName(env_id)
    if exp_id == 0:
        exp_id = get_latest_run_id(os.path.join(folder, algo), env_name)
    if exp_id > 0:
        return Path(folder, algo, f"{env_name}_{exp_id}")
    return Path(folder, algo)


def with_config_env_kwargs(argv: Sequence[str]) -> list[str]:
    """
    Pass a run's YAML ``env_kwargs`` to ``record_video`` explicitly.

    rl_zoo3's ``enjoy`` builds the env with the ``env_kwargs`` of the run's ``config.yml`` (overridden by
    the ``--env-kwargs`` of its ``args.yml``), but ``record_video`` reads only ``args.yml``, so a video of
    a model trained with ``env_kwargs`` in its YAML would show another task. Nothing changes when
    ``--env-kwargs`` is given or the training command line had one.

    :param argv: the ``record_video`` command line
    :return: the command line to hand to rl_zoo3
    """
    known = _pre_parse(
        argv,
        (("--env",), {"default": "CartPole-v1"}),
        (("-f", "--folder"), {"default": "rl-trained-agents"}),
        (("--algo",), {"default": "ppo"}),
        (("--exp-id",), {"default": 0, "type": int}),
        (("--env-kwargs",), {"nargs": "+", "default": None}),
    )
    if known.env_kwargs is not None:
        return list(argv)
    params = run_folder(known.folder, known.algo, known.env, known.exp_id) / EnvironmentName(known.env)
    config, args = params / "config.yml", params / "args.yml"
    if not config.is_file():
        return list(argv)
    # UnsafeLoader as in rl_zoo3: these files are the zoo's own dumps (they may hold python objects).
    env_kwargs = (yaml.load(config.read_text(), Loader=yaml.UnsafeLoader) or {}).get("env_kwargs")
    if args.is_file() and (yaml.load(args.read_text(), Loader=yaml.UnsafeLoader) or {}).get("env_kwargs") is not None:
        return list(argv)
    if not env_kwargs:
        return list(argv)
    # rl_zoo3 evaluates each value of key:value as python, so repr() round-trips plain YAML values.
    return [*argv, "--env-kwargs", *(f"{key}:{value!r}" for key, value in env_kwargs.items())]
