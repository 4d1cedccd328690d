"""The repeated-auction game (``AuctionGame``), its configuration and its gymnasium / VecEnv / PettingZoo views.

Importing this package registers the gymnasium ids (``sb3_draco/...-v0``) and never imports torch.
``AuctionVecEnv`` subclasses Stable-Baselines3's ``VecEnv``, and importing Stable-Baselines3 imports torch, so it
is loaded lazily, on first access of ``sb3_draco.envs.AuctionVecEnv``.
"""

from typing import TYPE_CHECKING, Any

from sb3_draco.envs.actions import ActionMap
from sb3_draco.envs.bidder_env import BidderEnv, SeatRunner
from sb3_draco.envs.bidders import (
    SCRIPTED_BIDDERS,
    AlwaysBackoffBidder,
    BNEBidder,
    BudgetPacingBidder,
    ConstantBidder,
    LinearShadingBidder,
    RandomBidder,
    ScriptedBidder,
    TruthfulBidder,
    joint_actions,
    make_bidder,
)
from sb3_draco.envs.config import AuctionConfig
from sb3_draco.envs.equilibria import (
    bne_bid,
    expected_bidder_surplus,
    expected_buyer_payment,
    expected_revenue,
    expected_welfare,
)
from sb3_draco.envs.game import ACTION_COLUMNS, AuctionGame, GameState, StepResult
from sb3_draco.envs.history import HistoryBuffer
from sb3_draco.envs.metrics import (
    EpisodeMetrics,
    LinearFit,
    absolute_utility_loss,
    bankruptcies,
    best_competing_price,
    bid_value_fit,
    bid_value_slope,
    buyer_payment,
    cumulated_payoff,
    jain_index,
    l2_distance,
    linf_distance,
    overbid_regret,
    relative_utility_loss,
    seller_revenue,
    social_welfare,
    stack_field,
    underbid_regret,
    win_rate,
)
from sb3_draco.envs.observation import FEATURE_INDEX, FEATURES, N_FEATURES, feature_bounds
from sb3_draco.envs.opponents import (
    CallableOpponent,
    Opponent,
    OpponentSet,
    PolicyOpponent,
    ScriptedOpponent,
    as_opponent,
    default_opponent,
    make_opponents,
)
from sb3_draco.envs.parallel_env import AuctionParallelEnv
from sb3_draco.envs.registration import ENV_IDS, make_registered_env, register_envs

if TYPE_CHECKING:
    from sb3_draco.envs.vec_env import AuctionVecEnv


def __getattr__(name: str) -> Any:
    # Lazy: the VecEnv view needs stable_baselines3, whose import pulls in torch.
    if name == "AuctionVecEnv":
        from sb3_draco.envs.vec_env import AuctionVecEnv

        return AuctionVecEnv
    raise AttributeError(f"module 'sb3_draco.envs' has no attribute {name!r}")


register_envs()

__all__ = [
    "ACTION_COLUMNS",
    "ENV_IDS",
    "FEATURES",
    "FEATURE_INDEX",
    "N_FEATURES",
    "SCRIPTED_BIDDERS",
    "ActionMap",
    "AlwaysBackoffBidder",
    "AuctionConfig",
    "AuctionGame",
    "AuctionParallelEnv",
    "AuctionVecEnv",
    "BNEBidder",
    "BidderEnv",
    "BudgetPacingBidder",
    "CallableOpponent",
    "ConstantBidder",
    "EpisodeMetrics",
    "GameState",
    "HistoryBuffer",
    "LinearFit",
    "LinearShadingBidder",
    "Opponent",
    "OpponentSet",
    "PolicyOpponent",
    "RandomBidder",
    "ScriptedBidder",
    "ScriptedOpponent",
    "SeatRunner",
    "StepResult",
    "TruthfulBidder",
    "absolute_utility_loss",
    "as_opponent",
    "bankruptcies",
    "best_competing_price",
    "bid_value_fit",
    "bid_value_slope",
    "bne_bid",
    "buyer_payment",
    "cumulated_payoff",
    "default_opponent",
    "expected_bidder_surplus",
    "expected_buyer_payment",
    "expected_revenue",
    "expected_welfare",
    "feature_bounds",
    "jain_index",
    "joint_actions",
    "l2_distance",
    "linf_distance",
    "make_bidder",
    "make_opponents",
    "make_registered_env",
    "overbid_regret",
    "register_envs",
    "relative_utility_loss",
    "seller_revenue",
    "social_welfare",
    "stack_field",
    "underbid_regret",
    "win_rate",
]
