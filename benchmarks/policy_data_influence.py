"""Where the estimator puts the influence on a trained policy's own data, per estimator.

The heat maps of ``sb3_scic.scic.influence_map`` show the CI of a SCIC model's own, online-trained estimator.
This benchmark separates the two parts of that estimator: it collects ``--transitions`` transitions with a
trained model's policy plus Gaussian exploration noise (std ``--noise``, as in training), trains fresh
estimators on them (``--steps`` updates of ``--batch-size``, the defaults of
``sb3_scic.scic.offline.train_estimator``), and reports, on ``--test-states`` held-out states of the same
policy, the mean ``CI^{ij}`` where agent ``i`` is inside agent ``j``'s view radius and where it is outside,
for every ordered pair. Both estimators share the forward models' design, so a difference between them is
the MINE statistics networks' doing.

On a task without a view radius (``--env sb3_scic/Line3-v0``, whose true one-step CI is 0) every state counts
as "outside": the figure is the mean CI over all held-out states. The model may be of any algorithm
(``--algo``), since only its policy is used.

Examples (the model from the README's heat-map command; a MADDPG model of the influence grid on Line3)::

    python -m benchmarks.policy_data_influence MODEL.zip --estimators gaussian_kl mine
    python -m benchmarks.policy_data_influence LINE3_MADDPG.zip --algo maddpg --env sb3_scic/Line3-v0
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
from sb3_scic.scic.offline import collect_transitions, predator_view_mask, train_estimator, view_split

#: The task whose observations :func:`~sb3_scic.scic.offline.predator_view_mask` reads the view radius from.
VIEW_TASK = "sb3_scic/PredatorPrey3-v0"
RESULTS_DIR = pathlib.Path(__file__).resolve().parent / "results" / "spurious_influence"


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["estimators"])
    fig, axes = plt.subplots(1, len(names), figsize=(4.5 * len(names), 3.5), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        pairs = {key: p for key, p in result["estimators"][name]["pairs"].items() if p["inside"] is not None}
        x = np.arange(len(pairs))
        if pairs:
            ax.bar(x - 0.2, [p["inside"] for p in pairs.values()], 0.4, label="inside j's view")
            ax.bar(x + 0.2, [p["outside"] for p in pairs.values()], 0.4, label="outside")
        else:  # no view radius: one bar per pair, over every state
            pairs = result["estimators"][name]["pairs"]
            x = np.arange(len(pairs))
            ax.bar(x, [p["outside"] for p in pairs.values()], 0.4, label="all states")
        ax.set_xticks(x, list(pairs))
        ax.set_xlabel("pair i->j")
        ax.set_ylabel("mean CI (nats)")
        ax.set_title(name)
        ax.legend(fontsize=8)
    fig.suptitle(f"{result['env'].split('/')[-1]}, a trained policy's own data")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", type=pathlib.Path, help="a model .zip trained on --env")
    parser.add_argument("--algo", default="scic_maddpg", choices=sorted(ALGORITHMS), help="the model's algorithm")
    parser.add_argument("--env", default=VIEW_TASK, help="the task (default: PredatorPrey3)")
    parser.add_argument("--estimators", nargs="+", default=["gaussian_kl", "mine"], choices=["gaussian_kl", "mine"])
    parser.add_argument("--transitions", type=int, default=20_000)
    parser.add_argument("--test-states", type=int, default=2000)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--noise", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help="the JSON file (default: policy_data.json, or policy_data_<task>.json for another task)")
    args = parser.parse_args()
    if args.out is None:
        task = args.env.split("/")[-1].removesuffix("-v0")
        args.out = RESULTS_DIR / ("policy_data.json" if args.env == VIEW_TASK else f"policy_data_{task}.json")
    th.set_num_threads(1)

    model = ALGORITHMS[args.algo].load(args.model, device="cpu")
    train_data = collect_transitions(args.env, args.transitions, args.seed, model, args.noise)
    test_obs = collect_transitions(args.env, args.test_states, args.seed + 1000, model, args.noise)[0]
    if args.env == VIEW_TASK:
        inside = predator_view_mask(test_obs)
    else:
        n_agents = test_obs.shape[1]
        inside = th.zeros(test_obs.shape[0], n_agents, n_agents, dtype=th.bool)
    result: dict[str, Any] = {
        "model": args.model.name,
        "env": args.env,
        "config": {k: v for k, v in vars(args).items() if k not in ("model", "out")},
        "estimators": {},
    }
    for name in args.estimators:
        estimator = train_estimator(name, train_data, args.steps, args.batch_size, args.seed)
        entry = view_split(estimator.influence(test_obs), inside)
        result["estimators"][name] = entry
        if not inside.any():
            print(f"{name}: mean CI {entry['mean_ci_outside_view']:.5f} nats over all held-out states", flush=True)
            continue
        print(f"{name}: inside {entry['mean_ci_inside_view']:.4f} vs outside {entry['mean_ci_outside_view']:.4f} nats, "
              f"{entry['pairs_larger_inside']} of {len(entry['pairs'])} pairs larger inside", flush=True)
    result["config"] = {k: str(v) for k, v in result["config"].items()}
    atomic_write_text(args.out, json.dumps(result, indent=2))
    plot(result, args.out.with_suffix(".png"))


if __name__ == "__main__":
    main()
