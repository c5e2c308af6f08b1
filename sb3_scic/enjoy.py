"""
Watch or evaluate a model trained with ``sb3_scic.train``:
``python -m sb3_scic.enjoy --algo scic_maddpg --env sb3_scic/PredatorPrey3-v0 -f logs``.

Every flag of ``python -m rl_zoo3.enjoy`` works (``--no-render``, ``-n``, ``--exp-id``, ``--load-best``,
``--load-checkpoint``, ``--env-kwargs``, ...). The model is loaded with ``buffer_size=1``, the env is built
from the run's saved ``config.yml`` and ``args.yml``. Torch runs with one thread unless ``--num-threads N``
says otherwise.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import rl_zoo3.enjoy

from sb3_scic.common.threads import num_threads_option, torch_threads
from sb3_scic.zoo.cli import command_line, zoo_session


def main(argv: Sequence[str] | None = None) -> None:
    """
    Run rl_zoo3's ``enjoy`` with this project's algorithms (loaded for inference) and env ids registered.

    :param argv: the command line without the program name (``sys.argv[1:]`` when ``None``)
    """
    args = list(sys.argv[1:] if argv is None else argv)
    # rl_zoo3 reads --num-threads too (and sets it when given); only the default differs.
    num_threads, _ = num_threads_option(args)
    with torch_threads(num_threads), zoo_session(inference=True), command_line("sb3_scic.enjoy", args):
        rl_zoo3.enjoy.enjoy()


if __name__ == "__main__":
    main()
