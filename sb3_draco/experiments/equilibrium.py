"""Equilibrium checks with learners (``auction-theory-anchors.md`` §5, B6, B7, B9): one learning seat against
scripted equilibrium opponents in a textbook auction, then the distance of its learned bid function to the
Bayes-Nash equilibrium (BNE).

* **B6**: second price, 5 truthful bots; the best response is truthful (slope 1).
* **B7**: first price, 5 bots at the BNE ``b = 5/6 v``; the best response is the BNE itself.
* **B9**: second price with a cost ``c = 0.1`` paid by every losing entrant (the engine's ``joining_cost``) and
  a join (backoff) decision; the 5 bots play the symmetric equilibrium: enter iff ``v >= v*`` with ``v* =
  0.6656`` (G11', ``equilibria.entry_cutoff``), then bid ``v + c`` (truthful in the effective value ``v + c``,
  the dominant bid once a loser pays ``c``). The learner's best response is that same strategy. B9's view has
  ``shading_max = 2.25`` (:attr:`EquilibriumCheck.shading_max`), so the policy's initial price mean bids
  ``1.125 v``, near ``v + c``, instead of ``0.75 v``, below every entrant's bid.

B8 (self-play of 6 learners, a diagnostic) is :mod:`sb3_draco.experiments.selfplay` (it trains with the population
runner); B10 (budget pacing) needs an engine option that does not exist yet (a spend budget in textbook mode, see
``docs/equilibrium.md``).

Evaluation (:func:`evaluate_policy`): the deterministic policy plays ``n_eval`` fresh decisions against the same
opponents through the real view; the engine's private values and effective prices of those decisions give the
bid/value fit, L2 / L-infinity distances to :func:`~sb3_draco.envs.equilibria.bne_bid` and the relative utility
loss ``eps_rel`` (bnelearn's). Utilities are interim expectations over the opponents, computed in closed form
for the opponents' known strategy (:class:`OpponentLaw`), and averaged over the *same* sampled values for the
learner and the BNE (common random numbers), so ``eps_rel`` has no Monte Carlo noise from the opponents.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from sb3_draco.envs import AuctionConfig, AuctionVecEnv
from sb3_draco.envs.actions import ActionMap
from sb3_draco.envs.equilibria import bne_bid, entry_cutoff, params_from
from sb3_draco.envs.metrics import (
    bid_value_fit,
    bid_value_slope,
    l2_distance,
    linf_distance,
    relative_utility_loss,
)
from sb3_draco.envs.observation import FEATURE_INDEX
from sb3_draco.population.learners import ALIASES, algorithm_entry, build_learner

__all__ = [
    "CHECK_HYPERPARAMS",
    "EQUILIBRIUM_CHECKS",
    "INITIAL_LOG_STD",
    "SKIPPED_CHECKS",
    "BNEViewPolicy",
    "CentredActions",
    "EquilibriumCheck",
    "EquilibriumEvaluation",
    "EquilibriumResult",
    "OpponentLaw",
    "bid_utility",
    "bne_utility",
    "canonical_algo",
    "evaluate_policy",
    "get_check",
    "make_check_env",
    "run_equilibrium_check",
    "set_initial_log_std",
    "write_equilibrium_report",
]

_PRIVATE_VALUE = FEATURE_INDEX["private_value"]


# ----------------------------------------------------------------------------------------------------------
# the checks
# ----------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class OpponentLaw:
    """
    The symmetric strategy of the ``n_opponents`` scripted opponents, in closed form: an opponent with value
    ``v ~ U[value_low, value_high]`` enters iff ``v >= cutoff`` and then bids ``slope * v + shift``.

    :param n_opponents: number of opponents ``m``
    :param slope: bid slope (> 0)
    :param shift: bid shift (>= 0)
    :param cutoff: entry cutoff type (``value_low``: always enters)
    :param value_low: lower end of the uniform value prior
    :param value_high: upper end of the uniform value prior
    """

    n_opponents: int
    slope: float = 1.0
    shift: float = 0.0
    cutoff: float = 0.0
    value_low: float = 0.0
    value_high: float = 1.0

    def __post_init__(self) -> None:
        if self.n_opponents < 1:
            raise ValueError(f"OpponentLaw: n_opponents={self.n_opponents} is invalid: must be >= 1")
        if not (self.slope > 0 and self.shift >= 0 and self.value_low >= 0):
            raise ValueError(
                f"OpponentLaw: slope={self.slope}, shift={self.shift}, value_low={self.value_low} are invalid: "
                "need slope > 0, shift >= 0, value_low >= 0 (bids are then >= 0)"
            )
        if not (self.value_low <= self.cutoff <= self.value_high):
            raise ValueError(
                f"OpponentLaw: cutoff={self.cutoff} is invalid: must be in [value_low, value_high] = "
                f"[{self.value_low}, {self.value_high}]"
            )

    def _cdf(self, x: np.ndarray) -> np.ndarray:
        return (x - self.value_low) / (self.value_high - self.value_low)

    def cdf_max(self, y: npt.ArrayLike) -> np.ndarray:
        """
        ``G(y)``: probability that no opponent bids above ``y`` (an opponent that stays out bids nothing).

        :param y: prices (>= 0)
        """
        x = np.clip((np.asarray(y, dtype=np.float64) - self.shift) / self.slope, self.cutoff, self.value_high)
        return self._cdf(x) ** self.n_opponents

    def integral_cdf_max(self, b: npt.ArrayLike) -> np.ndarray:
        """
        ``int_0^b G(y) dy`` for prices ``b >= 0`` (the second-price winner's expected rebate).

        :param b: prices (>= 0)
        """
        bb = np.maximum(np.asarray(b, dtype=np.float64), 0.0)
        m = self.n_opponents
        y0 = self.slope * self.cutoff + self.shift  # lowest bid of an entrant
        y1 = self.slope * self.value_high + self.shift  # highest bid
        flat = self._cdf(np.float64(self.cutoff)) ** m * np.minimum(bb, y0)
        top = (np.clip(bb, y0, y1) - self.shift) / self.slope
        span = self.slope * (self.value_high - self.value_low)
        ramp = span / (m + 1) * (self._cdf(top) ** (m + 1) - self._cdf(np.float64(self.cutoff)) ** (m + 1))
        return np.asarray(flat + ramp + np.maximum(bb - y1, 0.0))


@dataclasses.dataclass(frozen=True)
class EquilibriumCheck:
    """
    One named equilibrium check.

    :param name: ``"B6"``, ``"B7"``, ``"B9"``
    :param description: one line
    :param config: the textbook game
    :param opponents: scripted bidder name of the 5 opponents (``"truthful"``, ``"bne"``)
    :param opponent_law: the opponents' strategy in closed form (for the interim utilities)
    :param backoff_action: the learner has the join (backoff) decision
    :param default_steps: the training budget of the anchor (100k)
    :param target_slope: BNE bid/value slope (``metrics.bid_value_slope``, through the origin; ``None``: not
        checked)
    :param slope_rtol: relative tolerance on the slope
    :param eps_rel_max: upper bound of ``eps_rel`` (``None``: reported only)
    :param l2_max: upper bound of the L2 distance to the BNE (``None``: reported only)
    :param target_join_threshold: BNE entry cutoff (``None``: no join decision)
    :param join_tol: absolute tolerance on the learned join threshold
    :param shading_max: largest shading factor of the learner's view (``price = a * shading_max * v``;
        ``None``: the view's default 1.5). A view setting only: the game, the opponents and the criteria do not
        depend on it; it places the policy's initial mean ``a = 0.5`` at the bid ``shading_max / 2 * v``
    """

    name: str
    description: str
    config: AuctionConfig
    opponents: str
    opponent_law: OpponentLaw
    backoff_action: bool = False
    default_steps: int = 100_000
    target_slope: float | None = None
    slope_rtol: float | None = None
    eps_rel_max: float | None = None
    l2_max: float | None = None
    target_join_threshold: float | None = None
    join_tol: float | None = None
    shading_max: float | None = None

    @property
    def tolerances(self) -> dict[str, Any]:
        """The pass criteria of this check, by metric name."""
        out: dict[str, Any] = {}
        if self.target_slope is not None:
            out["slope"] = {"target": self.target_slope, "rtol": self.slope_rtol}
        if self.eps_rel_max is not None:
            out["eps_rel"] = {"max": self.eps_rel_max}
        if self.l2_max is not None:
            out["l2"] = {"max": self.l2_max}
        if self.target_join_threshold is not None:
            out["join_threshold"] = {"target": self.target_join_threshold, "atol": self.join_tol}
        return out

    def passed(self, ev: EquilibriumEvaluation) -> dict[str, bool]:
        """
        Which criteria an evaluation meets (NaN metrics fail).

        :param ev: the evaluation
        """
        flags: dict[str, bool] = {}
        if self.target_slope is not None and self.slope_rtol is not None:
            flags["slope"] = bool(
                abs(ev.slope - self.target_slope) <= self.slope_rtol * abs(self.target_slope)
            )
        if self.eps_rel_max is not None:
            flags["eps_rel"] = bool(ev.eps_rel < self.eps_rel_max)
        if self.l2_max is not None:
            flags["l2"] = bool(ev.l2 < self.l2_max)
        if self.target_join_threshold is not None and self.join_tol is not None:
            flags["join_threshold"] = bool(
                abs(ev.join_threshold - self.target_join_threshold) <= self.join_tol
            )
        return flags


def _build_checks() -> dict[str, EquilibriumCheck]:
    n = 6
    sp = AuctionConfig.textbook_sp(n)
    fp = AuctionConfig.textbook_fp(n)
    fp_slope = float(bne_bid(fp, np.array([1.0]))[0])  # (n - 1)/n: the BNE is linear through the origin
    # B9. The loser-pays cost is the engine's joining_cost. Abstaining needs every backoff_threshold > 0
    # (otherwise alpha = 0 still submits); with max_backoff_duration = 1 a backoff skips exactly this auction,
    # so the join decision is a one-shot choice. max_price = 1 + c: the equilibrium bid v + c must not be
    # clipped (clipped bids would tie at max_price).
    cost = 0.1
    b9 = AuctionConfig.textbook_sp(
        n, joining_cost=cost, backoff_threshold=0.5, max_backoff_duration=1, max_price=1.0 + cost
    )
    cutoff = entry_cutoff(b9)
    # B9's view: the equilibrium bid v + c is a shading (v + c) / v of 1.10 to 1.15 for the entrants (mean 1.12
    # over [v*, 1]), above the view's default range centre 0.75. With shading_max 2.25 the Box centre a = 0.5,
    # where every policy's mean starts, bids 1.125 v: the learner starts with a sensible bid and learns the join
    # decision, instead of bidding 0.75 v, below every entrant (v* + c = 0.766), where joining wins only when
    # alone and the price gets no gradient (docs/equilibrium.md, "B9"). The game and the criterion do not change.
    b9_shading_max = 2.25
    return {
        "B6": EquilibriumCheck(
            name="B6",
            description="textbook SP, 1 learner vs 5 truthful bots: truthful bidding (slope 1)",
            config=sp,
            opponents="truthful",
            opponent_law=OpponentLaw(n - 1),
            target_slope=1.0,
            slope_rtol=0.05,
            eps_rel_max=0.05,
        ),
        "B7": EquilibriumCheck(
            name="B7",
            description=f"textbook FP, 1 learner vs 5 BNE bots b = {fp_slope:.4f} v",
            config=fp,
            opponents="bne",
            opponent_law=OpponentLaw(n - 1, slope=fp_slope),
            target_slope=fp_slope,
            slope_rtol=0.05,
            eps_rel_max=0.05,
            l2_max=0.03,
        ),
        "B9": EquilibriumCheck(
            name="B9",
            description=(
                f"textbook SP, losers pay c = {cost}, learner joins or backs off; 5 bots enter iff "
                f"v >= {cutoff:.4f} and bid v + c"
            ),
            config=b9,
            opponents="bne",
            opponent_law=OpponentLaw(n - 1, slope=1.0, shift=cost, cutoff=cutoff),
            backoff_action=True,
            default_steps=200_000,
            target_join_threshold=cutoff,
            join_tol=0.05,
            shading_max=b9_shading_max,
        ),
    }


#: The checks by name.
EQUILIBRIUM_CHECKS: dict[str, EquilibriumCheck] = _build_checks()

#: Anchors of the same family that this module does not run, and why.
SKIPPED_CHECKS: dict[str, str] = {
    "B8": (
        "self-play population of 6 learners: run by sb3_draco.experiments.selfplay.run_selfplay_check "
        "(sb3-draco equilibrium --check B8), not by this single-learner runner"
    ),
    "B10": (
        "budget pacing: the engine has no spend budget in textbook mode (the reserve books the quasi-linear "
        "payoff v - p, not the payments), so there is no budget constraint to pace against"
    ),
}


def get_check(check: str | EquilibriumCheck) -> EquilibriumCheck:
    """
    The check of a name (case-insensitive), or the check itself.

    :param check: ``"B6"``, ``"B7"``, ``"B9"`` or an :class:`EquilibriumCheck`
    """
    if isinstance(check, EquilibriumCheck):
        return check
    if not isinstance(check, str):
        raise TypeError(f"check={check!r} is invalid: must be a str (one of {', '.join(EQUILIBRIUM_CHECKS)})")
    key = check.strip().upper()
    if key in SKIPPED_CHECKS:
        raise ValueError(f"check={check!r} is not run by this module: {SKIPPED_CHECKS[key]}")
    if key not in EQUILIBRIUM_CHECKS:
        raise ValueError(f"check={check!r} is unknown: must be one of {', '.join(EQUILIBRIUM_CHECKS)}")
    return EQUILIBRIUM_CHECKS[key]


def canonical_algo(algo: str) -> str:
    """
    The registry name of a learner (``dra`` -> ``draco2-dra``); unknown names raise ``ValueError``.

    :param algo: learner name or alias (see ``sb3_draco.population.learners``)
    """
    if not isinstance(algo, str):
        raise TypeError(f"algo={algo!r} is invalid: must be a str")
    algorithm_entry(algo)  # raises a ValueError listing the names
    return ALIASES.get(algo, algo)


# ----------------------------------------------------------------------------------------------------------
# hyperparameters
# ----------------------------------------------------------------------------------------------------------

#: Hyperparameter key handled by :func:`run_equilibrium_check` itself (not passed to the learner): the initial
#: log std of a stock SB3 Gaussian policy, one float or one per action dimension (:func:`set_initial_log_std`).
INITIAL_LOG_STD = "initial_log_std"


# DRACO2 on one-shot auctions against fixed opponents (docs/draco2.md, "What it took", and
# tests/test_draco2_learning.py): a small initial std (log_diag_init=-2, std 0.135 in the Box) because the FP
# payoff punishes exploration and the SP payoff is flat far from the optimum; the paper's one-step TD error;
# a learning rate decaying linearly to 0, because the objective is flat (second order) near the optimum and
# Adam's fixed-size steps make the mean random-walk at a constant rate; a *constant* FSP mixing eta = 0.5,
# because the default harmonic schedule leaves the best response ~1.5k of 100k decisions to learn from (as eta
# -> 0 FSP plays psi and the best response stops learning). The policy is the registry's DracoPolicy over the
# flat observation.
_DRACO2_BASE: dict[str, Any] = {
    "n_steps": 64,
    "learning_rate": LinearSchedule(1e-3, 0.0, 1.0),
    "gae_lambda": 0.0,
    "eta_schedule": 0.5,
    # nu = 1 (flat observation): only width-1 filters fit, say so instead of having wider ones dropped
    "policy_kwargs": {"log_diag_init": -2.0, "features_extractor_kwargs": {"filter_widths": (1,)}},
}

# PPO: gamma = 0 (each auction is a one-shot decision; the next observation carries no information the payoff
# depends on), a small initial std (log_std_init = -2) as in the anchors' calibration, and a learning rate
# decaying to 0 for the same flat-optimum reason as DRACO2. SB3's Gaussian mean starts at 0, i.e. shading 0
# (bid 0), clipped to the Box: the policy first has to climb out of the no-win region.
_PPO_BASE: dict[str, Any] = {
    "gamma": 0.0,
    "gae_lambda": 0.0,
    "n_steps": 128,
    "batch_size": 256,
    "learning_rate": LinearSchedule(1e-3, 0.0, 1.0),
    "policy_kwargs": {"log_std_init": -2.0},
}

#: ``(check, algo) -> hyperparameters`` used by default (see the comments above and ``docs/equilibrium.md``
#: for the measured numbers); merged over the registry's defaults.
CHECK_HYPERPARAMS: dict[tuple[str, str], dict[str, Any]] = {
    **{
        (check, f"draco2-{v}"): dict(_DRACO2_BASE)
        for check in ("B6", "B7", "B9")
        for v in ("sht", "cur", "dra")
    },
    **{(check, "ppo"): dict(_PPO_BASE) for check in ("B6", "B7", "B9")},
}
# B6 (SP against truthful bots) with DRACO2: with the initial std of 0.135 (log_diag_init = -2) the learners end
# overbidding at high values on some seeds (seed 0: CUR slope 1.049, eps_rel 0.068; seed 1: DRA slope 1.062,
# eps_rel 0.112). Bids are clipped to max_price = 1, so for a noisy policy an overbid near the top costs little,
# and the flat SP objective lets the mean drift there. A 3x smaller initial std (log_diag_init = -3, 0.05 in the
# Box; PPO's -2 in its [-1, 1] Box is 0.068 in the view's) removes most of it.
CHECK_HYPERPARAMS.update(
    {
        ("B6", f"draco2-{v}"): {
            **_DRACO2_BASE,
            "policy_kwargs": {"log_diag_init": -3.0, "features_extractor_kwargs": {"filter_widths": (1,)}},
        }
        for v in ("sht", "cur", "dra")
    }
)
# B9 (entry cutoff) with PPO, on the view of shading_max 2.25 (the price mean starts at 1.125 v, near the
# equilibrium bid v + c; see _build_checks): a narrow price std and a wide alpha std, per dimension
# (INITIAL_LOG_STD, (0, -3) in PPO's centred [-1, 1] Box, i.e. 0.5 and 0.025 in the view's [0, 1] Box: a bid
# noise of ~0.045 in money at v ~ 0.8, whose cost f sigma^2 / 2 ~ 1e-3 per joined auction no longer outweighs the
# join gain 0.13 (v - v*) near the cutoff), and 4x larger rollouts and minibatches (n_steps 512 x 8 games, batch
# 1024). With B7's n_steps 128 / batch 256 the price gradient, tiny next to the join decision's, is mostly noise:
# the bid mean drifted away from v + c (L2 0.014 -> 0.05) and the threshold with it (0.68 at 40k steps, 0.72 at
# 200k); with the larger batches it stays at v + c (L2 0.012-0.023) and the threshold at 0.652-0.668 on seeds 0-2
# (docs/equilibrium.md, "B9").
# B9 with DRACO2 (docs/draco2.md, "B9: why DRACO2 failed and what made it pass"). With B7's settings the mean
# alpha fell below the threshold 0.5 for every value within ~20k steps and the deterministic policy never joined
# (seeds 0 and 2). Logged per value bin at the start of training, the actor's gradient on the alpha mean had the
# same direction per bin as PPO's advantage (r - V(s), normalised) on the same data, and the critic's bootstrap
# V(s') differed by < 0.03 (scaled payoff units) between joined and backed-off decisions: the average-reward
# advantage was not the problem. The update was: one unclipped Adam step per 512 decisions, on a gradient whose
# only component consistent across rollouts is "back off" from the low values (joined payoff -c every time),
# while the high values' sign flips from rollout to rollout (a win or -c); through the shared layers that push
# lowers alpha everywhere. More unclipped steps per rollout diverge (n_epochs = 4 or 10). The opt-in clipped
# surrogate (clip_range, off by default; a departure from the paper) lets DRACO2 take PPO's B9 update: 10 epochs
# of minibatches, ratio clipped at 0.2, normalised advantages, PPO's initial std in the view's [0, 1] Box (alpha
# 0.5, price 0.025: log_diag_init = (log 0.5, log 0.025)), and rollouts of 1024 x 8 decisions in minibatches of
# 2048: twice PPO's, because with FSP (eta 0.5) only the best response's half of the rows carries the actor's
# gradient. With PPO's 512 / 1024 the threshold drifted up to 0.80 and the bids flattened (OLS 0.95 v + 0.19) by
# 140k steps on seed 0, as PPO's did with too small rollouts. The advantage stays DRACO2's (differential TD error
# with rho, FSP mask correction), as do FSP (eta 0.5) and the policy. SHT and CUR pass seeds 0-2 with it (CUR
# thanks to the curiosity error baseline); DRA joins too often through its learned credit multipliers
# (docs/equilibrium.md, "Why B9 is hard").
_DRACO2_B9: dict[str, Any] = {
    **_DRACO2_BASE,
    "clip_range": 0.2,
    "n_epochs": 10,
    "n_steps": 1024,
    "batch_size": 2048,
    "normalize_advantage": True,
    "policy_kwargs": {"log_diag_init": (-0.69, -3.69), "features_extractor_kwargs": {"filter_widths": (1,)}},
}
CHECK_HYPERPARAMS.update({("B9", f"draco2-{v}"): dict(_DRACO2_B9) for v in ("sht", "cur", "dra")})
CHECK_HYPERPARAMS[("B9", "ppo")] = {
    **_PPO_BASE,
    "n_steps": 512,
    "batch_size": 1024,
    INITIAL_LOG_STD: (0.0, -3.0),
}


def _describe(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _describe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_describe(v) for v in value]
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return repr(value)


# ----------------------------------------------------------------------------------------------------------
# utilities and the BNE policy
# ----------------------------------------------------------------------------------------------------------


def bid_utility(
    check: str | EquilibriumCheck,
    values: npt.ArrayLike,
    bids: npt.ArrayLike,
    entered: npt.ArrayLike | None = None,
) -> np.ndarray:
    """
    Interim expected utility of the learner's seat for each (value, action) against the check's opponents, in
    closed form. With ``G`` the probability that no opponent bids above ``b`` (:meth:`OpponentLaw.cdf_max`),
    entry cost ``e``, loser cost ``L`` and backoff cost ``k``:

    * first price: ``(v - b) G(b) - L (1 - G(b)) - e``;
    * second price: ``(v - b) G(b) + int_0^b G(y) dy - L (1 - G(b)) - e`` (the lone winner pays the engine's
      lone price, 0 here);
    * not entered: ``-k``.

    :param check: the check (name or object)
    :param values: the seat's values
    :param bids: its effective (engine) prices; ignored where it did not enter (may be NaN there)
    :param entered: whether it submitted (``None``: always)
    :return: utilities, same shape as ``values``
    """
    chk = get_check(check)
    cfg = chk.config
    if not cfg.forward or params_from(cfg).lone_price != 0.0:
        raise ValueError("bid_utility: only forward auctions without reserve are implemented")
    v = np.asarray(values, dtype=np.float64)
    b = np.asarray(bids, dtype=np.float64)
    e = np.ones(v.shape, dtype=bool) if entered is None else np.asarray(entered, dtype=bool)
    if b.shape != v.shape or e.shape != v.shape:
        raise ValueError(
            f"bid_utility: values {v.shape}, bids {b.shape} and entered {e.shape} must have the same shape"
        )
    if np.isnan(b[e]).any():
        raise ValueError("bid_utility: bids must be finite where the seat entered")
    bb = np.where(e, np.clip(np.nan_to_num(b), cfg.min_price, cfg.max_price), 0.0)
    law = chk.opponent_law
    g = law.cdf_max(bb)
    u = (v - bb) * g - cfg.joining_cost * (1.0 - g) - cfg.entry_cost
    if cfg.mechanism == "second_price":
        u = u + law.integral_cdf_max(bb)
    return np.where(e, u, -cfg.backoff_cost)


def _bne_actions(chk: EquilibriumCheck, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The BNE's (entered, bid) at ``values``: entered iff :func:`bne_bid` is not NaN."""
    bid = bne_bid(chk.config, values)
    return ~np.isnan(bid), bid


def bne_utility(check: str | EquilibriumCheck, values: npt.ArrayLike) -> np.ndarray:
    """
    Interim utility of the BNE strategy (the best response to the check's opponents) at ``values``.

    :param check: the check
    :param values: values
    """
    chk = get_check(check)
    v = np.asarray(values, dtype=np.float64)
    entered, bid = _bne_actions(chk, v)
    return bid_utility(chk, v, bid, entered)


class BNEViewPolicy:
    """
    The BNE as a view-space policy with SB3's ``predict`` (a reference that should pass every check): reads
    the private value from the observation and returns the normalised action (``alpha`` 1 to enter, 0 to back
    off; the shading of :func:`~sb3_draco.envs.equilibria.bne_bid`) through the view's ``ActionMap``.

    :param check: the check
    """

    def __init__(self, check: str | EquilibriumCheck) -> None:
        self.check = get_check(check)
        self.action_map = ActionMap(
            self.check.config,
            action_mode="shading",
            backoff=self.check.backoff_action,
            shading_max=self.check.shading_max,
        )

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """
        :param observation: ``(k, n_features)`` observations of the view (no history)
        :return: ``(k, action_dim)`` actions and ``None``
        """
        cfg = self.check.config
        obs = np.asarray(observation, dtype=np.float64)
        v = obs[:, _PRIVATE_VALUE] * cfg.value_high
        entered, bid = _bne_actions(self.check, v)
        engine = np.empty((v.size, 3))
        engine[:, 0] = np.where(entered, 1.0, 0.0)
        engine[:, 1] = np.where(entered, bid, cfg.min_price)
        engine[:, 2] = float(cfg.fixed_duration)
        return np.clip(self.action_map.from_engine(engine, v), 0.0, 1.0).astype(np.float32), None


# ----------------------------------------------------------------------------------------------------------
# evaluation
# ----------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class EquilibriumEvaluation:
    """
    Distance of a policy's decisions to the BNE.

    :param slope: the project's bid/value slope (:func:`~sb3_draco.envs.metrics.bid_value_slope`: least squares
        through the origin, ``k`` exactly for ``b = k v``), over the entered decisions
    :param intercept: intercept of the ordinary least-squares line ``b = ols_slope v + intercept``
    :param r2: R^2 of that line
    :param ols_slope: slope of that line (``1`` with intercept ``c`` for B9's ``v + c``)
    :param l2: RMS distance of the bids to the BNE bids (decisions where both the policy and the BNE enter)
    :param linf: largest distance there
    :param eps_rel: relative utility loss ``1 - u / u*`` (interim utilities, common values)
    :param u_policy: mean interim utility of the policy's decisions
    :param u_bne: mean interim utility of the BNE at the same values
    :param u_engine: mean realised payoff of the decisions through the engine (Monte Carlo; ``u_policy`` is its
        expectation)
    :param u_engine_se: its standard error
    :param entry_rate: fraction of decisions with a submitted bid
    :param join_threshold: the value threshold that best separates backing off from joining (NaN without a join
        decision)
    :param join_error_rate: fraction of decisions on the wrong side of that threshold
    :param n_decisions: decisions evaluated
    :param curve_values: centres of the value bins of the bid curve
    :param curve_bids: mean bid per bin (NaN where no bid)
    :param curve_entry: entry rate per bin
    """

    slope: float
    intercept: float
    r2: float
    ols_slope: float
    l2: float
    linf: float
    eps_rel: float
    u_policy: float
    u_bne: float
    u_engine: float
    u_engine_se: float
    entry_rate: float
    join_threshold: float
    join_error_rate: float
    n_decisions: int
    curve_values: tuple[float, ...]
    curve_bids: tuple[float, ...]
    curve_entry: tuple[float, ...]


def _join_threshold(values: np.ndarray, entered: np.ndarray) -> tuple[float, float]:
    """The threshold t minimising #(v < t, joined) + #(v >= t, backed off), and that error rate."""
    order = np.argsort(values, kind="stable")
    v, e = values[order], entered[order]
    # errors if the threshold sits before position i: joins among the first i + back-offs among the rest
    joins_before = np.concatenate([[0], np.cumsum(e)])
    backoffs_after = np.concatenate([np.cumsum((~e)[::-1])[::-1], [0]])
    errors = joins_before + backoffs_after
    i = int(np.argmin(errors))
    if i == 0:
        t = float(v[0])
    elif i == v.size:
        t = float(v[-1])
    else:
        t = float(0.5 * (v[i - 1] + v[i]))
    return t, float(errors[i] / v.size)


def _curve(
    values: np.ndarray, bids: np.ndarray, entered: np.ndarray, lo: float, hi: float, n_bins: int = 20
) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    edges = np.linspace(lo, hi, n_bins + 1)
    idx = np.clip(np.digitize(values, edges) - 1, 0, n_bins - 1)
    centres, means, entry = [], [], []
    for k in range(n_bins):
        sel = idx == k
        centres.append(float(0.5 * (edges[k] + edges[k + 1])))
        joined = sel & entered
        means.append(float(bids[joined].mean()) if joined.any() else math.nan)
        entry.append(float(entered[sel].mean()) if sel.any() else math.nan)
    return tuple(centres), tuple(means), tuple(entry)


class CentredActions(VecEnvWrapper):
    """
    Presents the view's ``[0, 1]^k`` action Box as ``[-1, 1]^k`` (affine map ``a -> (a + 1) / 2``), the
    normalisation SB3 recommends for Gaussian policies: a stock policy's mean starts at 0, which on the view's
    Box is the edge (shading 0, a bid of 0, a region without gradient); here it is the Box's centre.

    :param venv: the view
    """

    def __init__(self, venv: VecEnv) -> None:
        box = venv.action_space
        if not isinstance(box, spaces.Box):
            raise TypeError(f"CentredActions: action_space {box!r} is invalid: must be a Box")
        self._low = box.low.astype(np.float64)
        self._half = (box.high.astype(np.float64) - self._low) / 2.0
        space = spaces.Box(-1.0, 1.0, box.shape, np.float32)
        super().__init__(venv, action_space=space)

    def to_view(self, actions: npt.ArrayLike) -> np.ndarray:
        """
        The view's actions of ``[-1, 1]`` actions (clipped to ``[-1, 1]`` first, as SB3 clips to the Box).

        :param actions: ``(n_envs, k)`` actions in ``[-1, 1]``
        """
        a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        return self._low + (a + 1.0) * self._half

    def step_async(self, actions: np.ndarray) -> None:
        """:param actions: ``(n_envs, k)`` actions in ``[-1, 1]``"""
        self.venv.step_async(self.to_view(actions))

    def step_wait(self) -> VecEnvStepReturn:
        """The view's step."""
        return self.venv.step_wait()

    def reset(self) -> Any:
        """The view's reset."""
        return self.venv.reset()


def make_check_env(
    check: str | EquilibriumCheck, n_envs: int = 8, seed: int | None = 0, centred_actions: bool = False
) -> VecEnv:
    """
    The learner's view of a check: seat 0 of ``n_envs`` games, the 5 scripted opponents, shading action.

    :param check: the check
    :param n_envs: parallel games
    :param seed: seed of the engine and the opponents
    :param centred_actions: wrap the view in :class:`CentredActions` (actions in ``[-1, 1]``)
    """
    chk = get_check(check)
    env = AuctionVecEnv(
        chk.config,
        n_games=n_envs,
        seat=0,
        opponents=chk.opponents,
        action_mode="shading",
        backoff_action=chk.backoff_action,
        seed=seed,
        shading_max=chk.shading_max,
    )
    return CentredActions(env) if centred_actions else env


def evaluate_policy(
    check: str | EquilibriumCheck,
    policy: Any,
    n_decisions: int = 5000,
    seed: int = 12_345,
    n_games: int = 50,
    centred_actions: bool = False,
) -> EquilibriumEvaluation:
    """
    Play a policy deterministically against the check's opponents and measure its distance to the BNE.

    :param check: the check
    :param policy: anything with SB3's ``predict(obs, deterministic=True) -> (actions, state)`` on the check's
        view (an SB3 model trained on :func:`make_check_env`, or :class:`BNEViewPolicy`)
    :param n_decisions: decisions to evaluate (>= 2; rounded up to a multiple of ``n_games``)
    :param seed: seed of the evaluation games (the same for every policy: common values and opponents)
    :param n_games: parallel evaluation games
    :param centred_actions: the policy acts in ``[-1, 1]`` (:class:`CentredActions`, as it was trained)
    """
    chk = get_check(check)
    if isinstance(n_decisions, bool) or not isinstance(n_decisions, (int, np.integer)) or n_decisions < 2:
        raise ValueError(f"n_decisions={n_decisions!r} is invalid: must be an integer >= 2")
    if not callable(getattr(policy, "predict", None)):
        raise TypeError(f"policy of type {type(policy).__name__} is invalid: it needs a predict() method")
    env = make_check_env(chk, n_envs=n_games, seed=seed, centred_actions=centred_actions)
    obs = env.reset()
    values: list[float] = []
    prices: list[float] = []
    payoffs: list[float] = []
    for _ in range(-(-int(n_decisions) // n_games)):
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, _, infos = env.step(np.asarray(action))
        for info in infos:
            values.append(float(info["value"]))
            prices.append(math.nan if info["price"] is None else float(info["price"]))
            payoffs.append(float(info["payoff"]))
    env.close()
    v = np.asarray(values)
    p = np.asarray(prices)
    entered = ~np.isnan(p)
    u_policy = bid_utility(chk, v, p, entered)
    u_star = bne_utility(chk, v)
    bne_entered, bne = _bne_actions(chk, v)
    both = entered & bne_entered
    nan = math.nan
    if np.count_nonzero(entered) >= 2 and np.ptp(v[entered]) > 0:
        fit = bid_value_fit(v[entered], p[entered])
        ols_slope, intercept, r2 = fit.slope, fit.intercept, fit.r2
        slope = bid_value_slope(v[entered], p[entered])
    else:
        slope = intercept = r2 = ols_slope = nan
    l2 = l2_distance(p[both], bne[both], v[both]) if both.any() else nan
    linf = linf_distance(p[both], bne[both], v[both]) if both.any() else nan
    mean_u, mean_star = float(u_policy.mean()), float(u_star.mean())
    eps = float(relative_utility_loss(mean_u, mean_star))
    pay = np.asarray(payoffs)
    if chk.backoff_action:
        join_t, join_err = _join_threshold(v, entered)
    else:
        join_t, join_err = nan, nan
    cfg = chk.config
    cv, cb, ce = _curve(v, p, entered, cfg.value_low, cfg.value_high)
    return EquilibriumEvaluation(
        slope=slope,
        intercept=intercept,
        r2=r2,
        ols_slope=ols_slope,
        l2=l2,
        linf=linf,
        eps_rel=eps,
        u_policy=mean_u,
        u_bne=mean_star,
        u_engine=float(pay.mean()),
        u_engine_se=float(pay.std(ddof=1) / math.sqrt(pay.size)),
        entry_rate=float(entered.mean()),
        join_threshold=join_t,
        join_error_rate=join_err,
        n_decisions=int(v.size),
        curve_values=cv,
        curve_bids=cb,
        curve_entry=ce,
    )


# ----------------------------------------------------------------------------------------------------------
# one run
# ----------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class EquilibriumResult:
    """
    One trained learner on one check.

    :param check: check name
    :param algo: learner name (registry name)
    :param seed: training seed
    :param steps: training steps (decisions of the learner, all games together)
    :param n_envs: parallel training games
    :param tuned: trained with :data:`CHECK_HYPERPARAMS` (False: the registry defaults)
    :param centred_actions: trained and evaluated through :class:`CentredActions`
    :param hyperparams: the hyperparameters passed on top of the registry defaults (printable form)
    :param slope: bid/value slope of the learned bids (through the origin, the project's definition)
    :param intercept: intercept of the OLS line through them (see :class:`EquilibriumEvaluation`)
    :param l2: L2 distance to the BNE bid function
    :param linf: L-infinity distance
    :param eps_rel: relative utility loss vs the BNE (best response) utility
    :param join_threshold: learned join threshold (B9; NaN otherwise)
    :param passed: per criterion, whether it holds
    :param tolerances: the check's criteria
    :param train_seconds: wall time of training
    :param eval_seconds: wall time of the evaluation
    :param wall_seconds: total wall time
    :param evaluation: every metric of the evaluation
    """

    check: str
    algo: str
    seed: int
    steps: int
    n_envs: int
    tuned: bool
    centred_actions: bool
    hyperparams: dict[str, Any]
    slope: float
    intercept: float
    l2: float
    linf: float
    eps_rel: float
    join_threshold: float
    passed: dict[str, bool]
    tolerances: dict[str, Any]
    train_seconds: float
    eval_seconds: float
    wall_seconds: float
    evaluation: EquilibriumEvaluation

    @property
    def all_passed(self) -> bool:
        """Every criterion of the check holds."""
        return all(self.passed.values())

    def row(self) -> dict[str, Any]:
        """A flat row for CSV/Markdown tables."""
        ev = self.evaluation
        return {
            "check": self.check,
            "algo": self.algo,
            "seed": self.seed,
            "steps": self.steps,
            "n_envs": self.n_envs,
            "tuned": self.tuned,
            "centred_actions": self.centred_actions,
            "slope": self.slope,
            "ols_slope": ev.ols_slope,
            "intercept": self.intercept,
            "r2": ev.r2,
            "l2": self.l2,
            "linf": self.linf,
            "eps_rel": self.eps_rel,
            "u_policy": ev.u_policy,
            "u_bne": ev.u_bne,
            "u_engine": ev.u_engine,
            "u_engine_se": ev.u_engine_se,
            "entry_rate": ev.entry_rate,
            "join_threshold": self.join_threshold,
            "join_error_rate": ev.join_error_rate,
            "n_eval": ev.n_decisions,
            "passed": self.all_passed,
            **{f"pass_{k}": v for k, v in self.passed.items()},
            "train_seconds": self.train_seconds,
            "eval_seconds": self.eval_seconds,
            "wall_seconds": self.wall_seconds,
        }


class _Progress(BaseCallback):
    """Reports the steps done to ``report(done)``."""

    def __init__(self, report: Callable[[int], None]) -> None:
        super().__init__()
        self._report = report

    def _on_step(self) -> bool:
        self._report(self.num_timesteps)
        return True


def set_initial_log_std(model: BaseAlgorithm, log_std: float | Sequence[float]) -> None:
    """
    Set the initial log std of a stock SB3 Gaussian policy per action dimension (SB3's ``log_std_init`` takes
    one value for all dimensions). Call it after construction, before training: it overwrites the parameter in
    place, so the optimiser keeps stepping the same tensor. The values are in the policy's own action space
    (through :class:`CentredActions`, a std ``s`` there is ``s / 2`` in the view's ``[0, 1]`` Box).

    :param model: an SB3 model whose policy has a state-independent ``log_std`` parameter (PPO, A2C); DRACO2 has
        none, it takes ``policy_kwargs={"log_diag_init": (...)}``
    :param log_std: one float for every action dimension, or one per dimension
    """
    param = getattr(getattr(model, "policy", None), "log_std", None)
    if not isinstance(param, th.nn.Parameter):
        raise ValueError(
            f"{INITIAL_LOG_STD}={log_std!r} is invalid for {type(model).__name__}: its policy has no log_std "
            "parameter (only stock SB3 Gaussian policies, e.g. PPO; DRACO2 takes policy_kwargs={'log_diag_init': "
            "...})"
        )
    try:
        init = np.asarray(log_std, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"{INITIAL_LOG_STD}={log_std!r} is invalid: must be a float or a sequence of floats"
        ) from None
    shape = tuple(param.shape)
    if init.ndim > 1 or (init.ndim == 1 and init.shape != shape) or not np.isfinite(init).all():
        raise ValueError(
            f"{INITIAL_LOG_STD}={log_std!r} is invalid: must be one finite float or {shape[0]} (one per action "
            "dimension)"
        )
    with th.no_grad():
        param.copy_(th.as_tensor(np.broadcast_to(init, shape).copy(), dtype=param.dtype))


def _check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name}={value!r} is invalid: must be an integer >= {low}")
    return int(value)


def _check_hyperparams(hyperparams: Mapping[str, Any] | None) -> dict[str, Any]:
    """A deep copy of the user's extra hyperparameters (``{}`` for ``None``); a ``TypeError`` for a non-mapping."""
    if hyperparams is not None and not isinstance(hyperparams, Mapping):
        raise TypeError(f"hyperparams of type {type(hyperparams).__name__} is invalid: must be a mapping")
    return copy.deepcopy(dict(hyperparams or {}))


def _default_centred_actions(name: str, centred_actions: bool | None) -> bool:
    """``None`` -> centre stock SB3 Gaussian policies (mean starts at 0), not DRACO2 (it centres on the Box)."""
    return not name.startswith("draco2-") if centred_actions is None else centred_actions


def run_equilibrium_check(
    check: str | EquilibriumCheck,
    algo: str,
    steps: int,
    seed: int,
    n_envs: int = 8,
    hyperparams: Mapping[str, Any] | None = None,
    tuned: bool = True,
    n_eval: int = 5000,
    eval_seed: int = 12_345,
    centred_actions: bool | None = None,
    on_step: Callable[[int], None] | None = None,
) -> EquilibriumResult:
    """
    Train one learner on a check and evaluate its deterministic policy against the BNE.

    :param check: ``"B6"``, ``"B7"``, ``"B9"`` (or an :class:`EquilibriumCheck`, e.g. a variant made with
        ``dataclasses.replace``; its hyperparameters are looked up by its ``name``)
    :param algo: learner name of ``sb3_draco.population.learners`` (``draco2-sht``, ``draco2-cur``,
        ``draco2-dra``, ``ppo``, ... or an alias)
    :param steps: training steps (learner decisions over all games, >= 1)
    :param seed: seed of the learner and of the training games (>= 0)
    :param n_envs: parallel training games (>= 1)
    :param hyperparams: extra constructor arguments, on top of :data:`CHECK_HYPERPARAMS` (if ``tuned``); the key
        :data:`INITIAL_LOG_STD` is not passed to the learner but applied after construction
        (:func:`set_initial_log_std`)
    :param tuned: start from :data:`CHECK_HYPERPARAMS` (False: the registry's defaults, for comparison)
    :param n_eval: evaluation decisions (>= 2)
    :param eval_seed: seed of the evaluation games (fixed across runs: common random numbers)
    :param centred_actions: train and evaluate through :class:`CentredActions` (``None``: yes for stock SB3
        algorithms, whose Gaussian mean starts at 0, no for DRACO2, which centres its mean on the Box itself)
    :param on_step: called with the number of steps done after every training step (progress bars)
    """
    chk = get_check(check)
    name = canonical_algo(algo)
    steps = _check_int("steps", steps, 1)
    seed = _check_int("seed", seed, 0)
    n_envs = _check_int("n_envs", n_envs, 1)
    n_eval = _check_int("n_eval", n_eval, 2)
    eval_seed = _check_int("eval_seed", eval_seed, 0)
    extra = _check_hyperparams(hyperparams)
    params: dict[str, Any] = copy.deepcopy(dict(CHECK_HYPERPARAMS.get((chk.name, name), {}))) if tuned else {}
    params.update(extra)
    params.setdefault("device", "cpu")
    centred_actions = _default_centred_actions(name, centred_actions)
    learner_params = dict(params)
    initial_log_std = learner_params.pop(INITIAL_LOG_STD, None)
    start = time.perf_counter()
    env = make_check_env(chk, n_envs=n_envs, seed=seed, centred_actions=centred_actions)
    model: BaseAlgorithm = build_learner(name, env, learner_params, seed=seed)
    if initial_log_std is not None:
        set_initial_log_std(model, initial_log_std)
    callback = None if on_step is None else _Progress(on_step)
    model.learn(steps, callback=callback)
    trained = time.perf_counter()
    ev = evaluate_policy(chk, model, n_decisions=n_eval, seed=eval_seed, centred_actions=centred_actions)
    done = time.perf_counter()
    env.close()
    return EquilibriumResult(
        check=chk.name,
        algo=name,
        seed=seed,
        steps=steps,
        n_envs=n_envs,
        tuned=tuned,
        centred_actions=bool(centred_actions),
        hyperparams=_describe(params),
        slope=ev.slope,
        intercept=ev.intercept,
        l2=ev.l2,
        linf=ev.linf,
        eps_rel=ev.eps_rel,
        join_threshold=ev.join_threshold,
        passed=chk.passed(ev),
        tolerances=chk.tolerances,
        train_seconds=trained - start,
        eval_seconds=done - trained,
        wall_seconds=done - start,
        evaluation=ev,
    )


# ----------------------------------------------------------------------------------------------------------
# report
# ----------------------------------------------------------------------------------------------------------


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "**no**"
    if isinstance(value, float):
        if math.isnan(value):
            return "—"
        return f"{value:.4f}" if abs(value) < 100 else f"{value:.0f}"
    return str(value)


def _criteria(chk: EquilibriumCheck) -> str:
    parts = []
    if chk.target_slope is not None:
        parts.append(f"slope {chk.target_slope:.4f} ± {100 * (chk.slope_rtol or 0):.0f} %")
    if chk.eps_rel_max is not None:
        parts.append(f"eps_rel < {chk.eps_rel_max}")
    if chk.l2_max is not None:
        parts.append(f"L2 < {chk.l2_max}")
    if chk.target_join_threshold is not None:
        parts.append(f"join threshold {chk.target_join_threshold:.4f} ± {chk.join_tol}")
    return "; ".join(parts)


_TABLE_COLUMNS = (
    "check",
    "algo",
    "seed",
    "steps",
    "slope",
    "ols_slope",
    "intercept",
    "l2",
    "linf",
    "eps_rel",
    "join_threshold",
    "passed",
    "wall_seconds",
)


def write_equilibrium_report(
    results: Sequence[EquilibriumResult], out_dir: str | Path, selfplay: Sequence[Any] = ()
) -> Path:
    """
    Write ``equilibrium.csv`` (every metric), ``equilibrium.md`` (a table per check with the criteria) and
    ``bid_functions_<check>.png`` (learned bid functions vs the BNE, one panel per algorithm, one line per
    seed); with ``selfplay`` also B8's section, ``selfplay.csv``, ``selfplay_summary.csv`` and
    ``bid_functions_B8.png`` (:func:`sb3_draco.experiments.selfplay.write_selfplay_section`).

    :param results: results of :func:`run_equilibrium_check` (may be empty when ``selfplay`` is not)
    :param out_dir: folder (created)
    :param selfplay: results of :func:`sb3_draco.experiments.selfplay.run_selfplay_check`
    :return: the path of the Markdown report
    """
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not results and not selfplay:
        raise ValueError("write_equilibrium_report: results and selfplay are empty")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = [r.row() for r in results]
    fields: list[str] = []
    for row in rows:
        fields.extend(k for k in row if k not in fields)
    if rows:
        with (out / "equilibrium.csv").open("w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=fields, restval="")
            writer.writeheader()
            writer.writerows(rows)

    lines = ["# Equilibrium checks", ""]
    for name in dict.fromkeys(r.check for r in results):
        chk = get_check(name)
        mine = [r for r in results if r.check == name]
        lines += [f"## {name}: {chk.description}", "", f"Pass criteria: {_criteria(chk)}.", ""]
        lines.append("| " + " | ".join(_TABLE_COLUMNS) + " |")
        lines.append("|" + "|".join("---" for _ in _TABLE_COLUMNS) + "|")
        for r in mine:
            row = r.row()
            lines.append("| " + " | ".join(_fmt(row[c]) for c in _TABLE_COLUMNS) + " |")
        failed = [
            f"{r.algo} seed {r.seed}: {', '.join(k for k, ok in r.passed.items() if not ok)}"
            for r in mine
            if not r.all_passed
        ]
        if failed:
            lines += ["", "Failed criteria: " + "; ".join(failed) + "."]
        png = f"bid_functions_{name}.png"
        _plot_check(plt, chk, mine, out / png)
        lines += ["", f"![learned bid functions vs the BNE]({png})", ""]
    if selfplay:
        from sb3_draco.experiments.selfplay import write_selfplay_section

        lines += write_selfplay_section(selfplay, out, plt)
    md = out / "equilibrium.md"
    md.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return md


def _plot_check(plt: Any, chk: EquilibriumCheck, results: Sequence[EquilibriumResult], path: Path) -> None:
    algos = list(dict.fromkeys(r.algo for r in results))
    fig, axes = plt.subplots(1, len(algos), figsize=(3.6 * len(algos), 3.4), squeeze=False, sharey=True)
    cfg = chk.config
    grid = np.linspace(cfg.value_low, cfg.value_high, 201)
    bne = bne_bid(cfg, grid)
    for ax, algo in zip(axes[0], algos):
        ax.plot(grid, bne, color="black", lw=2, label="BNE")
        for r in (r for r in results if r.algo == algo):
            ev = r.evaluation
            (line,) = ax.plot(ev.curve_values, ev.curve_bids, marker=".", lw=1, label=f"seed {r.seed}")
            if chk.backoff_action and not math.isnan(r.join_threshold):
                ax.axvline(r.join_threshold, ls=":", lw=1, color=line.get_color())
        if chk.target_join_threshold is not None:
            ax.axvline(chk.target_join_threshold, color="black", ls="--", lw=1, label="BNE cutoff")
        ax.set_xlim(cfg.value_low, cfg.value_high)
        ax.set_title(f"{chk.name} {algo}")
        ax.set_xlabel("value")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("bid (mean per value bin)")
    axes[0][-1].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
