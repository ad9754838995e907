"""Benchmark POMDPs for the DESPOT solver: Tiger, RockSample(n, k), Tag and LaserTag."""

from .laser_tag import LaserTag
from .rocksample import RockSample
from .tag import Tag
from .tiger import Tiger

__all__ = ["LaserTag", "RockSample", "Tag", "Tiger"]
