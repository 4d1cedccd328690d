"""Fictitious self-play (FSP) mixing, usable by DRACO2 and by stock SB3 on-policy algorithms.

The public API, gathered from its parts:

* :func:`make_eta_schedule` / :class:`EtaSchedule` (``fsp_schedules``): eta_t, the probability of playing the
  RL best response zeta at the learner's decision t;
* :class:`ReservoirBuffer` (``fsp_memory``): uniform reservoir memory of (observation, action) pairs;
* :class:`BehaviourNetwork` (``fsp_psi``): the average policy psi;
* :class:`FSPMixer`, :class:`FSPModule` (``fsp_mixer``): the psi/zeta choice, psi's memory and supervised step;
* :func:`correct_advantages` (``fsp_correction``): the RL-side correction;
* :class:`FSPActorCriticPolicy`, :func:`make_fsp_policy`, :class:`FSPCallback` (``fsp_policy``): the pair that
  adds FSP to stock ``PPO``/``A2C``.

See ``docs/fsp.md``.
"""

from sb3_draco.common.fsp_correction import FSP_CORRECTIONS, correct_advantages
from sb3_draco.common.fsp_memory import ReservoirBuffer
from sb3_draco.common.fsp_mixer import FSP_SL_TARGETS, FSPChoice, FSPMixer, FSPModule
from sb3_draco.common.fsp_policy import (
    FSP_PREDICT_MODES,
    FSPActorCriticPolicy,
    FSPCallback,
    FSPStep,
    make_fsp_policy,
)
from sb3_draco.common.fsp_psi import BehaviourNetwork
from sb3_draco.common.fsp_schedules import ETA_SCHEDULES, EtaSchedule, make_eta_schedule

__all__ = [
    "ETA_SCHEDULES",
    "FSP_CORRECTIONS",
    "FSP_PREDICT_MODES",
    "FSP_SL_TARGETS",
    "BehaviourNetwork",
    "EtaSchedule",
    "FSPActorCriticPolicy",
    "FSPCallback",
    "FSPChoice",
    "FSPMixer",
    "FSPModule",
    "FSPStep",
    "ReservoirBuffer",
    "correct_advantages",
    "make_eta_schedule",
    "make_fsp_policy",
]
