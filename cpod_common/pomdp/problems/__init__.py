"""Benchmark POMDPs for the DESPOT solver: Tiger, RockSample(n, k) and Tag."""

from .rocksample import RockSample
from .tag import Tag
from .tiger import Tiger

__all__ = ["RockSample", "Tag", "Tiger"]
