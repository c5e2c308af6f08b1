"""
PMIC's released Predator-Prey env behind this project's joint-env interface, so that our algorithms train on it.

The release (yeshenpy/PMIC, ``multiagent/scenarios/simple_tag_coop_partial_obs_3_agents.py`` with its own
``multiagent/core.py`` and ``multiagent/environment.py``) is plain Python + NumPy + gym 0.26. It is imported
from its folder, so the interpreter needs the release's packages (``numpy<2``, ``gym==0.26.2``) beside this
project (``benchmarks/results/pmic_release/README.md``, "Our MADDPG on the release's env").

:class:`ReleaseJointEnv` has the spaces of ``sb3_scic/PredatorPrey3-v0``: observations ``Box(-inf, inf, (3, 16))``,
one force per predator ``Box(-1, 1, (3, 2))``, 25-step episodes that end by truncation, the team-mean reward, and
``info["agent_rewards"]``. A joint action ``a`` reaches the release's env as the rows ``[0, a_x, 0, a_y, 0]``
that the release's run script sends (``run_maxminMADDPG.py:396``); the release's env turns each row into the
force ``a * accel`` (``multiagent/environment.py``, ``discrete_action_space`` branch).

The release's env has no random generator of its own: its resets and its prey draw from NumPy's global one,
which the learner's exploration noise and replay sampling also draw from, as in the release. ``reset(seed=s)``
therefore seeds NumPy's global generator with ``s``. With ``generator="own"`` the scenario draws from a
generator of the env's own instead, as our env does, which separates the env from that shared stream.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

RELEASE_SCENARIO = "simple_tag_coop_partial_obs_3_agents"
#: what an entity of the release's world holds of its state (``multiagent/core.py``, ``EntityState``, ``AgentState``)
ENTITY_STATE = ("p_pos", "p_vel", "c")
#: where :class:`ReleaseJointEnv`'s resets and prey draw from
GENERATORS = ("global", "own")
#: the name the release's scenario module is registered under (the release loads it under the name ``''``)
SCENARIO_MODULE = "pmic_release_scenario"


class _NumpyWithOwnRandom:
    """NumPy as a module's ``np``, with ``np.random`` replaced by a generator of the module's own."""

    def __init__(self, random: np.random.RandomState) -> None:
        self.random = random

    def __getattr__(self, name: str) -> Any:
        return getattr(np, name)


def make_release_env(release: Path, random_state: np.random.RandomState | None = None) -> Any:
    """
    The release's ``MultiAgentEnv`` of its partially observed 3-predator scenario, built as its ``make_env`` does.

    :param release: the folder of the release (holding ``multiagent/``)
    :param random_state: ``None``: the scenario draws from NumPy's global generator, as in the release; otherwise
        a fresh copy of the scenario module whose ``np.random`` is this generator (its resets and its prey are the
        only draws of the release's env: ``multiagent/core.py`` draws only for action noise, which this scenario
        does not set)
    :return: the release's env
    :raises FileNotFoundError: when the folder has no scenario file
    """
    scenario_file = Path(release) / "multiagent" / "scenarios" / f"{RELEASE_SCENARIO}.py"
    if not scenario_file.is_file():
        raise FileNotFoundError(f"release must be the folder of PMIC's release, but {scenario_file} does not exist")
    if str(release) not in sys.path:
        sys.path.insert(0, str(release))
    from multiagent.environment import MultiAgentEnv  # the release's package, from its folder

    module = sys.modules.get(SCENARIO_MODULE) if random_state is None else None
    if module is None:
        spec = importlib.util.spec_from_file_location(SCENARIO_MODULE, scenario_file)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        if random_state is None:
            sys.modules[SCENARIO_MODULE] = module
        spec.loader.exec_module(module)
        if random_state is not None:
            module.np = _NumpyWithOwnRandom(random_state)  # type: ignore[attr-defined]
    scenario = module.Scenario()
    with contextlib.redirect_stdout(io.StringIO()):  # make_world prints every agent's view radius
        world = scenario.make_world()
    return MultiAgentEnv(world, scenario.reset_world, scenario.reward, scenario.observation)


class ReleaseJointEnv(gym.Env):
    """
    The release's ``simple_tag_coop_partial_obs_3_agents`` as a joint env with ``sb3_scic/PredatorPrey3-v0``'s spaces.

    Pickled, it keeps the release folder, the step count and every entity's position, velocity and
    communication state, and is rebuilt from the folder when unpickled: a checkpoint at an episode's step k
    continues that episode. Unpickling builds the release's world, whose constructor resets it by drawing from
    NumPy's global generator, so a resumed run restores that generator after unpickling.

    :param release: the folder of PMIC's release
    :param max_cycles: steps per episode (25 in the release, ``run_maxminMADDPG.py:404``)
    :param generator: where the env's resets and prey draw from: ``"global"``, NumPy's global generator, which
        the learner's noise and replay sampling also draw from (the release); ``"own"``, a ``RandomState`` of
        this env's own, seeded by ``reset(seed=...)``, as our env has
    :param release_env: an already built release env (default: :func:`make_release_env` of ``release``)
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, release: str | Path, max_cycles: int = 25, generator: str = "global", release_env: Any = None) -> None:
        if isinstance(max_cycles, bool) or not isinstance(max_cycles, int) or max_cycles < 1:
            raise ValueError(f"max_cycles must be a positive integer, got {max_cycles!r}")
        if generator not in GENERATORS:
            raise ValueError(f"generator must be one of {GENERATORS}, got {generator!r}")
        self.release = str(release)
        self.max_cycles = max_cycles
        self.generator = generator
        self.random_state = np.random.RandomState() if generator == "own" else None
        if release_env is None:
            release_env = make_release_env(Path(release), self.random_state)
        self.release_env = release_env
        self.n_agents = int(self.release_env.n)
        obs_dim = int(self.release_env.observation_space[0].shape[0])
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.n_agents, obs_dim), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.n_agents, 2), np.float32)
        self.steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            # The release's env draws from NumPy's global generator only, unless it was given its own.
            (np.random if self.random_state is None else self.random_state).seed(seed)
        self.steps = 0
        return self._joint(self.release_env.reset()), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float32)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        # Out-of-range forces are clipped, as the joint env's Force2DAdapter clips them.
        action = np.clip(action, -1.0, 1.0)
        rows = np.zeros((self.n_agents, 5))
        rows[:, 1], rows[:, 3] = action[:, 0], action[:, 1]
        obs, rewards, _, _ = self.release_env.step(rows)
        self.steps += 1
        agent_rewards = np.asarray(rewards, dtype=np.float32)
        info = {"agent_rewards": agent_rewards}
        return self._joint(obs), float(agent_rewards.mean()), False, self.steps >= self.max_cycles, info

    @staticmethod
    def _joint(obs: list[np.ndarray]) -> np.ndarray:
        return np.stack(obs).astype(np.float32)

    def _entities(self) -> list[Any]:
        world = self.release_env.world
        return [*world.agents, *world.landmarks]

    def __getstate__(self) -> dict[str, Any]:
        entities = [
            {
                name: np.copy(getattr(entity.state, name))
                for name in ENTITY_STATE
                if getattr(entity.state, name, None) is not None
            }
            for entity in self._entities()
        ]
        random_state = None if self.random_state is None else self.random_state.get_state()
        return {"release": self.release, "max_cycles": self.max_cycles, "generator": self.generator,
                "random_state": random_state, "steps": self.steps, "time": self.release_env.time,
                "entities": entities}  # fmt: skip

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["release"], state["max_cycles"], state["generator"])  # type: ignore[misc]
        if self.random_state is not None:
            self.random_state.set_state(state["random_state"])
        self.steps = state["steps"]
        self.release_env.time = state["time"]
        for entity, saved in zip(self._entities(), state["entities"], strict=True):
            for name, value in saved.items():
                setattr(entity.state, name, np.copy(value))
