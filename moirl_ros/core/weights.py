"""Weights files: YAML maps {feature name: weight}, e.g. ``running/goal: 0.01``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import os
import reprlib

from moirl_ros.core.errors import InvalidWeightsError
import numpy as np
import yaml

#: Values in error messages are cut short: YAML anchors can make a short file a value of
#: billions of numbers, whose full repr would never end.
_SHOWN = reprlib.Repr()
_SHOWN.maxlevel, _SHOWN.maxlist, _SHOWN.maxstring, _SHOWN.maxother = 2, 10, 100, 100


def load_weights_file(path: str | os.PathLike) -> dict[str, float]:
    """Read a weights file.

    Raises:
        InvalidWeightsError: the file is missing, not a YAML map of names to finite
            non-negative numbers.
    """
    try:
        with open(path, encoding='utf-8') as f:
            data = yaml.safe_load(f)
    except (OSError, yaml.YAMLError, ValueError, IndexError, TypeError, OverflowError) as exc:
        # ValueError: not UTF-8, a date 2001-02-30; IndexError: a bare '!!float' (PyYAML).
        raise InvalidWeightsError(f'weights file {path}: {exc}') from exc
    except RecursionError:                                 # '[[[[...' nested too deep
        raise InvalidWeightsError(f'weights file {path}: its YAML nests too deep') from None
    if not isinstance(data, Mapping) or not data:
        raise InvalidWeightsError(f'weights file {path}: expected a map of feature name to '
                                  f'weight, got {type(data).__name__}')
    weights = {}
    for name, value in data.items():
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise InvalidWeightsError(f'weights file {path}: {name}: {_SHOWN.repr(value)} is '
                                      'not a number') from None
        if not np.isfinite(value) or value < 0:
            raise InvalidWeightsError(f'weights file {path}: {name}: {value} must be finite '
                                      'and >= 0')
        weights[str(name)] = value
    return weights


def save_weights_file(path: str | os.PathLike, names: Sequence[str], values) -> None:
    """Write weights in the layout :func:`load_weights_file` reads, in feature order."""
    with open(path, 'w') as f:
        yaml.safe_dump({str(n): float(v) for n, v in zip(names, values)}, f, sort_keys=False)
