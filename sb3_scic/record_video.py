"""
Record a video of a model trained with ``sb3_scic.train``:
``python -m sb3_scic.record_video --algo scic_maddpg --env sb3_scic/PredatorPrey3-v0 -f logs -n 100``.

Every flag of ``python -m rl_zoo3.record_video`` works (``-o``, ``-n``, ``--exp-id``, ``--load-best``, ...).
The video (mp4, needs ``moviepy``) goes to ``<run folder>/videos/`` unless ``-o`` says otherwise. Torch runs
with one thread unless ``--num-threads N`` says otherwise (an option of this entry point; rl_zoo3's
``record_video`` has none).
"""

from __future__ import annotations

import os
import runpy
import sys
from collections.abc import Sequence

from sb3_scic.common.threads import num_threads_option, torch_threads
from sb3_scic.zoo.cli import command_line, with_config_env_kwargs, zoo_session


def main(argv: Sequence[str] | None = None) -> None:
    """
    Run rl_zoo3's ``record_video`` with this project's algorithms (loaded for inference) and env ids registered.

    :param argv: the command line without the program name (``sys.argv[1:]`` when ``None``)
    """
    # The frames are drawn on an off-screen pygame surface, so no display is needed; the dummy driver
    # keeps pygame from looking for one on headless machines.
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    # rl_zoo3's record_video does not know --num-threads: it is taken out of the command line here.
    num_threads, rest = num_threads_option(sys.argv[1:] if argv is None else argv)
    args = with_config_env_kwargs(rest)
    with torch_threads(num_threads), zoo_session(inference=True), command_line("sb3_scic.record_video", args):
        # rl_zoo3's record_video is a script (all of it under `if __name__ == "__main__"`), not a function.
        runpy.run_module("rl_zoo3.record_video", run_name="__main__")


if __name__ == "__main__":
    main()
