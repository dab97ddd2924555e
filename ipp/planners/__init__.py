"""Planners (paper §IV-D, §V-A): ``ipp`` (greedy + CMA-ES), ``coverage`` and ``random``, one interface."""

from ipp.planners.base import Objective, Planner, World
from ipp.planners.coverage import CoveragePlanner
from ipp.planners.informative import InformativePlanner
from ipp.planners.random import RandomPlanner

PLANNERS = {"ipp": InformativePlanner, "coverage": CoveragePlanner, "random": RandomPlanner}

__all__ = ["PLANNERS", "CoveragePlanner", "InformativePlanner", "Objective", "Planner", "RandomPlanner", "World"]
