"""Inverse reinforcement learning: MO-IRL (and later its baselines), one result type."""

from moirl_ros.core.irl.moirl import FeatureMap, MoIrl, MoIrlOptions, moirl
from moirl_ros.core.irl.result import IrlResult, IterationRecord

__all__ = ['FeatureMap', 'MoIrl', 'MoIrlOptions', 'moirl', 'IrlResult', 'IterationRecord']
