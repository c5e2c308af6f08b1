"""MADDPG that owns one intrinsic-reward hook: the shared front of SCICMADDPG, SIMADDPG and PMICMADDPG.

Each method adds a few arguments of its own to MADDPG's; the rest are passed through unchanged. The
class signature seen by ``inspect`` (and by the zoo's unknown-key check) lists both, and a keyword that
neither accepts is refused with a ValueError that names it.
"""

from __future__ import annotations

import inspect
from abc import abstractmethod
from typing import Any, ClassVar, TypeVar

import torch as th
from stable_baselines3.common.save_util import recursive_getattr
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from sb3_scic.maddpg.intrinsic_hook import IntrinsicRewardHook
from sb3_scic.maddpg.maddpg import MADDPG
from sb3_scic.maddpg.policies import MADDPGPolicy

SelfHookedMADDPG = TypeVar("SelfHookedMADDPG", bound="HookedMADDPG")

# MADDPG arguments that a hooked variant sets itself.
_OWNED = ("intrinsic_reward",)


class SavedHookMismatchError(RuntimeError, ValueError):
    """
    A saved hook module whose parts differ from those the loading model builds from its arguments.

    A ValueError like this package's other refusals of a bad input; also a RuntimeError, as torch's own
    ``load_state_dict`` errors are, because SB3's ``load`` passes those on as they are (a plain ValueError
    raised there is taken for a DQN file of SB3 < 2.4 and hidden behind a KeyError).
    """


def _maddpg_parameters() -> dict[str, inspect.Parameter]:
    return {name: p for name, p in inspect.signature(MADDPG.__init__).parameters.items() if name not in ("self", *_OWNED)}


class HookedMADDPG(MADDPG):
    """
    MADDPG whose intrinsic-reward hook is built from the subclass's own arguments and saved in its ``.zip``.

    Subclasses list their own arguments in :attr:`hook_arguments` (name -> default), build the hook in
    :meth:`_make_hook` and name the hook's modules and optimizers in :meth:`_hook_state_dicts` (and its
    tensors, if any, in :meth:`_hook_variables`). A saved hook whose modules lack a part that this model's
    hook has (or hold one it has not) is refused on load with a ValueError that names the part.

    :param policy: the policy model to use (``"MlpPolicy"`` or a :class:`MADDPGPolicy` subclass)
    :param env: the environment to learn from
    :param kwargs: the subclass's arguments and any argument of :class:`sb3_scic.MADDPG`
    """

    hook_arguments: ClassVar[dict[str, Any]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        # One signature with MADDPG's arguments and the method's, for inspect and rl-zoo. Everything after
        # policy and env is keyword-only, as the **kwargs of __init__ makes it.
        policy, env, *rest = _maddpg_parameters().values()
        keyword = inspect.Parameter.KEYWORD_ONLY
        own = [inspect.Parameter(name, keyword, default=value) for name, value in cls.hook_arguments.items()]
        cls.__signature__ = inspect.Signature(  # type: ignore[attr-defined]
            [policy, env, *own, *(p.replace(kind=keyword) for p in rest)]
        )

    def __init__(self, policy: str | type[MADDPGPolicy], env: GymEnv | str, **kwargs: Any) -> None:
        maddpg_names = set(_maddpg_parameters()) - {"policy", "env"}
        unknown = sorted(set(kwargs) - maddpg_names - set(self.hook_arguments))
        if unknown:
            owned = [name for name in unknown if name in _OWNED]
            what = (
                f"{type(self).__name__} builds its own {owned}"
                if owned
                else f"{type(self).__name__} got unknown argument(s) {unknown}"
            )
            raise ValueError(f"{what}; its own arguments are {sorted(self.hook_arguments)}, the rest are MADDPG's")
        self._set_hook_arguments({name: kwargs.pop(name) for name in self.hook_arguments if name in kwargs})
        # The hook is built in _setup_model (SB3's load() restores the attributes set above and then calls it).
        super().__init__(policy, env, intrinsic_reward=None, **kwargs)

    def _set_hook_arguments(self, given: dict[str, Any]) -> None:
        """
        Keep the method's arguments as attributes, which the model saves and :meth:`_make_hook` reads.

        :param given: the method's arguments that the caller passed; the others take their default
        """
        for name, default in self.hook_arguments.items():
            setattr(self, name, given.get(name, default))

    @abstractmethod
    def _make_hook(self) -> IntrinsicRewardHook:
        """Build the hook from the method's arguments (bad ones raise ValueError here, before any network)."""

    @abstractmethod
    def _hook_state_dicts(self) -> list[str]:
        """Attribute paths, from the model, of the hook's modules and optimizers to save in the ``.zip``."""

    def _hook_variables(self) -> list[str]:
        """Attribute paths, from the model, of the hook's tensors (not modules) to save in the ``.zip``."""
        return []

    def _setup_model(self) -> None:
        self.intrinsic_reward = self._make_hook()
        super()._setup_model()

    def set_intrinsic_reward(self, hook: IntrinsicRewardHook | None) -> None:
        raise ValueError(f"{type(self).__name__} owns its intrinsic reward; use MADDPG with a callback to plug another one")

    def learn(
        self: SelfHookedMADDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfHookedMADDPG:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name or type(self).__name__,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [*state_dicts, *self._hook_state_dicts()], [*variables, *self._hook_variables()]

    def set_parameters(
        self,
        load_path_or_dict: str | dict[str, Any],
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """
        Load saved parameters (SB3's ``set_parameters``), first checking the hook's modules part by part.

        :param load_path_or_dict: a saved ``.zip`` or the dict of state dicts read from one
        :param exact_match: every saved object must match one of the model's, and the other way round
        :param device: the torch device
        :raises SavedHookMismatchError: (a ValueError) when a saved hook module lacks a part the model's has, or
            holds one it has not
        """
        if isinstance(load_path_or_dict, dict) and exact_match:
            self._check_saved_hook(load_path_or_dict)
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)

    def _check_saved_hook(self, params: dict[str, Any]) -> None:
        # Torch would also refuse the state dict; this names the model and says what the mismatch means.
        for name in self._hook_state_dicts():
            module = recursive_getattr(self, name)
            if name not in params or not isinstance(module, th.nn.Module):
                continue  # an optimizer's state has no fixed keys; a missing object is named by SB3
            expected, saved = set(module.state_dict()), set(params[name])
            missing, extra = sorted(expected - saved), sorted(saved - expected)
            if missing or extra:
                parts = [f"lacks {missing}" if missing else "", f"holds {extra} besides" if extra else ""]
                raise SavedHookMismatchError(
                    f"the saved {name} {' and '.join(p for p in parts if p)}: the {type(self).__name__} being "
                    "loaded builds it with other parts from its arguments, so the file was written with other "
                    "settings or by another version of sb3-scic and cannot be loaded"
                )
