"""``AuctionConfig``: the frozen, validated configuration of the repeated-auction game.

The defaults are the paper's first-price reverse (FP) game. Presets build the paper's second-price forward (SP)
game, the textbook auctions with private values (forward and procurement) and the original code's rules
(``rules="original"``, see ``docs/rules.md``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["MAX_MONEY", "AuctionConfig"]

#: Largest money amount a field may hold (prices, costs, reserves, values, penalty). A game's sums and the Jain
#: index's squares of payments stay far inside float64 with it, so a step cannot overflow to inf or NaN.
MAX_MONEY = 1e12

_MECHANISMS = ("first_price", "second_price")
_DIRECTIONS = ("reverse", "forward")
_MODES = ("paper", "textbook")
_RULES = ("paper", "original")
_DURATION_RULES = ("action", "fixed")
_SIGNALS = ("payoff", "fairness")
_DISTRIBUTIONS = ("uniform",)


def _fail(field: str, value: Any, allowed: str) -> ValueError:
    return ValueError(f"AuctionConfig.{field}={value!r} is invalid: must be {allowed}")


def _as_int(field: str, value: Any, low: int, allowed: str | None = None) -> int:
    allowed = allowed or f"an integer >= {low}"
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        # Accept integral floats coming from YAML/JSON (e.g. ``5.0``), nothing else.
        if isinstance(value, float) and math.isfinite(value) and value == int(value):
            value = int(value)
        else:
            raise _fail(field, value, allowed)
    value = int(value)
    if value < low:
        raise _fail(field, value, allowed)
    return value


def _as_float(
    field: str,
    value: Any,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    allow_inf: bool = False,
    allowed: str | None = None,
) -> float:
    if allowed is None:
        lo = f"> {low:g}" if low_open else f">= {low:g}"
        bounds = lo if high == math.inf else f"in [{low:g}, {high:g}]"
        allowed = f"a finite number {bounds}" + (" (or math.inf)" if allow_inf else "")
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _fail(field, value, allowed)
    value = float(value)
    if math.isnan(value):
        raise _fail(field, value, allowed)
    if math.isinf(value):
        if allow_inf and value > 0:
            return value
        raise _fail(field, value, allowed)
    if value < low or (low_open and value == low) or value > high:
        raise _fail(field, value, allowed)
    return value


def _as_choice(field: str, value: Any, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise _fail(field, value, "one of " + ", ".join(repr(c) for c in choices))
    return value


@dataclass(frozen=True)
class AuctionConfig:
    """Configuration of the repeated auction (one commodity per step, ``n_bidders`` seats).

    All money amounts are in the same units as prices. Defaults are the paper's FP game.

    :param n_bidders: number of seats (>= 1)
    :param mechanism: ``"first_price"`` or ``"second_price"``
    :param direction: ``"reverse"`` (procurement: the best ask wins, bidders are sellers and receive the payment)
        or ``"forward"`` (highest bid wins, bidders are buyers)
    :param mode: ``"paper"`` (reserve pools, durations, the paper's payoffs) or ``"textbook"`` (private values
        drawn each step, quasi-linear utility)
    :param rules: ``"paper"`` (the paper's rules, implemented as written) or ``"original"`` (the original code's
        resolution quirks; only with ``mode="paper"``)
    :param initial_reserve: starting reserve pool (> 0; ``math.inf`` = unlimited: no bankruptcy, no price cap)
    :param carrying_cost: cost charged every step to every bidder (>= 0)
    :param joining_cost: cost paid by every losing participant (>= 0)
    :param entry_cost: cost paid by every participant, winner included (>= 0)
    :param backoff_cost: cost paid once per backoff decision (>= 0)
    :param min_price: lowest admissible price (>= 0)
    :param max_price: highest admissible price (> min_price)
    :param max_duration: longest service duration a bidder may request (>= 1)
    :param duration_rule: ``"action"`` (the bidder chooses 1..max_duration) or ``"fixed"``
    :param fixed_duration: service duration under ``duration_rule="fixed"`` (>= 0; 0 = no occupancy)
    :param game_length: steps per game T (>= 1)
    :param backoff_threshold: submit iff alpha >= threshold; one value or one per seat, each in [0, 1]
    :param max_backoff_duration: longest backoff in steps (>= 1)
    :param bankruptcy_penalty: penalty booked when a reserve is depleted (>= 0)
    :param extrinsic_signal: ``"payoff"`` (own game payoff at game over) or ``"fairness"`` (Jain index of payments
        at game end)
    :param scoring: name of a scoring rule in ``mechanisms.SCORING_RULES`` (``"default"`` picks per game)
    :param value_distribution: distribution of private values (textbook mode): ``"uniform"``
    :param value_low: lower bound of the private values (>= 0)
    :param value_high: upper bound of the private values (> value_low)
    :param reserve_price: forward: minimum acceptable bid; reverse: maximum acceptable ask; ``None`` = none
    :param jain_empty_value: Jain index reported when nobody received a payment, in [0, 1]
    """

    n_bidders: int = 6
    mechanism: str = "first_price"
    direction: str = "reverse"
    mode: str = "paper"
    rules: str = "paper"
    initial_reserve: float = 20.0
    carrying_cost: float = 1.0
    joining_cost: float = 5.0
    entry_cost: float = 0.0
    backoff_cost: float = 0.0
    min_price: float = 0.1
    max_price: float = 10.0
    max_duration: int = 5
    duration_rule: str = "action"
    fixed_duration: int = 5
    game_length: int = 150
    backoff_threshold: float | tuple[float, ...] = 0.1
    max_backoff_duration: int = 5
    bankruptcy_penalty: float = 10.0
    extrinsic_signal: str = "payoff"
    scoring: str = "default"
    value_distribution: str = "uniform"
    value_low: float = 0.0
    value_high: float = 1.0
    reserve_price: float | None = None
    jain_empty_value: float = 1.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: normalised values are written once, here
        set_(self, "n_bidders", _as_int("n_bidders", self.n_bidders, 1))
        set_(self, "mechanism", _as_choice("mechanism", self.mechanism, _MECHANISMS))
        set_(self, "direction", _as_choice("direction", self.direction, _DIRECTIONS))
        set_(self, "mode", _as_choice("mode", self.mode, _MODES))
        set_(self, "rules", _as_choice("rules", self.rules, _RULES))
        set_(
            self,
            "initial_reserve",
            _as_float(
                "initial_reserve",
                self.initial_reserve,
                0.0,
                MAX_MONEY,
                low_open=True,
                allow_inf=True,
                allowed=f"a finite number in (0, {MAX_MONEY:g}] (or math.inf)",
            ),
        )
        for name in ("carrying_cost", "joining_cost", "entry_cost", "backoff_cost", "bankruptcy_penalty"):
            set_(self, name, _as_float(name, getattr(self, name), 0.0, MAX_MONEY))
        set_(self, "min_price", _as_float("min_price", self.min_price, 0.0, MAX_MONEY))
        set_(
            self,
            "max_price",
            _as_float(
                "max_price",
                self.max_price,
                0.0,
                MAX_MONEY,
                low_open=True,
                allowed=f"a finite number in (0, {MAX_MONEY:g}]",
            ),
        )
        if self.max_price <= self.min_price:
            raise _fail("max_price", self.max_price, f"a finite number > min_price={self.min_price:g}")
        set_(self, "max_duration", _as_int("max_duration", self.max_duration, 1))
        set_(self, "duration_rule", _as_choice("duration_rule", self.duration_rule, _DURATION_RULES))
        set_(self, "fixed_duration", _as_int("fixed_duration", self.fixed_duration, 0))
        set_(self, "game_length", _as_int("game_length", self.game_length, 1))
        set_(self, "backoff_threshold", self._validated_threshold(self.backoff_threshold))
        set_(self, "max_backoff_duration", _as_int("max_backoff_duration", self.max_backoff_duration, 1))
        set_(self, "extrinsic_signal", _as_choice("extrinsic_signal", self.extrinsic_signal, _SIGNALS))
        set_(
            self,
            "value_distribution",
            _as_choice("value_distribution", self.value_distribution, _DISTRIBUTIONS),
        )
        set_(self, "value_low", _as_float("value_low", self.value_low, 0.0, MAX_MONEY))
        set_(
            self,
            "value_high",
            _as_float(
                "value_high",
                self.value_high,
                0.0,
                MAX_MONEY,
                low_open=True,
                allowed=f"a finite number in (0, {MAX_MONEY:g}]",
            ),
        )
        if self.value_high <= self.value_low:
            raise _fail("value_high", self.value_high, f"a finite number > value_low={self.value_low:g}")
        if self.reserve_price is not None:
            set_(
                self,
                "reserve_price",
                _as_float(
                    "reserve_price",
                    self.reserve_price,
                    self.min_price,
                    self.max_price,
                    allowed=f"None or a finite number in [min_price={self.min_price:g}, max_price={self.max_price:g}]",
                ),
            )
        set_(self, "jain_empty_value", _as_float("jain_empty_value", self.jain_empty_value, 0.0, 1.0))
        self._validate_scoring()
        self._validate_combinations()

    # ------------------------------------------------------------------ validation helpers
    def _validated_threshold(self, value: Any) -> float | tuple[float, ...]:
        allowed = f"a number in [0, 1] or a sequence of n_bidders={self.n_bidders} numbers in [0, 1]"
        if isinstance(value, (str, bytes)):
            raise _fail("backoff_threshold", value, allowed)
        if isinstance(value, (list, tuple, np.ndarray)):
            items = (
                list(np.asarray(value, dtype=object).ravel())
                if isinstance(value, np.ndarray)
                else list(value)
            )
            if len(items) != self.n_bidders:
                raise _fail("backoff_threshold", value, allowed)
            return tuple(_as_float("backoff_threshold", v, 0.0, 1.0, allowed=allowed) for v in items)
        return _as_float("backoff_threshold", value, 0.0, 1.0, allowed=allowed)

    def _validate_scoring(self) -> None:
        # Imported here: mechanisms must stay importable without the config (no cycle at import time).
        from sb3_draco.envs.mechanisms import SCORING_RULES

        names = ("default", *sorted(SCORING_RULES))
        if not isinstance(self.scoring, str) or self.scoring not in names:
            raise _fail("scoring", self.scoring, "one of " + ", ".join(repr(n) for n in names))
        if self.mechanism == "second_price" and self.scoring != "default":
            rule = SCORING_RULES[self.scoring]
            if rule.critical_price is None:
                raise _fail(
                    "scoring",
                    self.scoring,
                    "a scoring rule with a critical_price function when mechanism='second_price'",
                )
        if (
            self.scoring == "duration_per_price"
            and self.duration_rule == "fixed"
            and self.fixed_duration == 0
        ):
            # Every score would be 0 (price * 0 or 0 / price): the auction could not rank the bids, and the
            # second price's critical price would be 0 / 0.
            raise _fail(
                "fixed_duration",
                self.fixed_duration,
                "an integer >= 1 with scoring='duration_per_price' and duration_rule='fixed'",
            )

    def _validate_combinations(self) -> None:
        if self.rules == "original":
            if self.mode != "paper":
                raise _fail(
                    "rules", self.rules, "'paper' when mode='textbook' ('original' needs mode='paper')"
                )
            if (self.mechanism, self.direction) not in (
                ("first_price", "reverse"),
                ("second_price", "forward"),
            ):
                raise _fail(
                    "rules",
                    self.rules,
                    "'paper' unless (mechanism, direction) is ('first_price', 'reverse') or "
                    "('second_price', 'forward'): the original code has only these two games",
                )
            wanted = "action" if self.mechanism == "first_price" else "fixed"
            if self.duration_rule != wanted:
                raise _fail(
                    "duration_rule",
                    self.duration_rule,
                    f"{wanted!r} with rules='original' and mechanism={self.mechanism!r}",
                )
            if self.scoring != "default":
                raise _fail(
                    "scoring", self.scoring, "'default' with rules='original' (it has its own winner rule)"
                )

    # ------------------------------------------------------------------ derived quantities
    @property
    def thresholds(self) -> np.ndarray:
        """Backoff threshold of every seat, shape ``(n_bidders,)``."""
        if isinstance(self.backoff_threshold, tuple):
            return np.asarray(self.backoff_threshold, dtype=np.float64)
        return np.full(self.n_bidders, float(self.backoff_threshold), dtype=np.float64)

    @property
    def forward(self) -> bool:
        """True for a forward auction (highest bid wins)."""
        return self.direction == "forward"

    @property
    def textbook(self) -> bool:
        """True in textbook mode (private values, quasi-linear utility)."""
        return self.mode == "textbook"

    @property
    def unlimited_reserve(self) -> bool:
        """True when the reserve pool is unlimited (no bankruptcy, no price cap)."""
        return math.isinf(self.initial_reserve)

    @property
    def duration_cap(self) -> int:
        """Longest service duration that can occur."""
        return self.max_duration if self.duration_rule == "action" else self.fixed_duration

    @property
    def payoff_scale(self) -> float:
        """Normaliser of payoffs in observations: ``max_price * max(duration_cap, 1)`` (paper), ``value_high``
        (textbook)."""
        if self.textbook:
            return float(self.value_high)
        return float(self.max_price * max(self.duration_cap, 1))

    @property
    def scoring_rule_name(self) -> str:
        """The scoring rule actually used (``"default"`` resolved)."""
        from sb3_draco.envs.mechanisms import resolve_scoring_name

        return resolve_scoring_name(self.scoring, self.forward, self.mode, self.duration_rule)

    # ------------------------------------------------------------------ presets
    @classmethod
    def paper_fp(cls, **changes: Any) -> AuctionConfig:
        """The paper's first-price reverse auction: the bidder chooses its service duration."""
        return cls(**changes)

    @classmethod
    def paper_sp(cls, **changes: Any) -> AuctionConfig:
        """The paper's second-price forward auction with a fixed service duration of 5."""
        base: dict[str, Any] = {
            "mechanism": "second_price",
            "direction": "forward",
            "duration_rule": "fixed",
            "fixed_duration": 5,
        }
        return cls(**{**base, **changes})

    @classmethod
    def _textbook(
        cls, mechanism: str, direction: str, n_bidders: int, changes: dict[str, Any]
    ) -> AuctionConfig:
        base: dict[str, Any] = {
            "n_bidders": n_bidders,
            "mechanism": mechanism,
            "direction": direction,
            "mode": "textbook",
            "initial_reserve": math.inf,
            "carrying_cost": 0.0,
            "joining_cost": 0.0,
            "entry_cost": 0.0,
            "backoff_cost": 0.0,
            "min_price": 0.0,
            "max_price": 1.0,
            "duration_rule": "fixed",
            "fixed_duration": 0,
            "game_length": 100,
            "backoff_threshold": 0.0,
            "bankruptcy_penalty": 0.0,
            "value_low": 0.0,
            "value_high": 1.0,
        }
        return cls(**{**base, **changes})

    @classmethod
    def textbook_fp(cls, n_bidders: int = 6, **changes: Any) -> AuctionConfig:
        """Textbook first-price forward auction, values U[0, 1], always participate, no costs."""
        return cls._textbook("first_price", "forward", n_bidders, changes)

    @classmethod
    def textbook_sp(cls, n_bidders: int = 6, **changes: Any) -> AuctionConfig:
        """Textbook second-price (Vickrey) forward auction, values U[0, 1]."""
        return cls._textbook("second_price", "forward", n_bidders, changes)

    @classmethod
    def textbook_fp_reverse(cls, n_bidders: int = 6, **changes: Any) -> AuctionConfig:
        """Textbook first-price procurement auction (lowest ask wins), costs U[0, 1]."""
        return cls._textbook("first_price", "reverse", n_bidders, changes)

    @classmethod
    def textbook_sp_reverse(cls, n_bidders: int = 6, **changes: Any) -> AuctionConfig:
        """Textbook second-price procurement auction (lowest ask wins, paid the second-lowest ask)."""
        return cls._textbook("second_price", "reverse", n_bidders, changes)

    @classmethod
    def original_fp(cls, **changes: Any) -> AuctionConfig:
        """The original code's FP game (``rules="original"``): no penalty, Jain 0.5 when empty."""
        base: dict[str, Any] = {
            "rules": "original",
            "bankruptcy_penalty": 0.0,
            "jain_empty_value": 0.5,
            "max_backoff_duration": 1,
        }
        return cls(**{**base, **changes})

    @classmethod
    def original_sp(cls, **changes: Any) -> AuctionConfig:
        """The original code's SP game (``rules="original"``), fixed duration 5."""
        base: dict[str, Any] = {
            "rules": "original",
            "mechanism": "second_price",
            "direction": "forward",
            "duration_rule": "fixed",
            "fixed_duration": 5,
            "bankruptcy_penalty": 0.0,
            "jain_empty_value": 0.5,
            "max_backoff_duration": 1,
        }
        return cls(**{**base, **changes})

    # ------------------------------------------------------------------ copies and I/O
    def replace(self, **changes: Any) -> AuctionConfig:
        """A copy with some fields changed (validated again)."""
        unknown = sorted(set(changes) - set(self.field_names()))
        if unknown:
            raise ValueError(
                f"AuctionConfig.replace got unknown field(s) {unknown}; allowed: {', '.join(self.field_names())}"
            )
        return dataclasses.replace(self, **changes)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of all fields, in order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python dict (tuples become lists)."""
        out: dict[str, Any] = {}
        for name in self.field_names():
            value = getattr(self, name)
            out[name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AuctionConfig:
        """Build from a dict; unknown keys raise ``ValueError`` listing the allowed keys."""
        if not isinstance(data, dict):
            raise ValueError(f"AuctionConfig.from_dict expects a dict, got {type(data).__name__}")
        unknown = sorted(set(data) - set(cls.field_names()))
        if unknown:
            raise ValueError(
                f"AuctionConfig.from_dict got unknown key(s) {unknown}; allowed keys: {', '.join(cls.field_names())}"
            )
        return cls(**data)

    def save(self, path: str | Path) -> None:
        """Write to ``.yaml``/``.yml`` or ``.json`` (``inf`` is kept: YAML ``.inf``, JSON the string ``"inf"``)."""
        path = Path(path)
        data = self.to_dict()
        kind = _file_kind(path)
        if kind == "yaml":
            import yaml

            path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
        else:
            encoded = {k: _encode_json_float(v) for k, v in data.items()}
            path.write_text(json.dumps(encoded, indent=2, allow_nan=False) + "\n", encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> AuctionConfig:
        """Read a file written by :meth:`save` (or by hand)."""
        path = Path(path)
        kind = _file_kind(path)
        text = path.read_text(encoding="utf-8")
        if kind == "yaml":
            import yaml

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
            if isinstance(data, dict):
                data = {k: _decode_json_float(v) for k, v in data.items()}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping of AuctionConfig fields, got {type(data).__name__}")
        return cls.from_dict(data)


def _file_kind(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return "yaml"
    if suffix == ".json":
        return "json"
    raise ValueError(
        f"AuctionConfig file {str(path)!r}: suffix {suffix!r} is invalid: must be .yaml, .yml or .json"
    )


def _encode_json_float(value: Any) -> Any:
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value


def _decode_json_float(value: Any) -> Any:
    if isinstance(value, str) and value.lower() in ("inf", "+inf", "infinity", "-inf", "-infinity"):
        return float(value)
    return value
