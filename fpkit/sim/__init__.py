"""A physically plausible campaign simulator (``fpkit simulate``): uploads the real app could
have written, with the truth behind them. See :mod:`fpkit.sim.campaign`."""

from fpkit.sim.campaign import SimConfig, SimError, simulate

__all__ = ["simulate", "SimConfig", "SimError"]
