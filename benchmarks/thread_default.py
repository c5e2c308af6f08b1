"""Torch threads and training speed: why the command-line entry points default to one thread.

Each measurement is one training process (MADDPG or SCIC-MADDPG on a task, the paper's schedule of one
update of batch 1024 per 25-step episode) that fills its buffer, trains untimed until SCIC's bonus is on, then
times ``--steps`` env steps. It runs with ``--num-threads 1`` (this project's default) and with torch's own
default (``-1``: one thread per core), each

- ``alone``: the only training process on the machine;
- ``pair``: two identical processes started together, as two grid trials or a run beside the test suite
  (the rate reported is the mean of the two).

Every process starts in a fresh interpreter (``python -m benchmarks.thread_default --worker ...``), so torch's
thread pool is set before its first use, as in the entry points. Run it on an otherwise idle machine: the
``pair`` rows are the contention it measures.

Example (the committed result)::

    python -m benchmarks.thread_default --algos maddpg scic_maddpg --steps 1000
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import subprocess
import sys
from typing import Any

import torch as th
from stable_baselines3.common.env_util import make_vec_env

import sb3_scic  # noqa: F401  (registers the env ids)
from sb3_scic.algorithms import ALGORITHMS
from sb3_scic.common.atomic_files import atomic_write_text
from sb3_scic.common.threads import TORCH_DEFAULT, thread_count, torch_threads
from sb3_scic.common.timing import TimedVecEnv, timed_learn

RESULTS = pathlib.Path(__file__).parent / "results"
#: The paper's schedule (openai/maddpg's train.py): one update of batch 1024 per 25-step episode.
SCHEDULE: dict[str, Any] = {"train_freq": (1, "episode"), "gradient_steps": 1, "batch_size": 1024, "learning_starts": 1024}
#: SCIC's bonus from the 50th update, so that the timed window is the cost of an update with the bonus on.
ALGO_SPECIFIC: dict[str, dict[str, Any]] = {"scic_maddpg": {"bonus_warmup_updates": 50, "amortized_lead_updates": 50}}


def worker(algo: str, env_id: str, threads: int, steps: int, burn_in: int, seed: int) -> dict[str, Any]:
    """
    Train one model and time ``steps`` env steps after ``burn_in`` untimed ones.

    :param algo: a name of :data:`~sb3_scic.algorithms.ALGORITHMS`
    :param env_id: the task
    :param threads: torch threads (:data:`~sb3_scic.common.threads.TORCH_DEFAULT`: torch's own default)
    :param steps: timed env steps
    :param burn_in: untimed env steps after the buffer is filled
    :param seed: the seed
    :return: the torch thread count used and the timed rate
    """
    with torch_threads(threads):
        env = TimedVecEnv(make_vec_env(env_id, n_envs=1, seed=seed))
        model = ALGORITHMS[algo]("MlpPolicy", env, seed=seed, **SCHEDULE, **ALGO_SPECIFIC.get(algo, {}))
        model.learn(model.learning_starts + burn_in)
        wall_s, train_s, updates = timed_learn(model, env, steps)
        return {"torch_threads": th.get_num_threads(), "wall_s": wall_s, "env_steps_per_s": steps / wall_s,
                "train_fraction": train_s / wall_s, "gradient_steps": updates}


def run_processes(n: int, args: argparse.Namespace, algo: str, threads: int) -> list[dict[str, Any]]:
    """
    Start ``n`` identical worker processes together and wait for all of them.

    :return: each worker's result
    """
    command = [sys.executable, "-m", "benchmarks.thread_default", "--worker", "--algo", algo, "--env", args.env,
               "--threads", str(threads), "--steps", str(args.steps), "--burn-in", str(args.burn_in)]
    # OMP_NUM_THREADS would override what is measured here: leave torch to the --threads value alone.
    env = {key: value for key, value in os.environ.items() if key != "OMP_NUM_THREADS"}
    processes = [subprocess.Popen([*command, "--seed", str(k)], stdout=subprocess.PIPE, text=True, env=env) for k in range(n)]
    results = []
    for process in processes:
        out, _ = process.communicate()
        if process.returncode != 0:
            raise RuntimeError(f"worker {' '.join(command)} failed with exit code {process.returncode}")
        results.append(json.loads(out.strip().splitlines()[-1]))
    return results


def plot(rows: list[dict[str, Any]], path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    algos = sorted({row["algo"] for row in rows})
    fig, axes = plt.subplots(1, len(algos), figsize=(4.5 * len(algos), 3.6), squeeze=False)
    for ax, algo in zip(axes[0], algos, strict=True):
        mine = [row for row in rows if row["algo"] == algo]
        labels = [f"{row['threads_label']}\n{row['load']}" for row in mine]
        ax.bar(labels, [row["env_steps_per_s"] for row in mine],
               color=["tab:blue" if row["threads"] == 1 else "tab:orange" for row in mine])
        ax.set_title(algo)
        ax.set_ylabel("env steps/s per process")
    fig.suptitle("torch threads: one process alone, or two side by side")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=["maddpg", "scic_maddpg"], choices=sorted(ALGORITHMS))
    parser.add_argument("--env", default="sb3_scic/PredatorPrey3-v0")
    parser.add_argument("--steps", type=int, default=1000, help="timed env steps (40 updates)")
    parser.add_argument("--burn-in", type=int, default=1500, help="untimed env steps after the buffer is filled")
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS / "thread_default")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--algo", default="maddpg", choices=sorted(ALGORITHMS), help=argparse.SUPPRESS)
    parser.add_argument("--threads", type=thread_count, default=1, help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.algo, args.env, args.threads, args.steps, args.burn_in, args.seed)))
        return

    rows = []
    for algo in args.algos:
        for threads in (1, TORCH_DEFAULT):
            for load, n in (("alone", 1), ("pair", 2)):
                results = run_processes(n, args, algo, threads)
                rate = sum(result["env_steps_per_s"] for result in results) / n
                row = {"algo": algo, "threads": threads, "load": load,
                       "threads_label": "1 thread" if threads == 1 else f"default ({results[0]['torch_threads']})",
                       "env_steps_per_s": rate, "processes": results}
                rows.append(row)
                print(f"{algo:>12} {row['threads_label']:>12} {load:>5}: {rate:7.1f} env steps/s per process", flush=True)
                # Written after every row: a long measurement stopped midway keeps what it measured.
                result = {
                    "machine": {"processor": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
                                "torch": th.__version__},
                    "env": args.env,
                    "schedule": {**SCHEDULE, "train_freq": "1 episode", "steps": args.steps, "burn_in": args.burn_in},
                    "algo_specific": ALGO_SPECIFIC,
                    "rows": rows,
                }
                atomic_write_text(args.out.with_suffix(".json"), json.dumps(result, indent=2))
    plot(rows, args.out.with_suffix(".png"))


if __name__ == "__main__":
    main()
