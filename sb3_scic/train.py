"""
Train with rl-baselines3-zoo: ``python -m sb3_scic.train --algo scic_maddpg --env sb3_scic/PredatorPrey3-v0``.

Every flag of ``python -m rl_zoo3.train`` works (``-conf``, ``-f``, ``-n``, ``--hyperparams``,
``--env-kwargs``, ``--eval-freq``, ``--save-freq``, ``-tb``, ``-P``, ``-i``, ``-optimize``, ...); without
``-conf``, ``zoo_configs/<algo>.yml`` of the source checkout is used. Torch runs with one thread unless
``--num-threads N`` says otherwise (rl_zoo3's own default is one per core; see :mod:`sb3_scic.common.threads`).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import rl_zoo3.train

from sb3_scic.common.threads import num_threads_option, torch_threads
from sb3_scic.zoo.cli import check_optimize_dependencies, command_line, with_default_config, zoo_session


def main(argv: Sequence[str] | None = None) -> None:
    """
    Run rl_zoo3's ``train`` with this project's algorithms and env ids registered.

    :param argv: the command line without the program name (``sys.argv[1:]`` when ``None``)
    """
    args = with_default_config(sys.argv[1:] if argv is None else argv)
    check_optimize_dependencies(args)
    # rl_zoo3 reads --num-threads too (and sets it when given); only the default differs.
    num_threads, _ = num_threads_option(args)
    with torch_threads(num_threads), zoo_session(), command_line("sb3_scic.train", args):
        rl_zoo3.train.train()


if __name__ == "__main__":
    main()
