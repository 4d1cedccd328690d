"""Textbook anchors B1-B5 (``auction-theory-anchors.md`` section 5) through the real engine.

Every engine-based check plays ``AuctionGame`` with a textbook preset and scripted bidders from
``envs/bidders.py``; 10^5 auctions are 1000 parallel games x 100 steps. Common random numbers: runs that are
compared use the same engine seed, so the opponents' values (drawn by the engine's generator, whose draws do
not depend on the actions) are identical across the compared runs.

Pinning one seat's value (B2b, B4b). The engine draws every seat's value itself and offers no override. The
test seat therefore bids a constant ``b`` whatever its drawn value ``v0``, so that the allocation and the
price do not depend on ``v0`` at all, and its utility at a pinned value ``v`` is computed from the engine's
own payoff as ``payoff + (v - v0) * won`` (forward; reverse ``payoff + (c0 - c) * won``): exactly
``(v - price) * won``, the quasi-linear utility the engine would book with value ``v``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from sb3_draco.envs import equilibria as eq
from sb3_draco.envs import metrics as m
from sb3_draco.envs.bidders import (
    BNEBidder,
    ConstantBidder,
    LinearShadingBidder,
    ScriptedBidder,
    TruthfulBidder,
    joint_actions,
)
from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.game import AuctionGame

N = 6
FIELDS = ("payoff", "won", "payment", "values", "clearing_price")


def play(
    cfg: AuctionConfig,
    table: Sequence[ScriptedBidder],
    n_games: int = 1000,
    steps: int = 100,
    seed: int = 0,
    metrics: m.EpisodeMetrics | None = None,
) -> dict[str, np.ndarray]:
    """Play ``steps`` joint steps; return the FIELDS stacked over time ``(steps, n_games, ...)``."""
    for i, bidder in enumerate(table):
        bidder.reset(cfg, seed=1000 + i)
    game = AuctionGame(cfg, n_games=n_games, seed=seed)
    obs = game.reset()
    out: dict[str, list[np.ndarray]] = {f: [] for f in FIELDS}
    for _ in range(steps):
        result = game.step(joint_actions(table, obs, game.state.values))
        obs = result.obs
        for f in FIELDS:
            out[f].append(np.asarray(getattr(result, f)))
        if metrics is not None:
            metrics.update(result)
    return {f: np.stack(v) for f, v in out.items()}


def bots(bidder: ScriptedBidder, k: int = N - 1) -> list[ScriptedBidder]:
    return [bidder] * k


# ---------------------------------------------------------------- B1: SP truthful is a best response


def test_b1_sp_truthful_is_a_best_response() -> None:
    cfg = AuctionConfig.textbook_sp(N)
    alphas = np.round(np.arange(0.5, 1.51, 0.1), 2)
    mean, se = [], []
    for a in alphas:
        res = play(cfg, [LinearShadingBidder(k=float(a)), *bots(TruthfulBidder())], seed=11)
        u = res["payoff"][..., 0].ravel()
        mean.append(u.mean())
        se.append(u.std(ddof=1) / np.sqrt(u.size))
    mean_a, se_a = np.array(mean), np.array(se)
    one = int(np.flatnonzero(alphas == 1.0)[0])
    assert alphas[np.argmax(mean_a)] == 1.0
    assert (mean_a <= mean_a[one] + 3 * se_a[one]).all()
    # and truthful earns the equilibrium surplus 1/(n(n+1)) (G7)
    assert mean_a[one] == pytest.approx(eq.expected_bidder_surplus(eq.params_from(cfg)), abs=3 * se_a[one])


# ---------------------------------------------------------------- B2: FP BNE is a best response


@pytest.mark.parametrize("v", [0.2, 0.5, 0.8, 1.0])
def test_b2a_fp_exact_best_response(v: float) -> None:
    b = np.linspace(0.0, 1.0, 10_001)
    u = (v - b) * np.minimum(1.0, 6 * b / 5) ** 5
    assert b[np.argmax(u)] == pytest.approx(5 / 6 * v, abs=1e-3)


def _pinned_utility(
    cfg: AuctionConfig, bid: float, value: float, opponents: ScriptedBidder, seed: int
) -> float:
    res = play(cfg, [ConstantBidder(price=bid), *bots(opponents)], n_games=2000, seed=seed)
    won = res["won"][..., 0]
    drawn = res["values"][..., 0]
    shift = (value - drawn) if cfg.forward else (drawn - value)
    return float(np.mean(res["payoff"][..., 0] + shift * won))


@pytest.mark.parametrize("v", [0.8, 1.0])
def test_b2b_fp_engine_best_response(v: float) -> None:
    cfg = AuctionConfig.textbook_fp(N)
    target = 5 / 6 * v
    grid = target + np.arange(-0.05, 0.0501, 0.01)
    u = np.array([_pinned_utility(cfg, float(b), v, BNEBidder(), seed=21) for b in grid])
    assert grid[np.argmax(u)] == pytest.approx(target, abs=0.02)
    # the utility at the BNE bid is the interim utility v^n / n (G7), 2e5 draws
    at_bne = u[np.argmin(np.abs(grid - target))]
    assert at_bne == pytest.approx(float(eq.interim_utility(eq.params_from(cfg), v)), abs=0.004 * v**N + 1e-3)


# ---------------------------------------------------------------- B3: revenue equivalence and welfare


@pytest.mark.parametrize("preset, bidder", [("textbook_fp", BNEBidder), ("textbook_sp", TruthfulBidder)])
def test_b3_revenue_equivalence_and_welfare(preset: str, bidder: type[ScriptedBidder]) -> None:
    cfg = getattr(AuctionConfig, preset)(N)
    acc = m.EpisodeMetrics.from_config(cfg, n_games=1000)
    res = play(cfg, bots(bidder(), N), seed=31, metrics=acc)
    auctions = res["won"].shape[0] * res["won"].shape[1]
    revenue = m.seller_revenue(res["payment"]).mean()
    welfare = m.social_welfare(res["values"], res["won"]).mean()
    utility = res["payoff"].mean()
    assert revenue == pytest.approx(5 / 7, abs=0.005)
    assert welfare == pytest.approx(6 / 7, abs=0.005)
    assert utility == pytest.approx(1 / 42, abs=0.001)
    assert revenue == pytest.approx(eq.expected_revenue(cfg), abs=0.005)
    assert welfare == pytest.approx(eq.expected_welfare(cfg), abs=0.005)
    # the per-game accumulator sees the same numbers through StepResult
    rows = acc.rows
    assert len(rows) == 1000 * N and {r["steps"] for r in rows} == {100}
    per_game = {r["game"]: r for r in rows}
    assert sum(r["revenue"] for r in per_game.values()) / auctions == pytest.approx(revenue)
    assert sum(r["social_welfare"] for r in per_game.values()) / auctions == pytest.approx(welfare)
    assert sum(r["cumulated_payoff"] for r in rows) / (auctions * N) == pytest.approx(utility)
    assert sum(r["wins"] for r in rows) == auctions  # every textbook auction has a winner


# ---------------------------------------------------------------- B4: reverse FP mirror


@pytest.mark.parametrize("c", [0.0, 0.2, 0.5])
def test_b4a_reverse_fp_exact_best_response(c: float) -> None:
    b = np.linspace(0.0, 1.0, 10_001)
    u = (b - c) * (1.0 - np.clip((6 * b - 1) / 5, 0.0, 1.0)) ** 5
    assert b[np.argmax(u)] == pytest.approx((1 + 5 * c) / 6, abs=1e-3)


@pytest.mark.parametrize("c", [0.2, 0.0])
def test_b4b_reverse_fp_engine_best_response(c: float) -> None:
    cfg = AuctionConfig.textbook_fp_reverse(N)
    target = (1 + 5 * c) / 6
    grid = target + np.arange(-0.05, 0.0501, 0.01)
    u = np.array([_pinned_utility(cfg, float(b), c, BNEBidder(), seed=41) for b in grid])
    assert grid[np.argmax(u)] == pytest.approx(target, abs=0.02)


def test_b4_reverse_buyer_payment() -> None:
    cfg = AuctionConfig.textbook_fp_reverse(N)
    res = play(cfg, bots(BNEBidder(), N), seed=43)
    payment = m.buyer_payment(res["payment"]).mean()
    assert payment == pytest.approx(2 / 7, abs=0.005)
    assert payment == pytest.approx(eq.expected_buyer_payment(cfg), abs=0.005)
    assert m.social_welfare(res["values"], res["won"], reverse=True).mean() == pytest.approx(6 / 7, abs=0.005)
    assert res["payoff"].mean() == pytest.approx(1 / 42, abs=0.001)


# ---------------------------------------------------------------- B5: Jain index through the engine


def _game_rows(cfg: AuctionConfig, table: Sequence[ScriptedBidder], n_games: int = 100) -> list[dict]:
    acc = m.EpisodeMetrics.from_config(cfg, n_games=n_games)
    play(cfg, table, n_games=n_games, steps=cfg.game_length, seed=51, metrics=acc)
    assert len(acc.rows) == n_games * cfg.n_bidders
    return acc.rows


def test_b5_jain_through_the_engine() -> None:
    cfg = AuctionConfig.textbook_fp(N)
    rows = _game_rows(cfg, bots(BNEBidder(), N))
    jain = np.array([r["jain"] for r in rows])
    assert ((jain >= 1 / N) & (jain <= 1)).all()
    np.testing.assert_allclose(jain, [r["engine_jain"] for r in rows], rtol=1e-12)
    # symmetric bidders over 100 auctions: payments are spread, J well above the single-winner 1/6
    assert jain.mean() > 0.6
    # one seat wins everything: J = 1/n
    mono = _game_rows(cfg, [ConstantBidder(price=1.0), *bots(ConstantBidder(price=0.0))])
    np.testing.assert_allclose([r["engine_jain"] for r in mono], 1 / N)
    np.testing.assert_allclose([r["jain"] for r in mono], 1 / N)
    # nobody is paid (every bid below the reserve): the configured empty value, 0.5 as in the original code
    empty_cfg = AuctionConfig.textbook_fp(N, reserve_price=1.0, jain_empty_value=0.5)
    empty = _game_rows(empty_cfg, bots(ConstantBidder(price=0.5), N))
    assert {r["engine_jain"] for r in empty} == {0.5} and {r["jain"] for r in empty} == {0.5}
    assert {r["wins"] for r in empty} == {0}
