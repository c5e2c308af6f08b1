"""Reference outputs of short fixed-seed runs, to check that a change which should not alter results does not.

Every algorithm of ``sb3_scic.algorithms.ALGORITHMS`` and the independent learners train for a few hundred steps
on ``sb3_scic/PredatorPrey3-v0`` with one CPU thread and a fixed seed. Each run records:

- a sha256 of its final tensors: the policy's ``state_dict`` and that of every module the intrinsic-reward hook
  holds (SCIC's estimator and amortised network, SI's model of other agents, PMIC's bounds and dual buffer),
  tensors in sorted key order, hashed as the bytes of ``.detach().cpu().numpy()``;
- the greedy returns of a few fixed-seed episodes (and, for the joint methods, a sha256 of the actions taken);
- for the hooked methods, the bonus ``model.intrinsic_reward.reward_bonus(batch, model)`` on a fixed sampled
  batch after training (its sha256 and sum, and for SCIC which scoring path produced it).

The settings make each bonus active and scored during training (short warm-ups), and the two SCIC runs score
through the amortised network and through the exact Monte-Carlo path. Floats are stored as ``repr`` strings,
so equality is exact. Bit-identity only holds on one torch build, so the file records ``torch.__version__``.
It also holds only for one set of vectorised ATen kernels: under AVX-512 some reductions add in another order
than under AVX2 (the amortised network's parameters then differ in the last bits). The script therefore sets
``ATEN_CPU_CAPABILITY=avx2`` before it imports torch, so that every x86-64 machine with AVX2 computes the same
outputs, and records the capability torch used; a machine that cannot use it is reported, not compared.

The runs reach the code only through ``import sb3_scic`` (the registered env ids), the algorithm table
``sb3_scic.algorithms.ALGORITHMS``, the contract ``model.intrinsic_reward`` and the independent-learner baseline
``sb3_scic.baselines``, so that moving files inside the package leaves this check unchanged.

Usage::

    python scripts/reference_outputs.py --write   # (re)write tests/data/reference_outputs.json
    python scripts/reference_outputs.py --check   # recompute, compare, exit 1 naming each differing entry
    python scripts/reference_outputs.py --check --runs maddpg scic_maddpg   # some of the runs

``--check`` exits 3 when this machine cannot reproduce the recorded outputs (another torch build, or a CPU
without the recorded kernels).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

#: The vectorised kernels the outputs are computed with; read by torch when it is imported, so set first. A
#: value the user set wins (and is recorded, so that --check reports the mismatch).
os.environ.setdefault("ATEN_CPU_CAPABILITY", "avx2")

import gymnasium as gym  # after the kernel choice above
import numpy as np
import torch as th

import sb3_scic  # noqa: F401 (registers the env ids)
from sb3_scic.algorithms import ALGORITHMS

REFERENCE_FILE = Path(__file__).resolve().parent.parent / "tests" / "data" / "reference_outputs.json"
#: ``--check``'s exit status when this machine cannot reproduce the recorded outputs.
NOT_COMPARABLE = 3
ENV_ID = "sb3_scic/PredatorPrey3-v0"
SEED = 7
# Env steps of every run: 100 random steps, then one gradient step per 25-step episode, 12 in all.
TIMESTEPS = 400
# Seed of the first greedy episode; episode k is reset with EVAL_SEED + k. The second of these episodes ends
# in a capture for the briefly trained teams, so a return other than 0 is among the recorded ones.
EVAL_SEED = 1008
EVAL_EPISODES = 3
# Seed of the global numpy stream the replay buffer samples the bonus batch from.
BATCH_SEED = 11
BATCH_SIZE = 64

MADDPG_SETTINGS: dict[str, Any] = dict(
    learning_starts=100, batch_size=BATCH_SIZE, buffer_size=10_000, seed=SEED, device="cpu", verbose=0
)
# Held-out validation of the action decay every 5 estimator updates so that it runs within the 12 updates.
SMALL_ESTIMATOR: dict[str, Any] = dict(n_samples=16, estimator_kwargs=dict(decay_validation_interval=5))
# The bonus starts at the 3rd update, the amortised network trains from the 1st; with a fast learning rate,
# validation on the latest check alone and wide tolerances it is validated within the run, so that the
# amortised scoring path produces the bonus (the reference records which path did).
SCIC_SETTINGS: dict[str, Any] = dict(
    **SMALL_ESTIMATOR,
    bonus_warmup_updates=2,
    amortized_lead_updates=2,
    amortized_states=8,
    amortized_kwargs=dict(
        min_checks=1,
        check_rate=1.0,
        correlation_margin=1.0,
        mean_tolerance=1.0,
        learning_rate=1e-2,
        train_steps=8,
        memory_size=64,
        batch_size=32,
    ),
)
# One 25-step episode fills PMIC's superior store, so its bounds are trained and its bonus is added.
PMIC_SETTINGS: dict[str, Any] = dict(min_superior=25, dual_buffer_capacity=200)
SI_SETTINGS: dict[str, Any] = dict(n_samples=16, moa_net_arch=(32,))

#: Run name -> (algorithm name in ALGORITHMS, its keyword arguments).
JOINT_RUNS: dict[str, tuple[str, dict[str, Any]]] = {
    "maddpg": ("maddpg", {}),
    "scic_maddpg": ("scic_maddpg", SCIC_SETTINGS),
    "scic_maddpg_exact": ("scic_maddpg", {**SCIC_SETTINGS, "scoring": "exact"}),
    "si_maddpg": ("si_maddpg", SI_SETTINGS),
    "pmic_maddpg": ("pmic_maddpg", PMIC_SETTINGS),
}
INDEPENDENT_RUN = "independent"


def float_repr(value: Any) -> str:
    """The exact decimal form of a float (``repr`` round-trips every double)."""
    return repr(float(value))


def tensor_sha256(tensors: list[th.Tensor]) -> str:
    """
    sha256 of the tensors' bytes, in the given order.

    :param tensors: the tensors
    :return: the hex digest
    """
    digest = hashlib.sha256()
    for tensor in tensors:
        digest.update(np.ascontiguousarray(tensor.detach().cpu().numpy()).tobytes())
    return digest.hexdigest()


def state_dict_sha256(module: th.nn.Module) -> str:
    """
    sha256 of a module's ``state_dict`` tensors in sorted key order (independent of registration order).

    :param module: the module
    :return: the hex digest
    """
    state = module.state_dict()
    return tensor_sha256([state[key] for key in sorted(state)])


def hook_modules(hook: Any) -> dict[str, th.nn.Module]:
    """
    The torch modules an intrinsic-reward hook holds as attributes (its models, buffers of data), by name.

    :param hook: ``model.intrinsic_reward``, or ``None``
    :return: attribute name -> module, sorted by name
    """
    if hook is None:
        return {}
    return {name: value for name, value in sorted(vars(hook).items()) if isinstance(value, th.nn.Module)}


def joint_greedy_episodes(model: Any) -> dict[str, Any]:
    """
    The deterministic joint policy on fixed-seed episodes of the joint env.

    Predator-Prey rewards only captures, which a briefly trained team rarely makes, so the actions taken are
    recorded too: they follow every output of the policy, whatever the return.

    :param model: a trained MADDPG-family model
    :return: ``eval_returns`` (the team-mean reward summed, as exact float strings) and ``eval_actions_sha256``
    """
    env = gym.make(ENV_ID)
    returns, actions = [], []
    for episode in range(EVAL_EPISODES):
        obs, _ = env.reset(seed=EVAL_SEED + episode)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            actions.append(th.as_tensor(action))
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(float_repr(total))
    env.close()
    return {"eval_returns": returns, "eval_actions_sha256": tensor_sha256(actions)}


def bonus_outputs(model: Any) -> dict[str, Any]:
    """
    The hook's bonus on a fixed batch sampled after training (the call also trains the hook's models once).

    :param model: a trained model with an intrinsic-reward hook
    :return: the bonus's sha256 and sum, and for SCIC the scoring path that produced it
    """
    np.random.seed(BATCH_SEED)
    batch = model.replay_buffer.sample(BATCH_SIZE, env=None)
    bonus = model.intrinsic_reward.reward_bonus(batch, model)
    if bonus is None:
        raise RuntimeError(f"{type(model).__name__}'s bonus is not active after training: the reference would not score it")
    outputs: dict[str, Any] = {
        "shape": list(bonus.shape),
        "sha256": tensor_sha256([bonus]),
        "sum": float_repr(bonus.double().sum()),
    }
    scoring = getattr(model.intrinsic_reward, "last_scoring", None)
    if scoring is not None:
        outputs["scoring"] = scoring
    return outputs


def joint_run(algo: str, settings: dict[str, Any]) -> dict[str, Any]:
    """
    Train one algorithm of ``ALGORITHMS`` and record its outputs.

    :param algo: its name in ``ALGORITHMS``
    :param settings: its keyword arguments beyond :data:`MADDPG_SETTINGS`
    :return: parameter hashes, greedy returns and, for the hooked methods, the bonus on a fixed batch
    """
    model = ALGORITHMS[algo]("MlpPolicy", ENV_ID, **MADDPG_SETTINGS, **settings)
    model.learn(TIMESTEPS)
    modules = {"policy": model.policy, **hook_modules(model.intrinsic_reward)}
    outputs: dict[str, Any] = {
        "num_timesteps": model.num_timesteps,
        "n_updates": model._n_updates,
        "params_sha256": {name: state_dict_sha256(module) for name, module in modules.items()},
        **joint_greedy_episodes(model),
    }
    if model.intrinsic_reward is not None:
        outputs["bonus"] = bonus_outputs(model)
    return outputs


def independent_run() -> dict[str, Any]:
    """
    Train the independent learners (one TD3 policy shared by the agents) as the experiment grid builds them.

    :return: the policy's hash and its greedy returns on the same episodes as the joint methods
    """
    from sb3_scic.baselines import IndependentTD3, independent_greedy_returns, make_independent_vec_env

    env = make_independent_vec_env(ENV_ID, n_envs=1, seed=SEED)
    n_agents = int(env.n_agents)
    # IndependentTD3 counts agent transitions: the joint runs' buffer and warm-up, times n_agents.
    model = IndependentTD3(
        "MlpPolicy",
        env,
        buffer_size=MADDPG_SETTINGS["buffer_size"] * n_agents,
        learning_starts=MADDPG_SETTINGS["learning_starts"] * n_agents,
        batch_size=BATCH_SIZE,
        seed=SEED,
        device="cpu",
        verbose=0,
    )
    model.learn_joint(TIMESTEPS)
    returns = independent_greedy_returns(model, ENV_ID, EVAL_EPISODES, EVAL_SEED)
    return {
        "num_timesteps": model.num_timesteps,
        "n_updates": model._n_updates,
        "params_sha256": {"policy": state_dict_sha256(model.policy)},
        "eval_returns": [float_repr(value) for value in returns],
    }


def run_names() -> list[str]:
    """Names of every reference run, in the order they are computed."""
    return [*JOINT_RUNS, INDEPENDENT_RUN]


def compute_run(name: str) -> dict[str, Any]:
    """
    The outputs of one reference run, with one torch thread (other thread counts may sum in another order).

    :param name: one of :func:`run_names`
    :return: its outputs
    """
    if name not in run_names():
        raise ValueError(f"unknown reference run {name!r}; the runs are {run_names()}")
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        if name == INDEPENDENT_RUN:
            return independent_run()
        algo, settings = JOINT_RUNS[name]
        return joint_run(algo, settings)
    finally:
        th.set_num_threads(threads)


def build() -> dict[str, str]:
    """The torch build and the ATen kernels this process computes with, as the reference file records them."""
    return {"torch_version": th.__version__, "cpu_capability": th.backends.cpu.get_cpu_capability()}


def compute_all(names: Sequence[str] | None = None, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """
    Reference runs' outputs and the build they hold for.

    :param names: the runs (default: every one of :func:`run_names`)
    :param progress: called with each run's name before it is computed
    :return: the content of the reference file
    """
    runs = {}
    for name in run_names() if names is None else names:
        if progress is not None:
            progress(name)
        runs[name] = compute_run(name)
    return {**build(), "numpy_version": np.__version__, "runs": runs}


def not_comparable(recorded: dict[str, Any]) -> str | None:
    """
    Why this process cannot reproduce the recorded outputs bit for bit, if it cannot.

    :param recorded: the reference file's content
    :return: the reason, or ``None`` when the build and the kernels are the recorded ones
    """
    here = build()
    for key, what in (("torch_version", "torch"), ("cpu_capability", "ATen CPU capability")):
        if recorded.get(key) != here[key]:
            return (
                f"the outputs were recorded with {what} {recorded.get(key)}, this is {what} {here[key]}: "
                "bit-identity only holds on the same build and kernels; rerun --write here to compare against"
            )
    return None


def flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    """
    Nested dicts as one level of ``a.b.c`` keys (lists stay values), so that a difference is named by its path.

    :param value: a dict, or a leaf
    :param prefix: the path so far
    :return: path -> leaf
    """
    if not isinstance(value, dict):
        return {prefix: value}
    flat: dict[str, Any] = {}
    for key, item in value.items():
        flat.update(flatten(item, f"{prefix}.{key}" if prefix else str(key)))
    return flat


def differences(expected: dict[str, Any], actual: dict[str, Any]) -> list[str]:
    """
    Every entry that differs between two sets of runs, missing from one, or added in the other.

    :param expected: the recorded ``runs``
    :param actual: the recomputed ``runs``
    :return: one line per differing entry, ``path: expected ... got ...``
    """
    want, got = flatten(expected), flatten(actual)
    lines = []
    for key in sorted(set(want) | set(got)):
        if key not in got:
            lines.append(f"{key}: expected {want[key]!r}, missing")
        elif key not in want:
            lines.append(f"{key}: not recorded, got {got[key]!r}")
        elif want[key] != got[key]:
            lines.append(f"{key}: expected {want[key]!r}, got {got[key]!r}")
    return lines


def read_reference(path: Path = REFERENCE_FILE) -> dict[str, Any]:
    """
    :param path: the reference file
    :return: its content
    """
    return json.loads(path.read_text())


def write_reference(content: dict[str, Any], path: Path = REFERENCE_FILE) -> None:
    """
    :param content: what :func:`compute_all` returned
    :param path: the reference file
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(content, indent=2, sort_keys=True) + "\n")


def main(argv: list[str] | None = None) -> int:
    """
    :param argv: the command-line arguments (``--write`` or ``--check``)
    :return: the exit status: 0 when written or equal, 1 when some entry differs
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true", help=f"(re)write {REFERENCE_FILE}")
    mode.add_argument("--check", action="store_true", help="recompute and compare with the recorded outputs")
    parser.add_argument("--file", type=Path, default=REFERENCE_FILE, help="the reference file")
    parser.add_argument("--runs", nargs="+", choices=run_names(), help="check only these runs (default: all)")
    args = parser.parse_args(argv)
    if args.write and args.runs:
        parser.error("--runs applies to --check only: --write records every run")
    if args.check:
        recorded = read_reference(args.file)
        reason = not_comparable(recorded)
        if reason is not None:
            print(reason, file=sys.stderr)
            return NOT_COMPARABLE
    content = compute_all(args.runs, progress=lambda name: print(f"running {name}", file=sys.stderr))
    if args.write:
        write_reference(content, args.file)
        print(f"wrote {args.file}")
        return 0
    expected = {name: run for name, run in recorded["runs"].items() if args.runs is None or name in args.runs}
    lines = differences(expected, content["runs"])
    for line in lines:
        print(f"DIFFERS {line}")
    if lines:
        print(f"{len(lines)} entries differ from {args.file}", file=sys.stderr)
        return 1
    print(f"all {len(flatten(content['runs']))} entries equal {args.file}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
