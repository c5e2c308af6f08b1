"""
Saving that an interrupt cannot corrupt, and loading that says which file is damaged and why.

Stable-Baselines3 writes ``.zip`` models and pickled replay buffers straight to their final path, so a
SIGKILL or a second Ctrl-C in the middle of a save leaves a truncated file where the previous good one
was. Here the file is written beside its destination under a hidden temporary name, flushed to disk and
then renamed over the destination (an atomic step on POSIX and Windows file systems): a reader sees the
old file or the new one, never a part of one. A save killed midway leaves at most a hidden
``.<name>.<random>.partial.<suffix>`` file, which no loader picks up.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import pickle
import tempfile
import zipfile
import zlib
from collections.abc import Callable, Iterator
from typing import Any


def destination(path: str | os.PathLike[str], suffix: str) -> pathlib.Path:
    """
    The file SB3 writes for ``path``: ``path`` itself, with ``.<suffix>`` added when it has no suffix.

    :param path: the path given to ``save``
    :param suffix: SB3's default suffix (``"zip"`` for models, ``"pkl"`` for replay buffers)
    """
    path = pathlib.Path(path)
    return path.with_suffix(f".{suffix}") if path.suffix == "" else path


def readable_path(path: str | os.PathLike[str], suffix: str) -> pathlib.Path:
    """
    The file SB3 reads for ``path``: ``path`` if it exists, else ``path.<suffix>`` when ``path`` has no suffix.

    :param path: the path given to ``load``
    :param suffix: SB3's default suffix
    """
    path = pathlib.Path(path)
    if not path.exists() and path.suffix == "":
        return path.with_suffix(f".{suffix}")
    return path


def _fsync(path: pathlib.Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def _replacing(final: pathlib.Path, suffix: str) -> Iterator[pathlib.Path]:
    """A temporary path beside ``final`` (ending in ``.partial.<suffix>``) that replaces it when the block succeeds."""
    final.parent.mkdir(parents=True, exist_ok=True)
    ending = f".partial.{suffix}" if suffix else ".partial"
    fd, name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=ending, dir=final.parent)
    os.close(fd)
    partial = pathlib.Path(name)
    try:
        yield partial
        # mkstemp creates the file readable by its owner only; give it the mode an ordinary open() would.
        os.chmod(partial, 0o666 & ~_current_umask())
        _fsync(partial)
        os.replace(partial, final)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    with contextlib.suppress(OSError):  # not every platform can fsync a folder
        _fsync(final.parent)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str) -> Iterator[pathlib.Path]:
    """
    A temporary path to write to; when the block ends without error it replaces ``destination(path, suffix)``.

    The temporary file sits in the destination's folder (a rename does not cross file systems), ends in
    ``.<suffix>`` (so SB3 writes to it as given) and is fsynced before the rename, and the folder after it.
    An exception in the block (``KeyboardInterrupt`` included) removes it and leaves the destination as it was.

    :param path: the path given to ``save``
    :param suffix: SB3's default suffix of this kind of file
    :return: the temporary path
    """
    with _replacing(destination(path, suffix), suffix) as partial:
        yield partial


def atomic_write(path: str | os.PathLike[str], write: Callable[[pathlib.Path], Any]) -> None:
    """
    Write the file ``path`` through ``write``, atomically: a reader sees the old file or the new one, never a part.

    ``write`` is given a temporary path in the same folder that keeps ``path``'s suffix (so that a writer which
    adds a missing suffix, as SB3's ``save`` does, writes to it as given); it replaces ``path`` once ``write``
    returns, as :func:`atomic_path` does. If ``write`` raises, ``path`` is left as it was and nothing else remains.

    :param path: the file, exactly (no suffix is added)
    :param write: writes the content to the path it is given, e.g. ``lambda tmp: tmp.write_text(text)``
    """
    final = pathlib.Path(path)
    with _replacing(final, final.suffix.removeprefix(".")) as partial:
        write(partial)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """
    Write ``text`` to the file ``path`` atomically (see :func:`atomic_write`).

    :param path: the file, exactly (no suffix is added)
    :param text: its whole content
    """
    atomic_write(path, lambda partial: partial.write_text(text))


class DamagedFileError(ValueError):
    """A saved file that cannot be read: truncated, corrupted, or not what it should be."""


def check_model_archive(path: pathlib.Path) -> dict[str, Any]:
    """
    Verify every member of a saved model's zip archive and read its ``data`` entry without unpickling it.

    :param path: the ``.zip`` file
    :return: the ``data`` entry as JSON (its pickled values left as strings)
    :raises DamagedFileError: naming the file and what is wrong with it
    """
    try:
        with zipfile.ZipFile(path) as archive:
            bad_member = archive.testzip()
            if bad_member is not None:
                raise DamagedFileError(f"{path} is damaged: its member {bad_member!r} fails its CRC check")
            if "data" not in archive.namelist():
                raise DamagedFileError(f"{path} is not a saved model: it has no 'data' entry")
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, EOFError, zlib.error, OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        if isinstance(err, FileNotFoundError):
            raise
        raise DamagedFileError(
            f"{path} cannot be read as a saved model ({type(err).__name__}: {err}); it is probably truncated "
            "or corrupted, e.g. by an interrupted copy"
        ) from err
    if not isinstance(data, dict):
        raise DamagedFileError(f"{path} is not a saved model: its 'data' entry is not a mapping")
    return data


def load_pickle(path: str | os.PathLike[str], suffix: str = "pkl") -> Any:
    """
    Unpickle a file (a replay buffer), naming the file when it is truncated or corrupted.

    :param path: the path given to ``load_replay_buffer``
    :param suffix: SB3's default suffix
    :raises DamagedFileError: naming the file and the error
    """
    file = readable_path(path, suffix)
    with open(file, "rb") as f:
        try:
            return pickle.load(f)
        except (EOFError, pickle.UnpicklingError, ValueError, TypeError, IndexError, MemoryError) as err:
            raise DamagedFileError(
                f"{file} cannot be unpickled ({type(err).__name__}: {err}); it is probably truncated or corrupted"
            ) from err
