"""Generic helpers on ROS messages (and rcl's errors) that need no rosidl_runtime_py.

rosidl_runtime_py is not on PyPI.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def message_to_dict(message: Any) -> Any:
    """Convert a ROS message (or a field value) to plain Python data, recursively.

    Nested messages become dicts keyed by field name, sequences and numpy arrays become lists,
    so two messages compare field for field (floats exactly) with ``==``.

    Args:
        message: a generated rclpy message instance, or any field value of one.

    Returns:
        dict, list or scalar.
    """
    fields = getattr(message, 'get_fields_and_field_types', None)
    if fields is not None:
        return {name: message_to_dict(getattr(message, name)) for name in fields()}
    if isinstance(message, np.ndarray):
        return message.tolist()
    if isinstance(message, (list, tuple)) or type(message).__name__ == 'array':
        return [message_to_dict(item) for item in message]
    if isinstance(message, np.generic):
        return message.item()
    return message


def rcl_error_line(exc: BaseException) -> str:
    """Return an rcl error's message without its source location.

    rcl's messages run on with ', at /path/file.c:LINE' and a backtrace of such lines.
    """
    return str(exc).splitlines()[0].split(', at ')[0]
