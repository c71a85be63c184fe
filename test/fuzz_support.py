"""Fuzzing the message handlers and file loaders with hypothesis: settings, bounds, counts.

Every fuzz test calls a handler (the ROS-free function a node calls on a message, or a file
loader) through :meth:`Cases.call`: the call must return (the value is then checked by the
test) or raise the one named error the node catches, with a message that names the field.
Any other exception, or a call that runs longer than its bound (a hang), fails the test.

The number of cases of every handler is printed as it finishes (``pytest -s``) and again in
a summary at the end of the run. ``MOIRL_FUZZ_EXAMPLES=N`` sets every handler's number of
cases to N (``MOIRL_FUZZ_EXAMPLES=200`` for a quick look, ``=10000`` to bring the handlers
that run fewer by default to 10,000).
"""

from __future__ import annotations

import collections
import contextlib
import math
import os
import signal
import time

from hypothesis import HealthCheck, settings, strategies as st
from moirl_ros.core.errors import MoirlError
import numpy as np

#: Cases of a handler whose call takes about a millisecond (issue 23's target).
DEFAULT_EXAMPLES = 10_000
#: A call that runs longer than this is a hang (s). Generous: the machine is shared, and a
#: handler's call takes milliseconds; the bound only catches a call that never returns.
CALL_BOUND_S = 60.0


def examples(default: int = DEFAULT_EXAMPLES) -> int:
    """Return the number of cases of a handler: MOIRL_FUZZ_EXAMPLES if set, else default."""
    value = os.environ.get('MOIRL_FUZZ_EXAMPLES', '').strip()
    if not value:
        return default
    try:
        n = int(value)
    except ValueError:
        raise ValueError(f'MOIRL_FUZZ_EXAMPLES must be a whole number, got {value!r}') from None
    if n < 1:
        raise ValueError(f'MOIRL_FUZZ_EXAMPLES must be >= 1, got {n}')
    return n


def fuzz_settings(default: int = DEFAULT_EXAMPLES) -> settings:
    """Hypothesis settings of a fuzz test: ``examples(default)`` cases, no deadline.

    No example database (nothing written into the checkout) and no health checks (large
    and slow inputs are the point); each call is bounded by :meth:`Cases.call` instead. The
    default run tries the same cases every time (derandomized: a CI failure reproduces);
    with MOIRL_FUZZ_EXAMPLES set the cases are drawn afresh.
    """
    explore = bool(os.environ.get('MOIRL_FUZZ_EXAMPLES', '').strip())
    return settings(max_examples=examples(default), deadline=None, database=None,
                    suppress_health_check=list(HealthCheck), print_blob=True,
                    derandomize=not explore)


class CallTimedOut(Exception):
    """A handler's call ran longer than its bound: a hang."""


@contextlib.contextmanager
def bounded(seconds: float, what: str):
    """Raise CallTimedOut in the block once it has run ``seconds`` (wall clock, SIGALRM)."""
    def on_alarm(signum, frame):  # noqa: ARG001
        raise CallTimedOut(f'{what} did not return within {seconds:g} s')

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


class Cases:
    """Calls one handler with fuzzed inputs and counts them.

    Args:
        handler: how the summary names it, e.g. ``'JointState: joint_state_arrays'``.
        request: the test's pytest ``request`` (for the summary at the end of the run).
        expect: the named error(s) the node catches from it (MoirlError subclasses).
        words: the error's message must contain one of these (case-insensitive): the
            message's fields, the file's keys.
        bound_s: a call longer than this is a hang.
    """

    def __init__(self, handler: str, request, *, expect=(MoirlError,), words=(),
                 bound_s: float = CALL_BOUND_S):
        self.handler = handler
        self.expect = expect if isinstance(expect, tuple) else (expect,)
        self.words = tuple(w.lower() for w in words)
        self.bound_s = bound_s
        self.calls = 0
        self.accepted = 0
        self.crashes = 0   # calls that raised another exception (hypothesis then shrinks)
        self.rejected: collections.Counter[str] = collections.Counter()
        self._started = time.monotonic()
        self._elapsed: float | None = None
        self._cpu_started = time.process_time()
        self._cpu: float | None = None
        _Summary.register(request.config).handlers.append(self)

    def call(self, fn, *args, **kwargs):
        """Return ``(value, None)`` or ``(None, error)`` of ``fn(*args, **kwargs)``.

        Raises:
            AssertionError: the error is not one of ``expect``, its message is empty or
                names none of ``words``.
            CallTimedOut: the call did not return within the bound.
        """
        self.calls += 1
        try:
            with bounded(self.bound_s, self.handler):
                value = fn(*args, **kwargs)
        except self.expect as exc:
            text = str(exc)
            named = not self.words or any(w in text.lower() for w in self.words)
            if not text.strip() or not named:
                self.crashes += 1
                raise AssertionError(f'{self.handler}: {type(exc).__name__} with a message that '
                                     f'names no field of {self.words}: {text!r}') from exc
            self.rejected[type(exc).__name__] += 1
            return None, exc
        except BaseException:
            self.crashes += 1
            raise
        self.accepted += 1
        return value, None

    def refused(self, how: str) -> None:
        """Count the last call, which returned, as a refusal (a node's exit status 2)."""
        self.accepted -= 1
        self.rejected[how] += 1

    def line(self) -> str:
        """One line: cases, accepted, rejected by error, time."""
        errors = ', '.join(f'{n} {c}' for n, c in self.rejected.most_common())
        return (f'{self.handler}: {self.calls} cases, {self.accepted} accepted, '
                f'{sum(self.rejected.values())} rejected ({errors or "none"}), '
                f'{self.crashes} crashes; {self.elapsed_s:.1f} s, {self.cpu_s:.1f} s CPU')

    @property
    def cpu_s(self) -> float:
        """CPU time of this process from the start to the report (or to now, before it)."""
        return (time.process_time() - self._cpu_started) if self._cpu is None else self._cpu

    @property
    def elapsed_s(self) -> float:
        """Wall time from the start to the report (or to now, before it)."""
        return (time.monotonic() - self._started) if self._elapsed is None else self._elapsed

    def report(self, *, at_least: int = 1) -> None:
        """Print the line (seen with pytest -s) and check that the cases ran."""
        self._elapsed = time.monotonic() - self._started
        self._cpu = time.process_time() - self._cpu_started
        print(f'\nfuzz {self.line()}', flush=True)
        assert self.calls >= at_least, f'{self.handler}: only {self.calls} cases ran'


class _Summary:
    """The pytest plugin that prints every handler's line at the end of the run."""

    NAME = 'moirl-fuzz-summary'

    def __init__(self) -> None:
        self.handlers: list[Cases] = []

    @classmethod
    def register(cls, config) -> '_Summary':
        plugin = config.pluginmanager.get_plugin(cls.NAME)
        if plugin is None:
            plugin = cls()
            config.pluginmanager.register(plugin, cls.NAME)
        return plugin

    def pytest_terminal_summary(self, terminalreporter) -> None:
        """Write the cases of every fuzzed handler."""
        terminalreporter.section('fuzz cases per handler')
        for cases in self.handlers:
            terminalreporter.write_line(cases.line())


# ------------------------------------------------------------------------------ strategies
#: Floats a message may carry: any double (NaN and the infinities among them), the edges.
SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, -5e-324, 1e-300,
                  1.7976931348623157e308, -1.7976931348623157e308, 1e16, -1e16)
any_float = st.one_of(st.floats(), st.sampled_from(SPECIAL_FLOATS),
                      st.floats(-4.0, 4.0))
#: Mostly plausible numbers (deeper paths are reached), sometimes anything.
mostly_finite = st.one_of(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0),
                          any_float)
#: Names: ASCII, any unicode, empty, very long, control characters.
any_text = st.one_of(st.text(max_size=12), st.text(st.characters(codec='ascii'), max_size=8),
                     st.sampled_from(['', ' ', '\x00', 'é', '名前', '\U0001f916', 'a' * 5000,
                                      '/', '..', '../../etc/passwd', 'running/goal']))


def _vector(n: int, seed: int, kind: str, planted) -> list[float]:
    rng = np.random.default_rng(seed)
    if kind == 'plausible':
        values = rng.uniform(-3.0, 3.0, n)
    elif kind == 'zeros':
        values = np.zeros(n)
    elif kind == 'integers':
        values = rng.integers(-5, 6, n).astype(float)
    elif kind == 'huge':
        values = rng.uniform(-1.0, 1.0, n) * 1.7976931348623157e308
    else:  # 'tiny'
        values = rng.integers(-3, 4, n) * 5e-324
    for where, value in planted:
        if n:
            values[int(where * n) % n] = value
    return values.tolist()


def vectors(lengths):
    """Return lists of floats of a length drawn from ``lengths``, made by numpy from a few draws.

    Plausible, zero, integer, huge or subnormal values with up to three planted ones (NaN,
    the infinities, any double): a few draws instead of one per value keeps a case cheap,
    and hypothesis still shrinks the planted values and their places.
    """
    return st.builds(_vector, lengths, st.integers(0, 2 ** 32 - 1),
                     st.sampled_from(['plausible', 'plausible', 'zeros', 'integers', 'huge',
                                      'tiny']),
                     st.lists(st.tuples(st.floats(0.0, 1.0), any_float), max_size=3))


def float_list(*, min_size: int = 0, max_size: int = 12):
    """Return lists of floats of any length in [min_size, max_size], now and then a huge one."""
    return vectors(st.one_of(*[st.integers(min_size, max_size)] * 9,
                             st.integers(100, 50_000)))
