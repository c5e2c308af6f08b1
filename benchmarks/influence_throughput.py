"""
Time ``CausalInfluenceEstimator.influence`` and ``.train_step`` on CPU.

One full rescoring of a replay batch evaluates ``B * N * (N - 1) * K`` forward-model samples: at
``B = 1024``, ``N = 5`` (20 ordered pairs) and ``K = 64`` about 1.3 million, plus twice as many
statistics-network evaluations for MINE. Observations have the size of mpe2's ``simple_spread``
(``6 N``: own velocity and position, landmarks, other agents, communication) and the target is the
whole next observation, the estimator's default. Networks have their default sizes.

Each configuration is timed ``--repeats`` times after one warm-up call (``--threaded-repeats`` times
with more than one thread); the table shows the median wall-clock time, and the JSON adds the minimum
and the CPU time of the process (which adds up over threads). The machine the numbers come from may be
shared: the load average before and after is recorded with them. With more intra-op threads than free
cores, every parallel region waits for a descheduled thread, which can make a multi-threaded call far
slower than a single-threaded one.

Usage::

    python benchmarks/influence_throughput.py [--agents 3 5] [--threads 1 2] [--repeats 3]

Prints a table and writes ``benchmarks/results/influence_throughput.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch as th

from sb3_scic.influence import CausalInfluenceEstimator

RESULTS = Path(__file__).resolve().parent / "results" / "influence_throughput.json"


def _time(call: Callable[[], object], repeats: int) -> dict[str, float]:
    call()
    walls, cpus = [], []
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        call()
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    return {"wall_s": statistics.median(walls), "wall_min_s": min(walls), "cpu_s": statistics.median(cpus)}


def _batch(n_agents: int, obs_dim: int, batch_size: int, generator: th.Generator) -> tuple[th.Tensor, ...]:
    obs = th.randn(batch_size, n_agents, obs_dim, generator=generator)
    actions = th.rand(batch_size, n_agents, 2, generator=generator) * 2 - 1
    next_obs = obs + 0.1 * th.randn(batch_size, n_agents, obs_dim, generator=generator)
    return obs, actions, next_obs


def run_case(n_agents: int, estimator: str, n_threads: int, n_samples: int, repeats: int) -> dict[str, Any]:
    th.set_num_threads(n_threads)
    obs_dim = 6 * n_agents
    generator = th.Generator().manual_seed(0)
    model = CausalInfluenceEstimator(n_agents, obs_dim, 2, n_samples=n_samples, estimator=estimator, seed=0, device="cpu")
    obs, actions, next_obs = _batch(n_agents, obs_dim, 1024, generator)
    # A few updates so that normalisation statistics and the MINE moving average are in use.
    for _ in range(3):
        model.train_step(obs, actions, next_obs)
    return {
        "n_agents": n_agents,
        "n_pairs": n_agents * (n_agents - 1),
        "obs_dim": obs_dim,
        "estimator": estimator,
        "threads": n_threads,
        "repeats": repeats,
        "n_samples": n_samples,
        "states_per_chunk": model.states_per_chunk,
        "mine_batch_size": model.mine_batch_size if estimator == "mine" else None,
        "influence_B1024": _time(lambda: model.influence(obs), repeats),
        "influence_B256": _time(lambda: model.influence(obs[:256]), repeats),
        "train_step_B1024": _time(lambda: model.train_step(obs, actions, next_obs), repeats),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agents", type=int, nargs="+", default=[3, 5])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--estimators", nargs="+", default=["mine", "gaussian_kl"])
    parser.add_argument("--n-samples", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threaded-repeats", type=int, default=1)
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args()

    load_before = os.getloadavg()
    cases = []
    header = f"{'N':>2} {'estimator':>11} {'thr':>3} | {'influence B=1024':>17} {'influence B=256':>16}"
    header += f" {'train_step B=1024':>18}"
    print(header + "\n" + "-" * len(header))
    for n_agents in args.agents:
        for estimator in args.estimators:
            for n_threads in args.threads:
                repeats = args.repeats if n_threads == 1 else args.threaded_repeats
                case = run_case(n_agents, estimator, n_threads, args.n_samples, repeats)
                cases.append(case)
                print(
                    f"{n_agents:>2} {estimator:>11} {n_threads:>3} | {case['influence_B1024']['wall_s']:>15.3f} s"
                    f" {case['influence_B256']['wall_s']:>14.3f} s {case['train_step_B1024']['wall_s']:>16.3f} s",
                    flush=True,
                )
    report = {
        "description": "median wall-clock seconds per call (and process CPU seconds) of CausalInfluenceEstimator on CPU, "
        "default network sizes, obs_dim = 6 N (mpe2 simple_spread), target = whole next observation",
        "command": "python benchmarks/influence_throughput.py "
        + " ".join(
            [
                "--agents",
                *map(str, args.agents),
                "--threads",
                *map(str, args.threads),
                "--estimators",
                *args.estimators,
                f"--n-samples {args.n_samples} --repeats {args.repeats} --threaded-repeats {args.threaded_repeats}",
            ]
        ),
        "torch": th.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "processor": platform.processor() or platform.uname().machine,
        "cpu_count": os.cpu_count(),
        "load_average_before": [round(value, 2) for value in load_before],
        "load_average_after": [round(value, 2) for value in os.getloadavg()],
        "results": cases,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
