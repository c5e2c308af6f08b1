"""
What SCIC's bonus measures: ``CI^{ij}`` of a trained SCIC model as a heat map over agent j's position
relative to agent i, one panel per ordered pair ``(i, j)``.

Example::

    python -m sb3_scic.scic.influence_map model.zip --env sb3_scic/PredatorPrey3-v0 --out influence_maps/

The model's policy (with ``--random-actions``: uniform actions) drives the task for ``--steps`` steps;
every visited joint observation is scored by the model's estimator (the full Monte-Carlo estimate,
``model.intrinsic_reward.estimator.influence``), and each score ``CI^{ij}(s_t)`` is binned by
``p_j - p_i``, the two agents' world positions at ``t``. Writes ``<task>.png`` and ``<task>.json`` (the
binned means and counts, and the mean CI inside and outside the predators' view radius where the task
has one).
"""

from __future__ import annotations

import argparse
import json
import pathlib
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import sb3_scic  # noqa: F401  (registers the env ids)
from sb3_scic.scic.scic import SCICMADDPG


def collect_situations(
    model: SCICMADDPG,
    env_id: str,
    n_steps: int,
    seed: int = 0,
    random_actions: bool = False,
    noise_std: float = 0.1,
) -> tuple[np.ndarray, np.ndarray, float | None]:
    """
    Roll the task out and record each joint observation with the learning agents' world positions.

    :param model: the trained SCIC model (its policy acts unless ``random_actions``)
    :param env_id: the task
    :param n_steps: number of steps to record
    :param seed: seed of the env and of the action noise
    :param random_actions: act uniformly at random instead of with the policy
    :param noise_std: standard deviation of the Gaussian noise added to the policy's actions (more
        situations visited; MADDPG's exploration noise by default), drawn from ``seed``
    :return: observations ``(T, N, obs_dim)``, positions ``(T, N, 2)``, and the task's view radius (or None)
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be positive, got {n_steps}")
    env = gym.make(env_id)
    joint: Any = env.unwrapped
    if tuple(model.observation_space.shape or ()) != tuple(env.observation_space.shape or ()):
        raise ValueError(
            f"the model was trained on observations of shape {model.observation_space.shape}, "
            f"{env_id} has {env.observation_space.shape}"
        )
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    observations, positions = [], []
    for _ in range(n_steps):
        entities = {entity.name: entity for entity in joint.world.agents}
        positions.append(np.stack([entities[name].state.p_pos for name in joint.agent_ids]))
        observations.append(obs)
        if random_actions:
            action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
        else:
            action, _ = model.predict(obs, deterministic=True)
            action = np.clip(action + rng.normal(0.0, noise_std, action.shape), -1.0, 1.0).astype(np.float32)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    scenario = getattr(joint.parallel_env.unwrapped, "scenario", None)
    view_radius = getattr(scenario, "view_radius", None)
    env.close()
    return np.stack(observations).astype(np.float32), np.stack(positions), view_radius


def bin_by_relative_position(
    ci: np.ndarray, positions: np.ndarray, extent: float, bins: int
) -> tuple[np.ndarray, np.ndarray]:
    """
    Mean ``CI^{ij}`` per bin of ``p_j - p_i`` over ``[-extent, extent]^2``.

    :param ci: ``(T, N, N)`` influence
    :param positions: ``(T, N, 2)`` world positions
    :param extent: half-width of the square of relative positions
    :param bins: bins per axis
    :return: means ``(N, N, bins, bins)`` (NaN where a bin is empty; rows are y, columns x) and counts
    """
    n = ci.shape[1]
    edges = np.linspace(-extent, extent, bins + 1)
    sums = np.zeros((n, n, bins, bins))
    counts = np.zeros((n, n, bins, bins))
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            relative = positions[:, j] - positions[:, i]
            counts[i, j] = np.histogram2d(relative[:, 1], relative[:, 0], bins=[edges, edges])[0]
            sums[i, j] = np.histogram2d(relative[:, 1], relative[:, 0], bins=[edges, edges], weights=ci[:, i, j])[0]
    with np.errstate(invalid="ignore"):
        means = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    return means, counts


def plot_influence_map(
    means: np.ndarray, extent: float, title: str, path: pathlib.Path, view_radius: float | None = None
) -> None:
    """
    One heat-map panel per ordered pair ``(i, j)``, on a colour scale shared by all panels.

    :param means: ``(N, N, bins, bins)`` binned means from :func:`bin_by_relative_position`
    :param extent: half-width of the square of relative positions
    :param title: figure title
    :param path: where to write the PNG
    :param view_radius: drawn as a circle around agent i if given
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = means.shape[0]
    pairs = [(i, j) for i in range(n) for j in range(n) if i != j]
    finite = means[np.isfinite(means)]
    vmax = float(finite.max()) if finite.size else 1.0
    cols = n - 1
    fig, axes = plt.subplots(n, cols, figsize=(3.0 * cols + 1.5, 2.9 * n + 0.6), squeeze=False, layout="constrained")
    image = None
    for (i, j), ax in zip(pairs, axes.flat, strict=True):
        image = ax.imshow(means[i, j], origin="lower", extent=(-extent, extent, -extent, extent), vmin=0.0,
                          vmax=max(vmax, 1e-12), cmap="viridis")
        ax.plot(0, 0, marker="+", color="white")
        if view_radius is not None:
            ax.add_patch(plt.Circle((0, 0), view_radius, fill=False, color="white", linestyle="--"))
        ax.set_title(f"CI from agent {i} to agent {j}", fontsize=9)
        ax.set_xlabel(f"x{j} - x{i}", fontsize=8)
        ax.set_ylabel(f"y{j} - y{i}", fontsize=8)
    if image is not None:
        fig.colorbar(image, ax=axes, label="mean CI (nats)", shrink=0.8)
    fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summarize(ci: np.ndarray, positions: np.ndarray, view_radius: float | None) -> dict[str, Any]:
    """
    Mean ``CI^{ij}`` per pair, its correlation with the distance ``|p_j - p_i|``, and, given a view
    radius, its means inside and outside it.

    :param ci: ``(T, N, N)`` influence
    :param positions: ``(T, N, 2)`` world positions
    :param view_radius: the task's view radius, or None
    """
    n = ci.shape[1]
    pairs: dict[str, Any] = {}
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            distance = np.linalg.norm(positions[:, j] - positions[:, i], axis=1)
            values = ci[:, i, j]
            entry: dict[str, Any] = {
                "mean": float(values.mean()),
                "std": float(values.std()),
                "corr_with_distance": float(np.corrcoef(values, distance)[0, 1]) if values.std() > 0 else None,
            }
            if view_radius is not None:
                inside = distance <= view_radius
                entry["mean_inside_view"] = float(values[inside].mean()) if inside.any() else None
                entry["mean_outside_view"] = float(values[~inside].mean()) if (~inside).any() else None
                entry["share_inside_view"] = float(inside.mean())
            pairs[f"{i}->{j}"] = entry
    return {"view_radius": view_radius, "pairs": pairs}


def main(argv: Sequence[str] | None = None) -> None:
    """
    Draw the influence heat maps of a saved SCIC-MADDPG model.

    :param argv: the command line without the program name (``sys.argv[1:]`` when ``None``)
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", type=pathlib.Path, help="a SCICMADDPG .zip")
    parser.add_argument("--env", required=True, help="the task the model was trained on, e.g. sb3_scic/PredatorPrey3-v0")
    parser.add_argument("--out", type=pathlib.Path, required=True, help="folder for <task>.png and <task>.json")
    parser.add_argument("--steps", type=int, default=5000, help="visited states that are scored")
    parser.add_argument("--bins", type=int, default=24)
    parser.add_argument("--extent", type=float, default=1.5, help="half-width of the square of relative positions")
    parser.add_argument("--random-actions", action="store_true", help="uniform actions instead of the policy")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.bins < 1 or not args.extent > 0:
        raise ValueError(f"--bins must be positive and --extent > 0, got {args.bins} and {args.extent}")
    th.set_num_threads(1)
    # No replay buffer is needed to score states (a 1M-slot one would take seconds to allocate).
    model = SCICMADDPG.load(args.model, device="cpu", buffer_size=1)
    estimator = model.intrinsic_reward.estimator
    assert estimator is not None
    obs, positions, view_radius = collect_situations(model, args.env, args.steps, args.seed, args.random_actions)
    action_pool = None
    if model.scic.intervention == "buffer":
        # The ablation draws candidates from stored actions; uniform ones stand in for them here.
        action_pool = th.rand(4096, obs.shape[1], estimator.action_dim) * 2 - 1
    ci = estimator.influence(th.as_tensor(obs), action_pool=action_pool).cpu().numpy()
    means, counts = bin_by_relative_position(ci, positions, args.extent, args.bins)
    task = args.env.split("/")[-1]
    args.out.mkdir(parents=True, exist_ok=True)
    policy = "uniform random actions" if args.random_actions else "the model's policy"
    title = (
        f"{task}: CI^ij = I(S^j_t+1; A^i_t | S^i_t)\nby agent j's position relative to agent i"
        f"{' (dashed: view radius)' if view_radius is not None else ''}\n"
        f"{args.steps} states visited by {policy}\n{model.scic.mi_estimator}, K = {model.scic.n_samples}, "
        f"{model.intrinsic_reward.n_estimator_updates} estimator updates"
    )
    plot_influence_map(means, args.extent, title, args.out / f"{task}.png", view_radius)
    summary = {
        "model": str(args.model),
        "env": args.env,
        "steps": args.steps,
        "policy": policy,
        "estimator_updates": model.intrinsic_reward.n_estimator_updates,
        **summarize(ci, positions, view_radius),
        "extent": args.extent,
        "bin_means": np.where(np.isfinite(means), means, -1.0).round(5).tolist(),
        "bin_counts": counts.astype(int).tolist(),
    }
    (args.out / f"{task}.json").write_text(json.dumps(summary, indent=1))
    for pair, entry in summary["pairs"].items():
        print(f"{task} CI {pair}: " + ", ".join(f"{k} {v:.4g}" for k, v in entry.items() if isinstance(v, float)))


if __name__ == "__main__":
    main()
