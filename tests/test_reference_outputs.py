"""Short fixed-seed runs of every algorithm reproduce the recorded outputs bit for bit.

The outputs (parameter hashes, greedy returns and actions, the bonus on a fixed batch) are recorded in
``tests/data/reference_outputs.json`` by ``scripts/reference_outputs.py --write``; a change that should leave
results unchanged (a refactor, a move of files) must pass this test unchanged. A change that alters results on
purpose rewrites the file and says why in its commit. Each run is checked by the script in a fresh interpreter,
which computes with the recorded CPU kernels (AVX2) whatever this machine's best ones are.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "reference_outputs.py"


def load_reference_module() -> ModuleType:
    """``scripts/reference_outputs.py`` as a module (``scripts`` is not a package)."""
    spec = importlib.util.spec_from_file_location("reference_outputs", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, module)
    # The script sets ATEN_CPU_CAPABILITY for its own runs; the test process and its other subprocesses keep theirs.
    before = os.environ.get("ATEN_CPU_CAPABILITY")
    try:
        spec.loader.exec_module(module)
    finally:
        if before is None:
            os.environ.pop("ATEN_CPU_CAPABILITY", None)
        else:
            os.environ["ATEN_CPU_CAPABILITY"] = before
    return module


reference_outputs = load_reference_module()
RECORDED = reference_outputs.read_reference()


@pytest.mark.parametrize("name", reference_outputs.run_names())
def test_run_reproduces_recorded_outputs(name: str) -> None:
    assert name in RECORDED["runs"], f"run {name!r} is not recorded: rerun scripts/reference_outputs.py --write"
    # A fresh interpreter: the script chooses torch's CPU kernels before torch is imported, which this one has done.
    environment = {key: value for key, value in os.environ.items() if key != "ATEN_CPU_CAPABILITY"}
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--check", "--runs", name], capture_output=True, text=True, env=environment
    )
    if result.returncode == reference_outputs.NOT_COMPARABLE:
        pytest.skip(result.stderr.strip())
    assert result.returncode == 0, f"{result.stdout}{result.stderr}"


def test_the_check_uses_the_recorded_kernels_and_reports_a_machine_without_them(tmp_path: Path) -> None:
    assert RECORDED["cpu_capability"] == "AVX2"
    other = {**RECORDED, "cpu_capability": "AVX512"}
    (tmp_path / "other.json").write_text(json.dumps(other))
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--check", "--runs", "maddpg", "--file", str(tmp_path / "other.json")],
        capture_output=True, text=True,
    )
    assert result.returncode == reference_outputs.NOT_COMPARABLE
    assert "recorded with ATen CPU capability AVX512, this is ATen CPU capability AVX2" in result.stderr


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
