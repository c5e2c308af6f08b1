"""atomic_write(path, write): the exact path is replaced as a whole, whatever its suffix, and nothing else is left."""

from __future__ import annotations

import os
import pathlib

import pytest

from sb3_scic.common.atomic_files import atomic_write, atomic_write_text


@pytest.mark.parametrize(("name", "suffix"), [("model.zip", ".zip"), ("complete", ""), ("run.json", ".json")])
def test_the_writer_gets_a_hidden_path_with_the_files_suffix_and_the_file_is_replaced(
    tmp_path: pathlib.Path, name: str, suffix: str
) -> None:
    path = tmp_path / "sub" / name  # the folder is created
    seen: list[pathlib.Path] = []

    def write(partial: pathlib.Path) -> None:
        seen.append(partial)
        partial.write_text("new")

    atomic_write(path, write)
    (partial,) = seen
    assert partial.parent == path.parent and partial.name.startswith(".") and partial.suffix == (suffix or ".partial")
    assert path.read_text() == "new"
    assert os.listdir(path.parent) == [name]  # no suffix added, no temporary file left


def test_a_failed_write_keeps_the_old_file(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "complete"
    atomic_write_text(path, "old")

    def broken(partial: pathlib.Path) -> None:
        partial.write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, broken)
    assert path.read_text() == "old"
    assert os.listdir(tmp_path) == ["complete"]
