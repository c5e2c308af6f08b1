"""
The paper's three MPE tasks as joint envs; these factories are the Gymnasium entry points, so every
keyword can be overridden with ``gym.make(env_id, **kwargs)`` or rl-zoo's ``env_kwargs``.
"""

from __future__ import annotations

from mpe2 import simple_line_v1, simple_spread_v3

from sb3_scic.wrappers.actions import ACTION_MODES
from sb3_scic.wrappers.fixed_policies import WorldPolicy
from sb3_scic.wrappers.integration import set_integration
from sb3_scic.wrappers.joint_env import JointParallelEnv
from sb3_scic.wrappers.predator_prey import predator_prey_parallel_env
from sb3_scic.wrappers.prey_policies import make_prey_policy


def _check_common(n_agents: int, max_cycles: int, action_mode: str, *, min_agents: int = 1) -> None:
    if isinstance(n_agents, bool) or not isinstance(n_agents, int) or n_agents < min_agents:
        raise ValueError(f"n_agents must be an integer >= {min_agents}, got {n_agents!r}")
    if isinstance(max_cycles, bool) or not isinstance(max_cycles, int) or max_cycles < 1:
        raise ValueError(f"max_cycles must be a positive integer, got {max_cycles!r}")
    if action_mode not in ACTION_MODES:
        raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")


def _with_integration(env: JointParallelEnv, integration: str) -> JointParallelEnv:
    set_integration(env.world, integration)
    return env


def make_navigation(
    n_agents: int = 3,
    local_ratio: float = 0.5,
    max_cycles: int = 25,
    action_mode: str = "force2d",
    render_mode: str | None = None,
    integration: str = "mpe",
) -> JointParallelEnv:
    """
    Cooperative Navigation: mpe2's ``simple_spread_v3`` with ``n_agents`` agents and as many landmarks.

    :param n_agents: number of agents (and landmarks)
    :param local_ratio: weight of each agent's own collision penalty against the shared coverage reward
    :param max_cycles: episode length
    :param action_mode: ``"force2d"``, ``"raw"`` or ``"discrete"``
    :param render_mode: ``None``, ``"human"`` or ``"rgb_array"``
    :param integration: ``"mpe"`` (the original MPE's velocity-first step, as in the paper) or ``"mpe2"``
        (mpe2's position-first step); see :mod:`sb3_scic.wrappers.integration`
    """
    _check_common(n_agents, max_cycles, action_mode)
    if not 0.0 <= local_ratio <= 1.0:
        raise ValueError(f"local_ratio must lie in [0, 1], got {local_ratio}")
    env = simple_spread_v3.parallel_env(
        N=n_agents,
        local_ratio=local_ratio,
        max_cycles=max_cycles,
        continuous_actions=action_mode != "discrete",
        render_mode=render_mode,
    )
    return _with_integration(JointParallelEnv(env, action_mode=action_mode), integration)


def make_predator_prey(
    n_predators: int = 3,
    n_obstacles: int = 2,
    view_radius: float | None = 0.25,
    prey_policy: str | WorldPolicy = "escape",
    max_cycles: int = 25,
    action_mode: str = "force2d",
    render_mode: str | None = None,
    integration: str = "mpe",
) -> JointParallelEnv:
    """
    Partially observed cooperative Predator-Prey: ``n_predators`` learning predators chase one scripted prey.

    :param n_predators: number of learning predators
    :param n_obstacles: number of landmarks (obstacles)
    :param view_radius: how far predators see other agents and landmarks (``None``: everything)
    :param prey_policy: ``"escape"`` (flee toward the reachable point farthest from the predators),
        ``"random"``, or a :class:`~sb3_scic.wrappers.fixed_policies.WorldPolicy`
    :param max_cycles: episode length
    :param action_mode: ``"force2d"``, ``"raw"`` or ``"discrete"``
    :param render_mode: ``None``, ``"human"`` or ``"rgb_array"``
    :param integration: ``"mpe"`` (the original MPE's velocity-first step, as in the paper) or ``"mpe2"``
        (mpe2's position-first step); see :mod:`sb3_scic.wrappers.integration`
    """
    if isinstance(n_obstacles, bool) or not isinstance(n_obstacles, int) or n_obstacles < 0:
        raise ValueError(f"n_obstacles must be a non-negative integer, got {n_obstacles!r}")
    _check_common(n_predators, max_cycles, action_mode)
    policy = make_prey_policy(prey_policy)
    env = predator_prey_parallel_env(
        n_predators=n_predators,
        n_prey=1,
        n_obstacles=n_obstacles,
        view_radius=view_radius,
        max_cycles=max_cycles,
        continuous_actions=action_mode != "discrete",
        render_mode=render_mode,
    )
    return _with_integration(JointParallelEnv(env, fixed_policies={"prey_0": policy}, action_mode=action_mode), integration)


def make_line(
    n_agents: int = 3,
    max_cycles: int = 25,
    action_mode: str = "force2d",
    render_mode: str | None = None,
    integration: str = "mpe",
) -> JointParallelEnv:
    """
    Cooperative Line: mpe2's ``simple_line_v1``; ``n_agents`` agents spread evenly between two landmarks.

    :param n_agents: number of agents (at least 2, so that the line has two ends)
    :param max_cycles: episode length
    :param action_mode: ``"force2d"``, ``"raw"`` or ``"discrete"``
    :param render_mode: ``None``, ``"human"`` or ``"rgb_array"``
    :param integration: ``"mpe"`` (the original MPE's velocity-first step, as in the paper) or ``"mpe2"``
        (mpe2's position-first step); see :mod:`sb3_scic.wrappers.integration`
    """
    _check_common(n_agents, max_cycles, action_mode, min_agents=2)
    env = simple_line_v1.parallel_env(
        N=n_agents,
        max_cycles=max_cycles,
        continuous_actions=action_mode != "discrete",
        render_mode=render_mode,
    )
    return _with_integration(JointParallelEnv(env, action_mode=action_mode), integration)
