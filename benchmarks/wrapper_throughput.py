"""
Joint steps per second of mpe2's own parallel env against the joint Gymnasium wrapper on top of it.

Both sides run the same agents with the same precomputed random forces (the wrapper gets them as
``force2d`` actions, mpe2 as the equivalent 5-dim continuous actions), reset when the episode ends, in one
process without torch. For predator-prey the wrapper's prey replays its precomputed actions, so the
difference is the wrapper's overhead alone; the ``escape`` column adds the scripted prey's own cost.
``own us/step`` times the wrapper around a frozen env that replays one recorded step for free: the
wrapper's own cost, without the physics and its noise.

Usage::

    python benchmarks/wrapper_throughput.py [--steps 5000] [--chunk 250]

Prints a table and writes ``benchmarks/results/wrapper_throughput.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mpe2
import numpy as np
import pettingzoo
from mpe2 import simple_line_v1, simple_spread_v3
from pettingzoo.utils.env import ParallelEnv

from sb3_scic.wrappers import EscapePreyPolicy, JointParallelEnv, predator_prey_parallel_env

RESULTS = Path(__file__).resolve().parent / "results" / "wrapper_throughput.json"

# name -> (parallel env factory, names of the fixed agents)
CASES: dict[str, tuple[Callable[[], ParallelEnv], tuple[str, ...]]] = {
    "Navigation3": (lambda: simple_spread_v3.parallel_env(N=3, continuous_actions=True), ()),
    "Navigation5": (lambda: simple_spread_v3.parallel_env(N=5, continuous_actions=True), ()),
    "PredatorPrey3": (lambda: predator_prey_parallel_env(n_predators=3), ("prey_0",)),
    "Line3": (lambda: simple_line_v1.parallel_env(N=3, continuous_actions=True), ()),
}


def _mpe2_actions(forces: np.ndarray) -> np.ndarray:
    """(..., 2) forces in [-1, 1] -> (..., 5) mpe2 continuous actions with the same effect."""
    native = np.zeros((*forces.shape[:-1], 5), dtype=np.float32)
    native[..., 1], native[..., 2] = np.maximum(-forces[..., 0], 0), np.maximum(forces[..., 0], 0)
    native[..., 3], native[..., 4] = np.maximum(-forces[..., 1], 0), np.maximum(forces[..., 1], 0)
    return native


class RawRunner:
    """The mpe2 parallel env fed a dict of precomputed actions per step."""

    def __init__(self, make: Callable[[], ParallelEnv], native: np.ndarray) -> None:
        self.env = make()
        self.agents = list(self.env.possible_agents)
        self.native = native
        self.t = 0
        self.env.reset(seed=0)

    def run(self, n_steps: int) -> None:
        env, agents = self.env, self.agents
        for step_actions in self.native[self.t : self.t + n_steps]:
            env.step({agent: step_actions[i] for i, agent in enumerate(agents)})
            if not env.agents:
                env.reset()
        self.t += n_steps


class WrapperRunner:
    """The joint wrapper fed precomputed forces; fixed agents replay theirs or run the escape policy."""

    def __init__(self, make: Callable[[], ParallelEnv], fixed: tuple[str, ...], forces: np.ndarray, prey: str) -> None:
        parallel = make()
        agents = list(parallel.possible_agents)
        policies: dict[str, Any] = {}
        for agent in fixed:
            if prey == "escape":
                policies[agent] = EscapePreyPolicy()
            else:
                replay = iter(_mpe2_actions(forces[:, agents.index(agent)]))
                policies[agent] = lambda _obs, replay=replay: next(replay)
        self.env = JointParallelEnv(parallel, fixed_policies=policies)
        learner_rows = [i for i, agent in enumerate(agents) if agent not in fixed]
        self.joint = np.ascontiguousarray(forces[:, learner_rows])
        self.t = 0
        self.env.reset(seed=0)

    def run(self, n_steps: int) -> None:
        env = self.env
        for action in self.joint[self.t : self.t + n_steps]:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        self.t += n_steps


class FrozenParallelEnv(ParallelEnv):
    """
    Replays one recorded step of a real env at no cost, so that timing the wrapper around it gives the
    wrapper's own per-step overhead, free of the physics and of its noise.
    """

    def __init__(self, make: Callable[[], ParallelEnv]) -> None:
        real = make()
        self.possible_agents = list(real.possible_agents)
        self.metadata = dict(real.metadata)
        self.render_mode = None
        self._spaces = {agent: (real.observation_space(agent), real.action_space(agent)) for agent in self.possible_agents}
        self._reset = real.reset(seed=0)
        self._step = real.step({agent: real.action_space(agent).sample() for agent in self.possible_agents})
        self.agents = list(self.possible_agents)

    def observation_space(self, agent: str) -> Any:
        return self._spaces[agent][0]

    def action_space(self, agent: str) -> Any:
        return self._spaces[agent][1]

    def reset(self, seed: int | None = None, options: dict | None = None) -> Any:
        return self._reset

    def step(self, actions: dict[str, Any]) -> Any:
        return self._step


def wrapper_overhead_us(make: Callable[[], ParallelEnv], fixed: tuple[str, ...], n_steps: int) -> float:
    """CPU microseconds the wrapper adds to each step (best of three runs around a frozen env)."""
    frozen = FrozenParallelEnv(make)
    idle = {agent: np.zeros(frozen.action_space(agent).shape, np.float32) for agent in fixed}
    env = JointParallelEnv(frozen, fixed_policies={agent: (lambda _obs, a=idle[agent]: a) for agent in fixed})
    actions = np.random.default_rng(0).uniform(-1, 1, (n_steps, *env.action_space.shape)).astype(np.float32)
    env.reset(seed=0)
    best = np.inf
    for _ in range(3):
        start = time.process_time()
        for action in actions:
            env.step(action)
        best = min(best, time.process_time() - start)
    return 1e6 * best / n_steps


def measure(runners: dict[str, Any], n_steps: int, chunk: int) -> dict[str, list[float]]:
    """
    Steps/s of each runner, in chunks taken in turn, timed in process CPU time: on a shared machine
    this keeps other processes' load out of the numbers and hits every variant alike.
    """
    rates: dict[str, list[float]] = {name: [] for name in runners}
    for _ in range(n_steps // chunk):
        for name, runner in runners.items():
            start = time.process_time()
            runner.run(chunk)
            rates[name].append(chunk / (time.process_time() - start))
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=5000, help="joint steps timed per variant")
    parser.add_argument("--chunk", type=int, default=250, help="steps per turn when the variants take turns")
    parser.add_argument("--out", type=Path, default=RESULTS, help="where to write the JSON results")
    args = parser.parse_args()
    if args.steps < args.chunk:
        parser.error("--steps must be at least --chunk")

    results: dict[str, dict[str, Any]] = {}
    header = f"{'task':<14}{'raw mpe2':>12}{'wrapper':>12}{'overhead':>10}{'own us/step':>13}{'escape prey':>14}"
    print(f"{header}   (joint steps per CPU second)")
    for name, (make, fixed) in CASES.items():
        n_all = len(make().possible_agents)
        forces = np.random.default_rng(0).uniform(-1, 1, (args.steps, n_all, 2)).astype(np.float32)
        runners: dict[str, Any] = {
            "raw": RawRunner(make, _mpe2_actions(forces)),
            "wrapper": WrapperRunner(make, fixed, forces, prey="replay"),
        }
        if fixed:
            runners["escape"] = WrapperRunner(make, fixed, forces, prey="escape")
        chunk_rates = measure(runners, args.steps, args.chunk)
        # total steps over total CPU time, and the median chunk as a check against outliers
        rate = {variant: len(r) * args.chunk / sum(args.chunk / v for v in r) for variant, r in chunk_rates.items()}
        raw, wrapped = rate["raw"], rate["wrapper"]
        entry: dict[str, Any] = {
            "n_agents_total": n_all,
            "n_learning_agents": n_all - len(fixed),
            "raw_mpe2_steps_per_s": round(raw, 1),
            "wrapper_steps_per_s": round(wrapped, 1),
            "wrapper_overhead_pct": round(100.0 * (raw / wrapped - 1.0), 1),
            "median_chunk_raw_mpe2_steps_per_s": round(statistics.median(chunk_rates["raw"]), 1),
            "median_chunk_wrapper_steps_per_s": round(statistics.median(chunk_rates["wrapper"]), 1),
        }
        entry["wrapper_own_overhead_us_per_step"] = round(wrapper_overhead_us(make, fixed, args.steps), 1)
        escape = ""
        if "escape" in rate:
            entry["wrapper_escape_prey_steps_per_s"] = round(rate["escape"], 1)
            escape = f"{rate['escape']:14.0f}"
        results[name] = entry
        own = entry["wrapper_own_overhead_us_per_step"]
        print(f"{name:<14}{raw:12.0f}{wrapped:12.0f}{entry['wrapper_overhead_pct']:9.1f}%{own:13.1f}{escape}")

    report = {
        "description": "joint steps per CPU second: mpe2 parallel env vs sb3_scic.wrappers.JointParallelEnv "
        "(force2d), same agents, precomputed random actions, 1 process, variants taking turns in chunks",
        "command": "python benchmarks/wrapper_throughput.py " + f"--steps {args.steps} --chunk {args.chunk}",
        "steps_per_variant": args.steps,
        "chunk": args.chunk,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "mpe2": getattr(mpe2, "__version__", "unknown"),
        "pettingzoo": pettingzoo.__version__,
        "machine": platform.machine(),
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
