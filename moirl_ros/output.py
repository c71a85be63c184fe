"""Files the commands write: checked before the work that fills them, JSON that parsers read.

A command that learns for minutes and then cannot write its ``--json`` or ``--png`` loses the
run, so the paths are checked first. JSON has no NaN or infinity (Python writes them as bare
``NaN``, which strict parsers, JavaScript, Go and serde reject): they are written as null.
"""

from __future__ import annotations

from collections.abc import Iterator
import contextlib
import json
import math
import os
from pathlib import Path
from typing import Any

from moirl_ros.core.errors import InvalidOptionsError, OutputWriteError

#: Image formats plots are written in (matplotlib's raster and vector backends).
IMAGE_SUFFIXES = ('.png', '.pdf', '.svg', '.jpg', '.jpeg')


def check_output_file(path: str | os.PathLike, *, what: str,
                      suffixes: tuple[str, ...] | None = None) -> Path:
    """Check the path of a file to be written: its directory exists, it is not a directory.

    Returns the path.

    Args:
        path: the file.
        what: how the error names it (e.g. '--json').
        suffixes: accepted suffixes (lower case), or None for any.

    Raises:
        InvalidOptionsError: the file could not be written there.
    """
    p = Path(path)
    if p.is_dir():
        raise InvalidOptionsError(f'{what} {str(path)!r} is a directory; give a file name')
    parent = p.parent if str(p.parent) else Path('.')
    if not parent.is_dir():
        raise InvalidOptionsError(f'{what} {str(path)!r}: directory {str(parent)!r} does not '
                                  'exist')
    if not os.access(parent, os.W_OK):
        raise InvalidOptionsError(f'{what} {str(path)!r}: directory {str(parent)!r} is not '
                                  'writable')
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise InvalidOptionsError(f'{what} {str(path)!r}: the file name must end in one of '
                                  f'{", ".join(suffixes)}')
    return p


def json_safe(value: Any) -> Any:
    """Return value with every non-finite float replaced by None, recursively (dicts, lists)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def dumps_json(data: Any) -> str:
    """Indented strict JSON of data (NaN and infinities as null), ending in a newline."""
    return json.dumps(json_safe(data), indent=2, allow_nan=False) + '\n'


@contextlib.contextmanager
def writing(path: str | os.PathLike, *, what: str) -> Iterator[None]:
    """Turn an OSError while writing ``path`` into OutputWriteError naming it and ``what``.

    The check before the work cannot see a full disk or a file system that refuses files.
    """
    try:
        yield
    except OSError as exc:
        raise OutputWriteError(f'cannot write {what} {os.fspath(path)!r}: '
                               f'{exc.strerror or exc}') from exc


def write_json(path: str | os.PathLike, data: Any) -> None:
    """Write :func:`dumps_json` of data to path."""
    Path(path).write_text(dumps_json(data), encoding='utf-8')
