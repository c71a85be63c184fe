"""argparse types of the ``moirl`` command's numbers.

A bad value is refused by argparse (usage line, exit 2), naming the option, before any work
starts.
"""

from __future__ import annotations

import argparse
import math
from typing import Callable


def _parse(text: str, convert: Callable[[str], float], kind: str):
    try:
        value = convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not {kind}') from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'must be a finite number, got {text}')
    return value


def _bounded(value, ok: bool, requirement: str):
    if not ok:
        raise argparse.ArgumentTypeError(f'must be {requirement}, got {value:g}')
    return value


def nonnegative_int(text: str) -> int:
    """Parse an integer >= 0."""
    value = _parse(text, int, 'an integer')
    return _bounded(value, value >= 0, '>= 0')


def positive_int(text: str) -> int:
    """Parse an integer >= 1."""
    value = _parse(text, int, 'an integer')
    return _bounded(value, value >= 1, '>= 1')


def positive_float(text: str) -> float:
    """Parse a finite number > 0."""
    value = _parse(text, float, 'a number')
    return _bounded(value, value > 0, '> 0')


def nonnegative_float(text: str) -> float:
    """Parse a finite number >= 0."""
    value = _parse(text, float, 'a number')
    return _bounded(value, value >= 0, '>= 0')
