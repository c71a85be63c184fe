"""Inverse reinforcement learning: MO-IRL and its baselines (PI2-IRL, IS-IRL), one result type."""

from moirl_ros.core.irl.isirl import isirl, IsIrlOptions
from moirl_ros.core.irl.moirl import FeatureMap, MoIrl, moirl, MoIrlOptions
from moirl_ros.core.irl.pi2 import pi2irl, Pi2IrlOptions
from moirl_ros.core.irl.result import IrlResult, IterationRecord

__all__ = ['FeatureMap', 'MoIrl', 'MoIrlOptions', 'moirl', 'IrlResult', 'IterationRecord',
           'Pi2IrlOptions', 'pi2irl', 'IsIrlOptions', 'isirl']
