"""Experiments: training runs that write a run folder with per-game CSV rows, PNG plots and a Markdown report."""

from sb3_draco.experiments.recorder import GameRecorder
from sb3_draco.experiments.report import write_report
from sb3_draco.experiments.single_seat import SingleSeatExperiment

__all__ = ["GameRecorder", "SingleSeatExperiment", "write_report"]
