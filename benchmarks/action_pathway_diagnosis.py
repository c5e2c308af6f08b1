"""What the forward models' action pathway has learned on trained policies' data: an effect, or the policy?

On a policy's data the recorded action is ``pi(s^i) + noise``. Held-out validation compares the recorded
actions' likelihood with that of shuffled actions, which come from other states and so lack ``pi(s^i)``: a model
that reads ``pi(s^i)``, a summary of ``s^i``, off its action input passes that comparison although the action
moves nothing. Another draw of the behaviour distribution at the same state, ``pi(s^i)`` plus fresh noise of the
same std, keeps the summary: only an effect of the noise part of the action on ``s^j_{t+1}`` makes the recorded
action predict better than it.

For every model this collects ``--transitions`` transitions of its policy plus Gaussian noise (std ``--noise``,
as in training), fits an estimator's forward models on them as :func:`sb3_scic.scic.offline.train_estimator`
does (``gaussian_kl``: the validation concerns the forward models only, which MINE shares), with the held-out
validation against shuffled actions (this project's ``faithful`` default), and then, on ``--test-transitions``
fresh transitions of the same policy, reports per ordered pair ``i->j`` the mean held-out NLL gain (nats) of the
recorded action over a shuffled one and over a same-state draw, with its standard error. On PredatorPrey3 the
gains are also split by whether agent ``i`` is inside agent ``j``'s view radius.

Example (five MADDPG models trained by ``python -m sb3_scic.train --algo maddpg --env sb3_scic/Line3-v0``)::

    python -m benchmarks.action_pathway_diagnosis Line3_seed*.zip --env sb3_scic/Line3-v0
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
from typing import Any

import numpy as np
import torch as th

from sb3_scic.algorithms import ALGORITHMS
from sb3_scic.common.atomic_files import atomic_write_text
from sb3_scic.influence import CausalInfluenceEstimator
from sb3_scic.influence.forward_model import ordered_pairs
from sb3_scic.scic.offline import collect_transitions_with_behaviour, predator_view_mask, train_estimator

VIEW_TASK = "sb3_scic/PredatorPrey3-v0"
RESULTS_DIR = pathlib.Path(__file__).resolve().parent / "results" / "spurious_influence"


def summary(gain: th.Tensor) -> dict[str, float] | None:
    """:param gain: per-transition gains. :return: their mean and standard error (``None`` if fewer than 2)."""
    if gain.numel() < 2:
        return None
    return {"mean": gain.mean().item(), "se": gain.std().item() / math.sqrt(gain.numel()), "n": gain.numel()}


@th.no_grad()
def heldout_gains(
    estimator: CausalInfluenceEstimator,
    data: tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor],
    noise: float,
    seed: int,
    inside: th.Tensor | None,
) -> dict[str, dict[str, Any]]:
    """
    Per ordered pair, the NLL gain of the recorded actions over shuffled ones and over same-state draws.

    :param estimator: a trained estimator (its forward models are scored)
    :param data: test ``obs``, ``actions``, ``next_obs`` and ``behaviour`` (the policy's greedy actions)
    :param noise: std of the policy's Gaussian exploration noise, for the same-state draws
    :param seed: seed of the shuffle and of the draws
    :param inside: :func:`predator_view_mask` of the test states, or ``None`` without a view radius
    :return: ``{"i->j": {"shuffled": ..., "same_state": ..., and on a view task the same "inside"/"outside"}}``
    """
    obs, actions, next_obs, behaviour = data
    generator = th.Generator().manual_seed(seed)
    shuffled = actions[th.randperm(len(actions), generator=generator)]
    same_state = (behaviour + noise * th.randn(behaviour.shape, generator=generator)).clamp(-1.0, 1.0)
    model = estimator.forward_model
    recorded_nll = model.transition_negative_log_likelihood(obs, actions, next_obs)
    gains = {
        "shuffled": model.transition_negative_log_likelihood(obs, shuffled, next_obs) - recorded_nll,
        "same_state": model.transition_negative_log_likelihood(obs, same_state, next_obs) - recorded_nll,
    }
    result: dict[str, dict[str, Any]] = {}
    for pair, (i, j) in enumerate(zip(*ordered_pairs(obs.shape[1]), strict=True)):
        entry: dict[str, Any] = {name: summary(gain[pair]) for name, gain in gains.items()}
        if inside is not None:
            for where, mask in (("inside", inside[:, i, j]), ("outside", ~inside[:, i, j])):
                entry[where] = {name: summary(gain[pair][mask]) for name, gain in gains.items()}
        result[f"{i}->{j}"] = entry
    return result


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pairs = list(result["models"][0]["pairs"])
    fig, ax = plt.subplots(figsize=(1.2 * len(pairs) + 3, 3.5))
    x = np.arange(len(pairs))
    for offset, name in ((-0.2, "shuffled"), (0.2, "same_state")):
        values = np.array([[model["pairs"][p][name]["mean"] for p in pairs] for model in result["models"]])
        ax.bar(x + offset, values.mean(axis=0), 0.4, label=f"recorded vs {name.replace('_', '-')}")
        for row in values:  # one dot per model
            ax.scatter(x + offset, row, color="black", s=6, zorder=3)
    ax.axhline(0.0, color="gray", lw=0.8)
    ax.set_xticks(x, pairs)
    ax.set_xlabel("pair i->j")
    ax.set_ylabel("held-out NLL gain (nats)")
    ax.set_title(f"{result['env'].split('/')[-1]}: {len(result['models'])} trained MADDPG policies' data")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", type=pathlib.Path, nargs="+", help="model .zip files trained on --env")
    parser.add_argument("--algo", default="maddpg", choices=sorted(ALGORITHMS), help="the models' algorithm")
    parser.add_argument("--env", default=VIEW_TASK)
    parser.add_argument("--transitions", type=int, default=20_000)
    parser.add_argument("--test-transitions", type=int, default=5000)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--noise", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help="the JSON file (default: action_pathway_<task>.json)")
    args = parser.parse_args()
    task = args.env.split("/")[-1].removesuffix("-v0")
    out = args.out or RESULTS_DIR / f"action_pathway_{task}.json"
    th.set_num_threads(1)

    result: dict[str, Any] = {"env": args.env, "config": {k: str(v) for k, v in vars(args).items() if k != "models"},
                              "models": []}
    for path in args.models:
        model = ALGORITHMS[args.algo].load(path, device="cpu")
        train = collect_transitions_with_behaviour(args.env, args.transitions, args.seed, model, args.noise)
        test = collect_transitions_with_behaviour(args.env, args.test_transitions, args.seed + 1000, model, args.noise)
        estimator = train_estimator("gaussian_kl", train[:3], args.steps, args.batch_size, args.seed)
        inside = predator_view_mask(test[0]) if args.env == VIEW_TASK else None
        validation = estimator.action_validation
        entry = {
            "model": path.name,
            "action_weight_decay": None if validation is None else validation.action_weight_decay.tolist(),
            "pairs": heldout_gains(estimator, test, args.noise, args.seed, inside),
        }
        result["models"].append(entry)
        for pair, gains in entry["pairs"].items():
            print(f"{path.name} {pair}: recorded vs shuffled {gains['shuffled']['mean']:+.4f} "
                  f"(se {gains['shuffled']['se']:.4f}), vs same-state {gains['same_state']['mean']:+.4f} "
                  f"(se {gains['same_state']['se']:.4f}) nats", flush=True)
        atomic_write_text(out, json.dumps(result, indent=2))
    plot(result, out.with_suffix(".png"))


if __name__ == "__main__":
    main()
