"""How large SCIC's bonus is next to the extrinsic reward at a given alpha, over training.

The paper's alpha sweep needs the bonus to be a sizeable share of the reward. This benchmark trains SCIC-MADDPG
with the zoo config (``python -m sb3_scic.train``, logged every ``--log-interval`` episodes), reads the logged
``scic/bonus_per_step``, ``scic/extrinsic_per_step``, ``scic/bonus_to_extrinsic`` and the CI inside / outside the
view radius from its output, and writes them as a CSV and a plot, with the alpha at which the bonus would be a
target share of the extrinsic reward (the bonus is linear in alpha for a fixed estimator and batch).

    python -m benchmarks.bonus_share --env sb3_scic/PredatorPrey3-v0 -n 200000 --alpha 0.01
    python -m benchmarks.bonus_share --from-log train.log --alpha 0.01     # a log of the same training command
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from sb3_scic.experiments.run import write_csv

COLUMNS = (
    "total_timesteps",
    "bonus_per_step",
    "extrinsic_per_step",
    "bonus_to_extrinsic",
    "ci_inside_view",
    "ci_outside_view",
)
OUT = Path("benchmarks/results/bonus_share")
_ROW = re.compile(r"^\|\s+([\w/]+)\s+\|\s+([-+0-9.eE]+)\s+\|$")


def parse_log(text: str) -> list[dict[str, float]]:
    """The logged rows (SB3's stdout tables) that carry the bonus accounting."""
    rows, current = [], {}
    for line in text.splitlines():
        match = _ROW.match(line.strip())
        if match is None:
            continue
        key, value = match.group(1).split("/")[-1], float(match.group(2))
        current[key] = value
        if key == "total_timesteps":
            if "bonus_to_extrinsic" in current:
                rows.append({column: current.get(column, float("nan")) for column in COLUMNS})
            current = {}
    return rows


def summary(rows: list[dict[str, float]], alpha: float, last_steps: int, targets: tuple[float, ...]) -> dict[str, object]:
    """Mean share over the last ``last_steps`` env steps and the alpha for each target share."""
    end = max(row["total_timesteps"] for row in rows)
    window = [row for row in rows if row["total_timesteps"] > end - last_steps]
    share = float(np.nanmean([row["bonus_to_extrinsic"] for row in window]))
    return {
        "alpha": alpha,
        "window_env_steps": [end - last_steps, end],
        "logged_rows": len(window),
        "mean_bonus_to_extrinsic": share,
        "mean_bonus_per_step": float(np.nanmean([row["bonus_per_step"] for row in window])),
        "mean_extrinsic_per_step": float(np.nanmean([row["extrinsic_per_step"] for row in window])),
        "mean_ci_inside_view": float(np.nanmean([row["ci_inside_view"] for row in window])),
        "mean_ci_outside_view": float(np.nanmean([row["ci_outside_view"] for row in window])),
        "alpha_for_share": {f"{target:g}": alpha * target / share for target in targets},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="sb3_scic/PredatorPrey3-v0")
    parser.add_argument("-n", "--n-timesteps", type=int, default=200_000)
    parser.add_argument("--alpha", type=float, default=0.01)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--from-log", type=Path, default=None, help="parse a saved log of the training command instead")
    parser.add_argument("--last-steps", type=int, default=50_000, help="env steps averaged for the summary")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    command = [
        sys.executable, "-m", "sb3_scic.train", "--algo", "scic_maddpg", "--env", args.env, "-n", str(args.n_timesteps),
        "-conf", "zoo_configs/scic_maddpg.yml", "--seed", str(args.seed), "--log-interval", "40", "--eval-freq", "-1",
        "-f", str(args.out / "logs"), "--hyperparams", f"alpha:{args.alpha}",
    ]  # fmt: skip
    if args.from_log is None:
        text = subprocess.run(command, capture_output=True, text=True, check=True).stdout
    else:
        text = args.from_log.read_text()
    rows = parse_log(text)
    if not rows:
        raise SystemExit("no logged bonus accounting found (did the bonus start?)")
    name = f"{args.env.split('/')[-1].removesuffix('-v0')}_alpha{args.alpha:g}_seed{args.seed}"
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(args.out / f"{name}.csv", COLUMNS, rows)
    result = {"command": " ".join(command[1:]), "machine": "2-core x86_64 CPU, 1 torch thread", **summary(
        rows, args.alpha, args.last_steps, (0.05, 0.1, 0.2))}  # fmt: skip
    (args.out / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
    _plot(rows, args.out / f"{name}.png", name)
    print(json.dumps(result, indent=2))
    return 0


def _plot(rows: list[dict[str, float]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [row["total_timesteps"] for row in rows]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, [row["bonus_to_extrinsic"] for row in rows], lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("env steps")
    ax.set_ylabel("bonus / |extrinsic reward| per step")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
