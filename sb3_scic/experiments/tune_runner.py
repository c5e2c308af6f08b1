"""Run a grid on Ray Tune: one trial per unfinished run, each run checkpointing into its own folder.

Ray Tune only schedules here. Every run keeps its state in its own folder (``<out>/runs/<grid>/<run id>``:
CSVs, ``run.json``, ``checkpoints/``), so re-running the same command continues exactly where the last one
stopped, whatever happened to Tune's own folder: a finished run (its ``run.json`` says so, for as many env
steps as asked) is skipped, any other continues from its newest intact checkpoint, or starts.

Without an address a local Ray instance is started (one run per CPU core unless ``max_concurrent`` says
otherwise); with one, the grid joins that cluster and ``out`` must be storage every node sees. A lock file in
``out`` keeps two commands from training the same runs at once.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import os
import socket
import subprocess
import time
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch as th

from sb3_scic.common.atomic_files import atomic_write
from sb3_scic.common.threads import DEFAULT_NUM_THREADS
from sb3_scic.experiments.grids import Grid, RunSpec
from sb3_scic.experiments.independent_run import create_run
from sb3_scic.experiments.run import RunSettings, complete_checkpoints

# Tune's classic reporter prints the table of pending / running / terminated / error trials with the
# metric columns asked for; the newer console output ignores ``progress_reporter``.
os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")

from ray import tune

#: Seconds to wait for a Ray cluster given by ``--address HOST:PORT`` to answer.
ADDRESS_TIMEOUT_S = 30.0


class GridError(ValueError):
    """A grid that cannot run as asked (the message says why and what to do)."""


def run_dir(out: Path, spec: RunSpec) -> Path:
    """The output folder of a run: ``<out>/runs/<grid>/<run id>``."""
    return out / "runs" / spec.grid / spec.run_id


class GridTrainable(tune.Trainable):
    """A run of the grid as a Ray Tune trainable: one iteration trains up to the run's next checkpoint."""

    def setup(self, config: dict[str, Any]) -> None:
        # Each trial holds as many of Ray's CPUs as it runs torch threads (see _fit), so the trials of a
        # machine never ask for more cores than it has.
        th.set_num_threads(config.get("num_threads", DEFAULT_NUM_THREADS))
        spec = RunSpec.from_dict(config["spec"])
        self.folder = run_dir(Path(config["out"]), spec)
        self.run = self._guarded(lambda: create_run(spec, self.folder, RunSettings(**config["settings"])))
        self._guarded(self.run.resume)

    def _guarded(self, call: Any) -> Any:
        # The traceback also goes to the run's own folder, next to its CSVs.
        try:
            return call()
        except Exception:
            atomic_write(self.folder / "error.txt", lambda tmp: tmp.write_text(traceback.format_exc()))
            raise

    def step(self) -> dict[str, Any]:
        result = self._guarded(self.run.train_chunk)
        (self.folder / "error.txt").unlink(missing_ok=True)
        return result

    # The run checkpoints itself after every chunk; Tune's checkpoints are not used.
    def save_checkpoint(self, checkpoint_dir: str) -> None:
        return None

    def load_checkpoint(self, checkpoint: str | dict[str, Any] | None) -> None:
        return None


@dataclasses.dataclass
class GridReport:
    """
    What a call of :func:`run_grid` did.

    :param finished: run ids that ended with all their env steps
    :param failed: run id -> traceback of the runs that failed
    :param missing: method name -> why it could not run (its runs were not started)
    :param skipped: run ids that were already finished before this call
    :param unfinished: run ids that neither finished nor failed (the call was interrupted)
    """

    finished: list[str]
    failed: dict[str, str]
    missing: dict[str, str]
    skipped: list[str] = dataclasses.field(default_factory=list)
    unfinished: list[str] = dataclasses.field(default_factory=list)


def run_state(out: Path, spec: RunSpec, settings: RunSettings) -> str:
    """
    Where a run stands, from its own files: ``"finished"``, ``"extend"`` (finished with fewer env steps than
    ``spec`` asks, with its replay buffer kept), ``"resume"`` (has a checkpoint) or ``"new"``.

    :raises GridError: when the run folder holds a run of other settings, or a finished run that cannot be
        extended exactly (its replay buffer was not kept)
    """
    folder = run_dir(out, spec)
    record_path = folder / "run.json"
    record = json.loads(record_path.read_text()) if record_path.is_file() else None
    if record is not None and record.get("settings") not in (None, settings.record()):
        raise GridError(
            f"{folder} was trained with other settings ({record['settings']}, now {settings.record()}); "
            "re-run with the same options or choose another --out"
        )
    # run.json says finished only once final_model.zip and the CSVs are written; the model itself need not
    # stay (a study's results may be kept without it).
    if record is not None and record.get("finished"):
        asked = record["total_timesteps"] if spec.timesteps is None else spec.timesteps
        if asked == record["total_timesteps"]:
            return "finished"
        if asked < record["total_timesteps"]:
            raise GridError(f"{spec.run_id} is finished with {record['total_timesteps']} env steps, more than {asked}")
        checkpoints = complete_checkpoints(folder)
        if not checkpoints or not (checkpoints[-1] / "replay_buffer.pkl").is_file():
            raise GridError(
                f"{spec.run_id} finished at {record['total_timesteps']} env steps without keeping its replay buffer, "
                f"so it cannot be extended to {asked} exactly; train grids you mean to extend with --keep-replay-buffer"
            )
        return "extend"
    return "resume" if complete_checkpoints(folder) else "new"


def _grid_record(grid: Grid, runs: list[RunSpec], settings: RunSettings, missing: dict[str, str]) -> dict[str, Any]:
    return {
        "grid": grid.definition(),
        "runs": [{**run.to_dict(), "run_id": run.run_id, "group": run.group} for run in runs],
        "settings": settings.record(),
        "code": code_version(),
        "missing": missing,
    }


def code_version() -> dict[str, Any]:
    """The commit of the checkout this package runs from, and whether it has uncommitted changes."""
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, check=True, timeout=30
        ).stdout.strip()
        status = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
            timeout=30,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit, "dirty": bool(status.strip())}


@contextlib.contextmanager
def out_lock(out: Path) -> Iterator[None]:
    """
    Hold an exclusive lock on ``out`` for as long as the grid runs.

    :raises GridError: when another command holds it
    """
    out.mkdir(parents=True, exist_ok=True)
    path = out / ".lock"
    with path.open("a+") as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            raise GridError(f"another command is running a grid on --out {out} ({holder}); wait for it to end") from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        handle.flush()
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def check_address(address: str, timeout: float = ADDRESS_TIMEOUT_S) -> None:
    """
    Check that something listens at ``HOST:PORT`` before Ray is asked to join it (Ray waits for good).

    :param address: ``auto`` (Ray finds the local cluster itself) or ``HOST:PORT``
    :param timeout: seconds to wait for a connection
    :raises GridError: when nothing answers
    """
    if address == "auto":
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise GridError(f"--address must be 'auto' or HOST:PORT, got {address!r}")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as error:
        raise GridError(f"no Ray cluster answers at --address {address} within {timeout:g} s ({error})") from None


def run_grid(
    grid: Grid,
    runs: list[RunSpec],
    out: Path,
    settings: RunSettings,
    missing: dict[str, str] | None = None,
    address: str | None = None,
    max_concurrent: int | None = None,
    num_cpus: int | None = None,
    verbose: int = 1,
    num_threads: int = DEFAULT_NUM_THREADS,
) -> GridReport:
    """
    Train the runs of one grid on Ray Tune, going on from what an earlier call left.

    :param grid: the grid's definition (written to ``grid.json``)
    :param runs: its runs (runs of missing methods left out)
    :param out: output folder (shared storage on a cluster)
    :param settings: evaluation and checkpoint settings
    :param missing: methods that could not run, recorded with the grid
    :param address: a Ray cluster to join (``"auto"`` or ``HOST:PORT``); ``None`` starts a local instance
    :param max_concurrent: at most this many runs at once (default: as many as the CPUs hold, ``num_threads`` each)
    :param num_cpus: CPUs of the local instance (default: all of the machine)
    :param verbose: Tune's verbosity (1: the progress table)
    :param num_threads: torch threads of every run; each run also holds that many of Ray's CPUs
    :return: what finished, failed, was skipped or left unfinished
    :raises GridError: for a grid that cannot run as asked, before anything trains
    """

    if any(run.grid != grid.name for run in runs):
        raise GridError(f"runs must all belong to grid {grid.name!r}")
    if max_concurrent is not None and max_concurrent < 1:
        raise GridError(f"--max-concurrent must be at least 1, got {max_concurrent}")
    if isinstance(num_threads, bool) or not isinstance(num_threads, int) or num_threads < 1:
        raise GridError(f"--num-threads of a grid's runs must be a positive integer, got {num_threads!r}")
    out = out.resolve()
    if address is not None:
        check_address(address)
    with out_lock(out):
        states = {run.run_id: run_state(out, run, settings) for run in runs}
        record_path = out / "runs" / grid.name / "grid.json"
        record = _grid_record(grid, runs, settings, dict(missing or {}))
        atomic_write(record_path, lambda tmp: tmp.write_text(json.dumps(record, indent=2)))
        skipped = sorted(run_id for run_id, state in states.items() if state == "finished")
        # Shortest runs first, so a machine that stops early keeps the most finished runs; among equally long
        # ones lower seeds first, so that the early finished runs give every arm the same seeds to compare.
        todo = sorted(
            (run for run in runs if states[run.run_id] != "finished"),
            key=lambda run: (float("inf") if run.timesteps is None else run.timesteps, run.seed),
        )
        if todo:
            _start_ray(address, num_cpus, verbose)
            _fit(grid.name, todo, out, settings, max_concurrent, verbose, num_threads)
        return _report(runs, out, settings, skipped, dict(missing or {}))


def _start_ray(address: str | None, num_cpus: int | None, verbose: int) -> None:
    import ray

    if ray.is_initialized():
        return
    if address is None:
        # Workers import this checkout's sb3_scic, not another copy installed in the environment.
        root = str(Path(__file__).resolve().parents[2])
        os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=verbose > 1)
    else:
        ray.init(address=address, log_to_driver=verbose > 1)


def _fit(
    name: str,
    runs: list[RunSpec],
    out: Path,
    settings: RunSettings,
    max_concurrent: int | None,
    verbose: int,
    num_threads: int = DEFAULT_NUM_THREADS,
) -> None:
    param_space = {
        "spec": tune.grid_search([{**run.to_dict(), "run_id": run.run_id} for run in runs]),
        "settings": dataclasses.asdict(settings),
        "out": str(out),
        "num_threads": num_threads,
    }
    reporter = tune.CLIReporter(
        metric_columns={"env_steps": "env steps", "eval_return": "eval return"},
        parameter_columns={"spec/run_id": "run"},
        max_column_length=40,
        max_report_frequency=30,
    )
    tuner = tune.Tuner(
        tune.with_resources(GridTrainable, {"cpu": num_threads}),
        param_space=param_space,
        tune_config=tune.TuneConfig(max_concurrent_trials=max_concurrent, reuse_actors=False),
        run_config=tune.RunConfig(
            # A new Tune experiment per call: what to train comes from the runs' own folders.
            name=f"{name}-{time.strftime('%Y%m%d-%H%M%S')}",
            storage_path=str(out / "tune"),
            verbose=verbose,
            progress_reporter=reporter,
            failure_config=tune.FailureConfig(max_failures=0),
            checkpoint_config=tune.CheckpointConfig(checkpoint_frequency=0, checkpoint_at_end=False),
        ),
    )
    tuner.fit()


def _report(runs: list[RunSpec], out: Path, settings: RunSettings, skipped: list[str], missing: dict[str, str]) -> GridReport:
    # Each run's folder says how it ended: run.json (finished) or error.txt (the traceback).
    failed, finished, unfinished = {}, [], []
    for run in runs:
        folder = run_dir(out, run)
        if (folder / "error.txt").is_file():
            failed[run.run_id] = (folder / "error.txt").read_text()
        elif run_state(out, run, settings) == "finished":
            if run.run_id not in skipped:
                finished.append(run.run_id)
        else:
            unfinished.append(run.run_id)
    return GridReport(
        finished=sorted(finished), failed=failed, missing=missing, skipped=skipped, unfinished=sorted(unfinished)
    )
