"""Helpers for tests that run real nodes in real processes over real DDS."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
import contextlib
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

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


def log_stamp(line: str) -> float:
    """Return the ROS stamp (wall clock, s since the epoch) of a node's log line.

    The line reads ``[INFO] [<seconds>] [node]: ...``.
    """
    return float(line.split('] [', 1)[1].split(']', 1)[0])


def python_module(module: str, *args: str) -> list[str]:
    """Return the argv running ``python -m module args`` with this test's interpreter."""
    return [sys.executable, '-m', module, *args]


def resume_replay(client, log_path: str | os.PathLike, *, spin: Callable[[], None]) -> None:
    """Call a paused ``moirl replay``'s ~/resume and wait until the replay has resumed.

    ``client`` is a std_srvs/Trigger client, its server discovered. Resumed: its response, or
    its log saying so.

    A response can be lost while the request was taken: the server's response writer had
    not matched the client's reader yet (seen twice in ~5 full test runs, the replay played
    on). A request still unanswered and unlogged after 2 s is sent again.
    """
    from std_srvs.srv import Trigger

    def resumed() -> bool:
        return 'moirl replay: resumed' in Path(log_path).read_text(errors='replace')

    deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
    while True:
        future = client.call_async(Trigger.Request())
        try:
            wait_for(lambda: future.done() or resumed(), timeout=2.0, spin=spin,
                     what='the replay to resume')
            return
        except TimeoutError:
            if time.monotonic() > deadline:
                raise TimeoutError(f'timed out after {DISCOVERY_TIMEOUT_S:.1f} s waiting for '
                                   f'the replay to resume\n{Path(log_path).read_text()}')
