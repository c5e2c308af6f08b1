"""
Which order MPE integrates a step in: it decides whether an action is seen by the others one step later.

mpe2 (1.1) moves every entity with its *old* velocity and only then applies the step's forces, so an
action at step t changes the agent's own velocity at t + 1 and positions only at t + 2. The original
OpenAI MPE, on which MADDPG, PMIC and SCIC were evaluated, applies the forces first and moves with the
*new* velocity (semi-implicit Euler), so an action at t already moves the agent at t + 1 and shows in
every other agent's observation of it.

SCIC rewards I(S^j_{t+1}; A^i_t | S^i_t): under mpe2's order that quantity is zero for every pair in
these tasks. The tasks therefore default to ``integration="mpe"`` (the paper's physics); pass
``integration="mpe2"`` for mpe2's own order.
"""

from __future__ import annotations

import types
from typing import Any

import numpy as np
from mpe2._mpe_utils.core import World

INTEGRATIONS = ("mpe", "mpe2")


def _integrate_velocity_first(self: World, p_force: list[Any]) -> None:
    """Semi-implicit Euler: damp, apply forces, cap the speed, then move with the new velocity."""
    for i, entity in enumerate(self.entities):
        if not entity.movable:
            continue
        entity.state.p_vel = entity.state.p_vel * (1 - self.damping)
        if p_force[i] is not None:
            entity.state.p_vel = entity.state.p_vel + (p_force[i] / entity.mass) * self.dt
        if entity.max_speed is not None:
            speed = float(np.hypot(entity.state.p_vel[0], entity.state.p_vel[1]))
            if speed > entity.max_speed:
                entity.state.p_vel = entity.state.p_vel / speed * entity.max_speed
        entity.state.p_pos = entity.state.p_pos + entity.state.p_vel * self.dt


def set_integration(world: World, integration: str) -> None:
    """
    Choose the integration order of ``world`` (an instance-level override; mpe2's class is untouched).

    :param world: the mpe2 world of an env
    :param integration: ``"mpe"`` (original MPE: velocity first) or ``"mpe2"`` (mpe2: position first)
    """
    if integration not in INTEGRATIONS:
        raise ValueError(f"integration must be one of {INTEGRATIONS}, got {integration!r}")
    if integration == "mpe":
        world.integrate_state = types.MethodType(_integrate_velocity_first, world)
    elif "integrate_state" in vars(world):
        del world.integrate_state
