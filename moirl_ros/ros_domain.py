"""A DDS domain of its own for a run of processes on this machine.

The runs: the tests, a benchmark, the teaching demo.

Runs that pick a random domain in 1-100 meet one time in a hundred and then fail on each
other's messages (two ``make test`` runs side by side did). A run here reserves its
domain as ROS's own ``domain_coordinator`` (launch_testing's) does, by binding the local port
``PORT_BASE + domain`` for as long as it holds it, so no two runs that reserve one share it,
ours or launch_testing's. Not its context manager: an OSError raised in the ``with`` body goes
to its retry loop, which then yields a second domain. Nodes run by hand are outside all this:
the README's example domain is never picked.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import random
import socket
from typing import Iterator, Mapping

from domain_coordinator.impl import PORT_BASE

#: The README's domain for nodes run by hand.
BY_HAND_DOMAIN = 42


@contextlib.contextmanager
def local_domain(given: str | None = None) -> Iterator[int]:
    """Set ``ROS_DOMAIN_ID`` for this process and its children, and DDS on loopback.

    DDS on loopback unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` says otherwise.

    Args:
        given: the domain the user chose (e.g. ``MOIRL_TEST_DOMAIN_ID``), used as it is;
            None or '' reserves a free one in 1-100 for the time of the ``with``.

    Yields:
        The domain id. ``ROS_DOMAIN_ID`` is as before after the ``with``.

    Raises:
        RuntimeError: every domain in 1-100 is reserved by another run.
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.pop('ROS_LOCALHOST_ONLY', None)  # deprecated in Jazzy; it would only warn
    before = os.environ.get('ROS_DOMAIN_ID')
    try:
        if given:
            os.environ['ROS_DOMAIN_ID'] = str(int(given))
            yield int(given)
        else:
            with _reserved() as domain:
                os.environ['ROS_DOMAIN_ID'] = str(domain)
                yield domain
    finally:
        if before is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = before


@contextlib.contextmanager
def _reserved() -> Iterator[int]:
    """Reserve and hold a domain in 1-100 (not BY_HAND_DOMAIN) whose port no other run holds."""
    candidates = [d for d in range(1, 101) if d != BY_HAND_DOMAIN]
    random.SystemRandom().shuffle(candidates)
    for domain in candidates:
        reservation = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            reservation.bind(('', PORT_BASE + domain))
        except OSError:
            reservation.close()
            continue
        try:
            yield domain
        finally:
            reservation.close()
        return
    raise RuntimeError('every ROS domain in 1-100 is reserved by another run on this machine')


_HELD = contextlib.ExitStack()


def use_local_domain() -> int:
    """Run :func:`local_domain` for the rest of this process (a benchmark's, the demo's).

    With ``ROS_DOMAIN_ID`` when the user set it: the reservation ends with the process.
    Returns the domain id.
    """
    return _HELD.enter_context(local_domain(os.environ.get('ROS_DOMAIN_ID')))


#: Fast DDS on loopback over UDP only (see the file's comment for why).
UDP_LOOPBACK_PROFILE = pathlib.Path(__file__).resolve().parent / 'dds' / 'udp_loopback.xml'
_FAST_DDS_RMWS = ('', 'rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')
#: Variables by which the user configures DDS: the profile would override (or drop) them.
_USER_DDS_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
                       'FASTDDS_BUILTIN_TRANSPORTS', 'ROS_STATIC_PEERS')
#: The profile file Fast DDS loads from the working directory by itself.
_CWD_PROFILES = ('DEFAULT_FASTRTPS_PROFILES.xml', 'DEFAULT_FASTDDS_PROFILES.xml')


def udp_loopback_environment(environ: Mapping[str, str], *,
                             cwd: pathlib.Path | None = None) -> dict[str, str]:
    """Return the variables that put Fast DDS on loopback over UDP only (UDP_LOOPBACK_PROFILE).

    Or {} when the user configured DDS: another RMW, a Fast DDS profile (in ``environ`` or a
    default one in ``cwd``, default the working directory), builtin transports, static peers
    (under SYSTEM_DEFAULT rmw_fastrtps would drop them), or a discovery range other than
    LOCALHOST (unset counts as LOCALHOST, as local_domain does).

    Under LOCALHOST rmw_fastrtps sets its own transports, shared memory among them, so the
    profile needs SYSTEM_DEFAULT; its whitelist keeps DDS on 127.0.0.1 all the same.
    """
    if environ.get('RMW_IMPLEMENTATION', '') not in _FAST_DDS_RMWS:
        return {}
    if any(environ.get(name) for name in _USER_DDS_VARIABLES):
        return {}
    cwd = pathlib.Path.cwd() if cwd is None else cwd
    if any((cwd / name).exists() for name in _CWD_PROFILES):
        return {}
    if environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST') != 'LOCALHOST':
        return {}
    return {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT',
            'FASTRTPS_DEFAULT_PROFILES_FILE': str(UDP_LOOPBACK_PROFILE)}


def use_udp_loopback() -> bool:
    """Apply udp_loopback_environment to this process (and so its children), before rclpy starts.

    Returns whether it did.
    """
    changes = udp_loopback_environment(os.environ)
    os.environ.update(changes)
    return bool(changes)
