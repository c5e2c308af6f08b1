"""Scripted prey for the predator-prey task: an escape heuristic and a random mover."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces

from sb3_scic.wrappers.actions import force_to_native
from sb3_scic.wrappers.fixed_policies import WorldPolicy

if TYPE_CHECKING:
    from mpe2._mpe_utils.core import Agent, World

PREY_POLICIES = ("escape", "random")


class EscapePreyPolicy(WorldPolicy):
    """
    Sample target points around the prey, keep the reachable ones, and push at full force toward the one
    farthest from the predators.

    A target is reachable if the straight path to it stays inside the arena and clear of every other
    collider (landmarks, predators, other prey), checked at ``n_waypoints`` evenly spaced points. Its score
    is the distance to the nearest predator (``score="min"``) or the summed distance to all predators
    (``score="sum"``). With no reachable target the prey applies no force.

    :param n_candidates: number of target points sampled per step
    :param sample_radius: targets are drawn uniformly from the disc of this radius around the prey
    :param n_waypoints: points checked along each path (the last one is the target)
    :param score: ``"min"`` or ``"sum"`` over the predators' distances to a target
    :param arena_bound: targets (and waypoints) must satisfy ``|x|, |y| <= arena_bound``; ``None`` disables
        the check. Without it the faster prey can flee beyond reach for good.
    """

    def __init__(
        self,
        n_candidates: int = 100,
        sample_radius: float = 1.0,
        n_waypoints: int = 5,
        score: str = "min",
        arena_bound: float | None = 1.0,
    ) -> None:
        super().__init__()
        if n_candidates < 1 or n_waypoints < 1:
            raise ValueError(f"n_candidates and n_waypoints must be >= 1, got {n_candidates} and {n_waypoints}")
        if score not in ("min", "sum"):
            raise ValueError(f"score must be 'min' or 'sum', got {score!r}")
        if not sample_radius > 0:
            raise ValueError(f"sample_radius must be positive, got {sample_radius}")
        self.n_candidates = n_candidates
        self.sample_radius = sample_radius
        self.score = score
        self.arena_bound = arena_bound
        self._waypoint_fractions = (np.arange(1, n_waypoints + 1, dtype=np.float64) / n_waypoints)[:, None, None]

    def escape_force(self, world: World, agent: Agent) -> np.ndarray:
        """
        :param world: the mpe2 world
        :param agent: the prey
        :return: unit force toward the best target, or zeros if no target is reachable
        """
        radius = self.sample_radius * np.sqrt(self.rng.uniform(0.0, 1.0, self.n_candidates))
        angle = self.rng.uniform(0.0, 2.0 * np.pi, self.n_candidates)
        offsets = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)  # (n, 2)
        own_pos = agent.state.p_pos
        # (k, n, 2): every waypoint of every path
        waypoints = own_pos + self._waypoint_fractions * offsets

        reachable = np.ones(self.n_candidates, dtype=bool)
        if self.arena_bound is not None:
            reachable &= np.all(np.abs(waypoints) <= self.arena_bound, axis=(0, 2))
        colliders = [entity for entity in world.entities if entity is not agent and entity.collide]
        if colliders and agent.collide:
            centres = np.array([entity.state.p_pos for entity in colliders])  # (m, 2)
            clearance = np.array([entity.size + agent.size for entity in colliders])  # (m,)
            # A collider the prey already touches would block every path; the scores still push it away.
            apart = np.linalg.norm(centres - own_pos, axis=1) >= clearance
            centres, clearance = centres[apart], clearance[apart]
            gaps = np.linalg.norm(waypoints[:, :, None, :] - centres, axis=-1)  # (k, n, m)
            reachable &= np.all(gaps >= clearance, axis=(0, 2))

        predators = [other for other in world.agents if getattr(other, "adversary", False)]
        if not predators or not reachable.any():
            return np.zeros(2)
        predator_pos = np.array([predator.state.p_pos for predator in predators])  # (p, 2)
        distances = np.linalg.norm(waypoints[-1][:, None, :] - predator_pos, axis=-1)  # (n, p)
        scores = distances.min(axis=1) if self.score == "min" else distances.sum(axis=1)
        scores[~reachable] = -np.inf
        best = offsets[int(np.argmax(scores))]
        norm = float(np.linalg.norm(best))
        return best / norm if norm > 0 else np.zeros(2)

    def __call__(self, world: World, agent: Agent, action_space: spaces.Space) -> Any:
        return force_to_native(self.escape_force(world, agent), action_space)


class RandomPreyPolicy(WorldPolicy):
    """A force drawn uniformly from ``[-1, 1]^2`` every step (a baseline without evasion)."""

    def __call__(self, world: World, agent: Agent, action_space: spaces.Space) -> Any:
        return force_to_native(self.rng.uniform(-1.0, 1.0, 2), action_space)


def make_prey_policy(prey_policy: str | WorldPolicy) -> WorldPolicy:
    """
    :param prey_policy: ``"escape"``, ``"random"`` or a ready :class:`WorldPolicy`
    :raises ValueError: for any other value
    """
    if isinstance(prey_policy, WorldPolicy):
        return prey_policy
    if prey_policy == "escape":
        return EscapePreyPolicy()
    if prey_policy == "random":
        return RandomPreyPolicy()
    raise ValueError(f"prey_policy must be one of {PREY_POLICIES} or a WorldPolicy, got {prey_policy!r}")
