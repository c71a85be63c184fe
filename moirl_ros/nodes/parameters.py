"""The nodes' parameters: declared from one table each, read-only, read back type-checked.

Every node reads its parameters once, at start. Declared read-only, ``ros2 param set`` on
them is refused with rclpy's reason ("Trying to set a read-only parameter") instead of
succeeding without effect. Declared with dynamic typing, a params file or ``-p`` may write
``100`` for a double parameter (rclpy refuses the integer otherwise); the value is read back
as the default's type, and any other mismatch is an InvalidOptionsError naming the parameter.
"""

from __future__ import annotations

from collections.abc import Mapping
import math

from moirl_ros.core.errors import InvalidOptionsError
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidTopicNameException
from rclpy.node import Node
from rclpy.validate_topic_name import validate_topic_name

#: name -> (default, description); a default of None accepts any type.
ParameterTable = Mapping[str, tuple[object, str]]


def declare_parameters(node: Node, table: ParameterTable) -> dict[str, object]:
    """Declare the table's parameters on ``node``, read-only; returns {name: value}.

    Raises:
        InvalidOptionsError: a value is not of its default's type (an integer is taken for a
            float).
    """
    values = {}
    for name, (default, description) in table.items():
        node.declare_parameter(name, default, ParameterDescriptor(
            description=description, read_only=True, dynamic_typing=True))
        values[name] = typed_value(name, default, node.get_parameter(name).value)
    return values


def typed_value(name: str, default, value):
    """``value`` as the type of ``default`` (int -> float allowed), or InvalidOptionsError."""
    if default is None or isinstance(default, (list, tuple)):
        return value
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if isinstance(default, bool):
        ok, kind = isinstance(value, bool), 'true or false'
    elif isinstance(default, float):
        ok, kind = number, 'a number'
        value = float(value) if ok else value
    elif isinstance(default, int):
        ok, kind = number and isinstance(value, int), 'an integer'
    else:
        ok, kind = isinstance(value, str), 'a string'
    if not ok:
        raise InvalidOptionsError(f'parameter {name} must be {kind}, got {value!r}')
    return value


def check_parameter(name: str, value, ok: bool, requirement: str) -> None:
    """Raise InvalidOptionsError 'parameter NAME must be REQUIREMENT, got VALUE' unless ok."""
    if not ok:
        raise InvalidOptionsError(f'parameter {name} must be {requirement}, got {value!r}',
                                  option=name, requirement=requirement, value=value)


def parameter_error(exc: InvalidOptionsError, *, prefix: str = '',
                    requirement: str | None = None) -> InvalidOptionsError:
    """Return the core's error about one option, reworded for the parameter ``prefix + option``.

    For example 'parameter moirl.max_trials must be >= 1, got 0'; ``requirement`` rewords the
    requirement as a parameter is written. An error about no single option is returned as
    it is.
    """
    if exc.option is None:
        return exc
    return exc.renamed(prefix + exc.option, kind='parameter ', requirement=requirement)


def check_positive(name: str, value: float) -> float:
    """Return ``value`` if it is a finite number > 0, else raise InvalidOptionsError.

    The error reads 'parameter NAME must be a positive number, got VALUE'.
    """
    check_parameter(name, value, math.isfinite(value) and value > 0, 'a positive number')
    return value


#: Longest timer period a node accepts (s): rclpy's timers hold their period in int64
#: nanoseconds, and no node here waits a day between two ticks.
MAX_TIMER_PERIOD_S = 86400.0


def check_timer_period(name: str, value: float, period_s: float) -> float:
    """Return ``value`` if its timer period ``period_s`` is at most MAX_TIMER_PERIOD_S.

    ``value`` is the parameter as given (a period, or a rate whose period is 1 / rate).
    """
    check_parameter(name, value, period_s <= MAX_TIMER_PERIOD_S,
                    f'a timer period of at most {MAX_TIMER_PERIOD_S:g} s')
    return value


def check_topic_parameter(name: str, value: str) -> None:
    """Raise InvalidOptionsError naming parameter ``name`` unless ``value`` is a topic name.

    The topic name may be absolute, relative or private; rclpy must accept it.
    """
    try:
        validate_topic_name(value)
    except InvalidTopicNameException as exc:
        reason = str(exc).splitlines()[0].removeprefix('Invalid topic name: ').rstrip(':')
        raise InvalidOptionsError(
            f'parameter {name} must be a topic name, got {value!r}: {reason}') from None


def _type_name(msg_type) -> str:
    """Return 'package/Name' of a message class, e.g. 'sensor_msgs/JointState'."""
    return f'{msg_type.__module__.split(".")[0]}/{msg_type.__name__}'


def check_topic_types(node: Node, parameters: Mapping[str, tuple[str, type]],
                      fixed: Mapping[str, type]) -> None:
    """Raise InvalidOptionsError if a topic parameter names another of the node's topics.

    A node cannot publish or subscribe one topic name with two message types: rclpy's
    ``create_subscription`` then fails with "invalid allocator" and no parameter named.
    Names are compared as the node resolves them (namespace and remapping applied); the
    node's /rosout and /parameter_events, and /clock under use_sim_time, are among its
    topics.

    Args:
        node: the node, for name resolution.
        parameters: topic parameter name -> (its value, the message type the node uses it for).
        fixed: the node's other topic names -> message type.
    """
    from rcl_interfaces.msg import Log, ParameterEvent
    from rosgraph_msgs.msg import Clock
    own = {'/rosout': Log, '/parameter_events': ParameterEvent}
    if node.get_parameter('use_sim_time').value:
        own['/clock'] = Clock          # rclpy's time source subscribes to it
    owners: dict[str, tuple[str | None, type]] = {}     # resolved name -> (parameter, type)
    for topic, msg_type in {**own, **fixed}.items():
        owners[node.resolve_topic_name(topic)] = (None, msg_type)
    for name, (topic, msg_type) in parameters.items():
        resolved = node.resolve_topic_name(topic)
        owner, owner_type = owners.setdefault(resolved, (name, msg_type))
        if owner_type is msg_type:
            continue
        if owner is None:
            message = (f"parameter {name} names {resolved}, this node's "
                       f'{_type_name(owner_type)} topic: it must name a '
                       f'{_type_name(msg_type)} topic')
        else:
            message = (f'parameters {owner} and {name} both name {resolved}: the one a '
                       f'{_type_name(owner_type)} topic, the other a {_type_name(msg_type)} '
                       'topic')
        raise InvalidOptionsError(
            message + ' (a node cannot use one topic name with two message types)',
            option=name, requirement=f'a {_type_name(msg_type)} topic', value=topic)
