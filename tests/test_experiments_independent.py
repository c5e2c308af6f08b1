"""The independent learners as a grid run: available, counted in joint env steps, resumable, joint returns."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import yaml
from checkpointed_runs import interrupt_and_resume, train

from sb3_scic.baselines import IndependentTD3, independent_greedy_returns
from sb3_scic.experiments.grids import RunSpec, expand_grid, split_available
from sb3_scic.experiments.independent_run import IndependentRun, create_run, independent_hyperparams
from sb3_scic.experiments.run import ExperimentRun, RunSettings, read_csv

TASK = "sb3_scic/Navigation3-v0"  # dense rewards: every episode's return differs
# Tiny runs in the joint methods' units (converted for IndependentTD3): updates from joint step 100, one
# rollout of 100 vector steps between updates.
SMALL = {"batch_size": 32, "learning_starts": 100, "buffer_size": 2_000, "train_freq": 100}
SETTINGS = RunSettings(eval_freq=100, checkpoint_freq=200, hyperparams=SMALL)
SPEC = RunSpec("quick", TASK, "independent", seed=4, timesteps=400, eval_episodes=2)


@pytest.mark.parametrize("grid", ["quick", "paper"])
def test_independent_is_not_missing(grid: str) -> None:
    runs, missing = split_available(expand_grid(grid, seeds=1))
    assert "independent" not in missing
    tasks = {run.task for run in runs if run.method == "independent"}
    assert tasks == {run.task for run in runs}  # one independent run per task of the grid


def test_create_run_opens_the_baseline(tmp_path: Path) -> None:
    run = create_run(SPEC, tmp_path / "run", SETTINGS)
    assert isinstance(run, IndependentRun) and isinstance(run.model, IndependentTD3)
    # The joint units of --hyperparams are converted to agent transitions, 3 agents per game.
    assert run.model.learning_starts == 300 and run.model.gradient_steps == 3
    assert run.model.buffer_size == 3 * 400  # capped at the run's 400 joint steps of 3 agents
    with pytest.raises(ValueError, match="create_run"):
        ExperimentRun(SPEC, tmp_path / "joint", SETTINGS)


def test_hyperparams_are_converted_to_agent_transitions() -> None:
    converted = independent_hyperparams(
        {"buffer_size": 1_000, "learning_starts": 100, "gradient_steps": 1, "train_freq": [1, "episode"], "tau": 0.1}, 3
    )
    assert converted == {"buffer_size": 3_000, "learning_starts": 300, "gradient_steps": 3, "train_freq": 25, "tau": 0.1}
    assert independent_hyperparams({"gradient_steps": -1, "train_freq": [4, "step"]}, 3) == {
        "gradient_steps": -1,
        "train_freq": 4,
    }
    with pytest.raises(ValueError, match="alpha"):
        independent_hyperparams({"alpha": 0.5}, 3)


def test_interrupted_independent_run_resumes_to_the_same_end(tmp_path: Path) -> None:
    straight = train(create_run(SPEC, tmp_path / "straight", SETTINGS))

    stopped = interrupt_and_resume(lambda folder: create_run(SPEC, folder, SETTINGS), tmp_path, 200)
    resumed, rows_at_checkpoint, episodes_at_checkpoint = stopped.resumed, stopped.eval_rows, stopped.episode_rows
    assert isinstance(resumed.model, IndependentTD3) and resumed.model.n_agents == 3
    assert resumed.model.replay_buffer is not None and resumed.model.replay_buffer.size() == 200  # per sub-env
    train(resumed)

    assert resumed.timesteps == straight.timesteps == 400
    assert resumed.model.num_timesteps == straight.model.num_timesteps == 3 * 400  # agent transitions
    expected_steps = [0, 100, 200, 300, 400]
    assert [row["timesteps"] for row in straight.eval_rows] == expected_steps
    assert [row["timesteps"] for row in resumed.eval_rows] == expected_steps
    # Up to the checkpoint the two runs are the same run.
    assert [r["mean_return"] for r in resumed.eval_rows[:3]] == [r["mean_return"] for r in rows_at_checkpoint]
    assert [r["mean_return"] for r in straight.eval_rows[:3]] == [r["mean_return"] for r in rows_at_checkpoint]
    assert [r["return"] for r in straight.episode_rows[:8]] == [r["return"] for r in episodes_at_checkpoint]
    assert resumed.episode_rows[:8] == episodes_at_checkpoint
    episode_steps = [25 * (k + 1) for k in range(16)]
    assert [row["timesteps"] for row in resumed.episode_rows] == episode_steps
    assert [row["timesteps"] for row in straight.episode_rows] == episode_steps
    # After the checkpoint too, bit for bit: the SuperSuit env's state is in the checkpoint.
    for name in ("evaluations.csv", "episodes.csv"):
        strip = [{k: repr(v) for k, v in row.items() if k != "wall_time_s"} for row in read_csv(tmp_path / "resumed" / name)]
        assert strip == [
            {k: repr(v) for k, v in row.items() if k != "wall_time_s"} for row in read_csv(tmp_path / "straight" / name)
        ]
    assert [row["timesteps"] for row in read_csv(tmp_path / "resumed" / "evaluations.csv")] == expected_steps
    assert (tmp_path / "resumed" / "final_model.zip").is_file()
    assert any((tmp_path / "resumed" / "tensorboard").rglob("events.out.tfevents*"))
    assert (tmp_path / "resumed" / "config.yml").is_file() and (tmp_path / "resumed" / "args.yml").is_file()


def test_eval_rows_at_joint_steps_with_the_baselines_greedy_return(tmp_path: Path) -> None:
    # Two copies of the game: each vector step is 2 joint steps (6 agent transitions).
    hyperparams = {**SMALL, "n_envs": 2, "train_freq": 50, "learning_starts": 50}
    spec = RunSpec("quick", TASK, "independent", seed=1, timesteps=200, eval_episodes=3)
    settings = RunSettings(100, 200, eval_seed=123, hyperparams=hyperparams)
    run = create_run(spec, tmp_path / "run", settings)
    # The row of step 0 is the baseline's greedy return on the grid's evaluation seeds 123, 124, 125.
    direct = independent_greedy_returns(run.model, TASK, 3, seed=123)
    assert run.eval_rows[0]["mean_return"] == float(direct.mean())
    assert run.eval_rows[0]["std_return"] == float(direct.std())
    assert float(independent_greedy_returns(run.model, TASK, 3, seed=0).mean()) != float(direct.mean())
    train(run)
    assert [row["timesteps"] for row in run.eval_rows] == [0, 100, 200]
    assert run.model.num_timesteps == 6 * 100
    assert run.eval_rows[2]["mean_return"] != run.eval_rows[0]["mean_return"]  # it trained in between


def test_episode_returns_are_the_joint_envs_returns(tmp_path: Path) -> None:
    # Replay the actions the run sent to its two copies on two joint envs: each episode's return must be the
    # joint env's, the team-mean reward per step summed over the episode. mpe2's reward adds each agent's own
    # collision penalty, so the agents' returns differ and one agent's return is not the team's.
    env_kwargs = {"reward": "mpe2"}
    spec = RunSpec("quick", TASK, "independent", seed=7, timesteps=100, eval_episodes=2)
    hyperparams = {**SMALL, "n_envs": 2, "train_freq": 25, "learning_starts": 50, "env_kwargs": env_kwargs}
    run = create_run(spec, tmp_path / "run", RunSettings(50, 100, hyperparams=hyperparams))
    sent: list[np.ndarray] = []
    step_async = run.env.step_async

    def record(actions: np.ndarray) -> Any:
        sent.append(np.array(actions))
        return step_async(actions)

    run.env.step_async = record  # type: ignore[method-assign]
    train(run)
    n_agents, n_copies = 3, 2
    joints = [gym.make(TASK, **env_kwargs) for _ in range(n_copies)]
    expected: list[tuple[int, float]] = []
    agent_returns = []
    for copy, joint in enumerate(joints):
        joint.reset(seed=spec.seed + copy)
        total, own, step = 0.0, np.zeros(n_agents), 0
        for actions in sent:
            _, reward, terminated, truncated, info = joint.step(actions[copy * n_agents : (copy + 1) * n_agents])
            total, own, step = total + float(reward), own + info["agent_rewards"], step + 1
            if terminated or truncated:
                expected.append((step * n_copies + copy, total))
                agent_returns.append(own)
                total, own = 0.0, np.zeros(n_agents)
                joint.reset()
    expected.sort()
    assert any(np.ptp(own) > 0.1 for own in agent_returns)  # agents' own returns differ in some episode
    returns = [row["return"] for row in run.episode_rows]
    assert len(returns) == len(expected) == 4
    np.testing.assert_allclose(returns, [value for _, value in expected], rtol=1e-5)
    assert len(set(np.round(returns, 3))) == 4  # four different episodes, none repeated or mixed up
    assert [row["length"] for row in run.episode_rows] == [25] * 4
    assert [row["timesteps"] for row in run.episode_rows] == [50, 50, 100, 100]


def test_budget_and_task_keywords_are_maddpgs(tmp_path: Path) -> None:
    # The paper grid's runs train for the zoo config's n_timesteps of the task, as MADDPG's do.
    specs = {run.task: run for run in expand_grid("paper", seeds=1) if run.method == "independent"}
    settings = RunSettings(hyperparams={"buffer_size": 1_000})
    for task, steps in (("sb3_scic/PredatorPrey3-v0", 2_000_000), ("sb3_scic/Line3-v0", 1_000_000)):
        run = create_run(specs[task], tmp_path / task.split("/")[-1], settings)
        assert run.total_timesteps == steps
        config = dict(yaml.load((run.run_dir / "config.yml").read_text(), Loader=yaml.UnsafeLoader))
        assert config["n_timesteps"] == steps and config["env_kwargs"] == {"max_cycles": 25}
        assert config["buffer_size"] == 3_000 and config["learning_starts"] == 3 * 25_600
