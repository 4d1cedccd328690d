"""VecNormalize-style persistence shared by the learnable reward wrappers (curiosity, credit assignment)."""

from __future__ import annotations

import inspect
import pickle
from typing import Any, ClassVar, TypeVar

import torch as th
from stable_baselines3.common import utils
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvWrapper
from torch import nn

SelfPersistentWrapper = TypeVar("SelfPersistentWrapper", bound="PersistentVecEnvWrapper")


class PersistentVecEnvWrapper(VecEnvWrapper):
    """
    A ``VecEnvWrapper`` that pickles itself without its ``venv`` (VecEnvs are in general not picklable), like
    ``VecNormalize``: ``save(path)``, ``load(path, venv)`` and ``set_venv(venv)``.

    Subclasses list their per-step data in ``_runtime_keys`` (not saved), rebuild it in ``_reset_runtime`` and
    return the torch modules that ``load(..., device=...)`` moves in ``_modules``.
    """

    _runtime_keys: ClassVar[tuple[str, ...]] = ()
    device: th.device

    def _reset_runtime(self) -> None:
        """(Re)create the per-env runtime data for ``self.num_envs`` envs."""

    def _modules(self) -> list[nn.Module]:
        """The torch modules of the wrapper."""
        return []

    def __getstate__(self) -> dict[str, Any]:
        """State for pickling, without ``venv`` nor the per-step runtime data."""
        state = self.__dict__.copy()
        del state["venv"]
        del state["class_attributes"]
        for key in self._runtime_keys:
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore a pickled state; call :meth:`set_venv` before use."""
        self.__dict__.update(state)
        for key in self._runtime_keys:
            setattr(self, key, None)
        self.venv = None  # type: ignore[assignment]

    def set_venv(self, venv: VecEnv) -> None:
        """
        Set the VecEnv to wrap after unpickling (runtime data start empty).

        :param venv: a VecEnv with the same observation and action spaces
        """
        if self.venv is not None:
            raise ValueError(f"Trying to set venv of an already initialised {type(self).__name__} wrapper.")
        utils.check_shape_equal(self.observation_space, venv.observation_space)
        if venv.action_space != self.action_space:
            raise ValueError(
                f"action space mismatch: saved {self.action_space}, new venv {venv.action_space}"
            )
        self.venv = venv
        self.num_envs = venv.num_envs
        self.class_attributes = dict(inspect.getmembers(self.__class__))
        self.render_mode = venv.render_mode
        self._reset_runtime()

    def save(self, save_path: str) -> None:
        """
        Pickle the wrapper (modules, optimisers, statistics, buffers, settings).

        :param save_path: file to write
        """
        with open(save_path, "wb") as file_handler:
            pickle.dump(self, file_handler)

    @classmethod
    def load(
        cls: type[SelfPersistentWrapper], load_path: str, venv: VecEnv, device: th.device | str | None = None
    ) -> SelfPersistentWrapper:
        """
        Load a saved wrapper and wrap ``venv`` with it.

        :param load_path: file written by :meth:`save`
        :param venv: the VecEnv to wrap
        :param device: move the modules to this device (default: keep)
        :return: the wrapper
        """
        with open(load_path, "rb") as file_handler:
            wrapper = pickle.load(file_handler)
        if not isinstance(wrapper, cls):
            raise TypeError(f"{load_path} does not hold a {cls.__name__}, got {type(wrapper)}")
        if device is not None:
            wrapper.device = get_device(device)
            for module in wrapper._modules():
                module.to(wrapper.device)
        wrapper.set_venv(venv)
        return wrapper
