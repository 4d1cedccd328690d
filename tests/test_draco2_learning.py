"""Slow learning test: DRACO2 learns truthful bidding in the textbook second-price auction.

Against five truthful scripted opponents, bidding one's value is weakly dominant (Vickrey), so the learned
bid/value slope must approach 1.0 and the relative utility loss ``eps_rel`` (bnelearn's) must approach 0.
The action is the shading factor of the registered env (``price = a * 1.5 * value``, truthful at ``a = 2/3``;
the policy mean starts at the centre of the Box, ``a = 0.5``, i.e. shading 0.75).

What it took (see docs/draco2.md, "Results"): a small initial std (``log_diag_init=-2``), the paper's one-step
TD error (``gae_lambda=0``), 8 envs with rollouts of 64 steps and a learning rate decaying linearly from 1e-3
to 0; the FSP mixing is the default (constant ``eta = 0.9``).

The second test is the paper's FP game as a new user meets it: DRACO2 with its defaults on one seat against the
tuning objective's fixed scripted field (:mod:`sb3_draco.experiments.single_seat`).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_draco import DRACO2
from sb3_draco.envs.metrics import bid_value_slope, relative_utility_loss

ENV_ID = "sb3_draco/TextbookSecondPrice-v0"
TOTAL_STEPS = 100_000
N_ENVS = 8
N_BIDDERS = 6


def evaluate_bidding(model: DRACO2, n_decisions: int = 5000, seed: int = 1234) -> tuple[float, float]:
    """
    Run the deterministic best response against truthful opponents.

    :return: the bid/value slope (through the origin) and ``eps_rel``. The utility of a bid ``b`` at value
        ``v`` against ``n - 1`` truthful U[0, 1] opponents is ``v b^(n-1) - (n-1)/n b^n`` (``b <= 1``). The
        learner's and the truthful utilities are averaged over the *same* sampled states (common random
        numbers), so ``eps_rel`` carries no Monte Carlo noise from the values.
    """
    env = gym.make(ENV_ID, opponents="truthful", seed=seed)
    obs, _ = env.reset(seed=seed)
    values, bids = [], []
    for _ in range(n_decisions):
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        if info.get("price") is not None:
            values.append(info["value"])
            bids.append(info["price"])
        if terminated or truncated:
            obs, _ = env.reset()
    v, b = np.asarray(values), np.minimum(np.asarray(bids), 1.0)
    k = N_BIDDERS - 1
    u_learner = np.mean(v * b**k - k / (k + 1) * b ** (k + 1))
    u_truthful = np.mean(v ** (k + 1) / (k + 1))
    return bid_value_slope(v, np.asarray(bids)), float(relative_utility_loss(u_learner, u_truthful))


class Checkpoints(BaseCallback):
    """Evaluate every ``every`` steps; remember when both criteria first held."""

    def __init__(self, every: int) -> None:
        super().__init__()
        self.every = every
        self.next = every
        self.history: list[tuple[int, float, float]] = []

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next:
            self.next += self.every
            assert isinstance(self.model, DRACO2)
            slope, eps = evaluate_bidding(self.model, n_decisions=2000)
            self.history.append((self.num_timesteps, slope, eps))
        return True


def passes(slope: float, eps: float) -> bool:
    return abs(slope - 1.0) <= 0.10 and eps < 0.05


@pytest.mark.slow
@pytest.mark.parametrize(
    "variant",
    [
        "sht",
        "cur",
        pytest.param(
            "dra",
            marks=pytest.mark.xfail(
                strict=False,
                reason="with the default eta 0.9 DRA drifts to slope 1.049, eps_rel 0.065 at 100k steps on seed 0 "
                "(0.988 / 0.003 with eta 0.5); docs/notes/measurements.md",
            ),
        ),
    ],
)
def test_learns_truthful_bidding_in_second_price(variant: str) -> None:
    env = make_vec_env(ENV_ID, n_envs=N_ENVS, seed=0, env_kwargs={"opponents": "truthful"})
    model = DRACO2(
        "MlpPolicy",
        env,
        variant=variant,
        n_steps=64,
        learning_rate=lambda progress: 1e-3 * progress,
        gae_lambda=0.0,
        policy_kwargs={"log_diag_init": -2.0},
        seed=0,
        device="cpu",
    )
    checkpoints = Checkpoints(TOTAL_STEPS // 10)
    model.learn(TOTAL_STEPS, callback=checkpoints)
    slope, eps = evaluate_bidding(model)
    history = checkpoints.history
    first = next((steps for steps, s, e in history if passes(s, e)), None)
    # The earliest checkpoint from which every later checkpoint passes as well.
    stable = next(
        (history[i][0] for i in range(len(history)) if all(passes(s, e) for _, s, e in history[i:])), None
    )
    print(
        f"\nDRACO2-{variant}: final slope {slope:.3f}, eps_rel {eps:.4f}; criteria first met at {first} steps, "
        f"held at every checkpoint from {stable} steps on; "
        f"checkpoints {[(n, round(s, 3), round(e, 4)) for n, s, e in history]}"
    )
    assert abs(slope - 1.0) <= 0.10, f"bid/value slope {slope:.3f} not within 10% of 1"
    assert eps < 0.05, f"relative utility loss {eps:.4f} >= 0.05"


@pytest.mark.slow
def test_defaults_learn_the_single_seat_paper_game() -> None:
    """40k decisions against two random bidders, linear shading 0.5 and 0.8 and a truthful one. The defaults'
    played payoff per game, 722-728 on seeds 0-2 (A2C: 750-758), must clear 550; DRACO2 with the former defaults
    played -87 there and starts near 0, so a non-learner cannot pass."""
    from sb3_draco.experiments.single_seat import run_single_seat

    result = run_single_seat("draco2-dra", seed=0, steps=40_000)
    payoff, curve = result["last20"]["payoff_per_game"], result["curve"]
    print(f"\nDRACO2-dra defaults, single seat: {payoff:.1f} per game, curve {[round(c) for c in curve]}")
    assert payoff is not None and payoff > 550, f"played payoff {payoff} per game <= 550"
    assert result["last20"]["bankrupt_per_game"] < 1.5
    assert curve[-1] > curve[0] + 200, f"no learning between the first and the last fifth: {curve}"
