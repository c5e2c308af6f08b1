"""How closely SCIC's bonus follows the full Monte-Carlo influence of the current estimator, during training.

A SCIC-MADDPG run on a task keeps, at chosen updates, the sampled batch, the bonus the hook returned and a
copy of the estimator. Afterwards each copy scores its batch ``--evaluations`` times with the full
Monte-Carlo estimate (``estimator.influence``, K = 64 uniform candidates); reported per update: the mean
correlation between two of those evaluations (the yardstick), the mean correlation of the bonus with them,
the ratio of the means, and how the bonus was scored (the amortised network or the exact fallback). The
contract tested in ``tests/test_scic.py``: correlation at least the yardstick minus 0.1, mean within 20 %.

Example::

    python -m benchmarks.scic_freshness --estimator mine --scoring amortized --record 300 600 900
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time
from typing import Any

import numpy as np
import torch as th

import sb3_scic
from sb3_scic import MADDPG
from sb3_scic.common.atomic_files import atomic_write_text
from sb3_scic.maddpg.buffers import MultiAgentReplayBufferSamples
from sb3_scic.scic import SCICConfig, SCICIntrinsicReward

RESULTS = pathlib.Path(__file__).parent / "results"


class RecordingHook(SCICIntrinsicReward):
    """SCIC's hook that keeps the batch, the bonus, the scoring and the estimator's state at chosen updates."""

    def __init__(self, config: SCICConfig, record_at: set[int]) -> None:
        super().__init__(config)
        self.record_at = record_at
        self.records: dict[int, dict[str, Any]] = {}

    def reward_bonus(self, replay_data: MultiAgentReplayBufferSamples, model: MADDPG) -> th.Tensor | None:
        bonus = super().reward_bonus(replay_data, model)
        if self.n_estimator_updates in self.record_at and bonus is not None:
            assert self.estimator is not None
            self.records[self.n_estimator_updates] = {
                "observations": replay_data.observations.clone(),
                "bonus": bonus.clone(),
                "scoring": self.last_scoring,
                "state": {k: v.clone() for k, v in self.estimator.state_dict().items()},
            }
        return bonus


def correlation(a: th.Tensor, b: th.Tensor) -> float:
    return float(np.corrcoef(a.flatten().cpu().numpy(), b.flatten().cpu().numpy())[0, 1])


def plot(rows: list[dict[str, Any]], title: str, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.5))
    updates = np.arange(len(rows))
    labels = [f"{row['update']}\n{row['scored_by']}" for row in rows]
    left.bar(updates - 0.2, [row["between_evaluations_correlation"] for row in rows], 0.4, label="two evaluations")
    left.bar(updates + 0.2, [row["bonus_correlation"] for row in rows], 0.4, label="bonus vs evaluations")
    left.set_ylabel("correlation (batch x agents)")
    right.bar(updates, [row["mean_ratio"] for row in rows], 0.5, color="tab:gray")
    right.axhspan(0.8, 1.2, color="tab:green", alpha=0.15, label="contract: within 20 %")
    right.set_ylabel("mean bonus / mean evaluation")
    for ax in (left, right):
        ax.set_xticks(updates, labels)
        ax.set_xlabel("estimator update")
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="sb3_scic/PredatorPrey3-v0", choices=sb3_scic.ENV_IDS)
    parser.add_argument("--estimator", default="mine", choices=["mine", "gaussian_kl"])
    parser.add_argument("--scoring", default="amortized", choices=["amortized", "exact"])
    parser.add_argument("--record", type=int, nargs="+", default=[300, 600, 900], help="estimator updates to check")
    parser.add_argument("--warmup", type=int, default=300, help="bonus_warmup_updates (the first check at the earliest)")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--train-freq", type=int, default=5, help="env steps per update (shortens the run)")
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--evaluations", type=int, default=4, help="independent Monte-Carlo evaluations per check")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--amortized-kwargs", type=json.loads, default=None,
                        help="JSON of further AmortizedInfluence arguments (SCICConfig.amortized_kwargs)")
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS / "scic_freshness")
    args = parser.parse_args()
    th.set_num_threads(1)

    config = SCICConfig(alpha=0.5, mi_estimator=args.estimator, bonus_warmup_updates=args.warmup, scoring=args.scoring,
                        amortized_kwargs=args.amortized_kwargs)
    hook = RecordingHook(config, set(args.record))
    model = MADDPG("MlpPolicy", args.env, intrinsic_reward=hook, learning_starts=args.learning_starts,
                   batch_size=args.batch_size, train_freq=args.train_freq, seed=args.seed)
    start = time.perf_counter()
    model.learn(args.learning_starts + args.train_freq * max(args.record))
    wall = time.perf_counter() - start
    estimator = hook.estimator
    assert estimator is not None
    rows = []
    for update in sorted(hook.records):
        record = hook.records[update]
        estimator.load_state_dict(record["state"])
        references = [
            config.alpha * estimator.influence(record["observations"]).sum(dim=2) for _ in range(args.evaluations)
        ]
        between = np.mean([correlation(a, b) for k, a in enumerate(references) for b in references[k + 1 :]])
        with_bonus = np.mean([correlation(record["bonus"], reference) for reference in references])
        reference_mean = float(th.stack(references).mean())
        row = {
            "update": update,
            "scored_by": record["scoring"],
            "between_evaluations_correlation": float(between),
            "bonus_correlation": float(with_bonus),
            "bonus_mean": float(record["bonus"].mean()),
            "evaluation_mean": reference_mean,
            "mean_ratio": float(record["bonus"].mean()) / reference_mean,
        }
        rows.append(row)
        print(f"update {update} ({row['scored_by']}): correlation {with_bonus:.3f} vs {between:.3f} between "
              f"evaluations, mean ratio {row['mean_ratio']:.3f}", flush=True)
    name = f"{args.env.split('/')[-1]}_{args.estimator}_{args.scoring}"
    result = {"command_args": {k: str(v) for k, v in vars(args).items()}, "train_wall_s": wall, "rows": rows}
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / f"{name}.json", json.dumps(result, indent=2))
    plot(rows, f"SCIC bonus vs fresh Monte-Carlo CI: {name}", args.out / f"{name}.png")


if __name__ == "__main__":
    main()
