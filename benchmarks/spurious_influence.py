"""
Spurious influence on the tasks' own data: how much ``CI^{ij}`` the estimator reports where the truth is zero.

Transitions are collected from ``sb3_scic/PredatorPrey3-v0`` and ``sb3_scic/Line3-v0`` with uniform actions in
``[-1, 1]`` (the joint env truncates every 25 steps; the transition into the truncated state is kept and the
next one starts from the reset). For every estimator, with its defaults and ``mine_batch_size`` as SCIC builds
it (``DEFAULT_MINE_BATCH_SIZE``), three estimators are trained for ``--steps`` updates of ``--batch-size`` transitions drawn
uniformly from ``--transitions`` transitions:

- PredatorPrey3 with the recorded actions;
- PredatorPrey3 with the actions replaced by independent uniform noise (true CI exactly 0);
- Line3 with the recorded actions (agents never observe each other: true one-step CI exactly 0).

Each is scored on ``--test-states`` held-out states of its task (another seed). Reported per estimator:
the mean off-diagonal CI of each run, the ratios noise / recorded and Line3 / PredatorPrey3, and on
PredatorPrey3 the mean ``CI^{ij}`` over states where agent ``i`` is inside agent ``j``'s view radius
(agent ``j``'s observation slot of agent ``i`` is non-zero) against states where it is outside. The
forward models' held-out negative log-likelihood with the recorded actions and with the actions
shuffled across transitions says whether their action dependence generalises (a shuffled NLL no
worse than the recorded one means the action input carries nothing they can use on new data).

Targets: noise / recorded <= 0.2, Line3 / PredatorPrey3 <= 0.2, inside > outside.

Example (the committed results: ``current`` is the default estimator, scored without a clip at zero;
``fixed_action_decay`` and ``fixed_action_decay_30`` the same with one fixed action decay for every pair (3
and 30) instead of the held-out validation of each pair's decay;
``action_weight_decay_3`` the fixed decay 3 with per-state estimates clipped at 0; ``baseline`` the
estimator without the forward models' action-input weight decay)::

    python -m benchmarks.spurious_influence --steps 2000 --label current
    python -m benchmarks.spurious_influence --steps 2000 --label fixed_action_decay \
        --estimator-kwargs '{"heldout_fraction": 0.0}'
    python -m benchmarks.spurious_influence --steps 2000 --label fixed_action_decay_30 \
        --estimator-kwargs '{"heldout_fraction": 0.0, "forward_model_weight_decay": 30.0}'
    python -m benchmarks.spurious_influence --steps 2000 --label action_weight_decay_3 --clip-at-zero \
        --estimator-kwargs '{"heldout_fraction": 0.0}'
    python -m benchmarks.spurious_influence --steps 2000 --label baseline --clip-at-zero \
        --estimator-kwargs '{"forward_model_weight_decay": 0.0, "heldout_fraction": 0.0}'
    python -m benchmarks.spurious_influence --steps 2000 --label plain_statistics_network \
        --estimator-kwargs '{"statistics_residual_features": false, "heldout_fraction": 0.0}'

(``action_weight_decay_3``, ``plain_statistics_network`` and ``baseline`` were run with 32 states per MINE
step, before the benchmark used SCIC's 16: add ``"mine_batch_size": 32`` to reproduce them exactly.)

Results of every ``--label`` are kept side by side in ``--out`` (JSON), with a bar plot beside it.
``--diagnose`` instead writes ``diagnosis.json`` beside it: Line3's spurious CI against the sample size,
the number of updates and the decay, with training and held-out NLLs, and MINE's per-state estimate on
noise actions with and without its clamp at zero (see :func:`diagnose`).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import time
from typing import Any

import numpy as np
import torch as th

import sb3_scic  # noqa: F401  (registers the env ids)
from sb3_scic.common.atomic_files import atomic_write_text
from sb3_scic.influence import CausalInfluenceEstimator
from sb3_scic.scic.bonus import DEFAULT_MINE_BATCH_SIZE
from sb3_scic.scic.offline import collect_transitions, off_diagonal_mean, predator_view_mask, train_estimator, view_split

PREDATOR_PREY = "sb3_scic/PredatorPrey3-v0"
LINE = "sb3_scic/Line3-v0"
RESULTS_DIR = pathlib.Path(__file__).resolve().parent / "results" / "spurious_influence"
@th.no_grad()
def heldout_nll(
    estimator: CausalInfluenceEstimator, data: tuple[th.Tensor, th.Tensor, th.Tensor], seed: int
) -> dict[str, float]:
    """
    Forward-model NLL (mean over pairs, summed over target dimensions) with recorded and shuffled actions.

    :param estimator: a trained estimator
    :param data: held-out ``obs``, ``actions``, ``next_obs``
    :param seed: seed of the shuffle
    :return: ``recorded``, ``shuffled`` and their difference ``shuffled_minus_recorded`` (nats): positive
        when the model's action dependence holds on data it was not fitted to
    """
    obs, actions, next_obs = data
    permutation = th.randperm(len(obs), generator=th.Generator().manual_seed(seed))
    recorded = estimator.forward_model.negative_log_likelihood(obs, actions, next_obs)[0].mean().item()
    shuffled = estimator.forward_model.negative_log_likelihood(obs, actions[permutation], next_obs)[0].mean().item()
    return {"recorded": recorded, "shuffled": shuffled, "shuffled_minus_recorded": shuffled - recorded}


def run_estimator(
    estimator_name: str,
    tasks: dict[str, dict[str, tuple[th.Tensor, th.Tensor, th.Tensor]]],
    n_steps: int,
    batch_size: int,
    seed: int,
    clip_at_zero: bool = True,
    **kwargs: Any,
) -> dict[str, Any]:
    """
    The three controls for one estimator.

    :param estimator_name: ``"mine"`` or ``"gaussian_kl"``
    :param tasks: per env id, ``"train"`` and ``"test"`` transitions
    :param n_steps: updates per estimator
    :param batch_size: transitions per update
    :param seed: seed of the estimators, the batch draws and the noise actions
    :param clip_at_zero: score with per-state estimates clipped at 0 (``influence``'s ``clip_at_zero``)
    :param kwargs: further ``CausalInfluenceEstimator`` arguments
    :return: the measured means, ratios and held-out NLLs
    """
    pp_train, pp_test = tasks[PREDATOR_PREY]["train"], tasks[PREDATOR_PREY]["test"]
    line_train, line_test = tasks[LINE]["train"], tasks[LINE]["test"]
    noise_generator = th.Generator().manual_seed(seed + 1)
    noise_actions = th.rand(pp_train[1].shape, generator=noise_generator) * 2 - 1
    noise_test_actions = th.rand(pp_test[1].shape, generator=noise_generator) * 2 - 1
    runs = {
        "pp_recorded": (pp_train, pp_test),
        "pp_noise": ((pp_train[0], noise_actions, pp_train[2]), (pp_test[0], noise_test_actions, pp_test[2])),
        "line_recorded": (line_train, line_test),
    }
    result: dict[str, Any] = {}
    for name, (train_data, test_data) in runs.items():
        start = time.perf_counter()
        estimator = train_estimator(estimator_name, train_data, n_steps, batch_size, seed, **kwargs)
        train_s = time.perf_counter() - start
        ci = estimator.influence(test_data[0], clip_at_zero=clip_at_zero)
        entry: dict[str, Any] = {
            "mean_ci": off_diagonal_mean(ci),
            "heldout_nll": heldout_nll(estimator, test_data, seed),
            "train_s": train_s,
        }
        if name.startswith("pp"):
            entry.update(view_split(ci, predator_view_mask(test_data[0])))
        result[name] = entry
        print(f"  {estimator_name:11s} {name:14s} mean CI {entry['mean_ci']:.4f} nats ({train_s:.0f} s)", flush=True)
    recorded = result["pp_recorded"]["mean_ci"]
    result["noise_over_recorded"] = result["pp_noise"]["mean_ci"] / recorded
    result["line_over_predator_prey"] = result["line_recorded"]["mean_ci"] / recorded
    result["inside_over_outside"] = result["pp_recorded"]["mean_ci_inside_view"] / max(
        result["pp_recorded"]["mean_ci_outside_view"], 1e-12
    )
    result["meets_targets"] = bool(
        result["noise_over_recorded"] <= 0.2
        and result["line_over_predator_prey"] <= 0.2
        and result["pp_recorded"]["mean_ci_inside_view"] > result["pp_recorded"]["mean_ci_outside_view"]
    )
    return result


def diagnose(seed: int, batch_size: int) -> dict[str, Any]:
    """
    Why the forward models invent influence: gaussian_kl on Line3 (true CI 0) without action-input decay.

    The spurious CI against the sample size and the number of updates, with the NLL on 2000 training
    transitions and on held-out ones (recorded and shuffled actions): overfitting shows as a spurious CI
    falling with the sample size and growing with the updates while the held-out NLL rises. Then the
    same at the default decay, and MINE's per-state estimate on PredatorPrey3 noise actions with and
    without the clamp at zero.

    :param seed: seed of the data, estimators and batch draws
    :param batch_size: transitions per update
    :return: one entry per configuration
    """
    test = collect_transitions(LINE, 2000, seed + 1000)
    rows = []
    data = {n: collect_transitions(LINE, n, seed) for n in (5000, 20_000, 80_000)}
    for n, steps, decay in (
        (5000, 2000, 0.0),
        (20_000, 250, 0.0),
        (20_000, 1000, 0.0),
        (20_000, 2000, 0.0),
        (20_000, 4000, 0.0),
        (80_000, 2000, 0.0),
        (20_000, 2000, 3.0),
        (80_000, 2000, 3.0),
    ):
        # Fixed decays: the sweep that chose the default base decay, without the held-out validation.
        estimator = train_estimator(
            "gaussian_kl", data[n], steps, batch_size, seed, forward_model_weight_decay=decay, heldout_fraction=0.0
        )
        train_nll = heldout_nll(estimator, tuple(x[:2000] for x in data[n]), seed)  # type: ignore[arg-type]
        rows.append(
            {
                "transitions": n,
                "steps": steps,
                "forward_model_weight_decay": decay,
                "line_mean_ci": off_diagonal_mean(estimator.influence(test[0])),
                "train_nll": train_nll,
                "heldout_nll": heldout_nll(estimator, test, seed),
            }
        )
        print(f"  Line3 n={n} steps={steps} decay={decay}: CI {rows[-1]['line_mean_ci']:.4f}", flush=True)
    pp_train, pp_test = collect_transitions(PREDATOR_PREY, 20_000, seed), collect_transitions(PREDATOR_PREY, 1000, seed + 1000)
    noise = th.rand(pp_train[1].shape, generator=th.Generator().manual_seed(seed + 1)) * 2 - 1
    mine = train_estimator("mine", (pp_train[0], noise, pp_train[2]), 2000, batch_size, seed)
    off_diagonal = ~th.eye(pp_test[0].shape[1], dtype=th.bool)
    # One draw of candidates and samples, read with and without the clamp.
    bound = mine.influence(pp_test[0])[:, off_diagonal]
    clamp = {"unclamped_mean": bound.mean().item(), "clamped_mean": bound.clamp(min=0.0).mean().item()}
    print(f"  MINE on PP3 noise actions: unclamped {clamp['unclamped_mean']:.2e}, clamped {clamp['clamped_mean']:.2e}")
    return {"line_gaussian_kl": rows, "mine_clamp_pp_noise": clamp}


def plot(results: dict[str, Any], path: pathlib.Path) -> None:
    """Bar plot of the two ratios per label and estimator, with the 20 % target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(results["runs"])
    estimators = sorted({name for label in labels for name in results["runs"][label]["estimators"]})
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    width = 0.8 / max(1, len(labels))
    for k, label in enumerate(labels):
        runs = results["runs"][label]["estimators"]
        x = np.arange(len(estimators)) + k * width
        for ax, key in zip(axes[:2], ("noise_over_recorded", "line_over_predator_prey"), strict=True):
            ax.bar(x, [runs.get(name, {}).get(key, np.nan) for name in estimators], width, label=label)
        inside = [runs.get(name, {}).get("pp_recorded", {}).get("mean_ci_inside_view", np.nan) for name in estimators]
        outside = [runs.get(name, {}).get("pp_recorded", {}).get("mean_ci_outside_view", np.nan) for name in estimators]
        axes[2].bar(x, inside, width, label=f"{label}: inside")
        axes[2].bar(x, outside, width * 0.5, label=f"{label}: outside", color="black", alpha=0.6)
    titles = ("PP3: CI with noise actions / recorded", "Line3 CI / PP3 CI", "PP3 mean CI (nats) inside / outside view")
    for ax, title in zip(axes, titles, strict=True):
        ax.set_xticks(np.arange(len(estimators)) + 0.4 - width / 2, estimators)
        ax.set_title(title, fontsize=9)
    for ax in axes[:2]:
        ax.axhline(0.2, color="red", linestyle="--", linewidth=1, label="target 0.2")
    axes[0].legend(fontsize=7)
    axes[2].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000, help="updates per estimator")
    parser.add_argument("--batch-size", type=int, default=256, help="transitions per update")
    parser.add_argument("--transitions", type=int, default=20_000, help="training transitions per task")
    parser.add_argument("--test-states", type=int, default=2000, help="held-out states per task")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--estimators", nargs="+", default=["mine", "gaussian_kl"], choices=["mine", "gaussian_kl"])
    parser.add_argument("--label", default="current", help="name of this configuration in the JSON")
    parser.add_argument("--estimator-kwargs", type=json.loads, default={}, help="JSON of further estimator arguments")
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS_DIR / "spurious_influence.json")
    parser.add_argument(
        "--clip-at-zero",
        action="store_true",
        help="score with influence(..., clip_at_zero=True), per-state estimates clipped at 0 (as before "
        "that became the default)",
    )
    parser.add_argument("--diagnose", action="store_true", help="run the diagnosis instead (writes diagnosis.json)")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    if args.diagnose:
        out = args.out.with_name("diagnosis.json")
        atomic_write_text(out, json.dumps(diagnose(args.seed, args.batch_size), indent=2))
        print(f"wrote {out}")
        return

    tasks = {
        env_id: {
            "train": collect_transitions(env_id, args.transitions, args.seed),
            "test": collect_transitions(env_id, args.test_states, args.seed + 1000),
        }
        for env_id in (PREDATOR_PREY, LINE)
    }
    estimators = {}
    for name in args.estimators:
        estimators[name] = run_estimator(
            name, tasks, args.steps, args.batch_size, args.seed, clip_at_zero=args.clip_at_zero, **args.estimator_kwargs
        )
        print(
            f"{name}: noise/recorded {estimators[name]['noise_over_recorded']:.3f}, "
            f"Line3/PP3 {estimators[name]['line_over_predator_prey']:.3f}, "
            f"inside {estimators[name]['pp_recorded']['mean_ci_inside_view']:.4f} vs "
            f"outside {estimators[name]['pp_recorded']['mean_ci_outside_view']:.4f}",
            flush=True,
        )

    args.out.parent.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = json.loads(args.out.read_text()) if args.out.exists() else {"runs": {}}
    results["runs"][args.label] = {
        "config": {
            "steps": args.steps,
            "batch_size": args.batch_size,
            "transitions": args.transitions,
            "test_states": args.test_states,
            "seed": args.seed,
            "clip_at_zero": args.clip_at_zero,
            "estimator_kwargs": {"mine_batch_size": DEFAULT_MINE_BATCH_SIZE, **args.estimator_kwargs},
        },
        "machine": {"platform": platform.platform(), "cpu_threads": 1, "note": "2-core CPU, shared with other runs"},
        "estimators": estimators,
    }
    atomic_write_text(args.out, json.dumps(results, indent=2))
    plot(results, args.out.with_suffix(".png"))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
