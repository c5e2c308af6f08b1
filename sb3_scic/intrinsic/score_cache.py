"""Per-transition cache of intrinsic-reward scores kept beside a replay buffer."""

from __future__ import annotations

import numpy as np


class TransitionScoreCache:
    """
    Scores (one float per agent) for every slot of a replay buffer, with when they were computed.

    A score is reusable while the slot still holds the transition it was computed for (the buffer's
    insertion index has not changed) and it is at most ``max_staleness`` model updates old. The models
    behind the scores keep training, so bounding the age bounds how far a reused score can drift from
    what the current models would say; ``max_staleness=0`` rescores every sampled transition.

    :param n_slots: number of flat buffer slots (``buffer_size * n_envs``)
    :param n_agents: number of agents (scores per slot)
    :param max_staleness: largest age, in model updates, of a reused score
    """

    def __init__(self, n_slots: int, n_agents: int, max_staleness: int) -> None:
        if max_staleness < 0:
            raise ValueError(f"max_staleness must be >= 0, got {max_staleness}")
        self.max_staleness = max_staleness
        self.scores = np.zeros((n_slots, n_agents), dtype=np.float32)
        self.scored_at = np.full(n_slots, -1, dtype=np.int64)
        self.insertion = np.full(n_slots, -1, dtype=np.int64)

    def stale_mask(self, slots: np.ndarray, insertion: np.ndarray, update: int) -> np.ndarray:
        """
        Which of the sampled slots need (re)scoring.

        :param slots: flat buffer slots of the batch
        :param insertion: the buffer's insertion index of each slot now
        :param update: the current model-update count
        """
        never = self.scored_at[slots] < 0
        overwritten = self.insertion[slots] != insertion
        too_old = update - self.scored_at[slots] > self.max_staleness
        return never | overwritten | too_old

    def store(self, slots: np.ndarray, insertion: np.ndarray, scores: np.ndarray, update: int) -> None:
        """
        Remember fresh scores.

        :param slots: flat buffer slots
        :param insertion: the buffer's insertion index of each slot
        :param scores: ``(len(slots), n_agents)``
        :param update: the current model-update count
        """
        self.scores[slots] = scores
        self.scored_at[slots] = update
        self.insertion[slots] = insertion

    def ages(self, slots: np.ndarray, update: int) -> np.ndarray:
        """Age in model updates of the cached scores of ``slots``."""
        return update - self.scored_at[slots]
