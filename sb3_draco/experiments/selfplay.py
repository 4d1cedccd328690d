"""Equilibrium check B8 (``auction-theory-anchors.md`` §5): self-play of six learners in the textbook first-price
auction, then the distance of the learned population to the symmetric Bayes-Nash equilibrium (BNE).

Six independent learners of one algorithm, one per seat, train at the same time in the same games
(:class:`~sb3_draco.population.runner.PopulationRunner`, lock-step), with B7's action parametrisation (the
shading factor, ``price = a * 1.5 * v``, mean starting at ``a = 0.5``) and B7's hyperparameters. With six
learners in FP the BNE is ``b = 5/6 v`` for every seat and the seller's revenue is ``(n - 1)/(n + 1) = 5/7``.

B8 is a **diagnostic**, not a pass/fail check: learners in repeated first-price auctions may settle below the
BNE (Banchio & Skrzypacz, tacit collusion). The verdict of the population's mean bid/value slope is

* ``"near BNE"``: within 10 % of 5/6 (``[0.75, 0.9167]``);
* ``"collusive"``: below 0.75 (bids shaded more than the BNE; the revenue is reported next to 5/7);
* ``"neither"``: above the band (overbidding) or not measurable.

The learners start at shading 0.75, i.e. slope 0.75, on the border of the band: the verdict alone does not tell
a learned population from an untrained one; the per-learner ``eps_rel`` does (0.114 at the start).

Evaluation (:func:`evaluate_selfplay`): the six deterministic policies play fresh games together; the engine's
values, prices and payments give per learner the bid/value slope, the L2 / L-infinity distance to the BNE bid
function and two relative utility losses:

* ``eps_rel``: against the **best response to the other five learned policies** (bnelearn's ex-interim utility
  loss). For seat ``i`` let ``G_i(b)`` be the empirical probability that the highest bid of the other five in the
  same auction is below ``b`` (ties count half). The interim utility of bid ``b`` at value ``v`` is
  ``(v - b) G_i(b)``; the best response maximises it over a grid of 2001 bids (and the learner's own bid). Using
  the realised maximum of the others keeps any correlation between their bids;
* ``eps_rel_bne``: against five BNE bidders (B7's closed form), for comparison with B7.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from torch import nn

from sb3_draco.envs import AuctionConfig
from sb3_draco.envs.equilibria import bne_bid
from sb3_draco.envs.lockstep import LockstepGame
from sb3_draco.envs.metrics import (
    bid_value_fit,
    bid_value_slope,
    l2_distance,
    linf_distance,
    relative_utility_loss,
)
from sb3_draco.experiments.equilibrium import (
    CHECK_HYPERPARAMS,
    EQUILIBRIUM_CHECKS,
    _check_hyperparams,
    _check_int,
    _curve,
    _default_centred_actions,
    _describe,
    _Progress,
    bid_utility,
    bne_utility,
    canonical_algo,
)

__all__ = [
    "SELFPLAY_ALGOS",
    "SELFPLAY_CHECK",
    "VERDICTS",
    "LearnerEvaluation",
    "SelfPlayCheck",
    "SelfPlayEvaluation",
    "SelfPlayResult",
    "centre_gaussian_actions",
    "evaluate_selfplay",
    "run_selfplay_check",
    "selfplay_hyperparams",
    "selfplay_verdict",
    "write_selfplay_section",
]

#: The verdicts of B8.
VERDICTS: tuple[str, ...] = ("near BNE", "collusive", "neither")

#: Learners with a B7 calibration (:data:`~sb3_draco.experiments.equilibrium.CHECK_HYPERPARAMS`).
SELFPLAY_ALGOS: tuple[str, ...] = ("draco2-sht", "draco2-cur", "draco2-dra", "ppo")


@dataclasses.dataclass(frozen=True)
class SelfPlayCheck:
    """
    The self-play diagnostic.

    :param name: ``"B8"``
    :param description: one line
    :param config: the game (textbook FP, ``n`` learners)
    :param target_slope: BNE bid/value slope ``(n - 1)/n``
    :param near_rtol: relative band around it for ``"near BNE"``
    :param collusive_below: mean slope below which the population is flagged ``"collusive"``
    :param bne_revenue: the seller's expected revenue at the BNE, ``(n - 1)/(n + 1)``
    :param default_steps: training budget per learner (its decisions over all games)
    :param reference_check: the single-learner check whose action mode and hyperparameters are reused
    """

    name: str
    description: str
    config: AuctionConfig
    target_slope: float
    near_rtol: float
    collusive_below: float
    bne_revenue: float
    default_steps: int = 100_000
    reference_check: str = "B7"

    @property
    def n_learners(self) -> int:
        """One learner per seat."""
        return self.config.n_bidders

    def criteria(self) -> str:
        """The verdict rules, in words."""
        lo, hi = self.target_slope * (1 - self.near_rtol), self.target_slope * (1 + self.near_rtol)
        return (
            f"diagnostic: mean slope within {100 * self.near_rtol:.0f} % of {self.target_slope:.4f} "
            f"([{lo:.4f}, {hi:.4f}]): near BNE; below {self.collusive_below}: collusive (revenue vs BNE "
            f"{self.bne_revenue:.4f}); otherwise: neither"
        )


def _build_check() -> SelfPlayCheck:
    n = 6
    cfg = AuctionConfig.textbook_fp(n)
    slope = float(bne_bid(cfg, np.array([1.0]))[0])
    return SelfPlayCheck(
        name="B8",
        description=f"textbook FP, {n} learners in self-play (one per seat); BNE b = {slope:.4f} v",
        config=cfg,
        target_slope=slope,
        near_rtol=0.10,
        collusive_below=0.75,
        bne_revenue=(n - 1) / (n + 1),
    )


#: The check B8.
SELFPLAY_CHECK: SelfPlayCheck = _build_check()


def selfplay_verdict(mean_slope: float, check: SelfPlayCheck = SELFPLAY_CHECK) -> str:
    """
    The verdict of a population's mean bid/value slope (one of :data:`VERDICTS`).

    :param mean_slope: mean over the learners of their slopes
    :param check: the check (its band and collusion threshold)
    """
    if not math.isfinite(mean_slope):
        return "neither"
    # 1e-9: the borders are inclusive for "near BNE" (a population at exactly 0.75 v is measured as 0.7499..97)
    if abs(mean_slope - check.target_slope) <= check.near_rtol * check.target_slope + 1e-9:
        return "near BNE"
    if mean_slope < check.collusive_below:
        return "collusive"
    return "neither"


# ----------------------------------------------------------------------------------------------------------
# stock SB3 Gaussian policies: B7's CentredActions, inside the policy
# ----------------------------------------------------------------------------------------------------------


def _centre_hook(module: nn.Module, inputs: Any, output: th.Tensor) -> th.Tensor:
    return 0.5 * output + 0.5


def centre_gaussian_actions(model: BaseAlgorithm, shift_log_std: bool = True) -> None:
    """
    Make a stock SB3 Gaussian policy act as if trained through B7's
    :class:`~sb3_draco.experiments.equilibrium.CentredActions` on the ``[0, 1]`` action Box of a population seat
    (whose VecEnv this module cannot wrap): the mean becomes ``0.5 m + 0.5`` (a forward hook on
    ``policy.action_net``) and the log-std parameter is lowered by ``ln 2``. Sampling, clipping, log-probability
    gradients and Adam updates are then those of the centred policy (the log-probabilities differ by the constant
    ``ln 2`` per dimension, which cancels in PPO's ratio); ``tests/test_selfplay.py`` checks it against
    ``CentredActions``.

    The hook is not saved with the model: after ``PPO.load`` call this again with ``shift_log_std=False`` (the
    saved log-std is already shifted).

    :param model: a stock on-policy SB3 model with a diagonal Gaussian policy (``PPO``, ``A2C``)
    :param shift_log_std: lower ``policy.log_std`` by ``ln 2`` (once, at the start of training)
    """
    policy = getattr(model, "policy", None)
    action_net = getattr(policy, "action_net", None)
    log_std = getattr(policy, "log_std", None)
    if not isinstance(action_net, nn.Module) or not isinstance(log_std, nn.Parameter):
        raise TypeError(
            f"centre_gaussian_actions: model of type {type(model).__name__} is invalid: needs a diagonal "
            "Gaussian actor-critic policy (policy.action_net and policy.log_std), e.g. PPO or A2C"
        )
    assert policy is not None
    if getattr(policy, "_b8_centred", False):
        raise ValueError("centre_gaussian_actions: the policy is centred already")
    action_net.register_forward_hook(_centre_hook)
    if shift_log_std:
        with th.no_grad():
            log_std.sub_(math.log(2.0))
    policy._b8_centred = True  # type: ignore[union-attr]


class _CentreAtStart(BaseCallback):
    """Calls :func:`centre_gaussian_actions` before the first rollout."""

    def _on_training_start(self) -> None:
        centre_gaussian_actions(self.model)

    def _on_step(self) -> bool:
        return True


def selfplay_hyperparams(algo: str, tuned: bool = True) -> dict[str, Any]:
    """
    The hyperparameters of every learner of B8: those that make B7 pass (``CHECK_HYPERPARAMS[("B7", algo)]``),
    or none (the registry's defaults) when ``tuned`` is False. A deep copy.

    :param algo: learner name (or alias) among :data:`SELFPLAY_ALGOS`
    :param tuned: use the B7 calibration
    """
    name = canonical_algo(algo)
    if name not in SELFPLAY_ALGOS:
        raise ValueError(
            f"algo={algo!r} is invalid for B8: must be one of {', '.join(SELFPLAY_ALGOS)} (the learners with a B7 "
            "calibration)"
        )
    ref = SELFPLAY_CHECK.reference_check
    params = copy.deepcopy(dict(CHECK_HYPERPARAMS[(ref, name)])) if tuned else {}
    params.setdefault("device", "cpu")
    return params


# ----------------------------------------------------------------------------------------------------------
# evaluation
# ----------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class LearnerEvaluation:
    """
    One learner's (seat's) decisions in the evaluation games.

    :param seat: its seat
    :param slope: bid/value slope (least squares through the origin)
    :param ols_slope: slope of the OLS line
    :param intercept: intercept of the OLS line
    :param l2: RMS distance of its bids to the BNE bids at the same values
    :param linf: largest distance
    :param eps_rel: relative utility loss against the best response to the other five learned policies
    :param eps_rel_bne: relative utility loss against five BNE bidders (B7's closed form)
    :param u_policy: mean interim utility of its bids against the others' realised bids
    :param u_best_response: mean interim utility of the best response to them
    :param u_engine: mean realised payoff through the engine
    :param win_rate: fraction of auctions won
    :param curve_values: value-bin centres of the bid curve
    :param curve_bids: mean bid per bin
    """

    seat: int
    slope: float
    ols_slope: float
    intercept: float
    l2: float
    linf: float
    eps_rel: float
    eps_rel_bne: float
    u_policy: float
    u_best_response: float
    u_engine: float
    win_rate: float
    curve_values: tuple[float, ...]
    curve_bids: tuple[float, ...]


@dataclasses.dataclass(frozen=True)
class SelfPlayEvaluation:
    """
    The population's distance to the BNE.

    :param learners: per seat
    :param mean_slope: mean of the learners' slopes (the verdict's input)
    :param min_slope: smallest slope
    :param max_slope: largest slope
    :param mean_l2: mean of their L2 distances
    :param mean_eps_rel: mean of their ``eps_rel`` (vs the best response to the others)
    :param max_eps_rel: the largest
    :param mean_eps_rel_bne: mean of their ``eps_rel_bne``
    :param revenue: the seller's mean revenue per auction (sum of payments)
    :param revenue_se: its standard error
    :param bne_revenue: the revenue at the BNE (5/7)
    :param efficiency: fraction of auctions won by the highest value
    :param verdict: one of :data:`VERDICTS`
    :param n_auctions: auctions evaluated
    """

    learners: tuple[LearnerEvaluation, ...]
    mean_slope: float
    min_slope: float
    max_slope: float
    mean_l2: float
    mean_eps_rel: float
    max_eps_rel: float
    mean_eps_rel_bne: float
    revenue: float
    revenue_se: float
    bne_revenue: float
    efficiency: float
    verdict: str
    n_auctions: int


def _win_probability(others_max: np.ndarray, bids: np.ndarray) -> np.ndarray:
    """``G(b) = P(m < b) + P(m = b) / 2`` for the empirical sample ``others_max`` of the others' highest bid."""
    m = np.sort(others_max)
    below = np.searchsorted(m, bids, side="left")
    at_or_below = np.searchsorted(m, bids, side="right")
    return (below + at_or_below) / (2.0 * m.size)


def _interim_utilities(
    values: np.ndarray,
    prices: np.ndarray,
    entered: np.ndarray,
    others_max: np.ndarray,
    max_price: float,
    value_high: float,
) -> tuple[np.ndarray, np.ndarray]:
    """
    Interim utilities of the seat's own bids and of the best response to the others' highest bid, per decision,
    **cross-fitted**: the auctions are split in two halves (even, odd); the best-response bid at each value is
    chosen on one half's empirical ``G`` and both utilities are evaluated on the other half's. Choosing and
    scoring on the same sample would overfit its noise (measured: ``eps_rel`` 0.005 for six exact BNE
    bidders over 5,000 auctions, instead of 0).

    The best-response bid is chosen on a grid of 2001 bids for a grid of 2001 values and looked up at the
    nearest grid value (a value error of at most 2.5e-4 changes the utility to second order only).
    """
    n_grid = 2001
    grid = np.linspace(0.0, max_price, n_grid)
    value_grid = np.linspace(0.0, value_high, n_grid)
    nearest = np.clip(np.rint(values / value_high * (n_grid - 1)).astype(np.int64), 0, n_grid - 1)
    own_b = np.where(entered, prices, 0.0)
    u_own = np.zeros(values.size)
    u_star = np.zeros(values.size)
    idx = np.arange(values.size)
    halves = (idx % 2 == 0, idx % 2 == 1) if values.size >= 4 else (idx >= 0, idx >= 0)
    g = [_win_probability(others_max[h], grid) for h in halves]
    for fit, score in ((0, 1), (1, 0)):
        best = np.argmax((value_grid[:, None] - grid[None, :]) * g[fit][None, :], axis=1)[nearest]
        u_star += (values - grid[best]) * g[score][best] / 2.0
        m_score = others_max[halves[score]]
        u_own += np.where(entered, (values - own_b) * _win_probability(m_score, own_b), 0.0) / 2.0
    return u_own, u_star


def _safe_eps(u: float, u_star: float) -> float:
    return float(relative_utility_loss(u, u_star)) if u_star > 0 else math.nan


def evaluate_selfplay(
    policies: Sequence[Any],
    n_decisions: int = 20_000,
    seed: int = 12_345,
    n_games: int = 50,
    check: SelfPlayCheck = SELFPLAY_CHECK,
) -> SelfPlayEvaluation:
    """
    Play the learners' deterministic policies together in fresh games and measure the population's distance to
    the BNE (see the module docstring).

    :param policies: one per seat, in seat order: anything with SB3's ``predict(obs, deterministic=True)`` on a
        population seat's view (flat observation, shading action)
    :param n_decisions: decisions per seat, i.e. auctions (>= 2; rounded up to a multiple of ``n_games``). More
        than B7's 5,000 because ``eps_rel`` here rests on the empirical distribution of the others' bids: at 20,000
        six exact BNE bidders measure ``|eps_rel| < 0.001``
    :param seed: seed of the evaluation games (fixed: every population sees the same values)
    :param n_games: parallel evaluation games
    :param check: the check
    """
    cfg = check.config
    n = cfg.n_bidders
    if isinstance(n_decisions, bool) or not isinstance(n_decisions, (int, np.integer)) or n_decisions < 2:
        raise ValueError(f"n_decisions={n_decisions!r} is invalid: must be an integer >= 2")
    if isinstance(n_games, bool) or not isinstance(n_games, (int, np.integer)) or n_games < 1:
        raise ValueError(f"n_games={n_games!r} is invalid: must be an integer >= 1")
    if len(policies) != n:
        raise ValueError(f"policies has {len(policies)} entries: must have one per seat ({n})")
    for s, p in enumerate(policies):
        if not callable(getattr(p, "predict", None)):
            raise TypeError(
                f"policies[{s}] of type {type(p).__name__} is invalid: it needs a predict() method"
            )
    game = LockstepGame(cfg, n_games=int(n_games), history=None, action_mode="shading", seed=seed)
    obs = game.reset()
    k = game.action_space.shape[0]
    actions = np.zeros((game.n_games, n, k))
    values, prices, payments, won = [], [], [], []
    for _ in range(-(-int(n_decisions) // game.n_games)):
        for s, p in enumerate(policies):
            a, _ = p.predict(obs[:, s], deterministic=True)
            actions[:, s] = np.asarray(a, dtype=np.float64).reshape(game.n_games, k)
        res = game.step(actions)
        obs = res.obs
        values.append(np.array(res.engine.values, dtype=np.float64))
        prices.append(np.array(res.engine.price, dtype=np.float64))
        payments.append(np.array(res.engine.payment, dtype=np.float64))
        won.append(np.array(res.engine.won, dtype=bool))
    v_all = np.concatenate(values)  # (auctions, n)
    p_all = np.concatenate(prices)
    revenue_t = np.concatenate(payments).sum(axis=1)
    won_all = np.concatenate(won)
    bids = np.where(np.isnan(p_all), -np.inf, p_all)  # a seat that did not bid never wins
    ref = EQUILIBRIUM_CHECKS[check.reference_check]
    learners = []
    nan = math.nan
    for s in range(n):
        v, p = v_all[:, s], p_all[:, s]
        entered = ~np.isnan(p)
        others_max = np.delete(bids, s, axis=1).max(axis=1)
        if np.count_nonzero(entered) >= 2 and np.ptp(v[entered]) > 0:
            fit = bid_value_fit(v[entered], p[entered])
            ols, intercept = fit.slope, fit.intercept
            slope = bid_value_slope(v[entered], p[entered])
        else:
            slope = ols = intercept = nan
        bne = bne_bid(cfg, v)
        l2 = l2_distance(p[entered], bne[entered], v[entered]) if entered.any() else nan
        linf = linf_distance(p[entered], bne[entered], v[entered]) if entered.any() else nan
        u_own, u_star = _interim_utilities(v, p, entered, others_max, cfg.max_price, cfg.value_high)
        u_bne_opp = bid_utility(ref, v, p, entered)
        cv, cb, _ = _curve(v, p, entered, cfg.value_low, cfg.value_high)
        payoff = np.where(won_all[:, s], v - np.nan_to_num(p), 0.0)
        learners.append(
            LearnerEvaluation(
                seat=s,
                slope=slope,
                ols_slope=ols,
                intercept=intercept,
                l2=l2,
                linf=linf,
                eps_rel=_safe_eps(float(u_own.mean()), float(u_star.mean())),
                eps_rel_bne=_safe_eps(float(u_bne_opp.mean()), float(bne_utility(ref, v).mean())),
                u_policy=float(u_own.mean()),
                u_best_response=float(u_star.mean()),
                u_engine=float(payoff.mean()),
                win_rate=float(won_all[:, s].mean()),
                curve_values=cv,
                curve_bids=cb,
            )
        )
    slopes = np.array([x.slope for x in learners])
    eps = np.array([x.eps_rel for x in learners])
    mean_slope = float(slopes.mean())
    sold = won_all.any(axis=1)
    efficient = sold & won_all[np.arange(v_all.shape[0]), v_all.argmax(axis=1)]
    return SelfPlayEvaluation(
        learners=tuple(learners),
        mean_slope=mean_slope,
        min_slope=float(slopes.min()),
        max_slope=float(slopes.max()),
        mean_l2=float(np.mean([x.l2 for x in learners])),
        mean_eps_rel=float(eps.mean()),
        max_eps_rel=float(eps.max()),
        mean_eps_rel_bne=float(np.mean([x.eps_rel_bne for x in learners])),
        revenue=float(revenue_t.mean()),
        revenue_se=float(revenue_t.std(ddof=1) / math.sqrt(revenue_t.size)),
        bne_revenue=check.bne_revenue,
        efficiency=float(efficient.mean()),
        verdict=selfplay_verdict(mean_slope, check),
        n_auctions=int(v_all.shape[0]),
    )


# ----------------------------------------------------------------------------------------------------------
# one run
# ----------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SelfPlayResult:
    """
    One trained population of B8.

    :param check: ``"B8"``
    :param algo: the learners' algorithm (registry name)
    :param seed: the population's seed (the learners' seeds are derived from it by the runner)
    :param steps: training decisions per learner (``engine_steps * n_games``)
    :param engine_steps: engine steps of every game
    :param n_games: parallel training games
    :param tuned: trained with B7's hyperparameters (False: the registry defaults)
    :param centred_actions: stock SB3 policies centred on the action Box (:func:`centre_gaussian_actions`)
    :param hyperparams: every learner's hyperparameters (printable form)
    :param train_seconds: wall time of training
    :param eval_seconds: wall time of the evaluation
    :param wall_seconds: total wall time
    :param evaluation: the metrics
    """

    check: str
    algo: str
    seed: int
    steps: int
    engine_steps: int
    n_games: int
    tuned: bool
    centred_actions: bool
    hyperparams: dict[str, Any]
    train_seconds: float
    eval_seconds: float
    wall_seconds: float
    evaluation: SelfPlayEvaluation

    @property
    def verdict(self) -> str:
        """The diagnostic's verdict."""
        return self.evaluation.verdict

    def row(self) -> dict[str, Any]:
        """The population's summary row."""
        ev = self.evaluation
        return {
            "check": self.check,
            "algo": self.algo,
            "seed": self.seed,
            "steps": self.steps,
            "n_games": self.n_games,
            "tuned": self.tuned,
            "centred_actions": self.centred_actions,
            "mean_slope": ev.mean_slope,
            "min_slope": ev.min_slope,
            "max_slope": ev.max_slope,
            "mean_l2": ev.mean_l2,
            "mean_eps_rel": ev.mean_eps_rel,
            "max_eps_rel": ev.max_eps_rel,
            "mean_eps_rel_bne": ev.mean_eps_rel_bne,
            "revenue": ev.revenue,
            "revenue_se": ev.revenue_se,
            "bne_revenue": ev.bne_revenue,
            # a bidder's mean realised payoff per auction; at the BNE E[v^n]/n = 1/(n (n + 1)) = 1/42
            "bidder_payoff": float(np.mean([x.u_engine for x in ev.learners])),
            "bne_bidder_payoff": 1.0 / (len(ev.learners) * (len(ev.learners) + 1)),
            "efficiency": ev.efficiency,
            "verdict": ev.verdict,
            "n_eval": ev.n_auctions,
            "train_seconds": self.train_seconds,
            "eval_seconds": self.eval_seconds,
            "wall_seconds": self.wall_seconds,
        }

    def learner_rows(self) -> list[dict[str, Any]]:
        """One row per learner (seat)."""
        return [
            {
                "check": self.check,
                "algo": self.algo,
                "seed": self.seed,
                "seat": x.seat,
                "slope": x.slope,
                "ols_slope": x.ols_slope,
                "intercept": x.intercept,
                "l2": x.l2,
                "linf": x.linf,
                "eps_rel": x.eps_rel,
                "eps_rel_bne": x.eps_rel_bne,
                "u_policy": x.u_policy,
                "u_best_response": x.u_best_response,
                "u_engine": x.u_engine,
                "win_rate": x.win_rate,
            }
            for x in self.evaluation.learners
        ]


def run_selfplay_check(
    algo: str,
    steps: int = SELFPLAY_CHECK.default_steps,
    seed: int = 0,
    n_games: int = 8,
    hyperparams: Mapping[str, Any] | None = None,
    tuned: bool = True,
    n_eval: int = 20_000,
    eval_seed: int = 12_345,
    centred_actions: bool | None = None,
    on_step: Callable[[int], None] | None = None,
    out_dir: str | Path | None = None,
    torch_threads: int = 1,
) -> SelfPlayResult:
    """
    Train six learners of one algorithm in self-play (B8) and evaluate the population against the BNE.

    :param algo: learner name among :data:`SELFPLAY_ALGOS` (or an alias: ``sht``, ``cur``, ``dra``)
    :param steps: training decisions per learner (>= 1; rounded up to a multiple of ``n_games``)
    :param seed: seed of the population (games and learners)
    :param n_games: parallel training games; every learner plays its seat in all of them (B7: 8 envs)
    :param hyperparams: extra constructor arguments for every learner, on top of :func:`selfplay_hyperparams`
    :param tuned: start from B7's calibration (False: the registry's defaults)
    :param n_eval: evaluation auctions (decisions per seat, >= 2; see :func:`evaluate_selfplay`)
    :param eval_seed: seed of the evaluation games
    :param centred_actions: centre stock SB3 Gaussian policies on the action Box, as B7's ``CentredActions``
        (``None``: yes for ``ppo``, no for DRACO2, which centres its mean itself)
    :param on_step: called with the decisions done by the first learner (progress bars)
    :param out_dir: the runner's folder (``games.csv``, ``train.csv``, ``models/``; ``None``: a temporary folder,
        deleted afterwards). Saved PPO models need :func:`centre_gaussian_actions` with ``shift_log_std=False``
        after loading when ``centred_actions``
    :param torch_threads: torch threads of the run (1: reproducible and fastest for these small networks)
    """
    from sb3_draco.population.runner import PopulationRunner
    from sb3_draco.population.spec import LearnerSpec, PopulationSpec

    chk = SELFPLAY_CHECK
    name = canonical_algo(algo)
    steps = _check_int("steps", steps, 1)
    seed = _check_int("seed", seed, 0)
    n_games = _check_int("n_games", n_games, 1)
    n_eval = _check_int("n_eval", n_eval, 2)
    eval_seed = _check_int("eval_seed", eval_seed, 0)
    torch_threads = _check_int("torch_threads", torch_threads, 1)
    extra = _check_hyperparams(hyperparams)
    params = selfplay_hyperparams(name, tuned=tuned)
    params.update(extra)
    centred_actions = _default_centred_actions(name, centred_actions)
    engine_steps = -(-steps // n_games)
    label = name.split("-", 1)[-1]
    learners = tuple(
        LearnerSpec(name=f"{label}{s}", algo=name, seats=(s,), hyperparams=params)
        for s in range(chk.n_learners)
    )
    spec = PopulationSpec(
        config=chk.config,
        learners=learners,
        n_games=n_games,
        history=None,  # B7's flat observation
        action_mode="shading",  # B7's action: price = a * 1.5 * v (the LockstepGame default shading_max)
        name=f"{chk.name}-{name}",
    )
    callbacks: dict[str, list[BaseCallback]] = {
        ls.name: [_CentreAtStart()] if centred_actions else [] for ls in learners
    }
    if on_step is not None:
        callbacks[learners[0].name].append(_Progress(on_step))
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="b8_") as tmp:
        runner = PopulationRunner(
            spec,
            seed=seed,
            steps=engine_steps,
            out_dir=Path(tmp) if out_dir is None else Path(out_dir),
            progress=False,
            tensorboard=False,
            torch_threads=torch_threads,
            callbacks=callbacks,
        )
        runner.run()
        models = [runner.models[ls.name] for ls in learners]
    trained = time.perf_counter()
    ev = evaluate_selfplay(models, n_decisions=n_eval, seed=eval_seed, check=chk)
    done = time.perf_counter()
    return SelfPlayResult(
        check=chk.name,
        algo=name,
        seed=seed,
        steps=engine_steps * n_games,
        engine_steps=engine_steps,
        n_games=n_games,
        tuned=tuned,
        centred_actions=bool(centred_actions),
        hyperparams=_describe(params),
        train_seconds=trained - start,
        eval_seconds=done - trained,
        wall_seconds=done - start,
        evaluation=ev,
    )


# ----------------------------------------------------------------------------------------------------------
# report
# ----------------------------------------------------------------------------------------------------------

_SUMMARY_COLUMNS = (
    "algo",
    "seed",
    "steps",
    "mean_slope",
    "min_slope",
    "max_slope",
    "mean_l2",
    "mean_eps_rel",
    "max_eps_rel",
    "mean_eps_rel_bne",
    "revenue",
    "bidder_payoff",
    "efficiency",
    "verdict",
    "wall_seconds",
)
_LEARNER_COLUMNS = (
    "algo",
    "seed",
    "seat",
    "slope",
    "intercept",
    "l2",
    "linf",
    "eps_rel",
    "eps_rel_bne",
    "win_rate",
)


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isnan(value):
            return "—"
        return f"{value:.4f}" if abs(value) < 100 else f"{value:.0f}"
    return str(value)


def _table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> list[str]:
    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    lines += ["| " + " | ".join(_fmt(r[c]) for c in columns) + " |" for r in rows]
    return lines


def write_selfplay_section(results: Sequence[SelfPlayResult], out_dir: str | Path, plt: Any) -> list[str]:
    """
    Write ``selfplay.csv`` (one row per learner) and ``bid_functions_B8.png`` (one panel per algorithm and seed,
    the six learners' bid functions and the BNE) into ``out_dir``, and return the Markdown section of the report
    (used by :func:`~sb3_draco.experiments.equilibrium.write_equilibrium_report`).

    :param results: results of :func:`run_selfplay_check`
    :param out_dir: the report folder (exists)
    :param plt: ``matplotlib.pyplot`` (Agg backend)
    """
    import csv

    if not results:
        raise ValueError("write_selfplay_section: results is empty")
    out = Path(out_dir)
    chk = SELFPLAY_CHECK
    learner_rows = [row | {"verdict": r.verdict} for r in results for row in r.learner_rows()]
    with (out / "selfplay.csv").open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(learner_rows[0]))
        writer.writeheader()
        writer.writerows(learner_rows)
    with (out / "selfplay_summary.csv").open("w", newline="", encoding="utf-8") as fh:
        summary = [r.row() for r in results]
        writer = csv.DictWriter(fh, fieldnames=list(summary[0]))
        writer.writeheader()
        writer.writerows(summary)
    png = "bid_functions_B8.png"
    _plot_selfplay(plt, results, out / png)
    lines = [
        f"## {chk.name}: {chk.description}",
        "",
        f"Verdict rule ({chk.criteria()}). At the BNE the revenue is {chk.bne_revenue:.4f} and a bidder's payoff "
        f"{1 / (chk.n_learners * (chk.n_learners + 1)):.4f} per auction. `eps_rel`: against the best response to "
        "the other five learned policies; `eps_rel_bne`: against five BNE bidders.",
        "",
        *_table([r.row() for r in results], _SUMMARY_COLUMNS),
        "",
        "Per learner:",
        "",
        *_table(learner_rows, _LEARNER_COLUMNS),
        "",
        f"![learned bid functions of the six learners vs the BNE]({png})",
        "",
    ]
    return lines


def _plot_selfplay(plt: Any, results: Sequence[SelfPlayResult], path: Path) -> None:
    algos = list(dict.fromkeys(r.algo for r in results))
    seeds = list(dict.fromkeys(r.seed for r in results))
    fig, axes = plt.subplots(
        len(algos),
        len(seeds),
        figsize=(3.4 * len(seeds), 3.2 * len(algos)),
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    cfg = SELFPLAY_CHECK.config
    grid = np.linspace(cfg.value_low, cfg.value_high, 201)
    for i, algo in enumerate(algos):
        for j, seed in enumerate(seeds):
            ax = axes[i][j]
            mine = [r for r in results if r.algo == algo and r.seed == seed]
            ax.plot(grid, bne_bid(cfg, grid), color="black", lw=2, label="BNE 5/6 v")
            ax.plot(grid, 0.75 * grid, color="grey", ls="--", lw=1, label="start / collusive border 0.75 v")
            if mine:
                r = mine[-1]
                for x in r.evaluation.learners:
                    ax.plot(x.curve_values, x.curve_bids, marker=".", ms=3, lw=1, label=f"seat {x.seat}")
                ax.set_title(
                    f"{algo} seed {seed}: {r.verdict}\nmean slope {r.evaluation.mean_slope:.3f}", fontsize=9
                )
            else:
                ax.set_visible(False)
            ax.set_xlim(cfg.value_low, cfg.value_high)
            ax.grid(alpha=0.3)
            if i == len(algos) - 1:
                ax.set_xlabel("value")
            if j == 0:
                ax.set_ylabel("bid (mean per value bin)")
    axes[0][0].legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
