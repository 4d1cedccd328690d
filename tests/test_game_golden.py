"""Golden trajectories of ``AuctionGame``: any change of behaviour, however small, fails here.

Each case runs a few hundred steps of one configuration with seeded random actions that exercise the engine's
branches (backoff, out-of-range values, ties through prices on a coarse grid, bankruptcies, game ends, NaN in
rows the engine must ignore, ``active=`` masks that pull the games' clocks apart), and hashes every
``StepResult`` field of every step, then the final ``game.state``, ``game.observe()`` and the generator's state
(the random stream must be consumed identically). The digests were recorded with the former numpy engine
(``git show f48b7bb:envs/game.py``); the compiled engine reproduces them bit for bit (NaN payloads excepted:
every NaN hashes alike; signed zeros are compared exactly), except the cases whose digests were recomputed when
the engine got one step for every batch size: the former engine gave some zeros a sign that depended on the
batch size (a price -0.0 at a price floor +0.0 in textbook games of 64 games, an idle payoff -0.0 without
carrying cost in games of 1 and 7), and the compiled engine gives every batch size the signs of the same
formulas (every other number is equal: ``git log tests/test_game_golden.py`` has the comparison).

Regenerate (only for a deliberate, documented change of behaviour)::

    OMP_NUM_THREADS=1 .venv/bin/python tests/test_game_golden.py

prints the ``GOLDEN`` dict to paste below.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import zlib
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import STEP_RESULT_FIELDS, AuctionGame, StepResult
from sb3_draco.envs.mechanisms import SCORING_RULES, register_scoring_rule

STATE_FIELDS = (
    "reserve",
    "free",
    "values",
    "step_in_game",
    "occupied_left",
    "backoff_left",
    "pending",
    "pending_created",
    "clock",
)

STEPS = 130
RESET_AT = 120  # a reseeded reset near the end (clocks apart in the masked runs)
SIZES = (1, 7, 64)

# name -> config. Together they cover: FP/SP, forward/reverse, paper/textbook/original, duration as an action or
# fixed, both scoring rules, reserve prices, unlimited reserves, costs that are 0 or not, backoff (cost, per-seat
# thresholds), fairness and payoff signals, short games (many game ends), one and two seats.
CONFIGS: dict[str, Callable[[], AuctionConfig]] = {
    "paper_fp": AuctionConfig.paper_fp,
    "paper_sp": AuctionConfig.paper_sp,
    "paper_fp_costs": lambda: AuctionConfig.paper_fp(
        game_length=23,
        extrinsic_signal="fairness",
        backoff_cost=0.5,
        entry_cost=0.3,
        backoff_threshold=(0.0, 0.1, 0.3, 0.5, 0.05, 0.2),
        max_backoff_duration=3,
    ),
    "paper_sp_reserve_price": lambda: AuctionConfig.paper_sp(
        reserve_price=3.0, bankruptcy_penalty=0.0, game_length=31, initial_reserve=12.0
    ),
    "paper_fp_forward_price": lambda: AuctionConfig.paper_fp(direction="forward", scoring="price"),
    "paper_fp_forward_service": lambda: AuctionConfig.paper_fp(
        direction="forward", scoring="duration_per_price", game_length=29
    ),
    "paper_fp_odd_scores": lambda: AuctionConfig.paper_fp(
        direction="forward", duration_rule="fixed", scoring=ODD_RULE, game_length=45
    ),
    "paper_sp_reverse_action": lambda: AuctionConfig.paper_sp(
        direction="reverse", duration_rule="action", game_length=40
    ),
    "paper_fp_unlimited": lambda: AuctionConfig.paper_fp(initial_reserve=math.inf, game_length=37),
    "paper_fp_no_costs_reserve_price": lambda: AuctionConfig.paper_fp(
        reserve_price=6.0, carrying_cost=0.0, joining_cost=0.0, bankruptcy_penalty=0.0, game_length=50
    ),
    "paper_fp_one_seat": lambda: AuctionConfig.paper_fp(n_bidders=1, game_length=19),
    "paper_fp_free_carrying": lambda: AuctionConfig.paper_fp(carrying_cost=0.0, game_length=33),
    "textbook_fp": AuctionConfig.textbook_fp,
    "textbook_sp": AuctionConfig.textbook_sp,
    "textbook_fp_reverse": AuctionConfig.textbook_fp_reverse,
    "textbook_sp_reverse": AuctionConfig.textbook_sp_reverse,
    "textbook_sp_variant": lambda: AuctionConfig.textbook_sp(
        n_bidders=3,
        value_low=0.2,
        value_high=2.0,
        max_price=2.0,
        reserve_price=0.5,
        fixed_duration=2,
        backoff_threshold=0.2,
        extrinsic_signal="fairness",
        game_length=40,
        carrying_cost=0.1,
        joining_cost=0.05,
    ),
    "textbook_fp_two_seats": lambda: AuctionConfig.textbook_fp(n_bidders=2, game_length=15),
    "textbook_fp_negative_zero_floor": lambda: AuctionConfig.textbook_fp(min_price=-0.0, game_length=27),
    "textbook_fp_reverse_service": lambda: AuctionConfig.textbook_fp_reverse(
        scoring="duration_per_price", fixed_duration=2, game_length=33
    ),
    "original_fp": AuctionConfig.original_fp,
    "original_sp": AuctionConfig.original_sp,
    "original_fp_unlimited": lambda: AuctionConfig.original_fp(initial_reserve=math.inf, game_length=20),
    "original_sp_fairness": lambda: AuctionConfig.original_sp(
        extrinsic_signal="fairness", bankruptcy_penalty=2.0, game_length=25, entry_cost=0.4, backoff_cost=0.3
    ),
}

MASK_MODES = ("all", "masked")

# A user scoring rule with NaN scores (that game has no winner) and scores of -max float (the lowest finite
# score still wins), registered only while a trajectory runs: the Python scoring path.
ODD_RULE = "golden_odd_scores"
_LOWEST = -float(np.finfo(np.float64).max)


def _odd_score(price: np.ndarray, duration: np.ndarray, forward: bool) -> np.ndarray:
    return np.where(price > 9.0, np.nan, np.where(price < 1.5, _LOWEST, price))


@contextlib.contextmanager
def _odd_rule() -> Iterator[None]:
    register_scoring_rule(ODD_RULE, _odd_score, overwrite=True)
    try:
        yield
    finally:
        SCORING_RULES.pop(ODD_RULE, None)


def _canonical(x: np.ndarray) -> bytes:
    arr = np.ascontiguousarray(x)
    if arr.dtype.kind == "f":
        arr = np.where(np.isnan(arr), np.nan, arr).astype(arr.dtype)  # one NaN bit pattern
    return f"{arr.dtype.str}{arr.shape}".encode() + arr.tobytes()


def _hash_result(h: Any, r: StepResult) -> None:
    """All fields at once (cheap enough to hash every step): their dtypes and shapes, then their values as one
    float64 vector (exact for float32, bool and small ints) with one NaN bit pattern."""
    arrays = [getattr(r, name) for name in STEP_RESULT_FIELDS]
    h.update(str([(a.dtype.char, a.shape) for a in arrays]).encode())
    flat = np.concatenate(arrays, axis=None, dtype=np.float64)
    h.update(np.where(flat != flat, np.nan, flat).tobytes())


def random_actions(
    rng: np.random.Generator, cfg: AuctionConfig, B: int, free: np.ndarray, mask: np.ndarray | None
) -> np.ndarray:
    """Random engine actions: alpha and durations partly out of range, prices on a coarse grid (ties), NaN in some
    rows the engine must ignore (seats that are not free, inactive games)."""
    u = rng.random((4, B, cfg.n_bidders))
    lo, hi = cfg.min_price, cfg.max_price
    grid = (hi - lo) / 8.0
    a = np.stack(
        [
            u[0] * 1.3 - 0.1,
            np.round((lo - grid + u[1] * (hi - lo + 2 * grid)) / grid) * grid,
            np.floor(u[2] * (cfg.max_duration + 3)),
        ],
        axis=-1,
    )
    if u[3, 0, 0] < 0.3:  # ignored rows may hold anything
        ignored = ~free
        if mask is not None:
            ignored |= ~mask[:, None]
        a[ignored & (u[3] < 0.15)] = np.nan
    return a


def trajectory_digest(name: str, n_games: int, mask_mode: str) -> str:
    """Digest of a whole seeded trajectory: every StepResult field of every step, then the final state."""
    with _odd_rule():
        cfg = CONFIGS[name]()
        return _digest(cfg, name, n_games, mask_mode)


def _digest(cfg: AuctionConfig, name: str, n_games: int, mask_mode: str) -> str:
    seed = (
        zlib.crc32(name.encode()) % 10_000 + 100_000 * SIZES.index(n_games) + 17 * MASK_MODES.index(mask_mode)
    )
    game = AuctionGame(cfg, n_games=n_games, seed=seed)
    rng = np.random.default_rng(seed + 12345)
    h = hashlib.sha256()
    h.update(_canonical(game.reset()))
    free = np.ones((n_games, cfg.n_bidders), dtype=bool)
    for t in range(STEPS):
        mask: np.ndarray | None = None
        if mask_mode == "masked":
            u = rng.random()
            if u < 0.6:
                mask = rng.random(n_games) < 0.6
            elif u < 0.7:
                mask = np.ones(n_games, dtype=bool)
        elif t % 50 == 49:
            mask = np.ones(n_games, dtype=bool)  # the same as None
        result = game.step(random_actions(rng, cfg, n_games, free, mask), active=mask)
        _hash_result(h, result)
        free = result.free
        if t == RESET_AT:
            game.reset(seed=seed + 1)  # a reseeded reset mid-run (also from clocks apart)
            free = np.ones((n_games, cfg.n_bidders), dtype=bool)
    state = game.state
    for field in STATE_FIELDS:
        h.update(field.encode())
        h.update(_canonical(getattr(state, field)))
    h.update(repr(state.global_step).encode())
    h.update(_canonical(game.observe()))
    h.update(repr(game.rng.bit_generator.state).encode())
    return h.hexdigest()[:24]


CASES = [(name, B, mode) for name in CONFIGS for B in SIZES for mode in MASK_MODES]

# See the module docstring for where the digests come from and how to regenerate them.
GOLDEN: dict[str, str] = {
    "paper_fp-B1-all": "b8acbd6f5a563cd53c1cb7f2",
    "paper_fp-B1-masked": "6b50f794485ec9d8c649ce57",
    "paper_fp-B7-all": "44cca9d418da5b868b6813ad",
    "paper_fp-B7-masked": "9cd88294a8de2991d34927de",
    "paper_fp-B64-all": "7c53bc1aaa6100dcb56048c5",
    "paper_fp-B64-masked": "d0f10efaff3c7efc429f63a8",
    "paper_sp-B1-all": "0ad9ee40568de50ea057e224",
    "paper_sp-B1-masked": "bae7000f58bdb89963005524",
    "paper_sp-B7-all": "f1974cb868ed7190f6420932",
    "paper_sp-B7-masked": "6911f2d7d82f47418afd1c8e",
    "paper_sp-B64-all": "3b8617dd50bcdd820a1f92f3",
    "paper_sp-B64-masked": "bae413f07592e821912aa067",
    "paper_fp_costs-B1-all": "a182da003faca9ef7f1d4aae",
    "paper_fp_costs-B1-masked": "b88aa7398c179e667cb03437",
    "paper_fp_costs-B7-all": "c23fa42da56ecefb8cc8bd6c",
    "paper_fp_costs-B7-masked": "a8af0b152812dc8484554c93",
    "paper_fp_costs-B64-all": "0f211b8d950c371eba8e5565",
    "paper_fp_costs-B64-masked": "45a787a443b366eb46392f44",
    "paper_sp_reserve_price-B1-all": "6449f3b4c1a1b1e195eac912",
    "paper_sp_reserve_price-B1-masked": "bb8b7b5d2b79fe9f0a2a7903",
    "paper_sp_reserve_price-B7-all": "fae32d7cf00bb6909a3e6674",
    "paper_sp_reserve_price-B7-masked": "296ef6babbb8107d468386d0",
    "paper_sp_reserve_price-B64-all": "ac4c91da2dbe4f8f642433e5",
    "paper_sp_reserve_price-B64-masked": "0a824e26b4132a372418eddb",
    "paper_fp_forward_price-B1-all": "183cccde625fbcf03195f1df",
    "paper_fp_forward_price-B1-masked": "24f4fe5e0d98b6aedec95af8",
    "paper_fp_forward_price-B7-all": "db520d7b1cd8c7fdd72e7456",
    "paper_fp_forward_price-B7-masked": "36bc45111e51625ec9b0e3fb",
    "paper_fp_forward_price-B64-all": "d3cbf319dd8eb634b8df139d",
    "paper_fp_forward_price-B64-masked": "f8b8c67a16c3a9e83e16991a",
    "paper_fp_forward_service-B1-all": "fecae4a4ecec5036d54cc65a",
    "paper_fp_forward_service-B1-masked": "92bad8a01c2fea976f4960ae",
    "paper_fp_forward_service-B7-all": "7c0e6c0dafe8a84b0c215f7e",
    "paper_fp_forward_service-B7-masked": "0bcb59771b08dca9f4c4d7b1",
    "paper_fp_forward_service-B64-all": "0bfdccea597b0b3da16cf5ed",
    "paper_fp_forward_service-B64-masked": "13d6b91a6a6dfcbe66e95de5",
    "paper_fp_odd_scores-B1-all": "981c9e8d765603aacf065cce",
    "paper_fp_odd_scores-B1-masked": "70ae2bbc9c9854a13c4ff86d",
    "paper_fp_odd_scores-B7-all": "d09270226d163f5e8032ae3e",
    "paper_fp_odd_scores-B7-masked": "3480df91f7bbbcb37073b791",
    "paper_fp_odd_scores-B64-all": "45460180bddb325d93f82dc4",
    "paper_fp_odd_scores-B64-masked": "bd1cbdcff21bff2fb9efc25e",
    "paper_sp_reverse_action-B1-all": "e723316e7d139d9e7306c6e8",
    "paper_sp_reverse_action-B1-masked": "c707b71adbab4891f44fa952",
    "paper_sp_reverse_action-B7-all": "b01aedcf0be62c558e4107f4",
    "paper_sp_reverse_action-B7-masked": "ca5c353cdbf5aca185005e8b",
    "paper_sp_reverse_action-B64-all": "6e886be71f54f134114fb4a2",
    "paper_sp_reverse_action-B64-masked": "e3bb000e7f8ee6eb17f6cdbc",
    "paper_fp_unlimited-B1-all": "e4c067ede0b55eabcf722a92",
    "paper_fp_unlimited-B1-masked": "8bcd194f2bf27f23c147e422",
    "paper_fp_unlimited-B7-all": "4f32fb647d59d107cc38e756",
    "paper_fp_unlimited-B7-masked": "16fe2e36df65d0cc159365da",
    "paper_fp_unlimited-B64-all": "351575d4ce6c8a283cf3773d",
    "paper_fp_unlimited-B64-masked": "ceb115d94e71fa05ed150a1a",
    "paper_fp_no_costs_reserve_price-B1-all": "f77099964f9fe6b9541f7b10",
    "paper_fp_no_costs_reserve_price-B1-masked": "44d46f3ea8ad11795610afa7",
    "paper_fp_no_costs_reserve_price-B7-all": "29c5ccc9378a05c5a877ee18",
    "paper_fp_no_costs_reserve_price-B7-masked": "e176d698dad866033b8bc50b",
    "paper_fp_no_costs_reserve_price-B64-all": "b78a958be4940ee6fa438f5b",
    "paper_fp_no_costs_reserve_price-B64-masked": "4f28c127c2507cc22a0633ad",
    "paper_fp_one_seat-B1-all": "e681c3fff86f639f6578b318",
    "paper_fp_one_seat-B1-masked": "d7c31f648bea2b8b6e7a9203",
    "paper_fp_one_seat-B7-all": "fc7a7d4ed148108d873f7570",
    "paper_fp_one_seat-B7-masked": "c68f6833ac35f7f1f1820762",
    "paper_fp_one_seat-B64-all": "ff4b37578589f40132e65a9f",
    "paper_fp_one_seat-B64-masked": "93119563396df817860c8c21",
    "paper_fp_free_carrying-B1-all": "52392bdb43e0698658f3f25b",
    "paper_fp_free_carrying-B1-masked": "6675e7977008e8e022f365f1",
    "paper_fp_free_carrying-B7-all": "6378c4ac1cc0477e36ef24cb",
    "paper_fp_free_carrying-B7-masked": "8d66bc867c2c5386676efe61",
    "paper_fp_free_carrying-B64-all": "13457639344d81183e401941",
    "paper_fp_free_carrying-B64-masked": "63226e318b9a53dec5a4834f",
    "textbook_fp-B1-all": "caeda1ff8ae2982ef708450c",
    "textbook_fp-B1-masked": "52a1af9cf4ec9e1b633a1f44",
    "textbook_fp-B7-all": "dc87554f6c24cd3792f15fdf",
    "textbook_fp-B7-masked": "40975c5834f35364582b5dc4",
    "textbook_fp-B64-all": "b679d28d8171e8cbfdab7c73",
    "textbook_fp-B64-masked": "e2171f10da85dcb9e3a3cb9d",
    "textbook_sp-B1-all": "bcc1f98a2b6e7e750803ac9f",
    "textbook_sp-B1-masked": "14596917dc27879f395a734e",
    "textbook_sp-B7-all": "e322946267270c1693c6c4bd",
    "textbook_sp-B7-masked": "e7a9f48c5d2d0b16c0f57e86",
    "textbook_sp-B64-all": "2589e2682fc799f31a95cd21",
    "textbook_sp-B64-masked": "4dce5fd0dfe23ae41d6b3b4e",
    "textbook_fp_reverse-B1-all": "492c23af73204a30b258eba4",
    "textbook_fp_reverse-B1-masked": "dc74769deaca5b83bfdd59a9",
    "textbook_fp_reverse-B7-all": "3c2742ae7e47e3bdcab1bb9a",
    "textbook_fp_reverse-B7-masked": "7dd842c35365a5c77cf98612",
    "textbook_fp_reverse-B64-all": "0b42c5b9567074d2b447f9d8",
    "textbook_fp_reverse-B64-masked": "a415ba7cdb164272bd119705",
    "textbook_sp_reverse-B1-all": "bfd13bfd9fa480d5cbf15a11",
    "textbook_sp_reverse-B1-masked": "b22519cb0f278e90a6a6dd42",
    "textbook_sp_reverse-B7-all": "17856ef095aefe4faf963ffe",
    "textbook_sp_reverse-B7-masked": "a1c11872a24d532ddbe4cb95",
    "textbook_sp_reverse-B64-all": "89aa40fd76a727749efc8ee3",
    "textbook_sp_reverse-B64-masked": "085d7aed6f44c3052c2d6b33",
    "textbook_sp_variant-B1-all": "66921f4a1cd38fb665f977f9",
    "textbook_sp_variant-B1-masked": "0cd5a5e3849abcbee87bb082",
    "textbook_sp_variant-B7-all": "7220f4bee90fbe2bf3693913",
    "textbook_sp_variant-B7-masked": "2e1b92e2216d2019c3eab6d9",
    "textbook_sp_variant-B64-all": "44ef574000e9f59a6139d0e6",
    "textbook_sp_variant-B64-masked": "2264316088d25a25a318e5a4",
    "textbook_fp_two_seats-B1-all": "3cb98e47f85a01b33ff225a2",
    "textbook_fp_two_seats-B1-masked": "1410c4c38c89ecd4e9c11908",
    "textbook_fp_two_seats-B7-all": "369d02b6e209f01a87444e69",
    "textbook_fp_two_seats-B7-masked": "9a5452a84fd4aff9fc02a328",
    "textbook_fp_two_seats-B64-all": "6fd97607e16b78bd7559b51e",
    "textbook_fp_two_seats-B64-masked": "f3431701892ad3f8c34c4305",
    "textbook_fp_negative_zero_floor-B1-all": "156683926f9748eeb3cb3be2",
    "textbook_fp_negative_zero_floor-B1-masked": "b8863fe048d0f9db3b6f517e",
    "textbook_fp_negative_zero_floor-B7-all": "e49f77ce60bd62507169df25",
    "textbook_fp_negative_zero_floor-B7-masked": "578b8732b89c443e23b58214",
    "textbook_fp_negative_zero_floor-B64-all": "16a407d8d4376f9b5759ec9c",
    "textbook_fp_negative_zero_floor-B64-masked": "9cffc4fd12cf0e53db945936",
    "textbook_fp_reverse_service-B1-all": "d3e01aad87f3a4990c594b62",
    "textbook_fp_reverse_service-B1-masked": "ec1626587e4c187dad897205",
    "textbook_fp_reverse_service-B7-all": "ab13c93fca03081eae50527e",
    "textbook_fp_reverse_service-B7-masked": "e3bec02f617bb51efd2fd2b6",
    "textbook_fp_reverse_service-B64-all": "8408d11c838d850385c54c1c",
    "textbook_fp_reverse_service-B64-masked": "8d8d5178afda43257071a859",
    "original_fp-B1-all": "6c8e3a4ac06c172e7c9b56f3",
    "original_fp-B1-masked": "ee9e24e4f8e3496cd3255012",
    "original_fp-B7-all": "d80a0c944c53eb902fca6055",
    "original_fp-B7-masked": "04b1898dd5825d3ba84bb463",
    "original_fp-B64-all": "609f1723631ce45405090638",
    "original_fp-B64-masked": "5075ed08a59537bf3076ee07",
    "original_sp-B1-all": "a3e7318692b57be75115da70",
    "original_sp-B1-masked": "498852a56ca21ddaefb73fe4",
    "original_sp-B7-all": "9c9840f21dafb253e9fa602c",
    "original_sp-B7-masked": "5ea71d7612a4ce1cb93570d6",
    "original_sp-B64-all": "4d784a432b316a9e37a93923",
    "original_sp-B64-masked": "54f61e9f7b4fc03dcbe24eab",
    "original_fp_unlimited-B1-all": "7a7d67b73101578c45ac9711",
    "original_fp_unlimited-B1-masked": "1af37eb690f184c80d897be4",
    "original_fp_unlimited-B7-all": "abe8bf6c946f31eab8bfbe2e",
    "original_fp_unlimited-B7-masked": "034644674084bdbc44b398b3",
    "original_fp_unlimited-B64-all": "6f5b39d42bde9d988dc646c2",
    "original_fp_unlimited-B64-masked": "1f060a77b7ddfa86a001c4bc",
    "original_sp_fairness-B1-all": "dca06a2d3b63f7322096fb76",
    "original_sp_fairness-B1-masked": "de01e81ee039a1ee08fc6623",
    "original_sp_fairness-B7-all": "759947fef9da3ea2f2f36f5e",
    "original_sp_fairness-B7-masked": "b8e518fe900ebb95ea4202b8",
    "original_sp_fairness-B64-all": "c181713dfa577eabca993569",
    "original_sp_fairness-B64-masked": "123784fbaef4437bb87d4f59",
}


def _case_id(name: str, n_games: int, mask_mode: str) -> str:
    return f"{name}-B{n_games}-{mask_mode}"


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_golden_trajectories(name: str) -> None:
    mismatched = []
    for B in SIZES:
        for mode in MASK_MODES:
            key = _case_id(name, B, mode)
            got = trajectory_digest(name, B, mode)
            if GOLDEN.get(key) != got:
                mismatched.append(f"{key}: expected {GOLDEN.get(key)}, got {got}")
    assert not mismatched, "behaviour changed:\n" + "\n".join(mismatched)


def test_golden_table_is_complete() -> None:
    assert sorted(GOLDEN) == sorted(_case_id(*case) for case in CASES)


def test_results_are_not_rewritten_by_later_steps() -> None:
    """Every array of a StepResult keeps its values after later steps (the engine's ownership rule)."""
    for name in ("paper_fp", "textbook_sp", "original_fp"):
        for B in SIZES:
            cfg = CONFIGS[name]()
            game = AuctionGame(cfg, n_games=B, seed=3)
            game.reset()
            rng = np.random.default_rng(4)
            kept: list[tuple[StepResult, dict[str, np.ndarray]]] = []
            for t in range(40):
                mask = rng.random(B) < 0.7 if t % 3 == 2 else None
                r = game.step(random_actions(rng, cfg, B, np.array(game.state.free), mask), active=mask)
                kept.append((r, {f: np.array(getattr(r, f), copy=True) for f in STEP_RESULT_FIELDS}))
            for t, (r, copies) in enumerate(kept):
                for f in STEP_RESULT_FIELDS:
                    np.testing.assert_array_equal(
                        getattr(r, f), copies[f], err_msg=f"{name} B={B} step {t} field {f}"
                    )


if __name__ == "__main__":
    print("GOLDEN: dict[str, str] = {")
    for case in CASES:
        print(f'    "{_case_id(*case)}": "{trajectory_digest(*case)}",')
    print("}")
