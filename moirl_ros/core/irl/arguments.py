"""The arguments every learner shares (options, rng, callback), checked where they enter.

A wrong one is thus named at once instead of failing deep inside an iteration.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from moirl_ros.core.errors import InvalidOptionsError
import numpy as np

Options = TypeVar('Options')


def learner_arguments(options: Options | None, options_type: type[Options],
                      rng: np.random.Generator | None,
                      callback: Callable | None) -> tuple[Options, np.random.Generator]:
    """``options`` (default ``options_type()``) and ``rng`` (default seeded 0), checked.

    Raises:
        InvalidOptionsError: options of another type (a dict, say), an rng that is not a
            numpy Generator (a seed, a RandomState), or a callback that cannot be called.
    """
    if options is None:
        options = options_type()
    elif not isinstance(options, options_type):
        raise InvalidOptionsError(
            f'options must be {options_type.__name__}, got {type(options).__name__} '
            f'(build one: {options_type.__name__}(max_iter=...), or .replace(...))')
    if rng is None:
        rng = np.random.default_rng(0)
    elif not isinstance(rng, np.random.Generator):
        raise InvalidOptionsError(f'rng must be a numpy.random.Generator '
                                  f'(np.random.default_rng(seed)), got {type(rng).__name__}')
    if callback is not None and not callable(callback):
        raise InvalidOptionsError(f'callback must be callable, got {type(callback).__name__}')
    return options, rng
