"""Attach an intrinsic-reward hook to a MADDPG model for the duration of ``learn()``."""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback

from sb3_scic.maddpg.intrinsic_hook import IntrinsicRewardHook
from sb3_scic.maddpg.maddpg import MADDPG


class IntrinsicRewardCallback(BaseCallback):
    """
    Reward-wrapper callback: installs ``hook`` on the model at the start of training and removes it at the end.

    The bonus is added to sampled batches inside ``MADDPG.train()``, not to the rewards seen during
    collection: SB3 stores the original rewards under ``VecNormalize``, so editing ``locals["rewards"]`` in a
    callback would be silently dropped there.

    :param hook: the intrinsic-reward module
    :param verbose: verbosity level
    """

    def __init__(self, hook: IntrinsicRewardHook, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.hook = hook

    def _on_training_start(self) -> None:
        if not isinstance(self.model, MADDPG):
            raise ValueError(f"{type(self).__name__} needs a MADDPG model, got {type(self.model).__name__}")
        if self.model.intrinsic_reward is not None and self.model.intrinsic_reward is not self.hook:
            raise ValueError(
                "the model already has an intrinsic reward hook "
                f"({type(self.model.intrinsic_reward).__name__}); use plain MADDPG with this callback"
            )
        self.model.set_intrinsic_reward(self.hook)

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        assert isinstance(self.model, MADDPG)
        if self.model.intrinsic_reward is self.hook:
            self.model.set_intrinsic_reward(None)
