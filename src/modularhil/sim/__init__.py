"""Synthetic worlds for the paper's simulation study (an application of the core)."""

from modularhil.sim.logic_world import LogicWorld

__all__ = ["LogicWorld"]
