"""Mixing schedules eta_t of fictitious self-play: the probability of playing the RL best response at decision t.

``t`` counts the learner's *own* decisions, starting at 1 (the original code counts global simulation steps
from 0, shared by all bidders; with one decision per step the two differ by one).

* ``"harmonic"`` (default): ``eta_t = c / (c + t)``, ``c = 256`` as in the original code (paper-vs-code D10);
* ``"inverse"``: ``eta_t = 1 / t``, the paper's Alg. 1 (classical fictitious play's step size);
* a constant in ``[0, 1]`` (NFSP's "anticipatory parameter");
* any callable ``t -> eta`` (checked to return a number in ``[0, 1]`` at every call).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["ETA_SCHEDULES", "EtaSchedule", "make_eta_schedule"]

ETA_SCHEDULES = ("harmonic", "inverse")


def _check_t(t: Any) -> np.ndarray:
    array = np.asarray(t)
    if array.dtype == np.bool_ or not np.issubdtype(array.dtype, np.integer):
        raise TypeError(f"t (decision index) must be an int or an integer array, got {t!r}")
    if array.size and array.min() < 1:
        raise ValueError(f"t (decision index) starts at 1, got t={int(array.min())}")
    return array.astype(np.float64)


class EtaSchedule:
    """
    A mixing schedule ``t -> eta_t`` in ``[0, 1]``; ``t >= 1`` counts the learner's own decisions.

    Call it with an int to get a float, or use :meth:`values` on an integer array.

    :param name: ``"harmonic"``, ``"inverse"``, ``"constant"`` or ``"callable"``
    :param c: the harmonic schedule's constant (unused otherwise)
    :param value: the constant's value (unused otherwise)
    :param function: the user's function (``"callable"`` only)
    """

    def __init__(
        self,
        name: str,
        c: float = 256.0,
        value: float = 1.0,
        function: Callable[[int], float] | None = None,
    ) -> None:
        self.name = name
        self.c = c
        self.value = value
        self.function = function

    def values(self, t: np.ndarray | int) -> np.ndarray:
        """
        :param t: decision indices (>= 1)
        :return: ``eta_t`` for every entry, float64, same shape as ``t``
        """
        t_float = _check_t(t)
        if self.name == "harmonic":
            return self.c / (self.c + t_float)
        if self.name == "inverse":
            return 1.0 / t_float
        if self.name == "constant":
            return np.full(t_float.shape, self.value)
        assert self.function is not None
        flat = [float(self.function(int(k))) for k in np.asarray(t).reshape(-1)]
        out = np.asarray(flat, dtype=np.float64).reshape(t_float.shape)
        bad = ~((out >= 0.0) & (out <= 1.0))  # also catches NaN
        if bad.any():
            first = int(np.flatnonzero(bad.reshape(-1))[0])
            raise ValueError(
                f"eta schedule {self.function!r} returned eta={flat[first]!r} at t={int(np.asarray(t).reshape(-1)[first])}; "
                "eta must lie in [0, 1]"
            )
        return out

    def __call__(self, t: int) -> float:
        return float(self.values(t))

    def __repr__(self) -> str:
        if self.name == "harmonic":
            return f"EtaSchedule(harmonic: c / (c + t), c={self.c})"
        if self.name == "inverse":
            return "EtaSchedule(inverse: 1 / t)"
        if self.name == "constant":
            return f"EtaSchedule(constant: {self.value})"
        return f"EtaSchedule(callable: {self.function!r})"


def make_eta_schedule(
    spec: str | float | EtaSchedule | Callable[[int], float] = "harmonic", c: float = 256.0
) -> EtaSchedule:
    """
    Build the FSP mixing schedule ``eta_t`` (probability of playing the RL best response at decision ``t``).

    :param spec: ``"harmonic"`` (``c / (c + t)``, the original code's, default), ``"inverse"`` (``1 / t``, the
        paper's), a constant in ``[0, 1]``, an :class:`EtaSchedule` (returned as is) or a callable ``t -> eta``
    :param c: the harmonic constant (> 0, finite); 256 in the original code
    :return: the schedule; ``schedule(t)`` for ``t >= 1``
    :raises ValueError: unknown name, constant outside ``[0, 1]``, ``c <= 0``
    :raises TypeError: ``spec`` of an unsupported type
    """
    if isinstance(spec, EtaSchedule):
        return spec
    if isinstance(spec, str):
        if spec not in ETA_SCHEDULES:
            raise ValueError(
                f"eta schedule name must be one of {ETA_SCHEDULES} (or a constant in [0, 1]), got {spec!r}"
            )
        if spec == "harmonic":
            if isinstance(c, bool) or not isinstance(c, (int, float, np.floating, np.integer)):
                raise TypeError(f"c (harmonic eta constant) must be a number, got {c!r}")
            if not (math.isfinite(float(c)) and float(c) > 0.0):
                raise ValueError(f"c (harmonic eta constant) must be finite and > 0, got {c!r}")
            return EtaSchedule("harmonic", c=float(c))
        return EtaSchedule("inverse")
    if isinstance(spec, bool):
        raise TypeError(f"eta must be a schedule name, a number in [0, 1] or a callable, got {spec!r}")
    if isinstance(spec, (int, float, np.floating, np.integer)):
        if not (0.0 <= float(spec) <= 1.0):  # also rejects NaN
            raise ValueError(f"constant eta must lie in [0, 1], got eta={spec!r}")
        return EtaSchedule("constant", value=float(spec))
    if callable(spec):
        return EtaSchedule("callable", function=spec)
    raise TypeError(f"eta must be a schedule name, a number in [0, 1] or a callable, got {spec!r}")
