"""Gymnasium ids of the paper's tasks, registered by ``import sb3_scic``."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

_TASKS = "sb3_scic.wrappers.tasks"

# id -> (entry point, default kwargs); every kwarg can be overridden through gym.make / rl-zoo's env_kwargs
_SPECS: dict[str, tuple[str, dict[str, Any]]] = {
    **{f"sb3_scic/PredatorPrey{n}-v0": (f"{_TASKS}:make_predator_prey", {"n_predators": n}) for n in (3, 4, 5)},
    **{f"sb3_scic/Navigation{n}-v0": (f"{_TASKS}:make_navigation", {"n_agents": n}) for n in (3, 4, 5)},
    **{f"sb3_scic/Line{n}-v0": (f"{_TASKS}:make_line", {"n_agents": n}) for n in (3, 5)},
}

ENV_IDS: tuple[str, ...] = tuple(_SPECS)


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` with Gymnasium; ids already registered are left alone."""
    for env_id, (entry_point, kwargs) in _SPECS.items():
        if env_id not in gym.registry:
            # mpe2 truncates at max_cycles itself, so no TimeLimit (max_episode_steps) is added on top.
            gym.register(id=env_id, entry_point=entry_point, kwargs=dict(kwargs))
