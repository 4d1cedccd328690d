"""sb3-draco: DRACO2 (long-term multi-agent RL for repeated auctions) for Stable-Baselines3."""

from pathlib import Path
from typing import TYPE_CHECKING, Any

from sb3_draco import envs  # noqa: F401  (registers the gymnasium ids)

__version__ = (Path(__file__).parent / "version.txt").read_text(encoding="utf-8").strip()

__all__ = ["DRACO2", "__version__"]

if TYPE_CHECKING:
    from sb3_draco.draco2 import DRACO2
else:

    def __getattr__(name: str) -> Any:
        # Lazy, so that ``import sb3_draco.envs`` (which runs this file first) does not import torch.
        if name == "DRACO2":
            from sb3_draco.draco2 import DRACO2

            return DRACO2
        raise AttributeError(f"module 'sb3_draco' has no attribute {name!r}")
