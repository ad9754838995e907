"""Online POMDP planning: batch model protocol, particle belief and the DESPOT solver."""

from .belief import ParticleBelief
from .despot import Despot, DespotConfig, SearchResult, tree_signature
from .model import BatchPOMDP, StepResult

__all__ = ["BatchPOMDP", "Despot", "DespotConfig", "ParticleBelief", "SearchResult", "StepResult", "tree_signature"]
