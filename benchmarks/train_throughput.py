"""Training throughput of MADDPG and SCIC-MADDPG, and where the time goes.

``--protocol paper`` (the default) is the paper's schedule (that of openai/maddpg's train.py): one gradient
step of batch 1024 per 25-step episode (``train_freq=(1, "episode")`` with one env). ``--protocol pmic``
builds every model as the ``pmic_protocol`` grid does, from ``zoo_configs/<algo>_pmic_protocol.yml`` (one
update per 100 env steps, the team critic, the decaying Ornstein-Uhlenbeck noise; MADDPG, PMIC-MADDPG and
SCIC-MADDPG), where stepping the env and choosing actions, not the updates, take most of the time. For each
task and algorithm the model first fills its replay buffer (``--learning-starts``) and trains untimed for
``--burn-in`` steps (default 250, 10,000 in PMIC's protocol), then trains for ``--steps`` environment steps
(default 1000, 10,000 in PMIC's protocol) while three timers run: time inside the VecEnv's ``step`` (the
environment), time inside ``train()`` (gradient steps, including SCIC's estimator training and scoring), and
the rest (action selection, buffer writes, SB3 bookkeeping); the process's CPU time is reported beside the
wall time (``env_steps_per_cpu_s``), the steadier figure on a shared machine. SCIC runs with its defaults
except a shorter warm-up (``bonus_warmup_updates=250``, the amortised network's default lead, so that it
trains from the first update; 20 with a lead of 10 in PMIC's protocol, as in
``benchmarks.pmic_protocol_cost``), and its burn-in goes on until the bonus is active and, with
``scoring="amortized"`` (the default), the amortised network has been validated against fresh Monte-Carlo
scores (at most ``--max-validation-updates`` updates), as after the warm-up of a real run: the timed window is
the cost of an update after the warm-up. The share of timed updates whose bonus the network gave is reported
(``amortized_share``); ``--hyperparams '{"scoring": "exact"}'`` with ``--algos scic_maddpg`` times the exact
path. Both algorithms run in the same process one after the other, so the ratios compare like with like on a
shared machine.

SI-MADDPG's ``scoring="amortized"`` is burnt in and reported the same way. ``--hyperparams`` applies to every
run; ``--algo-hyperparams`` gives one run's own (MADDPG refuses ``scoring``), and an entry ``name@label`` of
``--algos`` is a further run of ``name`` with the hyperparameters given to ``name@label`` (the row's
``variant``), so that one process times MADDPG, SI exact and SI amortised side by side. For every run with an
amortised network the row also reports, averaged over the timed updates, how the network's bonus (per
agent, the row sum of its influence) agreed with the two fresh exact evaluations of each update's check
(``amortized_check``: correlation, mean ratio and mean absolute error relative to the mean exact bonus,
each beside the two evaluations' own agreement).

Examples::

    python -m benchmarks.train_throughput --envs sb3_scic/PredatorPrey3-v0 sb3_scic/PredatorPrey5-v0
    python -m benchmarks.train_throughput --protocol pmic --algos maddpg pmic_maddpg scic_maddpg
    python -m benchmarks.train_throughput --algos maddpg si_maddpg si_maddpg@amortized \
        --algo-hyperparams '{"si_maddpg@amortized": {"scoring": "amortized"}}' --out benchmarks/results/si_amortized_throughput
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pathlib
import platform
import pstats
import tempfile
import time
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

import sb3_scic  # noqa: F401  (registers the env ids)
from sb3_scic.algorithms import ALGORITHMS
from sb3_scic.common.atomic_files import atomic_write_text
from sb3_scic.common.timing import TimedVecEnv, timed_learn
from sb3_scic.experiments.grids import RunSpec
from sb3_scic.experiments.methods import METHODS
from sb3_scic.experiments.run import ExperimentRun, RunSettings

RESULTS = pathlib.Path(__file__).parent / "results"


PROTOCOLS = ("paper", "pmic")
#: SCIC's shortened warm-up in PMIC's protocol (one update per 100 steps), as in benchmarks.pmic_protocol_cost
PMIC_PROTOCOL_SCIC_WARMUP = {"bonus_warmup_updates": 20, "amortized_lead_updates": 10}


def build_model(
    name: str, env_id: str, protocol: str, hyperparams: dict[str, Any], seed: int, folder: pathlib.Path
) -> tuple[OffPolicyAlgorithm, TimedVecEnv]:
    """
    The model to time and its timed env.

    :param name: the algorithm (a key of ``ALGORITHMS``)
    :param env_id: the task
    :param protocol: ``"paper"``: ``hyperparams`` are all the model's keywords; ``"pmic"``: the ``pmic_protocol``
        grid's run of ``<name>_pmic_protocol``, with ``hyperparams`` as zoo-config overrides
    :param hyperparams: see ``protocol``
    :param seed: the model's seed
    :param folder: where a ``pmic`` run may write its config and logs
    """
    if protocol == "paper":
        env = TimedVecEnv(make_vec_env(env_id, n_envs=1, seed=seed))
        return ALGORITHMS[name]("MlpPolicy", env, seed=seed, **hyperparams), env
    method = f"{name}_pmic_protocol"
    if method not in METHODS:
        pmic_algos = sorted(m.removesuffix("_pmic_protocol") for m in METHODS if m.endswith("_pmic_protocol"))
        raise ValueError(f"{name!r} has no PMIC-protocol config; --protocol pmic takes {pmic_algos}")
    spec = RunSpec("train_throughput", env_id, method, seed, timesteps=1_000_000, overrides=hyperparams or None)
    model = ExperimentRun(spec, folder, RunSettings()).model
    timed = TimedVecEnv(model.get_env())  # type: ignore[arg-type]
    model.set_env(timed)
    return model, timed


def measure(
    model: OffPolicyAlgorithm,
    env: TimedVecEnv,
    env_id: str,
    steps: int,
    burn_in: int = 0,
    max_validation_updates: int = 0,
    profile_path: pathlib.Path | None = None,
) -> dict[str, Any]:
    algo = type(model)
    model.learn(model.learning_starts + burn_in)
    validation_updates = burn_in_until_validated(model, max_validation_updates)
    scorings = count_scorings(model)
    checks = record_checks(model)
    profiler = cProfile.Profile() if profile_path is not None else None
    cpu_start = time.process_time()
    total, train_time, updates = timed_learn(model, env, steps, profiler)
    cpu = time.process_time() - cpu_start
    if profiler is not None and profile_path is not None:
        # The profiler's own overhead inflates these seconds; the shares are what the profile is for.
        text = io.StringIO()
        pstats.Stats(profiler, stream=text).sort_stats("cumulative").print_stats(40)
        atomic_write_text(profile_path, f"{algo.__name__} on {env_id}, {steps} timed steps\n{text.getvalue()}")
    return {
        "algo": algo.__name__,
        "env": env_id,
        "train_freq": f"{model.train_freq.frequency} {model.train_freq.unit.value}",
        "batch_size": model.batch_size,
        "steps": steps,
        "gradient_steps": updates,
        "wall_s": total,
        "env_steps_per_s": steps / total,
        "env_steps_per_cpu_s": steps / cpu,
        "gradient_steps_per_s": updates / total,
        "env_fraction": env.step_time / total,
        "train_fraction": train_time / total,
        "other_fraction": 1 - (env.step_time + train_time) / total,
        "train_ms_per_gradient_step": 1000 * train_time / max(updates, 1),
        **({} if scorings is None else {
            "validation_burn_in_updates": validation_updates,
            "amortized_share": scorings["amortized"] / max(sum(scorings.values()), 1),
        }),
        **({} if checks is None else {"amortized_check": summarise_checks(checks)}),
    }


def burn_in_until_validated(model: OffPolicyAlgorithm, max_updates: int) -> int:
    """
    Train untimed, one episode at a time, until SCIC's bonus is active and (amortised scoring, SCIC or SI) the
    network validated; a no-op for other models.

    :param model: the model, past its replay warm-up
    :param max_updates: give up after this many gradient steps
    :return: gradient steps it took
    """
    hook = getattr(model, "intrinsic_reward", None)
    if hook is None or not (hasattr(hook, "bonus_active") or getattr(hook, "amortizer", None) is not None):
        return 0
    start = model._n_updates

    def ready() -> bool:
        # SI's bonus has no update-counted warm-up here (bonus_warmup_steps=0): only its network is waited for.
        active = getattr(hook, "bonus_active", True)
        return active and (hook.amortizer is None or hook.amortizer.validated)

    while not ready() and model._n_updates - start < max_updates:
        model.learn(25, reset_num_timesteps=False)
    return model._n_updates - start


def count_scorings(model: OffPolicyAlgorithm) -> dict[str, int] | None:
    """Count, from now on, how SCIC's bonus is scored ("amortized" or "exact"); ``None`` for other models."""
    hook = getattr(model, "intrinsic_reward", None)
    if getattr(hook, "amortizer", None) is None:
        return None
    counts = {"amortized": 0, "exact": 0}
    original = hook.reward_bonus  # type: ignore[union-attr]

    def counted(replay_data: Any, host: Any) -> Any:
        bonus = original(replay_data, host)
        if hook.last_scoring is not None:  # type: ignore[union-attr]
            counts[hook.last_scoring] += 1  # type: ignore[union-attr]
        return bonus

    hook.reward_bonus = counted  # type: ignore[union-attr]
    return counts


def record_checks(model: OffPolicyAlgorithm) -> list[dict[str, float]] | None:
    """
    Record, from now on, how the amortised network's bonus agrees with each update's two fresh exact evaluations.

    :param model: the model
    :return: the list the checks are appended to, or ``None`` for a model without an amortised network
    """
    amortizer = getattr(getattr(model, "intrinsic_reward", None), "amortizer", None)
    if amortizer is None:
        return None
    records: list[dict[str, float]] = []
    original = amortizer.check

    def bonus_agreement(a: th.Tensor, b: th.Tensor) -> tuple[float, float, float]:
        flat = th.stack([a.flatten(), b.flatten()]).double()
        correlation = float(th.corrcoef(flat)[0, 1].nan_to_num(0.0))
        mean = float(flat[1].mean())
        return correlation, float(flat[0].mean()) / mean, float((flat[0] - flat[1]).abs().mean()) / abs(mean)

    def checked(normalized_obs: th.Tensor, scores: th.Tensor, other_scores: th.Tensor) -> dict[str, float]:
        # The prediction before the check: the network is trained only after it (the check itself trains nothing).
        with th.no_grad():
            bonus = amortizer(normalized_obs).sum(dim=2)
        exact, other = scores.sum(dim=2), other_scores.sum(dim=2)
        correlation, mean_ratio, mae = bonus_agreement(bonus, 0.5 * (exact + other))
        between, between_ratio, between_mae = bonus_agreement(other, exact)
        records.append({
            "bonus_correlation": correlation, "between_bonus_correlation": between,
            "bonus_mean_ratio": mean_ratio, "between_bonus_mean_ratio": between_ratio,
            "bonus_relative_mae": mae, "between_bonus_relative_mae": between_mae,
        })
        return original(normalized_obs, scores, other_scores)

    amortizer.check = checked
    return records


def summarise_checks(records: list[dict[str, float]]) -> dict[str, float]:
    """The mean of every recorded agreement over the timed updates, and how many checks they are."""
    summary = {key: float(np.mean([r[key] for r in records])) for key in records[0]} if records else {}
    return {**summary, "checks": len(records)}


def raw_env_steps_per_s(env_id: str, steps: int = 5000, seed: int = 0) -> float:
    import gymnasium as gym

    env = gym.make(env_id)
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, *env.action_space.shape)).astype(np.float32)
    t0 = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def plot(rows: list[dict[str, Any]], path: pathlib.Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{run_label(r)}\n{r['env'].split('/')[-1]}" for r in rows]
    fig, ax = plt.subplots(figsize=(max(6, 1.3 * len(rows)), 4))
    bottom = np.zeros(len(rows))
    for key, color in (("env_fraction", "tab:green"), ("train_fraction", "tab:red"), ("other_fraction", "tab:gray")):
        seconds_per_kstep = np.array([1000 * r[key] / r["env_steps_per_s"] for r in rows])
        ax.bar(labels, seconds_per_kstep, bottom=bottom, color=color, label=key.replace("_fraction", ""))
        bottom += seconds_per_kstep
    ax.set_ylabel("seconds per 1000 env steps")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def algo_entry(text: str) -> str:
    """An entry of ``--algos``: an algorithm's name, or ``name@label`` for a further run of it."""
    name, _, _ = text.partition("@")
    if name not in ALGORITHMS:
        raise argparse.ArgumentTypeError(f"{name!r} is not one of {sorted(ALGORITHMS)}")
    return text


def run_label(row: dict[str, Any]) -> str:
    """A row's algorithm, with its ``variant`` where it has one (``SIMADDPG@amortized``)."""
    return f"{row['algo']}@{row['variant']}" if "variant" in row else row["algo"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=["sb3_scic/PredatorPrey3-v0", "sb3_scic/PredatorPrey5-v0"])
    parser.add_argument("--algos", nargs="+", default=["maddpg", "scic_maddpg"], type=algo_entry,
                        help=f"runs, each an algorithm of {sorted(ALGORITHMS)} or name@label: a further run of it")
    parser.add_argument("--protocol", choices=PROTOCOLS, default="paper",
                        help="paper: one update per 25-step episode; pmic: the pmic_protocol grid's runs")
    parser.add_argument("--steps", type=int, default=None,
                        help="timed env steps (default 1000, 40 updates at the paper's schedule; 10,000 in PMIC's)")
    parser.add_argument("--burn-in", type=int, default=None,
                        help="untimed training steps before timing (default 250; 10,000 in PMIC's protocol)")
    parser.add_argument("--learning-starts", type=int, default=1_024, help="random steps that fill the buffer first")
    parser.add_argument("--max-validation-updates", type=int, default=1000,
                        help="SCIC: at most this many untimed updates waiting for its amortised network's validation")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--hyperparams", type=json.loads, default={}, help="JSON dict applied to every run")
    parser.add_argument("--algo-hyperparams", type=json.loads, default={},
                        help="JSON dict: entry of --algos -> its own hyperparameters, over --hyperparams")
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help="path stem of the JSON and PNG (default results/train_throughput, with _pmic_protocol "
                             "for --protocol pmic)")
    parser.add_argument("--profile", action="store_true",
                        help="profile the timed window of every method but MADDPG (cProfile) and write only "
                             "<out>_profile_<task>.txt (SCIC-MADDPG) or <out>_profile_<algo>[_<variant>]_<task>.txt: "
                             "the profiler slows what it measures, so the timings are not written")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    if args.out is None:
        args.out = RESULTS / ("train_throughput" if args.protocol == "paper" else "train_throughput_pmic_protocol")
    if args.steps is None:
        args.steps = 1_000 if args.protocol == "paper" else 10_000
    if args.burn_in is None:
        args.burn_in = 250 if args.protocol == "paper" else 10_000
    if args.protocol == "paper":
        # The paper's schedule: one update of batch 1024 per 25-step episode.
        schedule: dict[str, Any] = {"train_freq": (1, "episode"), "gradient_steps": 1, "batch_size": 1024,
                                    "learning_starts": args.learning_starts}
        algo_specific = {"scic_maddpg": {"bonus_warmup_updates": 250}}
    else:
        # The zoo configs set the schedule; --learning-starts is theirs (1024, as the release's).
        schedule = {}
        algo_specific = {"scic_maddpg": PMIC_PROTOCOL_SCIC_WARMUP}

    unknown = sorted(set(args.algo_hyperparams) - set(args.algos))
    if unknown:
        parser.error(f"--algo-hyperparams names {unknown}, which are not entries of --algos {args.algos}")

    rows = []
    for env_id in args.envs:
        raw = raw_env_steps_per_s(env_id)
        for entry in args.algos:
            name, _, variant = entry.partition("@")
            hyperparams = {**schedule, **algo_specific.get(name, {}), **args.hyperparams,
                           **args.algo_hyperparams.get(entry, {})}
            profile_path = None
            if args.profile and name != "maddpg":
                # SCIC's tables keep their short name; any other method's carry its algo and variant.
                label = "" if entry == "scic_maddpg" else f"{entry.replace('@', '_')}_"
                profile_path = args.out.parent / f"{args.out.name}_profile_{label}{env_id.split('/')[-1]}.txt"
            with tempfile.TemporaryDirectory() as folder:
                model, env = build_model(name, env_id, args.protocol, hyperparams, 0, pathlib.Path(folder))
                row = measure(model, env, env_id, args.steps, burn_in=args.burn_in,
                              max_validation_updates=args.max_validation_updates, profile_path=profile_path)
            if variant:
                row["variant"] = variant
            row["burn_in_steps"] = args.burn_in
            row["wrapped_env_alone_steps_per_s"] = raw
            rows.append(row)
            print(
                f"{run_label(row):>10} {env_id:<26} "
                f"{row['env_steps_per_s']:8.0f} env steps/s ({row['env_steps_per_cpu_s']:.0f} per CPU s) "
                f"{row['gradient_steps_per_s']:7.2f} grad steps/s "
                f"env {row['env_fraction']:.0%} train {row['train_fraction']:.0%} other {row['other_fraction']:.0%} "
                f"({row['train_ms_per_gradient_step']:.1f} ms/update)"
                + (f", amortised bonus in {row['amortized_share']:.0%} of updates" if "amortized_share" in row else ""),
                flush=True,
            )
        same_env = {run_label(r): r for r in rows if r["env"] == env_id}
        if "MADDPG" in same_env:
            for algo, row in same_env.items():
                if algo != "MADDPG":
                    ratio = same_env["MADDPG"]["env_steps_per_s"] / row["env_steps_per_s"]
                    row["wall_time_ratio_to_maddpg"] = ratio
                    print(f"{algo} / MADDPG wall time per env step on {env_id}: {ratio:.2f}x", flush=True)
    result = {
        "machine": {"processor": platform.processor() or platform.machine(), "torch_threads": args.threads,
                    "torch": th.__version__, "note": "shared 2-core machine: absolute rates are noisy, ratios are "
                    "measured side by side in one process"},
        "protocol": args.protocol,
        "schedule": ({**schedule, "train_freq": "1 episode"} if args.protocol == "paper" else
                     {"config": "zoo_configs/<algo>_pmic_protocol.yml"}) | {"steps": args.steps, "burn_in": args.burn_in},
        "rows": rows,
    }
    if args.profile:
        return  # profiled timings would overwrite the real ones
    atomic_write_text(args.out.with_suffix(".json"), json.dumps(result, indent=2))
    title = ("one update of batch 1024 per 25-step episode" if args.protocol == "paper" else
             "PMIC's release protocol: one update of batch 1024 per 100 env steps")
    plot(rows, args.out.with_suffix(".png"), f"{title} (1 CPU thread)")


if __name__ == "__main__":
    main()
