"""Text rendering of the views: one line of state per step (``render_mode="human"`` prints it, ``"ansi"``
returns it). The game has no picture; ``"rgb_array"`` stays unsupported."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["TEXT_RENDER_MODES", "check_render_mode", "seat_text"]

TEXT_RENDER_MODES: tuple[str, ...] = ("human", "ansi")


def check_render_mode(owner: str, render_mode: Any) -> str | None:
    """
    The render mode, or a ``TypeError`` for any other than ``None``, ``"human"`` and ``"ansi"`` (a TypeError, as
    for an unexpected keyword, so that SB3 retries ``gym.make`` without ``render_mode="rgb_array"``).

    :param owner: the view's name, for the message
    :param render_mode: the requested mode
    """
    if render_mode is None or render_mode in TEXT_RENDER_MODES:
        return render_mode
    raise TypeError(
        f"{owner}: render_mode={render_mode!r} is not supported: must be None, 'human' (prints one line per "
        "step) or 'ansi' (render() returns it)"
    )


def _number(x: float) -> str:
    return f"{x:.4g}"


def seat_text(info: Mapping[str, Any] | None) -> str:
    """
    What a seat did in the last step, from its step ``info`` (``"bid 5.55 won, paid 5.55, payoff -0.45"``).

    :param info: the seat's info of the last step (None: no step yet)
    """
    if not info:
        return "no step yet"
    if info.get("acted") is False:
        what = "busy"
    elif info.get("backed_off"):
        what = "backed off"
    elif info.get("price") is None:
        what = "no bid"
    elif info.get("won"):
        what = f"bid {_number(float(info['price']))} won, paid {_number(float(info.get('payment', 0.0)))}"
    else:
        what = f"bid {_number(float(info['price']))} lost"
    text = f"{what}, payoff {_number(float(info.get('payoff', 0.0)))}"
    if info.get("bankrupt"):
        text += ", bankrupt"
    if info.get("game_over"):
        text += f", game over (game payoff {_number(float(info.get('game_payoff', 0.0)))})"
    return text
