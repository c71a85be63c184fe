"""From a stream of joint samples to a demonstration on the optimal control time grid.

The steps, none of which knows about ROS (docs/recording.md says why each is as it is):

1. :class:`StampOrder` puts samples back in stamp order within a short window.
2. :class:`MotionSegmenter` cuts one motion out of a continuous stream: the expert's arm is
   still, moves, and is still again. Its speed is the slope of a local linear fit of the
   positions, and its threshold stays above the speed that the stream's own noise makes.
3. :func:`validate_samples` checks the recorded samples (finite values, matching shapes,
   enough of them, no gaps, stamps in order or, for the smoothing estimator, sortable).
4. :func:`steady_clock` puts the jittered stamps of a steady-rate source back on its clock,
   :func:`smooth_positions` fits a penalised quintic spline to the positions, its smoothing
   chosen per joint by generalised cross-validation (the noise the stream carries, stamp
   jitter included), and :func:`motion_span` cuts the motion where the smoothed speed
   crosses the threshold.
5. :func:`estimate_trajectory` puts it on knots 0..T at a constant dt: positions and
   velocities from the fit, joint torques from the measured efforts or by inverse dynamics
   (Pinocchio RNEA) of the fit, so positions, velocities and torques agree with the robot's
   dynamics. ``estimator='interpolate'`` keeps the exact cubic interpolation of clean streams.

The result is a :class:`moirl_ros.core.demo.Trajectory` with xs = [q, v] (T+1, 2 n) and
us = joint torques (T, n).

The modules: ``samples`` (Samples, SampleBuffer, StampOrder, validate_samples), ``segmenter``
(MotionSegmenter and the noise floor), ``smoothing`` (steady_clock, smooth_positions,
motion_span), ``estimate`` (estimate_trajectory and the knots' torques) and ``stream``
(stream_statistics); every name is also here.
"""

from moirl_ros.core.recording.estimate import *  # noqa: F401,F403
from moirl_ros.core.recording.estimate import __all__ as _estimate
from moirl_ros.core.recording.samples import *  # noqa: F401,F403
from moirl_ros.core.recording.samples import __all__ as _samples
from moirl_ros.core.recording.segmenter import *  # noqa: F401,F403
from moirl_ros.core.recording.segmenter import __all__ as _segmenter
from moirl_ros.core.recording.smoothing import *  # noqa: F401,F403
from moirl_ros.core.recording.smoothing import __all__ as _smoothing
from moirl_ros.core.recording.stream import *  # noqa: F401,F403
from moirl_ros.core.recording.stream import __all__ as _stream

__all__ = [*_samples, *_segmenter, *_smoothing, *_estimate, *_stream]
