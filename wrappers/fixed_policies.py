"""
Policies for the agents that do not learn (the prey), driven inside the joint env.

A fixed policy is either

- any callable ``policy(observation) -> action`` taking that agent's own observation, or
- a :class:`WorldPolicy`, which reads the simulator state (mpe2's ``World``) because a scripted
  behaviour such as escaping needs positions the agent's observation does not hold.

Both return an action in the agent's native PettingZoo action space.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np
from gymnasium import spaces

if TYPE_CHECKING:
    from mpe2._mpe_utils.core import Agent, World


class WorldPolicy(ABC):
    """
    A scripted policy that acts from the simulator state.

    The joint env calls :meth:`reset` on every ``reset()`` with a generator derived from its own seeded
    RNG, so a seeded reset reproduces the fixed agents' behaviour too.
    """

    def __init__(self) -> None:
        self.rng = np.random.default_rng()

    def reset(self, rng: np.random.Generator) -> None:
        """
        Start an episode.

        :param rng: the generator to draw every random choice of this episode from
        """
        self.rng = rng

    @abstractmethod
    def __call__(self, world: World, agent: Agent, action_space: spaces.Space) -> Any:
        """
        :param world: the mpe2 world, in its state before this step
        :param agent: the world's entity for the agent this policy drives
        :param action_space: that agent's native action space
        :return: an action in ``action_space``
        """


ObservationPolicy: TypeAlias = Callable[[np.ndarray], Any]
FixedPolicy: TypeAlias = "ObservationPolicy | WorldPolicy"
