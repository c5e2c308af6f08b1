"""
Behaviour-policy confounding: what mixing the transitions of two behaviour policies does to ``CI^{ij}``.

A replay buffer holds the transitions of every policy the agents have had. Which policy acted is a common
cause of agent ``i``'s action and of agent ``j``'s next observation (through ``j``'s own action), and the
observation ``s^i`` alone does not say which it was. A forward model ``p(s^j' | s^i, a^i)`` fitted to the
mixture therefore reads the policy's signature in ``a^i`` as influence, wherever ``i`` is. The estimator's
``context_dim`` (SCIC's ``behaviour_context``) gives the forward models each transition's age as an input
while they are fitted and scores influence at age 0, the newest policy.

PredatorPrey3 transitions are collected with two behaviour policies: the newest (a trained SCIC model's
policy plus Gaussian exploration noise of std ``--noise``, age 0) and an older one (another model, for
example an earlier checkpoint of the same run, or ``random`` uniform actions; age 1). Fresh estimators are
trained for ``--steps`` updates of batch 256 on: the newest policy's transitions alone (the reference), the
mixture without the age, and the mixture with it; each is scored on held-out states of the newest policy
(at age 0). Reported per estimator and run: the mean ``CI^{ij}`` inside and outside agent ``j``'s view
radius, per ordered pair (``sb3_scic.scic.offline.view_split``). Results go to
``benchmarks/results/behaviour_context.{json,png}``.

Example::

    python -m benchmarks.behaviour_context NEWEST.zip --older EARLIER.zip --estimators gaussian_kl mine
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any

import numpy as np
import torch as th

from sb3_scic.common.atomic_files import atomic_write_text
from sb3_scic.scic import SCICMADDPG
from sb3_scic.scic.offline import collect_transitions, predator_view_mask, train_estimator, view_split

PREDATOR_PREY = "sb3_scic/PredatorPrey3-v0"

RESULTS = pathlib.Path(__file__).resolve().parent / "results"
Transitions = tuple[th.Tensor, th.Tensor, th.Tensor]


def collect_behaviour(policy: str | pathlib.Path, n_transitions: int, seed: int, noise: float) -> Transitions:
    """
    PredatorPrey3 transitions of one behaviour policy.

    :param policy: ``"random"`` (uniform actions) or the path of a SCICMADDPG ``.zip`` (its greedy policy plus
        clipped Gaussian noise)
    :param n_transitions: number of transitions
    :param seed: seed of the env and of the actions
    :param noise: standard deviation of a model's exploration noise
    :return: ``obs``, ``actions``, ``next_obs`` as float32 tensors
    """
    model = None if str(policy) == "random" else SCICMADDPG.load(policy, device="cpu")
    return collect_transitions(PREDATOR_PREY, n_transitions, seed, model, noise)


def mixed(newest: Transitions, older: Transitions) -> tuple[Transitions, th.Tensor]:
    """
    Two policies' transitions in one dataset, with each transition's age as a context.

    :param newest: the newest policy's transitions (age 0)
    :param older: an older policy's transitions (age 1)
    :return: the concatenated transitions and their ages ``(T, 1)``
    """
    data = tuple(th.cat([a, b]) for a, b in zip(newest, older, strict=True))
    age = th.cat([th.zeros(len(newest[0]), 1), th.ones(len(older[0]), 1)])
    return data, age  # type: ignore[return-value]


def run(
    estimator_name: str,
    newest: str | pathlib.Path,
    older: str | pathlib.Path,
    n_each: int,
    n_steps: int,
    test_states: int,
    seed: int,
    noise: float,
) -> dict[str, Any]:
    """
    The three runs (newest policy alone, the mixture without and with the age) for one estimator.

    :param estimator_name: ``"mine"`` or ``"gaussian_kl"``
    :param newest: the newest behaviour policy (see :func:`collect_behaviour`)
    :param older: the older behaviour policy
    :param n_each: transitions per behaviour policy
    :param n_steps: updates per estimator
    :param test_states: held-out states of the newest policy scored
    :param seed: seed of the data, the estimators and the batches
    :param noise: the models' exploration noise
    :return: per run, :func:`sb3_scic.scic.offline.view_split` of the held-out CI
    """
    newest_data = collect_behaviour(newest, n_each, seed, noise)
    older_data = collect_behaviour(older, n_each, seed + 1, noise)
    test_obs = collect_behaviour(newest, test_states, seed + 1000, noise)[0]
    inside = predator_view_mask(test_obs)
    data, age = mixed(newest_data, older_data)
    runs = {
        "newest_policy_only": train_estimator(estimator_name, newest_data, n_steps, 256, seed),
        "mixture_without_age": train_estimator(estimator_name, data, n_steps, 256, seed),
        "mixture_with_age": train_estimator(estimator_name, data, n_steps, 256, seed, context=age),
    }
    return {name: view_split(estimator.influence(test_obs), inside) for name, estimator in runs.items()}


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    """Bars of the mean CI inside and outside the view radius, per estimator and run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["estimators"])
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 3.6), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        runs = result["estimators"][name]
        x = np.arange(len(runs))
        ax.bar(x - 0.2, [r["mean_ci_inside_view"] for r in runs.values()], 0.4, label="i inside j's view")
        ax.bar(x + 0.2, [r["mean_ci_outside_view"] for r in runs.values()], 0.4, label="outside")
        ax.set_xticks(x, [key.replace("_", "\n") for key in runs], fontsize=8)
        ax.set_ylabel("mean CI on the newest policy's states (nats)")
        ax.set_title(name)
        ax.legend(fontsize=8)
    fig.suptitle(f"PredatorPrey3: {result['config']['newest']} (newest) and {result['config']['older']} (older)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("newest", type=pathlib.Path, help="SCICMADDPG .zip whose policy is the newest behaviour")
    parser.add_argument("--older", default="random", help="an older SCICMADDPG .zip, or 'random' (uniform actions)")
    parser.add_argument("--estimators", nargs="+", default=["gaussian_kl", "mine"], choices=["gaussian_kl", "mine"])
    parser.add_argument("--transitions", type=int, default=10_000, help="transitions per behaviour policy")
    parser.add_argument("--steps", type=int, default=2000, help="updates per estimator")
    parser.add_argument("--test-states", type=int, default=2000)
    parser.add_argument("--noise", type=float, default=0.1, help="the models' exploration noise (MADDPG's default)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS / "behaviour_context.json")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    config = {k: str(v) for k, v in vars(args).items() if k != "out"}
    config.update(newest=args.newest.name, older=pathlib.Path(args.older).name)
    result: dict[str, Any] = {"config": config, "estimators": {}}
    for name in args.estimators:
        result["estimators"][name] = run(
            name, args.newest, args.older, args.transitions, args.steps, args.test_states, args.seed, args.noise
        )
        for run_name, split in result["estimators"][name].items():
            print(
                f"{name:11s} {run_name:20s} inside {split['mean_ci_inside_view']:.4f} outside "
                f"{split['mean_ci_outside_view']:.4f} nats, {split['pairs_larger_inside']}/6 pairs larger inside",
                flush=True,
            )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=2))
    plot(result, args.out.with_suffix(".png"))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
