"""Short fixed-seed runs of every algorithm reproduce the recorded outputs bit for bit.

The outputs (parameter hashes, greedy returns and actions, the bonus on a fixed batch) are recorded in
``tests/data/reference_outputs.json`` by ``scripts/reference_outputs.py --write``; a change that should leave
results unchanged (a refactor, a move of files) must pass this test unchanged. A change that alters results on
purpose rewrites the file and says why in its commit.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest
import torch as th


def load_reference_module() -> ModuleType:
    """``scripts/reference_outputs.py`` as a module (``scripts`` is not a package)."""
    path = Path(__file__).resolve().parent.parent / "scripts" / "reference_outputs.py"
    spec = importlib.util.spec_from_file_location("reference_outputs", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, module)
    spec.loader.exec_module(module)
    return module


reference_outputs = load_reference_module()
RECORDED = reference_outputs.read_reference()


@pytest.mark.parametrize("name", reference_outputs.run_names())
def test_run_reproduces_recorded_outputs(name: str) -> None:
    if RECORDED["torch_version"] != th.__version__:
        pytest.skip(
            f"reference outputs were recorded with torch {RECORDED['torch_version']}, this is torch {th.__version__}: "
            "bit-identity only holds on the same build"
        )
    assert name in RECORDED["runs"], f"run {name!r} is not recorded: rerun scripts/reference_outputs.py --write"
    outputs = reference_outputs.compute_run(name)
    lines = reference_outputs.differences({name: RECORDED["runs"][name]}, {name: outputs})
    assert not lines, "entries differ from tests/data/reference_outputs.json:\n" + "\n".join(lines)


def test_every_recorded_run_is_computed() -> None:
    assert sorted(RECORDED["runs"]) == sorted(reference_outputs.run_names())


def test_differences_name_each_differing_entry() -> None:
    recorded = RECORDED["runs"]
    changed = {name: dict(run) for name, run in recorded.items()}
    changed["maddpg"]["eval_returns"] = ["1.0", *recorded["maddpg"]["eval_returns"][1:]]
    changed["maddpg"]["params_sha256"] = {"policy": "0" * 64}
    del changed["si_maddpg"]["bonus"]
    lines = reference_outputs.differences(recorded, changed)
    assert [line.split(":")[0] for line in lines] == [
        "maddpg.eval_returns",
        "maddpg.params_sha256.policy",
        "si_maddpg.bonus.sha256",
        "si_maddpg.bonus.shape",
        "si_maddpg.bonus.sum",
    ]
    assert reference_outputs.differences(recorded, recorded) == []
