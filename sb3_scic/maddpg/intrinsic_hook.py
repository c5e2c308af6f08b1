"""The small interface through which MADDPG receives per-agent reward bonuses at training time.

MADDPG knows nothing about SCIC, SI or PMIC: it hands every sampled batch to an
:class:`IntrinsicRewardHook` and adds the bonus it returns to the agents' rewards before the critic
targets are computed. Relabelling sampled batches (instead of the rewards seen during collection) keeps
the bonus correct under ``VecNormalize`` and lets it follow the current state of the hook's models.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import torch as th

from sb3_scic.maddpg.buffers import MultiAgentReplayBufferSamples

if TYPE_CHECKING:
    from sb3_scic.maddpg.maddpg import MADDPG


class IntrinsicRewardHook(ABC):
    """A module that turns sampled batches into per-agent reward bonuses."""

    def attach(self, model: MADDPG) -> None:  # noqa: B027 (optional hook, empty by default)
        """
        Called once when the hook is attached to a model, after the model's networks exist.

        :param model: the algorithm the hook serves (spaces, device, replay buffer, logger)
        """

    @abstractmethod
    def reward_bonus(self, replay_data: MultiAgentReplayBufferSamples, model: MADDPG) -> th.Tensor | None:
        """
        Update the hook's own models on the batch if it has any, and return the bonus.

        :param replay_data: the sampled batch (unnormalised observations as stored by SB3)
        :param model: the algorithm being trained
        :return: ``(batch, n_agents)`` bonus added to ``replay_data.rewards``, or ``None`` for no bonus
        """

    def detach(self, model: MADDPG) -> None:  # noqa: B027 (optional hook, empty by default)
        """
        Called when the hook is removed from the model.

        :param model: the algorithm the hook served
        """
