"""
PettingZoo parallel envs as joint Gymnasium envs, and the paper's MPE tasks built on them.

Imported as ``sb3_scic.wrappers``; ``import sb3_scic`` registers the ids in :data:`ENV_IDS`.
"""

from sb3_scic.wrappers.actions import ACTION_MODES, force_to_native
from sb3_scic.wrappers.fixed_policies import FixedPolicy, ObservationPolicy, WorldPolicy
from sb3_scic.wrappers.joint_env import JointParallelEnv
from sb3_scic.wrappers.predator_prey import PartialObsPredatorPreyScenario, PredatorPreyMPEEnv, predator_prey_parallel_env
from sb3_scic.wrappers.prey_policies import PREY_POLICIES, EscapePreyPolicy, RandomPreyPolicy, make_prey_policy
from sb3_scic.wrappers.registration import ENV_IDS, register_envs
from sb3_scic.wrappers.tasks import make_line, make_navigation, make_predator_prey

__all__ = [
    "ACTION_MODES",
    "ENV_IDS",
    "PREY_POLICIES",
    "EscapePreyPolicy",
    "FixedPolicy",
    "JointParallelEnv",
    "ObservationPolicy",
    "PartialObsPredatorPreyScenario",
    "PredatorPreyMPEEnv",
    "RandomPreyPolicy",
    "WorldPolicy",
    "force_to_native",
    "make_line",
    "make_navigation",
    "make_predator_prey",
    "make_prey_policy",
    "predator_prey_parallel_env",
    "register_envs",
]
