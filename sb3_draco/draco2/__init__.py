"""DRACO2, the paper's long-term learning bidder, as a Stable-Baselines3 on-policy algorithm."""

from sb3_draco.draco2.draco2 import DRACO2
from sb3_draco.draco2.policies import DracoPolicy, MlpPolicy
from sb3_draco.draco2.presets import PRESETS

__all__ = ["DRACO2", "PRESETS", "DracoPolicy", "MlpPolicy"]
