"""Exploration noise of PMIC's release: an Ornstein-Uhlenbeck process whose scale decays over episodes."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.noise import ActionNoise

from sb3_scic.common.validation import integer, real


class DecayingOrnsteinUhlenbeckNoise(ActionNoise):
    """
    Ornstein-Uhlenbeck noise with unit time step, scaled by a factor that decays linearly over episodes.

    This is the exploration of PMIC's release (github.com/yeshenpy/PMIC, ``algorithms/mpe_new_maxminMADDPG.py``,
    class ``OUNoise``; ``run_maxminMADDPG.py``, ``scale_noise(0.3 * explr_pct_remaining)`` with
    ``explr_pct_remaining = max(0, 25000 - episode_num) / 25000`` and ``reset_noise()`` at every episode start):

    - the process steps as ``x <- x + theta * (mu - x) + sigma * N(0, 1)`` and the noise is ``scale * x``;
    - ``x`` restarts at ``mu`` when an episode starts, and the scale of episode ``k`` (counted from 0) is
      ``initial_scale * max(0, 1 - k / decay_episodes)``;
    - with ``shared_process=True`` (the release) one process of the per-agent action size is advanced once per
      agent, in agent order, at every call, so agent ``i`` gets the process after ``i + 1`` steps of this call;
      with ``False`` every agent and action dimension has a process of its own.

    SB3 calls :meth:`reset` when an episode ends, and again at the start of every ``learn()``. A reset that
    follows no call of the noise counts no episode, so a ``learn()`` that starts at an episode boundary (as every
    chunk of a grid run does) leaves the schedule where it was. With several envs SB3 gives each its own copy
    (``VectorizedActionNoise``), which counts the episodes of that env. The draws come from NumPy's global
    generator, as those of SB3's own noises, so seeding the model seeds them.

    :param mean: ``mu`` of the process, of the joint action shape ``(n_agents, act_dim)``
    :param sigma: std of the process's innovations (0.2 in the release), a scalar or of the action shape
    :param theta: rate of the pull towards ``mu`` (0.15 in the release)
    :param initial_scale: scale of the first episode (0.3 in the release)
    :param decay_episodes: episodes over which the scale falls linearly to 0 (25,000 in the release)
    :param shared_process: one process advanced per agent call (the release) or one per agent
    """

    def __init__(
        self,
        mean: np.ndarray,
        sigma: float | np.ndarray = 0.2,
        theta: float = 0.15,
        initial_scale: float = 0.3,
        decay_episodes: int = 25_000,
        shared_process: bool = True,
    ) -> None:
        super().__init__()
        real(low=0.0)("theta", theta)
        real(low=0.0)("initial_scale", initial_scale)
        integer(minimum=1)("decay_episodes", decay_episodes)
        self._mu = np.asarray(mean, dtype=np.float64)
        if self._mu.ndim != 2:
            raise ValueError(f"mean must have the joint action shape (n_agents, act_dim), got shape {self._mu.shape}")
        self._sigma = np.broadcast_to(np.asarray(sigma, dtype=np.float64), self._mu.shape).copy()
        if not np.all(np.isfinite(self._sigma)) or np.any(self._sigma < 0):
            raise ValueError(f"sigma must be finite and >= 0, got {sigma!r}")
        if shared_process and not (np.all(self._mu == self._mu[0]) and np.all(self._sigma == self._sigma[0])):
            raise ValueError(
                "shared_process=True advances one process for every agent, so mean and sigma must be equal across agents"
            )
        self._theta = float(theta)
        self.initial_scale = float(initial_scale)
        self.decay_episodes = int(decay_episodes)
        self.shared_process = shared_process
        self.episodes = 0
        self._steps_since_reset = 0
        self.state = self._mu.copy()

    @property
    def scale(self) -> float:
        """The factor of the current episode, ``initial_scale * max(0, 1 - episodes / decay_episodes)``."""
        return self.initial_scale * max(0.0, 1.0 - self.episodes / self.decay_episodes)

    def __call__(self) -> np.ndarray:
        if self.shared_process:
            # One process of the per-agent size, stepped once for each agent in turn. One draw of all agents'
            # innovations is the same stream as one draw per agent (NumPy's legacy generator keeps its spare
            # Gaussian between calls) at a third of the calls.
            innovations = np.random.normal(size=self._mu.shape)
            x = self.state[-1].copy()
            for agent in range(self._mu.shape[0]):
                x = x + self._theta * (self._mu[0] - x) + self._sigma[0] * innovations[agent]
                self.state[agent] = x
        else:
            increment = self._theta * (self._mu - self.state) + self._sigma * np.random.normal(size=self._mu.shape)
            self.state = self.state + increment
        self._steps_since_reset += 1
        return self.scale * self.state

    def reset(self) -> None:
        """Start a new episode: the process restarts at ``mean``, and the episode count advances if the noise was used."""
        if self._steps_since_reset > 0:
            self.episodes += 1
        self._steps_since_reset = 0
        self.state = self._mu.copy()

    def __repr__(self) -> str:
        return (
            f"DecayingOrnsteinUhlenbeckNoise(theta={self._theta}, sigma={self._sigma[0, 0]:g}, "
            f"initial_scale={self.initial_scale}, decay_episodes={self.decay_episodes}, episodes={self.episodes})"
        )
