"""moirl_ros: online cost learning with MO-IRL on ROS 2."""

import os as _os
import sys as _sys

__version__ = '0.1.0'

#: Variables by which a user chooses the BLAS thread count; any of them set wins over ours.
_THREAD_VARIABLES = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')


def _single_threaded_blas() -> None:
    """Run numpy's BLAS on one thread unless the user chose otherwise.

    Every matrix here is small (at most 37 features, 14 states), so BLAS threads gain nothing
    and compete with Crocoddyl's OpenMP threads for the cores: on 2 cores the Kuka MO-IRL run
    took 0.48 s with them and 0.15 s without, PI2-IRL 0.16 / 0.06 s, IS-IRL 1.3 / 0.39 s
    (bench/bench_baselines.py). Before numpy's import the variable is enough; after it,
    threadpoolctl sets the loaded library's thread count.
    """
    if any(name in _os.environ for name in _THREAD_VARIABLES):
        return
    _os.environ['OPENBLAS_NUM_THREADS'] = '1'   # also for the processes this one starts
    if 'numpy' in _sys.modules:
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:
            return
        threadpool_limits(limits=1, user_api='blas')


_single_threaded_blas()
