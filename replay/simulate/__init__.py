"""Synthetic field drives with exact ground truth: ``simulate(outdir, SimConfig(...))``."""

from replay.simulate.config import SimConfig, SimResult
from replay.simulate.core import simulate

__all__ = ["SimConfig", "SimResult", "simulate"]
