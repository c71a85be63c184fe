"""Helpers for tests that run real nodes in real processes over real DDS."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence

DISCOVERY_TIMEOUT_S = 15.0


def wait_for(predicate: Callable[[], bool], *, timeout: float, what: str,
             spin: Callable[[], None] | None = None) -> None:
    """Poll ``predicate`` (spinning ``spin`` between polls) until true; fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f'timed out after {timeout:.1f} s waiting for {what}')
        if spin is not None:
            spin()
        else:
            time.sleep(0.02)


@contextlib.contextmanager
def process(argv: Sequence[str], *, log_path: str | os.PathLike | None = None,
            env: dict[str, str] | None = None) -> Iterator[subprocess.Popen]:
    """Start ``argv`` (a Python module or console script) and stop it with SIGINT on exit.

    The process inherits the test run's ROS_DOMAIN_ID and loopback discovery (conftest.py).
    If it does not stop within 10 s after SIGINT it is killed and the test fails.
    """
    log = open(log_path, 'w') if log_path else subprocess.DEVNULL
    proc = subprocess.Popen(list(argv), stdout=log, stderr=subprocess.STDOUT,
                            env={**os.environ, **(env or {})})
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                raise AssertionError(f'{argv[0]} did not stop within 10 s of SIGINT')
        if log_path:
            log.close()


def python_module(module: str, *args: str) -> list[str]:
    """argv running ``python -m module args`` with this test's interpreter."""
    return [sys.executable, '-m', module, *args]
