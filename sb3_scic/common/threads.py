"""
How many threads torch uses in the command-line entry points: 1 unless ``--num-threads N`` says otherwise.

The networks of MADDPG and SCIC are small (64-unit layers, batches of at most a few thousand rows), so a
second torch thread buys little and, on a machine whose other cores are busy (another run, the test
suite, a grid's other trials), costs more in contention than it gains
(``benchmarks/thread_default.py`` measures both cases). Every entry point therefore runs with one thread
by default; ``--num-threads -1`` keeps torch's own default (one thread per core), as in rl_zoo3.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator, Sequence

import torch as th

#: Torch threads of an entry point when ``--num-threads`` is not given.
DEFAULT_NUM_THREADS = 1
#: The ``--num-threads`` value that leaves torch's own default in place (rl_zoo3's convention).
TORCH_DEFAULT = -1


def thread_count(text: str) -> int:
    """
    The value of ``--num-threads``: a positive integer, or -1 for torch's own default.

    :param text: the command-line text
    :return: the number
    :raises argparse.ArgumentTypeError: for anything else (argparse names the option in its message)
    """
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1 and value != TORCH_DEFAULT:
        raise argparse.ArgumentTypeError(
            f"expected a positive number of threads or {TORCH_DEFAULT} (torch's default), got {text!r}"
        )
    return value


def add_num_threads_argument(parser: argparse.ArgumentParser, *aliases: str) -> None:
    """
    Add ``--num-threads`` (default :data:`DEFAULT_NUM_THREADS`) to a parser, stored as ``num_threads``.

    :param parser: the parser
    :param aliases: further option strings for the same value
    """
    parser.add_argument(
        "--num-threads",
        *aliases,
        dest="num_threads",
        type=thread_count,
        default=DEFAULT_NUM_THREADS,
        help=f"torch threads (default {DEFAULT_NUM_THREADS}; {TORCH_DEFAULT}: torch's default, one per core)",
    )


def num_threads_option(argv: Sequence[str]) -> tuple[int, list[str]]:
    """
    Read ``--num-threads`` from a command line that another parser (rl_zoo3's) handles.

    :param argv: the command line
    :return: the thread count (:data:`DEFAULT_NUM_THREADS` when not given) and the command line without the
        option, for a parser that does not know it
    """
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    add_num_threads_argument(parser)
    known, rest = parser.parse_known_args(list(argv))
    return known.num_threads, rest


@contextlib.contextmanager
def torch_threads(num_threads: int) -> Iterator[None]:
    """
    Run the block with ``num_threads`` torch threads, then restore the previous count.

    Restoring matters for the entry points called in-process (tests, notebooks), which must not leave the
    caller's torch changed.

    :param num_threads: a positive count, or :data:`TORCH_DEFAULT` to leave torch's setting as it is
    """
    if isinstance(num_threads, bool) or not isinstance(num_threads, int) or (num_threads < 1 and num_threads != TORCH_DEFAULT):
        raise ValueError(f"num_threads must be a positive integer or {TORCH_DEFAULT}, got {num_threads!r}")
    previous = th.get_num_threads()
    if num_threads != TORCH_DEFAULT:
        th.set_num_threads(num_threads)
    try:
        yield
    finally:
        th.set_num_threads(previous)
