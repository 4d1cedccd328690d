"""sb3-draco: DRACO2 (long-term multi-agent RL for repeated auctions) for Stable-Baselines3."""

from pathlib import Path

from sb3_draco import envs  # noqa: F401  (registers the gymnasium ids)

__version__ = (Path(__file__).parent / "version.txt").read_text(encoding="utf-8").strip()

__all__ = ["__version__"]
