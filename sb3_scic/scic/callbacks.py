"""SCIC's bonus for a plain MADDPG model, attached for the duration of ``learn()``."""

from __future__ import annotations

from typing import Any

from sb3_scic.maddpg.callbacks import IntrinsicRewardCallback
from sb3_scic.scic.bonus import SCICConfig, SCICIntrinsicReward


class SCICRewardCallback(IntrinsicRewardCallback):
    """
    SCIC for a plain MADDPG model: ``MADDPG("MlpPolicy", env).learn(n, callback=SCICRewardCallback())``.

    The estimator lives in the callback (reuse the same callback object to keep it across ``learn`` calls);
    use :class:`sb3_scic.SCICMADDPG` to have it saved in and restored from the model's ``.zip``.

    :param verbose: verbosity level
    :param seed: seed of the estimator (defaults to the model's seed)
    :param scic_kwargs: the SCIC arguments, fields of :class:`SCICConfig` (``alpha``, ``n_samples``, ...)
    """

    hook: SCICIntrinsicReward

    def __init__(self, verbose: int = 0, seed: int | None = None, **scic_kwargs: Any) -> None:
        config = SCICConfig.from_kwargs(type(self).__name__, scic_kwargs)
        super().__init__(SCICIntrinsicReward(config, seed=seed), verbose=verbose)
