"""Where the estimator puts the influence on a trained policy's own data, per estimator.

The heat maps of ``sb3_scic.scic.influence_map`` show the CI of a SCIC model's own, online-trained estimator.
This benchmark separates the two parts of that estimator: it collects ``--transitions`` transitions with a
trained model's policy plus Gaussian exploration noise (std ``--noise``, as in training), trains fresh
estimators on them (``--steps`` updates of ``--batch-size``, the defaults of
``sb3_scic.scic.offline.train_estimator``), and reports, on ``--test-states`` held-out states of the same
policy, the mean ``CI^{ij}`` where agent ``i`` is inside agent ``j``'s view radius and where it is outside,
for every ordered pair. Both estimators share the forward models' design, so a difference between them is
the MINE statistics networks' doing. ``--reference same_state`` fits the forward models with the held-out
validation against same-state draws (``action_validation_reference``; the transitions' greedy actions are the
behaviour actions). Given several models, it reports each and the mean over them.

On a task without a view radius (``--env sb3_scic/Line3-v0``, whose true one-step CI is 0) every state counts
as "outside": the figure is the mean CI over all held-out states. The model may be of any algorithm
(``--algo``), since only its policy is used.

Examples (the model from the README's heat-map command; a MADDPG model of the influence grid on Line3)::

    python -m benchmarks.policy_data_influence MODEL.zip --estimators gaussian_kl mine
    python -m benchmarks.policy_data_influence LINE3_MADDPG.zip --algo maddpg --env sb3_scic/Line3-v0
    python -m benchmarks.policy_data_influence Line3_seed*.zip --algo maddpg --env sb3_scic/Line3-v0 --reference same_state
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any

import numpy as np
import torch as th

from sb3_scic.algorithms import ALGORITHMS
from sb3_scic.common.atomic_files import atomic_write_text
from sb3_scic.influence.action_validation import REFERENCES
from sb3_scic.scic.offline import collect_transitions_with_behaviour, predator_view_mask, train_estimator, view_split

#: The task whose observations :func:`~sb3_scic.scic.offline.predator_view_mask` reads the view radius from.
VIEW_TASK = "sb3_scic/PredatorPrey3-v0"
RESULTS_DIR = pathlib.Path(__file__).resolve().parent / "results" / "spurious_influence"


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    means = result["mean"]
    names = list(means)
    fig, axes = plt.subplots(1, len(names), figsize=(4.5 * len(names), 3.5), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        pairs = {key: p for key, p in means[name]["pairs"].items() if p["inside"] is not None}
        x = np.arange(len(pairs))
        if pairs:
            ax.bar(x - 0.2, [p["inside"] for p in pairs.values()], 0.4, label="inside j's view")
            ax.bar(x + 0.2, [p["outside"] for p in pairs.values()], 0.4, label="outside")
        else:  # no view radius: one bar per pair, over every state
            pairs = means[name]["pairs"]
            x = np.arange(len(pairs))
            ax.bar(x, [p["outside"] for p in pairs.values()], 0.4, label="all states")
        ax.set_xticks(x, list(pairs))
        ax.set_xlabel("pair i->j")
        ax.set_ylabel("mean CI (nats)")
        ax.set_title(name)
        ax.legend(fontsize=8)
    n_models = len(result["models"])
    data = "a trained policy's own data" if n_models == 1 else f"the mean over {n_models} trained policies' own data"
    fig.suptitle(f"{result['env'].split('/')[-1]}, {data}, {result['config']['reference']} validation")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def validation_options(args: argparse.Namespace) -> dict[str, float]:
    """The estimator keywords of the validation options given on the command line."""
    options = {"decay_validation_significance": args.significance, "max_forward_model_weight_decay": args.max_decay}
    return {key: value for key, value in options.items() if value is not None}


def influence_on_policy_data(path: pathlib.Path, args: argparse.Namespace) -> dict[str, Any]:
    """Train fresh estimators on one model's policy data and split their CI on held-out states by the view."""
    model = ALGORITHMS[args.algo].load(path, device="cpu")
    obs, actions, next_obs, behaviour = collect_transitions_with_behaviour(
        args.env, args.transitions, args.seed, model, args.noise
    )
    test_obs = collect_transitions_with_behaviour(args.env, args.test_states, args.seed + 1000, model, args.noise)[0]
    if args.env == VIEW_TASK:
        inside = predator_view_mask(test_obs)
    else:
        n_agents = test_obs.shape[1]
        inside = th.zeros(test_obs.shape[0], n_agents, n_agents, dtype=th.bool)
    result: dict[str, Any] = {"model": path.name, "estimators": {}}
    for name in args.estimators:
        estimator = train_estimator(
            name, (obs, actions, next_obs), args.steps, args.batch_size, args.seed,
            behaviour=behaviour, action_validation_reference=args.reference,
            **validation_options(args),
        )
        validation = estimator.action_validation
        entry = view_split(estimator.influence(test_obs), inside)
        entry["action_weight_decay"] = None if validation is None else validation.action_weight_decay.tolist()
        result["estimators"][name] = entry
        if not inside.any():
            print(f"{path.name} {name}: mean CI {entry['mean_ci_outside_view']:.5f} nats over all held-out states", flush=True)
            continue
        print(f"{path.name} {name}: inside {entry['mean_ci_inside_view']:.4f} vs outside "
              f"{entry['mean_ci_outside_view']:.4f} nats, {entry['pairs_larger_inside']} of {len(entry['pairs'])} pairs "
              "larger inside", flush=True)
    return result


def mean_over_models(models: list[dict[str, Any]]) -> dict[str, Any]:
    """Per estimator, the mean over models of the inside/outside CI, overall and per pair."""
    means: dict[str, Any] = {}
    for name in models[0]["estimators"]:
        entries = [m["estimators"][name] for m in models]
        pairs = {}
        for pair in entries[0]["pairs"]:
            inside = [e["pairs"][pair]["inside"] for e in entries if e["pairs"][pair]["inside"] is not None]
            pairs[pair] = {
                "inside": float(np.mean(inside)) if inside else None,
                "outside": float(np.mean([e["pairs"][pair]["outside"] for e in entries])),
            }
        inside_means = [e["mean_ci_inside_view"] for e in entries if not np.isnan(e["mean_ci_inside_view"])]
        means[name] = {
            "mean_ci_inside_view": float(np.mean(inside_means)) if inside_means else None,
            "mean_ci_outside_view": float(np.mean([e["mean_ci_outside_view"] for e in entries])),
            "pairs": pairs,
        }
    return means


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", type=pathlib.Path, nargs="+", help="model .zip files trained on --env")
    parser.add_argument("--algo", default="scic_maddpg", choices=sorted(ALGORITHMS), help="the models' algorithm")
    parser.add_argument("--env", default=VIEW_TASK, help="the task (default: PredatorPrey3)")
    parser.add_argument("--estimators", nargs="+", default=["gaussian_kl", "mine"], choices=["gaussian_kl", "mine"])
    parser.add_argument("--reference", default="shuffled", choices=list(REFERENCES),
                        help="the held-out validation's reference actions (action_validation_reference)")
    parser.add_argument("--significance", type=float, default=None,
                        help="standard errors a held-out gain must exceed (decay_validation_significance; default 1)")
    parser.add_argument("--max-decay", type=float, default=None,
                        help="largest action weight decay of the validation (max_forward_model_weight_decay; default 100)")
    parser.add_argument("--transitions", type=int, default=20_000)
    parser.add_argument("--test-states", type=int, default=2000)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--noise", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help="the JSON file (default: policy_data.json, or policy_data_<task>.json for another task, "
                        "with _same_state, _significance<value> and _max_decay<value> before .json for those options)")
    args = parser.parse_args()
    if args.out is None:
        task = args.env.split("/")[-1].removesuffix("-v0")
        stem = "policy_data" if args.env == VIEW_TASK else f"policy_data_{task}"
        suffix = "_same_state" if args.reference == "same_state" else ""
        suffix += "" if args.significance is None else f"_significance{args.significance:g}"
        suffix += "" if args.max_decay is None else f"_max_decay{args.max_decay:g}"
        args.out = RESULTS_DIR / (stem + suffix + ".json")
    th.set_num_threads(1)

    result: dict[str, Any] = {
        "env": args.env,
        "config": {k: str(v) for k, v in vars(args).items() if k not in ("models", "out")},
        "models": [],
    }
    for path in args.models:
        result["models"].append(influence_on_policy_data(path, args))
        result["mean"] = mean_over_models(result["models"])
        atomic_write_text(args.out, json.dumps(result, indent=2))
    plot(result, args.out.with_suffix(".png"))


if __name__ == "__main__":
    main()
