"""Mapping between a view's normalised action vector in ``[0, 1]^k`` and the engine's actions.

Components, in order: ``alpha`` (only if the backoff decision is part of the action), ``price``, ``duration``
(only if ``duration_rule == "action"`` under ``rules="paper"``; under ``rules="original"`` the engine derives
the duration from alpha). Engine actions are ``(alpha, price, duration)`` in semantic units (see
``docs/architecture.md``).

Price mappings (``action_mode``):

* ``"absolute"``: ``price = min_price + a * (max_price - min_price)``.
* ``"shading"`` (textbook mode only): forward ``price = a * shading_max * value`` (default ``shading_max=1.5``:
  truthful bidding is ``a = 2/3``, the FP BNE ``(n-1)/n * v`` is ``a = 5/9`` for n = 6). Reverse, two forms:
  ``reverse_shading="cost"`` (default, the contract's form) ``ask = a * shading_max * cost`` (default
  ``shading_max=2.0``: truthful ``a = 1/2``; the FP BNE ``(1 + 5c)/6`` is interior only for costs
  ``c >= 1/(6 * shading_max - 5)`` = 1/7, because the ratio BNE / cost is unbounded as c -> 0);
  ``reverse_shading="mirror"`` ``ask = value_high - a * shading_max * (value_high - cost)`` (default
  ``shading_max=1.5``: shading of the "mirror value" ``value_high - c``; truthful ``a = 2/3``, the FP BNE is
  ``a = 5/9`` for every cost, i.e. always interior).

Out-of-range rule: a view clips its action to the Box (exactly as SB3 does for Box actions) and reports the
number of clipped entries; NaN/inf raise ``ValueError``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_draco.envs.config import AuctionConfig

__all__ = ["ActionLayout", "ActionMap"]

_MODES = ("absolute", "shading")
_REVERSE_SHADING = ("cost", "mirror")


class ActionMap:
    """Maps normalised view actions to engine actions for one :class:`AuctionConfig`.

    :param config: the game configuration
    :param action_mode: ``"absolute"`` or ``"shading"`` (textbook mode only)
    :param backoff: include the backoff decision ``alpha`` in the action (default: True in paper mode, False in
        textbook mode, where alpha = 1, i.e. always participate)
    :param shading_max: largest shading factor (default 1.5 forward, 2.0 reverse ``"cost"``, 1.5 reverse
        ``"mirror"``)
    :param reverse_shading: reverse-auction shading form, ``"cost"`` or ``"mirror"`` (see the module doc)
    """

    def __init__(
        self,
        config: AuctionConfig,
        action_mode: str = "absolute",
        backoff: bool | None = None,
        shading_max: float | None = None,
        reverse_shading: str = "cost",
    ) -> None:
        if not isinstance(config, AuctionConfig):
            raise TypeError(f"ActionMap: config={config!r} is invalid: must be an AuctionConfig")
        if action_mode not in _MODES:
            raise ValueError(f"ActionMap: action_mode={action_mode!r} is invalid: must be one of {_MODES}")
        if action_mode == "shading" and not config.textbook:
            raise ValueError(
                f"ActionMap: action_mode='shading' is invalid with mode={config.mode!r}: shading needs private "
                "values, i.e. mode='textbook'"
            )
        if reverse_shading not in _REVERSE_SHADING:
            raise ValueError(
                f"ActionMap: reverse_shading={reverse_shading!r} is invalid: must be one of {_REVERSE_SHADING}"
            )
        if backoff is None:
            backoff = not config.textbook
        if not isinstance(backoff, (bool, np.bool_)):
            raise TypeError(f"ActionMap: backoff={backoff!r} is invalid: must be a bool or None")
        if shading_max is None:
            shading_max = 2.0 if (not config.forward and reverse_shading == "cost") else 1.5
        if isinstance(shading_max, bool) or not isinstance(
            shading_max, (int, float, np.floating, np.integer)
        ):
            raise ValueError(
                f"ActionMap: shading_max={shading_max!r} is invalid: must be a finite number > 0"
            )
        shading_max = float(shading_max)
        if not np.isfinite(shading_max) or shading_max <= 0:
            raise ValueError(
                f"ActionMap: shading_max={shading_max!r} is invalid: must be a finite number > 0"
            )
        self.config = config
        self.action_mode = action_mode
        self.backoff = bool(backoff)
        self.shading_max = shading_max
        self.reverse_shading = reverse_shading
        names: list[str] = []
        if self.backoff:
            names.append("alpha")
        names.append("price")
        if config.duration_rule == "action" and config.rules == "paper":
            names.append("duration")
        self.components: tuple[str, ...] = tuple(names)
        self._index = {name: i for i, name in enumerate(names)}
        self.action_space = spaces.Box(0.0, 1.0, (len(names),), np.float32)

    @property
    def size(self) -> int:
        """Number of action components k."""
        return len(self.components)

    @property
    def needs_values(self) -> bool:
        """True when :meth:`to_engine` needs the private values (shading)."""
        return self.action_mode == "shading"

    # ------------------------------------------------------------------ checks
    def _as_matrix(self, actions: Any, name: str) -> tuple[np.ndarray, bool]:
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(
                f"ActionMap.{name}: actions of type {type(actions).__name__} are invalid: must be a numeric array"
            ) from None
        single = a.ndim == 1
        if single:
            a = a[None, :]
        if a.ndim != 2 or a.shape[1] != self.size:
            raise ValueError(
                f"ActionMap.{name}: actions.shape={np.shape(actions)} is invalid: expected (m, {self.size}) or "
                f"({self.size},) for components {self.components}"
            )
        return a, single

    def clip(self, actions: Any) -> tuple[np.ndarray, int]:
        """Apply the out-of-range rule: clip to ``[0, 1]`` (the Box); NaN/inf raise ``ValueError``.

        :param actions: ``(m, k)`` or ``(k,)`` normalised actions
        :return: the clipped copy (same shape) and the number of entries that were out of range
        """
        a, single = self._as_matrix(actions, "clip")
        finite = np.isfinite(a)
        if not finite.all():
            i, j = (int(v) for v in np.argwhere(~finite)[0])
            raise ValueError(
                f"ActionMap.clip: action[{i}, {j}] ({self.components[j]}) = {a[i, j]} is invalid: must be finite "
                "(NaN/inf are reported, never clipped)"
            )
        clipped = np.clip(a, 0.0, 1.0)
        n_clipped = int(np.count_nonzero(clipped != a))
        return (clipped[0] if single else clipped), n_clipped

    # ------------------------------------------------------------------ mapping
    def to_engine(self, actions: Any, values: Any = None) -> np.ndarray:
        """Engine actions ``(m, 3)`` (alpha, price, duration) from normalised actions ``(m, k)``.

        Entries outside ``[0, 1]`` are mapped linearly (the engine clips to its own ranges); call :meth:`clip`
        first to apply the view's rule. NaN/inf raise ``ValueError``.

        :param actions: ``(m, k)`` (or ``(k,)``) normalised actions
        :param values: ``(m,)`` private values (forward) or costs (reverse); needed for shading
        """
        a, single = self._as_matrix(actions, "to_engine")
        if not np.isfinite(a).all():
            i, j = (int(v) for v in np.argwhere(~np.isfinite(a))[0])
            raise ValueError(
                f"ActionMap.to_engine: action[{i}, {j}] ({self.components[j]}) = {a[i, j]} is invalid: must be finite"
            )
        cfg = self.config
        m = a.shape[0]
        out = np.empty((m, 3))
        out[:, 0] = a[:, self._index["alpha"]] if self.backoff else 1.0
        p = a[:, self._index["price"]]
        if self.action_mode == "absolute":
            out[:, 1] = cfg.min_price + p * (cfg.max_price - cfg.min_price)
        else:
            v = self._values(values, m)
            if cfg.forward or self.reverse_shading == "cost":
                out[:, 1] = p * self.shading_max * v
            else:
                out[:, 1] = cfg.value_high - p * self.shading_max * (cfg.value_high - v)
        if "duration" in self._index:
            out[:, 2] = 1.0 + np.rint(a[:, self._index["duration"]] * (cfg.max_duration - 1))
        else:
            out[:, 2] = float(cfg.fixed_duration) if cfg.duration_rule == "fixed" else 0.0
        return out[0] if single else out

    def from_engine(self, engine_actions: Any, values: Any = None) -> np.ndarray:
        """Inverse of :meth:`to_engine` (normalised ``(m, k)``; not clipped; durations map to their grid point).

        :param engine_actions: ``(m, 3)`` or ``(3,)`` engine actions
        :param values: ``(m,)`` private values/costs; needed for shading
        """
        e = np.asarray(engine_actions, dtype=np.float64)
        single = e.ndim == 1
        if single:
            e = e[None, :]
        if e.ndim != 2 or e.shape[1] != 3:
            raise ValueError(
                f"ActionMap.from_engine: engine_actions.shape={np.shape(engine_actions)} is invalid: expected (m, 3)"
            )
        cfg = self.config
        m = e.shape[0]
        out = np.empty((m, self.size))
        if self.backoff:
            out[:, self._index["alpha"]] = e[:, 0]
        if self.action_mode == "absolute":
            p = (e[:, 1] - cfg.min_price) / (cfg.max_price - cfg.min_price)
        else:
            v = self._values(values, m)
            with np.errstate(divide="ignore", invalid="ignore"):
                if cfg.forward or self.reverse_shading == "cost":
                    p = np.where(v > 0, e[:, 1] / (self.shading_max * v), 0.0)
                else:
                    gap = self.shading_max * (cfg.value_high - v)
                    p = np.where(gap > 0, (cfg.value_high - e[:, 1]) / gap, 0.0)
        out[:, self._index["price"]] = p
        if "duration" in self._index:
            span = max(cfg.max_duration - 1, 1)
            out[:, self._index["duration"]] = (e[:, 2] - 1.0) / span if cfg.max_duration > 1 else 0.0
        return out[0] if single else out

    def _values(self, values: Any, m: int) -> np.ndarray:
        if values is None:
            raise ValueError(
                "ActionMap: values=None is invalid with action_mode='shading': pass the private values"
            )
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        if v.shape != (m,):
            raise ValueError(f"ActionMap: values.shape={np.shape(values)} is invalid: expected ({m},)")
        if not np.isfinite(v).all():
            raise ValueError("ActionMap: values contain NaN/inf: they must be finite")
        return v

    def __repr__(self) -> str:
        return (
            f"ActionMap(components={self.components}, action_mode={self.action_mode!r}, "
            f"shading_max={self.shading_max}, reverse_shading={self.reverse_shading!r})"
        )


#: Alias: the layout of a view's action vector is described by the same object.
ActionLayout = ActionMap
