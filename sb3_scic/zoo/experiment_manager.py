"""rl_zoo3's experiment manager with the two fixes that joint multi-agent envs need."""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np
from gymnasium import spaces
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.utils import ALGOS
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.vec_env import VecEnv

# Passed by the experiment manager itself (from --seed, --device, -tb, --verbose and the env id), so a
# YAML entry must not set them.
SET_BY_ZOO = ("env", "seed", "device", "tensorboard_log", "verbose")


def joint_action_noise(noise_type: str, noise_std: float | list[float], shape: tuple[int, ...]) -> ActionNoise:
    """
    Build rl-zoo's ``noise_type`` / ``noise_std`` exploration noise with the full action shape.

    :param noise_type: ``"normal"`` or ``"ornstein-uhlenbeck"`` (rl-zoo's names)
    :param noise_std: std of the noise, a scalar or anything that broadcasts to ``shape``
    :param shape: the action shape, ``(n_agents, act_dim)`` for a joint env
    :return: the noise, one independent process per agent and action dimension
    """
    mean = np.zeros(shape)
    sigma = np.broadcast_to(np.asarray(noise_std, dtype=np.float64), shape).copy()
    if "normal" in noise_type:
        return NormalActionNoise(mean=mean, sigma=sigma)
    if "ornstein-uhlenbeck" in noise_type:
        return OrnsteinUhlenbeckActionNoise(mean=mean, sigma=sigma)
    raise RuntimeError(f'Unknown noise type "{noise_type}"')


def accepted_hyperparameters(algo_class: type) -> set[str] | None:
    """
    The keyword arguments of an algorithm's constructor.

    :param algo_class: the algorithm class
    :return: their names, or ``None`` when the constructor takes ``**kwargs`` (anything goes)
    """
    parameters = inspect.signature(algo_class).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return None
    return {name for name in parameters if not name.startswith("_")}


class MultiAgentExperimentManager(ExperimentManager):
    """
    rl_zoo3's :class:`~rl_zoo3.exp_manager.ExperimentManager` for joint multi-agent envs.

    Everything (reading the YAML, schedules, wrappers, callbacks, logging, saving, Optuna) is rl_zoo3's;
    two steps are changed:

    - ``noise_type`` / ``noise_std``: rl_zoo3 sizes the noise with ``action_space.shape[0]``, which for a
      joint action space ``Box((n_agents, act_dim))`` is the number of agents, so the noise of shape
      ``(n_agents,)`` does not broadcast against actions of shape ``(n_envs, n_agents, act_dim)``. Here the
      noise gets the whole action shape.
    - the hyperparameters left after rl-zoo's own keys are taken out are checked against the algorithm's
      constructor, so a misspelt YAML key fails before any env step with its name, the env id and the
      YAML file (on a fresh start the constructor would name it too, but ``-i`` sets unknown keys as
      attributes of the loaded model without complaint).
    """

    def _preprocess_action_noise(
        self, hyperparams: dict[str, Any], saved_hyperparams: dict[str, Any], env: VecEnv
    ) -> dict[str, Any]:
        action_space = env.action_space
        shape = action_space.shape or ()
        joint_box = isinstance(action_space, spaces.Box) and len(shape) > 1
        noise_type = hyperparams.get("noise_type")
        if joint_box and noise_type is not None:
            del hyperparams["noise_type"]
            noise_std = hyperparams.pop("noise_std")
            hyperparams = super()._preprocess_action_noise(hyperparams, saved_hyperparams, env)
            hyperparams["action_noise"] = joint_action_noise(noise_type.strip(), noise_std, shape)
            print(f"Applying {noise_type} noise with std {noise_std} and shape {shape}")
        else:
            hyperparams = super()._preprocess_action_noise(hyperparams, saved_hyperparams, env)
        self.check_hyperparameters(hyperparams)
        return hyperparams

    def check_hyperparameters(self, hyperparams: dict[str, Any]) -> None:
        """
        Fail with a message that names them when hyperparameters are not arguments of the algorithm.

        :param hyperparams: the preprocessed hyperparameters (rl-zoo's own keys already removed)
        """
        algo_class = ALGOS[self.algo]
        where = f"{self.config} (entry {self.env_name.gym_id!r}) or --hyperparams"
        reserved = sorted(set(hyperparams) & set(SET_BY_ZOO))
        if reserved:
            raise ValueError(
                f"hyperparameter(s) {reserved} from {where} are set by the zoo from the command line "
                "(--seed, --device, -tb, --verbose); remove them from the YAML"
            )
        accepted = accepted_hyperparameters(algo_class)
        if accepted is None:
            return
        unknown = sorted(set(hyperparams) - accepted)
        if unknown:
            raise ValueError(
                f"hyperparameter(s) {unknown} from {where} are not accepted by {algo_class.__name__} "
                f"(--algo {self.algo}); its arguments are {sorted(accepted - set(SET_BY_ZOO))}"
            )
