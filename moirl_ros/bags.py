"""Rosbag2 bags of demonstrations and experiments, read and written with ``rosbags``.

No ROS install is needed here (this module never imports rclpy): the moirl_msgs types are
registered into a rosbags typestore from their ``.msg`` files, found through the ament index
(``AMENT_PREFIX_PATH``, where colcon installs them) or else in the source tree's msg_defs, and
every bag stores the definitions of the types it holds, so any rosbags or ROS 2 reader decodes
it. Bags are rosbag2 version 9 (what Jazzy's ``ros2 bag`` reads), MCAP by default or sqlite3.

Crash safety: a :class:`BagWriter` checkpoints on request (:meth:`BagWriter.checkpoint`; a
:class:`DemonstrationBag` after every demonstration): everything written so far is made durable
and a provisional metadata.yaml, marked ``moirl.state: recording``, lists it. A bag whose writer
died (kill -9) keeps that mark; :func:`open_bag` then reads it up to its last complete record and
says in :attr:`BagReader.notes` (and a :class:`BagRecoveredWarning`) what was cut. A bag marked
closed whose files are damaged is an error (:class:`~moirl_ros.core.errors.BagCorruptError`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
import contextlib
import dataclasses
import functools
import os
from pathlib import Path
import reprlib
import shutil
import sqlite3
import struct
import tempfile
import time
from typing import Any, Literal, TYPE_CHECKING
import warnings

from moirl_ros.core.errors import (
    BagCorruptError,
    BagError,
    BagMessageTypeError,
    BagMetadataError,
    BagStorageError,
    BagTopicError,
    BagWriteError,
)
import numpy as np
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
    Nodetype,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos, ReaderMetadata
from rosbags.rosbag2.reader import DirectoryReader
from rosbags.rosbag2.storage_mcap import decompress as mcap_decompress
from rosbags.rosbag2.storage_mcap import McapReader
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader
from rosbags.serde import SerdeError
from rosbags.typesys import (
    get_types_from_idl,
    get_types_from_msg,
    get_typestore,
    Stores,
    TypesysError,
)
import yaml

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

#: Topics and types of the teaching loop.
DEMONSTRATION_TOPIC = '/moirl/demonstration'
SCENE_TOPIC = '/moirl/scene'
JOINT_STATES_TOPIC = '/joint_states'
DEMONSTRATION_TYPE = 'moirl_msgs/msg/Demonstration'
SCENE_TYPE = 'moirl_msgs/msg/Scene'
JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
MOIRL_MSGS_PACKAGE = 'moirl_msgs'

Storage = Literal['mcap', 'sqlite3']
STORAGES: tuple[str, ...] = ('mcap', 'sqlite3')
ROSBAG2_VERSION = 9

#: custom_data keys of the provisional metadata a checkpoint writes.
STATE_KEY = 'moirl.state'
CHECKPOINT_TIME_KEY = 'moirl.checkpoint_unix_ns'
STATE_RECORDING = 'recording'
STATE_CLOSED = 'closed'

_PLUGINS = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
_SUFFIXES = {'mcap': '.mcap', 'sqlite3': '.db3'}
_MCAP_MAGIC = b'\x89MCAP0\r\n'
#: Bytes of the MCAP footer record: opcode, length, summary start, summary offset start, crc.
_MCAP_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4
_SQLITE_MAGIC = b'SQLite format 3\x00'
_YamlDumper = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)
_YamlLoader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
_SOURCE_MSG_DIR = Path(__file__).resolve().parent.parent / 'msg_defs' / 'msg'


class BagRecoveredWarning(UserWarning):
    """A bag was not closed by its writer; it was read up to its last complete record."""


# ------------------------------------------------------------------------------- type store
def msg_definition_dirs(package: str = MOIRL_MSGS_PACKAGE) -> list[Path]:
    """Directories holding ``package``'s ``.msg`` files, most authoritative first.

    The ament index (``<prefix>/share/<package>/msg`` for every ``AMENT_PREFIX_PATH`` entry)
    comes first, as in ROS; for moirl_msgs the source tree's ``msg_defs/msg`` is the fallback,
    so a checkout reads bags without a colcon build.
    """
    dirs = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix and (candidate := Path(prefix, 'share', package, 'msg')).is_dir():
            dirs.append(candidate)
    if package == MOIRL_MSGS_PACKAGE and _SOURCE_MSG_DIR.is_dir():
        dirs.append(_SOURCE_MSG_DIR)
    return dirs


def find_msg_file(msgtype: str) -> Path | None:
    """Return the ``.msg`` file of ``msgtype`` ('pkg/msg/Name') on the search path, or None."""
    package, kind, name = _split_msgtype(msgtype)
    if kind != 'msg':
        return None
    for directory in msg_definition_dirs(package):
        if (path := directory / f'{name}.msg').is_file():
            return path
    return None


def register_types(typestore: Typestore, msgtypes: Iterable[str]) -> dict[str, str]:
    """Register ``msgtypes`` and the types they use from their ``.msg`` files, where missing.

    Args:
        typestore: the store to extend in place.
        msgtypes: type names 'pkg/msg/Name'.

    Returns:
        For each type that could not be registered, why (no definition found, parse error).
    """
    found: dict[str, Any] = {}
    problems: dict[str, str] = {}
    pending = ['/'.join(_split_msgtype(t)) for t in msgtypes]
    while pending:
        msgtype = pending.pop()
        if msgtype in found or msgtype in problems or msgtype in typestore.fielddefs:
            continue
        path = find_msg_file(msgtype)
        if path is None:
            problems[msgtype] = 'no .msg definition on AMENT_PREFIX_PATH'
            continue
        try:
            parsed = get_types_from_msg(path.read_text(), msgtype)
        except (OSError, TypesysError, ValueError) as exc:
            problems[msgtype] = f'cannot parse {path}: {_one_line(exc)}'
            continue
        found.update(parsed)
        pending.extend(_dependencies(parsed[msgtype]))
    resolvable = {t: d for t, d in found.items()
                  if not _missing_closure(t, {**typestore.fielddefs, **found})}
    for msgtype in found.keys() - resolvable.keys():
        missing = ', '.join(sorted(_missing_closure(msgtype, {**typestore.fielddefs, **found})))
        problems[msgtype] = f'it uses types without a definition: {missing}'
    if resolvable:
        typestore.register(resolvable)
    return problems


@functools.lru_cache(maxsize=1)
def _default_store() -> tuple[Typestore, dict[str, str]]:
    """Jazzy plus moirl_msgs (from the first directory holding its .msg files), and problems."""
    store = get_typestore(Stores.ROS2_JAZZY)
    names = sorted(p.stem for d in msg_definition_dirs()[:1] for p in d.glob('*.msg'))
    problems = register_types(store, [f'{MOIRL_MSGS_PACKAGE}/msg/{n}' for n in names])
    if not names:
        problems[f'{MOIRL_MSGS_PACKAGE}/msg/*'] = 'no moirl_msgs .msg files found'
    return store, problems


def make_typestore() -> Typestore:
    """Return a rosbags typestore of ROS 2 Jazzy with the moirl_msgs types registered.

    Shared and cached: extend a store of your own (:func:`register_types` on
    ``get_typestore(Stores.ROS2_JAZZY)``) rather than this one.

    Raises:
        BagError: the moirl_msgs definitions cannot be found or parsed.
    """
    store, problems = _default_store()
    if problems:
        detail = '; '.join(f'{t}: {p}' for t, p in sorted(problems.items()))
        raise BagError(f'cannot register the moirl_msgs types: {detail}')
    return store


def _split_msgtype(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split('/')
    if len(parts) == 2:  # 'pkg/Name', the ROS 1 and rosidl short form
        return parts[0], 'msg', parts[1]
    if len(parts) != 3 or not all(parts):
        raise BagError(f"invalid message type name {msgtype!r} (expected 'pkg/msg/Name')")
    return parts[0], parts[1], parts[2]


def _dependencies(fielddef: Any) -> set[str]:
    """Message types used by the fields of one parsed type."""
    deps = set()
    for _, desc in fielddef[1]:
        node, arg = desc
        if node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            node, arg = arg[0]
        if node == Nodetype.NAME:
            deps.add(arg)
    return deps


def _missing_closure(msgtype: str, fielddefs: dict[str, Any]) -> set[str]:
    """Types reachable from ``msgtype`` that ``fielddefs`` lacks."""
    missing, seen, stack = set(), set(), [msgtype]
    while stack:
        name = stack.pop()
        if name in seen:
            continue
        seen.add(name)
        if name not in fielddefs:
            missing.add(name)
            continue
        stack.extend(_dependencies(fielddefs[name]))
    return missing


def _parse_msgdef(msgdef: MessageDefinition, msgtype: str) -> dict[str, Any]:
    """Types in a definition stored in a bag (ros2msg concatenation or ros2idl)."""
    if msgdef.format == MessageDefinitionFormat.MSG:
        return get_types_from_msg(msgdef.data, msgtype)
    typs: dict[str, Any] = {}
    sep = '=' * 80 + '\n'
    if msgdef.data.startswith(f'{sep}IDL: '):
        for section in msgdef.data.split(sep)[1:]:
            typs.update(get_types_from_idl(section.split('\n', 1)[1]))
    else:
        typs.update(get_types_from_idl(msgdef.data))
    return typs


def _reader_typestore(connections: Sequence[Connection]) -> tuple[Typestore, dict[str, str]]:
    """Return a store that decodes ``connections``.

    It reads the bag's own definitions first, then defaults.

    Returns:
        The store and, per message type it cannot decode, why.
    """
    base, _ = _default_store()
    from_bag: dict[str, Any] = {}
    problems: dict[str, str] = {}
    for conn in connections:
        # An empty text (whatever its encoding) is rosbag2's "no definition found", not a type.
        if (conn.msgdef.format == MessageDefinitionFormat.NONE or not conn.msgdef.data.strip()
                or conn.msgtype in from_bag):
            continue
        try:
            from_bag.update(_parse_msgdef(conn.msgdef, conn.msgtype))
        except (TypesysError, ValueError, IndexError) as exc:
            problems[conn.msgtype] = f'its stored definition cannot be parsed: {_one_line(exc)}'
    conflict = any(_normalized(d) != _normalized(base.fielddefs[t])
                   for t, d in from_bag.items() if t in base.fielddefs)
    store = get_typestore(Stores.EMPTY) if conflict else get_typestore(Stores.ROS2_JAZZY)
    known = {**base.fielddefs, **from_bag}
    wanted: dict[str, Any] = {}
    for conn in connections:
        if conn.msgtype in problems or conn.msgtype in store.fielddefs:
            continue
        missing = _missing_closure(conn.msgtype, known)
        if missing:
            problems[conn.msgtype] = ('no definition of ' + ', '.join(sorted(missing))
                                      + ' in the bag or on this system')
            continue
        stack = [conn.msgtype]
        while stack:
            name = stack.pop()
            if name not in wanted and name not in store.fielddefs:
                wanted[name] = known[name]
                stack.extend(_dependencies(known[name]))
    if wanted:
        store.register(wanted)
    return store, problems


_DECODE_ERRORS = (SerdeError, TypesysError, KeyError, IndexError, struct.error, ValueError,
                  UnicodeDecodeError)


def decode_cdr(typestore: Typestore, raw: bytes | memoryview, msgtype: str) -> tuple[object, int]:
    """Deserialise CDR like ``typestore.deserialize_cdr``, tolerating trailing bytes.

    ``rclpy.serialization.serialize_message`` (rmw_fastrtps) reports its size estimate as the
    length, so some messages carry junk after their end; DDS and rclpy ignore it, rosbags'
    strict check does not.

    Returns:
        The message object and the CDR size in bytes (encapsulation header included).
    """
    if len(raw) < 4 or bytes(raw[:2]) not in (b'\x00\x00', b'\x00\x01'):
        raise SerdeError('invalid or unsupported CDR encapsulation header')
    msgdef = typestore.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
    message, pos = func(raw[4:], 0, msgdef.cls, typestore)
    return message, 4 + pos


def cdr_size(typestore: Typestore, raw: bytes | memoryview, msgtype: str) -> int:
    """Length of ``raw`` that holds the message, with its final padding to 4 bytes."""
    size = decode_cdr(typestore, raw, msgtype)[1]
    return min(len(raw), size + (-size) % 4)


def _normalized(fielddef: Any) -> list:
    return [(name.lower(), desc) for name, desc in fielddef[1]]


# ------------------------------------------------------------------------------- QoS helpers
def qos_profile(*, reliable: bool = True, transient_local: bool = False,
                depth: int = 10) -> Qos:
    """Return a rosbags QoS profile from the three settings that matter.

    The profile is as stored in rosbag2 metadata.

    Args:
        reliable: RELIABLE, else BEST_EFFORT.
        transient_local: TRANSIENT_LOCAL (latched), else VOLATILE.
        depth: KEEP_LAST depth.
    """
    zero = QosTime(0, 0)  # 0 s means "default", i.e. infinite, to rmw
    return Qos(QosHistory.KEEP_LAST, depth,
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


DEMONSTRATION_QOS = qos_profile(transient_local=True, depth=100)
SCENE_QOS = qos_profile(transient_local=True, depth=1)
JOINT_STATE_QOS = qos_profile(depth=10)


# ------------------------------------------------------------------------------- writing
class BagWriter:
    """Writes a rosbag2 bag (version 9, with type definitions); use it as a context manager.

    Example:
        >>> with BagWriter('run1', storage='mcap') as bag:
        ...     bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        ...     bag.write('/joint_states', raw_cdr, time.time_ns())

    :meth:`checkpoint` makes everything written so far durable: a kill -9 after it loses
    nothing before it (see the module docstring). Leaving the ``with`` block on an exception
    still closes the bag, so what was written stays readable.
    """

    def __init__(self, path: str | os.PathLike, *, storage: Storage = 'mcap',
                 typestore: Typestore | None = None,
                 custom_data: dict[str, str] | None = None) -> None:
        """Prepare a new bag at ``path`` (a directory that must not exist yet).

        Args:
            path: bag directory to create.
            storage: 'mcap' (default, what ``ros2 bag`` writes) or 'sqlite3'.
            typestore: store resolving the message types of :meth:`add_topic`; default: ROS 2
                Jazzy plus moirl_msgs plus whatever :func:`register_types` finds.
            custom_data: string key/values for the metadata's custom_data.

        Raises:
            BagStorageError: unknown storage.
        """
        if storage not in _PLUGINS:
            raise BagStorageError(f'{path}: unknown storage {storage!r} '
                                  f'(known: {", ".join(STORAGES)})')
        self.path = Path(path)
        self.storage: Storage = storage
        self._typestore = typestore
        self._own_store = typestore is None
        self._custom = dict(custom_data or {})
        self._writer: Writer | None = None
        self._connections: dict[str, Connection] = {}
        self._closed = False

    # -- lifecycle
    def open(self) -> BagWriter:  # noqa: A003  (public API)
        """Create the bag directory and its storage file and a provisional metadata.yaml.

        Raises:
            BagWriteError: the path exists or cannot be created.
        """
        if self._writer is not None or self._closed:
            raise BagWriteError(f'{self.path}: bag writer already opened')
        try:
            writer = Writer(self.path, version=ROSBAG2_VERSION,
                            storage_plugin=_PLUGINS[self.storage])
            writer.open()
        except WriterError as exc:
            raise BagWriteError(f'{self.path}: cannot create bag: {_one_line(exc)}') from None
        except OSError as exc:
            raise BagWriteError(f'{self.path}: cannot create bag: {exc.strerror}') from None
        self._writer = writer
        _fsync_dir(self.path.parent)
        self.checkpoint()
        return self

    def close(self) -> None:
        """Finish the storage file (MCAP summary, sqlite3 commit) and write the final metadata."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        self._closed = True
        for key, value in {**self._custom, STATE_KEY: STATE_CLOSED}.items():
            writer.set_custom_data(key, value)
        try:
            writer.close()
        except (WriterError, OSError) as exc:
            raise BagWriteError(f'{self.path}: cannot close bag: {_one_line(exc)}') from None
        _fsync_file(self.path / 'metadata.yaml')
        _fsync_dir(self.path)

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- topics and messages
    @property
    def typestore(self) -> Typestore:
        """The store resolving this bag's message types (created on first use)."""
        if self._typestore is None:
            defaults = make_typestore()  # fails, naming the problem, without moirl_msgs
            self._typestore = get_typestore(Stores.ROS2_JAZZY)  # own: add_topic may extend it
            self._typestore.register({t: d for t, d in defaults.fielddefs.items()
                                      if t not in self._typestore.fielddefs})
        return self._typestore

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type of the topics added so far."""
        return {name: conn.msgtype for name, conn in self._connections.items()}

    def add_topic(self, name: str, msgtype: str, *, qos: Sequence[Qos] = ()) -> None:
        """Add a topic of type ``msgtype`` ('pkg/msg/Name'); its full definition goes in the bag.

        Args:
            name: topic name.
            msgtype: message type; a type the store lacks is looked up in the ament index.
            qos: offered QoS profiles to record (a replay publishes with them).

        Raises:
            BagWriteError: the topic exists, the type is unknown, or the writer is not open.
        """
        writer = self._require_open()
        try:
            msgtype = '/'.join(_split_msgtype(msgtype))
        except BagError as exc:
            raise BagWriteError(f'{self.path}: cannot add topic {name}: {exc}') from None
        if name in self._connections:
            if self._connections[name].msgtype != msgtype:
                raise BagWriteError(f'{self.path}: topic {name} is already in the bag with type '
                                    f'{self._connections[name].msgtype}, not {msgtype}')
            return
        store = self.typestore
        if msgtype not in store.fielddefs:
            problems = register_types(store, [msgtype]) if self._own_store else {
                msgtype: 'not in the given typestore'}
            if msgtype in problems:
                raise BagWriteError(f'{self.path}: cannot add topic {name}: unknown message type '
                                    f'{msgtype} ({problems[msgtype]})')
        try:
            self._connections[name] = writer.add_connection(
                name, msgtype, typestore=store, offered_qos_profiles=list(qos))
        except (WriterError, TypesysError, KeyError) as exc:
            raise BagWriteError(f'{self.path}: cannot add topic {name} ({msgtype}): '
                                f'{_one_line(exc)}') from None

    def write(self, topic: str, raw: bytes | memoryview, timestamp_ns: int, *,
              validate: bool = False) -> None:
        """Write one CDR-serialised message (as rclpy's ``raw=True`` subscriptions deliver it).

        Args:
            topic: an added topic.
            raw: the message's CDR bytes, stored verbatim unless ``validate``.
            timestamp_ns: bag (receive) time.
            validate: decode ``raw`` as the topic's type first (~10-50 us) and drop trailing
                bytes past its end: ``rclpy.serialization.serialize_message`` (FastDDS) pads
                some messages with junk that strict readers such as rosbags' reject.

        Raises:
            BagWriteError: unknown topic, writer not open, or (validate) not of the topic's type.
        """
        writer = self._require_open()
        try:
            conn = self._connections[topic]
        except KeyError:
            raise BagWriteError(f'{self.path}: write to topic {topic}, which was never added '
                                '(add_topic first)') from None
        if validate:
            try:
                raw = raw[:cdr_size(self.typestore, raw, conn.msgtype)]
            except _DECODE_ERRORS as exc:
                source = find_msg_file(conn.msgtype)
                hint = (f' (built from another definition than {source}? rebuild the '
                        'interfaces)' if source else '')
                raise BagWriteError(f'{self.path}: message for {topic} is not a valid '
                                    f'{conn.msgtype}: {_one_line(exc)}{hint}') from None
        writer.write(conn, int(timestamp_ns), raw)

    def write_message(self, topic: str, message: object, timestamp_ns: int) -> None:
        """Serialise a rosbags message object of the topic's type and write it."""
        try:
            msgtype = self._connections[topic].msgtype
        except KeyError:
            raise BagWriteError(f'{self.path}: write to topic {topic}, which was never added '
                                '(add_topic first)') from None
        self.write(topic, self.typestore.serialize_cdr(message, msgtype), timestamp_ns)

    def checkpoint(self) -> None:
        """Make everything written so far durable and list it in a provisional metadata.yaml.

        Costs one or two fsyncs (a few ms): call it at natural boundaries (after each
        demonstration) or on a timer, not per message.
        """
        writer = self._require_open()
        storage = writer.storage
        if self.storage == 'mcap':
            # Close the pending chunk only if it holds messages: a chunk of just schema and
            # channel records would carry a meaningless time range.
            if storage.chunk.msgs:
                storage.close_chunk()
            storage.bio.flush()
            os.fsync(storage.bio.fileno())
        else:
            storage.conn.commit()  # rosbags only commits at close
        _write_atomically(self.path / 'metadata.yaml', self._provisional_metadata(writer))

    def _provisional_metadata(self, writer: Writer) -> str:
        counts = writer.counts
        total = sum(counts.values())
        start = writer.min_timestamp if total else 0
        duration = max(0, writer.max_timestamp - writer.min_timestamp) if total else 0
        name = writer.storage.path.name
        info = {
            'version': ROSBAG2_VERSION,
            'storage_identifier': self.storage,
            'relative_file_paths': [name],
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': total,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': conn.topic, 'type': conn.msgtype,
                    'serialization_format': conn.ext.serialization_format,
                    'offered_qos_profiles': dump_qos_v9(conn.ext.offered_qos_profiles),
                    'type_description_hash': conn.digest},
                 'message_count': counts[conn.id]}
                for conn in writer.connections],
            'compression_format': '',
            'compression_mode': '',
            'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': total}],
            'custom_data': {**self._custom, STATE_KEY: STATE_RECORDING,
                            CHECKPOINT_TIME_KEY: str(time.time_ns())},
            'ros_distro': 'rosbags',
        }
        # PyYAML's C dumper: a checkpoint should cost fsyncs, not YAML formatting.
        return yaml.dump({'rosbag2_bagfile_information': info}, Dumper=_YamlDumper,
                         default_flow_style=False)

    def _require_open(self) -> Writer:
        if self._writer is None:
            state = 'closed' if self._closed else 'not opened'
            raise BagWriteError(f'{self.path}: bag writer is {state}')
        return self._writer


class DemonstrationBag:
    """The demo recorder's bag: every accepted demonstration, durable when append returns.

    Each :meth:`append` writes the demonstration's raw JointState stream, its Scene and the
    Demonstration message (in that order: a Demonstration closes its group) and checkpoints.
    A kill -9 leaves every earlier demonstration readable (:func:`read_demonstrations`).

    Example:
        >>> with DemonstrationBag('demos', storage='mcap') as bag:
        ...     bag.append([(t0, js0_raw), (t1, js1_raw)], demo_raw, scene_raw)
    """

    def __init__(self, path: str | os.PathLike, *, storage: Storage = 'mcap',
                 joint_states_topic: str = JOINT_STATES_TOPIC,
                 demonstration_topic: str = DEMONSTRATION_TOPIC,
                 scene_topic: str = SCENE_TOPIC) -> None:
        """Prepare a new bag (a directory that must not exist yet); ``with`` or open() opens it."""
        self._bag = BagWriter(path, storage=storage)
        self.path = self._bag.path
        self.topics = {'joint_states': joint_states_topic, 'scene': scene_topic,
                       'demonstration': demonstration_topic}
        self.count = 0

    def open(self) -> DemonstrationBag:  # noqa: A003  (public API)
        """Create the bag with its three topics.

        Raises:
            BagWriteError: the path exists or the types cannot be resolved.
        """
        self._bag.open()
        self._bag.add_topic(self.topics['joint_states'], JOINT_STATE_TYPE, qos=[JOINT_STATE_QOS])
        self._bag.add_topic(self.topics['scene'], SCENE_TYPE, qos=[SCENE_QOS])
        self._bag.add_topic(self.topics['demonstration'], DEMONSTRATION_TYPE,
                            qos=[DEMONSTRATION_QOS])
        self._bag.checkpoint()
        return self

    def append(self, joint_states: Iterable[tuple[int, bytes | memoryview]],
               demonstration: bytes | memoryview, scene: bytes | memoryview, *,
               timestamp_ns: int | None = None) -> int:
        """Write one accepted demonstration and make it durable.

        Args:
            joint_states: (receive time ns, raw sensor_msgs/JointState CDR) of the stream the
                demonstration was made from, in time order.
            demonstration: raw moirl_msgs/Demonstration CDR.
            scene: raw moirl_msgs/Scene CDR of the scene it was shown in.
            timestamp_ns: bag time of the Scene and Demonstration; default: now, and never
                before the last joint state, so the Demonstration ends its group on reading.

        Returns:
            Number of demonstrations in the bag.
        """
        last = 0
        for stamp, raw in joint_states:
            self._bag.write(self.topics['joint_states'], raw, stamp, validate=True)
            last = max(last, int(stamp))
        stamp = time.time_ns() if timestamp_ns is None else int(timestamp_ns)
        stamp = max(stamp, last)
        self._bag.write(self.topics['scene'], scene, stamp, validate=True)
        self._bag.write(self.topics['demonstration'], demonstration, stamp, validate=True)
        self._bag.checkpoint()
        self.count += 1
        return self.count

    def write_joint_state(self, raw: bytes | memoryview, timestamp_ns: int) -> None:
        """Write one JointState of the live stream now (durable at the next append/checkpoint)."""
        self._bag.write(self.topics['joint_states'], raw, timestamp_ns, validate=True)

    def checkpoint(self) -> None:
        """Make the joint states written so far durable (see :meth:`BagWriter.checkpoint`)."""
        self._bag.checkpoint()

    def close(self) -> None:
        """Finish the bag (final metadata, MCAP summary)."""
        self._bag.close()

    def __enter__(self) -> DemonstrationBag:
        return self.open()

    def __exit__(self, *exc_info: object) -> None:
        self.close()


# ------------------------------------------------------------------------------- reading
@dataclasses.dataclass(frozen=True)
class BagTopic:
    """One topic of a bag."""

    name: str
    msgtype: str
    count: int
    qos: tuple[Qos, ...] = ()
    #: Why its messages cannot be deserialised here ('' when they can).
    undecodable: str = ''


class BagMessage:
    """One message of a bag: raw CDR bytes, deserialised (by rosbags) on first access."""

    __slots__ = ('topic', 'msgtype', 'timestamp_ns', 'raw', '_reader', '_message')

    def __init__(self, topic: str, msgtype: str, timestamp_ns: int, raw: bytes | memoryview,
                 reader: BagReader) -> None:
        self.topic = topic
        self.msgtype = msgtype
        self.timestamp_ns = timestamp_ns
        self.raw = raw
        self._reader = reader
        self._message: object | None = None

    @property
    def message(self) -> object:
        """The rosbags message object.

        Raises:
            BagCorruptError: the bytes do not decode as ``msgtype``.
            BagMessageTypeError: the type cannot be decoded here (no definition).
        """
        if self._message is None:
            self._message = self._reader.deserialize(self.raw, self.msgtype, topic=self.topic)
        return self._message

    def __iter__(self) -> Iterator[Any]:
        """Unpack as ``topic, msgtype, timestamp_ns, raw, message`` (message decoded lazily)."""
        yield from (self.topic, self.msgtype, self.timestamp_ns, self.raw)
        yield self.message

    def __repr__(self) -> str:
        return (f'BagMessage({self.topic!r}, {self.msgtype!r}, {self.timestamp_ns}, '
                f'<{len(self.raw)} bytes>)')


class BagReader:
    """An open bag (see :func:`open_bag`); a context manager that closes it."""

    def __init__(self, path: Path, storage: str, files: list[Path], connections: list[Connection],
                 raw_messages: Callable[..., Iterator[tuple[Connection, int, bytes]]],
                 stack: contextlib.ExitStack, *, ros_distro: str | None = None,
                 start_ns: int | None = None, end_ns: int | None = None,
                 notes: Sequence[str] = ()) -> None:
        self.path = path
        self.storage = storage
        self.files = files
        self.ros_distro = ros_distro
        #: What was cut from a bag whose writer died, one line each ([] for a closed bag).
        self.notes = list(notes)
        self._connections = connections
        self._raw_messages = raw_messages
        self._stack = stack
        self._typestore, problems = _reader_typestore(connections)
        counts: dict[str, int] = {}
        first: dict[str, Connection] = {}
        for conn in connections:
            counts[conn.topic] = counts.get(conn.topic, 0) + conn.msgcount
            first.setdefault(conn.topic, conn)
        self.topics: dict[str, BagTopic] = {
            name: BagTopic(name, conn.msgtype, counts[name],
                           tuple(getattr(conn.ext, 'offered_qos_profiles', ())),
                           problems.get(conn.msgtype, ''))
            for name, conn in first.items()}
        self.message_count = sum(counts.values())
        self.start_ns = start_ns
        self.end_ns = end_ns

    @property
    def duration_s(self) -> float:
        """Seconds from the first to the last message (0 for fewer than two)."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return max(0, self.end_ns - self.start_ns) / 1e9

    def messages(self, *, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[BagMessage]:
        """Messages in time order, optionally only of ``topics`` and in [start_ns, stop_ns).

        Raises:
            BagTopicError: a requested topic is not in the bag.
            BagCorruptError: a storage file cannot be decoded.
        """
        if topics is None:
            conns = list(self._connections)
        else:
            wanted = set(topics)
            if missing := wanted - self.topics.keys():
                raise BagTopicError(f'{self.path}: no topic {", ".join(sorted(missing))} in the '
                                    f'bag (it has {", ".join(sorted(self.topics)) or "none"})')
            conns = [c for c in self._connections if c.topic in wanted]
        if not conns:
            return
        try:
            for conn, stamp, raw in self._raw_messages(conns, start_ns, stop_ns):
                yield BagMessage(conn.topic, conn.msgtype, stamp, raw, self)
        except (ReaderError, OSError) as exc:  # OSError: a seek to a corrupt offset
            raise BagCorruptError(f'{self.path}: cannot read messages: {_one_line(exc)}') from None
        except (sqlite3.Error, _apsw_error()) as exc:
            raise BagCorruptError(f'{self.path}: corrupt sqlite3 storage: {_one_line(exc)}') \
                from None
        except _PARSE_ERRORS as exc:
            raise BagCorruptError(f'{self.path}: cannot read messages, the storage is corrupt '
                                  f'({type(exc).__name__}: {_one_line(exc)})') from None

    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    def can_deserialize(self, msgtype: str) -> bool:
        """Whether messages of ``msgtype`` decode here (a definition is in the bag or known)."""
        return msgtype in self._typestore.fielddefs

    def deserialize(self, raw: bytes | memoryview, msgtype: str, *, topic: str = '?') -> object:
        """Decode raw CDR of ``msgtype`` with the bag's definitions.

        Raises:
            BagMessageTypeError: no definition of ``msgtype``.
            BagCorruptError: the bytes do not decode.
        """
        if msgtype not in self._typestore.fielddefs:
            why = next((t.undecodable for t in self.topics.values() if t.msgtype == msgtype), '')
            raise BagMessageTypeError(f'{self.path}: cannot decode {msgtype} on {topic}: '
                                      f'{why or "type unknown"}')
        try:
            return decode_cdr(self._typestore, raw, msgtype)[0]
        except _DECODE_ERRORS as exc:
            raise BagCorruptError(f'{self.path}: a {msgtype} message on {topic} does not decode:'
                                  f' {_one_line(exc)}') from None

    def close(self) -> None:
        """Close the storage files."""
        self._stack.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def open_bag(path: str | os.PathLike) -> BagReader:
    """Open a rosbag2 bag (directory with metadata.yaml, or a bare .mcap / .db3 file).

    Bags written by rosbags, by this module or by a real ``ros2 bag record`` (MCAP or sqlite3)
    all open. A bag whose writer died after a checkpoint opens up to its last complete record,
    with :attr:`BagReader.notes` saying what was cut and a :class:`BagRecoveredWarning`.

    Raises:
        BagError: no such bag.
        BagMetadataError: metadata.yaml missing, corrupt, or listing missing files.
        BagStorageError: unknown storage plugin or compression.
        BagCorruptError: a storage file of a closed bag is truncated or corrupt.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag (neither a directory nor a file)')
    if path.is_file():
        return _open_storage_file(path)
    meta_path = path / 'metadata.yaml'
    info = _load_metadata(meta_path)
    storage = info['storage_identifier']
    files = [path / Path(str(p)).name for p in info['relative_file_paths']]
    custom = info.get('custom_data')
    state = custom.get(STATE_KEY) if isinstance(custom, dict) else None
    if state == STATE_RECORDING:
        return _open_recovered(path, storage, files, info)
    for file in files:
        _check_storage_file(file, storage)
    stack = contextlib.ExitStack()
    reader = _opened_reader(path)
    stack.callback(reader.close)
    _check_connection_names(path, reader.connections, stack)
    _align_connections(reader)
    count = reader.message_count
    return BagReader(path, storage, files, list(reader.connections), reader.messages, stack,
                     ros_distro=reader.ros_distro,
                     start_ns=reader.start_time if count else None,
                     end_ns=reader.end_time - 1 if count else None)


#: What rosbags' MCAP parsing raises on overwritten bytes besides its ReaderError (a record
#: length beyond the file: OverflowError, or MemoryError when it reads that many bytes; a
#: broken schema name: UnicodeDecodeError).
_PARSE_ERRORS = (OverflowError, ValueError, IndexError, KeyError, EOFError, struct.error,
                 MemoryError)


def _check_connection_names(path: Path, connections, stack: contextlib.ExitStack) -> None:
    """Raise BagMetadataError (closing ``stack``) if a topic's name or type is not text.

    rosbags reads metadata.yaml itself (as YAML 1.2: 'type: 1e400' is a number to it), and a
    corrupt sqlite3 topics table gives None.
    """
    if bad := [c for c in connections
               if not (isinstance(c.topic, str) and isinstance(c.msgtype, str))]:
        stack.close()
        raise BagMetadataError(f'{path}: a topic name or type of the bag is not text: '
                               f'{_shown(bad[0].topic)} of type {_shown(bad[0].msgtype)}')


def _opened_reader(path: Path) -> Reader:
    """Open a :func:`_rosbags_reader` of ``path``; BagCorruptError if it cannot be opened."""
    try:
        reader = _rosbags_reader(path)
        reader.open()
    except (ReaderError, OSError) as exc:
        raise BagCorruptError(f'{path}: cannot open bag: {_one_line(exc)}') from None
    except _PARSE_ERRORS as exc:
        raise BagCorruptError(f'{path}: cannot open bag, the storage is corrupt '
                              f'({type(exc).__name__}: {_one_line(exc)})') from None
    except _apsw_error() as exc:
        raise BagCorruptError(f'{path}: corrupt sqlite3 storage: {_one_line(exc)}') from None
    except (TypeError, AttributeError) as exc:  # rosbags on a metadata value of another type
        raise BagMetadataError(f'{path}: cannot open bag, a value in its metadata.yaml has the '
                               f'wrong type ({type(exc).__name__}: {_one_line(exc)})') from None
    return reader


def _rosbags_reader(path: Path) -> Reader:
    """Make rosbags' Reader of a bag directory or storage file, with the storage readers below."""
    reader = Reader(path)
    if isinstance(reader.storage, DirectoryReader):
        reader.storage.STORAGE_PLUGINS = {**reader.storage.STORAGE_PLUGINS,
                                          'mcap': _McapReader, 'sqlite3': _Sqlite3Reader}
    elif isinstance(reader.storage, Sqlite3Reader):
        reader.storage = _Sqlite3Reader(path)
    elif isinstance(reader.storage, McapReader):
        reader.storage = _McapReader(path)
    return reader


class _McapSchemas(dict):
    """Schemas by id, one whose encoding rosbags has no format for read as no definition.

    Some rosbag2 versions write the encoding 'unknown' for a type whose definition they could
    not find; rosbags' MCAP reader fails on it with a KeyError.
    """

    def __setitem__(self, key: int, schema: Any) -> None:
        if schema.encoding not in ('ros2msg', 'ros2idl', 'omgidl', ''):
            schema = schema._replace(encoding='', data='')
        super().__setitem__(key, schema)


class _McapReader(McapReader):
    """rosbags' MCAP storage reader, also for schemas of no known encoding."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.schemas = _McapSchemas()


class _Sqlite3Reader(Sqlite3Reader):
    """rosbags' sqlite3 storage reader, also for message definitions of no known encoding.

    rosbag2 (Jazzy) stores the definition of a type it could not find (every action type a
    ``ros2 bag record -a`` meets) with an empty encoding ('unknown' in some versions); rosbags'
    reader fails on that with a KeyError. Here such a type has no definition and the bag reads.
    """

    def _open(self) -> None:
        try:
            super()._open()
        except KeyError:
            try:
                self._open_skipping_unknown_definitions()
            except sqlite3.Error as exc:
                raise ReaderError(f'Cannot open database {self.path}: {exc}') from None

    def _open_skipping_unknown_definitions(self) -> None:
        """Read what rosbags' _open reads of a schema 4 storage.

        Unknown encodings read as no definition.
        """
        formats = {'ros2msg': MessageDefinitionFormat.MSG, 'ros2idl': MessageDefinitionFormat.IDL}
        uri = f'{Path(self.path).absolute().as_uri()}?immutable=1'
        with contextlib.closing(sqlite3.connect(uri, uri=True)) as db:
            (schema,) = db.execute('SELECT schema_version FROM schema').fetchone()
            msgtypes = [{'name': n, 'encoding': e, 'msgdef': d, 'digest': h}
                        for n, e, d, h in db.execute(
                            'SELECT topic_type, encoding, encoded_message_definition, '
                            'type_description_hash FROM message_definitions ORDER BY id')]
            first = {}
            for msgtype in msgtypes:
                first.setdefault(msgtype['name'], msgtype)
            msgdefs = {name: MessageDefinition(formats[x['encoding']], x['msgdef'])
                       for name, x in first.items() if x['encoding'] in formats}
            none = MessageDefinition(MessageDefinitionFormat.NONE, '')
            connections = [
                Connection(cid, topic, msgtype, msgdefs.get(msgtype, none), digest, count,
                           ConnectionExtRosbag2(fmt, parse_qos(qos)), self)
                for cid, topic, msgtype, count, fmt, qos, digest in db.execute(
                    'SELECT topics.id, name, type, count(messages.id), serialization_format, '
                    'offered_qos_profiles, type_description_hash FROM topics LEFT JOIN messages '
                    'ON topics.id == messages.topic_id GROUP BY topics.id ORDER BY topics.id')]
            start, end, count = db.execute(
                'SELECT MIN(timestamp), MAX(timestamp) + 1, COUNT(*) FROM messages').fetchone()
        self.schema, self.msgtypes, self.connections = schema, msgtypes, connections
        self.metadata = ReaderMetadata(end - start if count else 0, start if count else 2**63 - 1,
                                       end if count else 0, count, None, None, None, None)


def _align_connections(reader: Reader) -> None:
    """Make metadata.yaml's topics match their storage file's, QoS included.

    rosbags pairs them on topic, type *and* QoS: a metadata.yaml whose QoS differs from the
    storage's (edited, or written by another tool) would silently yield no messages.
    """
    directory = reader.storage
    stored = [c for s in getattr(directory, 'storages', ()) for c in s.connections]
    for i, conn in enumerate(getattr(directory, 'connections', [])):
        same = [c for c in stored if c.topic == conn.topic and c.msgtype == conn.msgtype]
        if same and all(c.ext != conn.ext for c in same):
            directory.connections[i] = conn._replace(ext=same[0].ext)


def _open_storage_file(path: Path) -> BagReader:
    """Open a bare storage file, as ``ros2 bag`` also accepts."""
    storage = {'.mcap': 'mcap', '.db3': 'sqlite3'}.get(path.suffix)
    if storage is None:
        raise BagStorageError(f'{path}: unknown storage file type {path.suffix!r} '
                              '(a bag is a directory with metadata.yaml, or a .mcap/.db3 file)')
    if storage == 'mcap' and not _has_mcap_footer(path):
        # A bare MCAP whose writer died (ros2 bag's too): read what is complete, say what not.
        return _open_recovered(path, storage, [path], {'custom_data': {}})
    _check_storage_file(path, storage)
    stack = contextlib.ExitStack()
    reader = _opened_reader(path)
    stack.callback(reader.close)
    count = reader.message_count
    return BagReader(path, storage, [path], list(reader.connections), reader.messages, stack,
                     ros_distro=_storage_ros_distro(path, storage),
                     start_ns=reader.start_time if count else None,
                     end_ns=reader.end_time - 1 if count else None)


def _storage_ros_distro(file: Path, storage: str) -> str | None:
    """Return the ROS distribution a storage file records without metadata.yaml, or None.

    sqlite3: the ``schema`` table (schema version >= 3); MCAP: ros_distro in the YAML of the
    ``rosbag2`` Metadata records (serialized_metadata: BagMetadata as YAML, the mapping
    inside metadata.yaml's rosbag2_bagfile_information), found through the summary's
    metadata index. Only informative, so anything unexpected reads as None.
    """
    try:
        if storage == 'sqlite3':
            with contextlib.closing(sqlite3.connect(f'file:{file}?mode=ro', uri=True)) as db:
                row = db.execute('SELECT ros_distro FROM schema').fetchone()
            return str(row[0]) if row and row[0] else None
        with file.open('rb') as stream:
            size = stream.seek(0, os.SEEK_END)
            footer = size - len(_MCAP_MAGIC) - _MCAP_FOOTER_SIZE
            stream.seek(footer)
            op, _, summary_start = struct.unpack('<BQQ', stream.read(17))
            if op != 0x02 or not summary_start:
                return None
            stream.seek(summary_start)
            summary = stream.read(footer - summary_start)
            pos, offsets = 0, []
            while pos + 9 <= len(summary):
                op, length = summary[pos], struct.unpack_from('<Q', summary, pos + 1)[0]
                if op == 0x0D:                                    # metadata index
                    offset, _, n = struct.unpack_from('<QQI', summary, pos + 9)
                    if summary[pos + 29:pos + 29 + n] == b'rosbag2':
                        offsets.append(offset)
                pos += 9 + length
            # rosbag2 writes one at open and one at close: the last that says wins.
            for offset in reversed(offsets):
                distro = _mcap_metadata_ros_distro(stream, offset)
                if distro:
                    return distro
    except (OSError, sqlite3.Error, struct.error, ValueError, KeyError, TypeError,
            AttributeError, yaml.YAMLError):
        return None
    return None


def _mcap_metadata_ros_distro(stream, offset: int) -> str | None:
    """ros_distro of the serialized_metadata in the MCAP Metadata record at offset."""
    stream.seek(offset)
    op, length = struct.unpack('<BQ', stream.read(9))
    record = stream.read(length)
    if op != 0x0C:
        return None
    (n,) = struct.unpack_from('<I', record, 0)
    serialized = _mcap_string_map(record[4 + n + 4:]).get('serialized_metadata')  # name, size
    if serialized is None:
        return None
    info = yaml.load(serialized, Loader=_YamlLoader)
    return str(info['ros_distro']) if info.get('ros_distro') else None


_SHOWN = reprlib.Repr()
_SHOWN.maxlevel, _SHOWN.maxlist, _SHOWN.maxstring, _SHOWN.maxother = 2, 10, 100, 100


def _shown(value: Any) -> str:
    """Return the repr of a metadata value for an error message, cut short."""
    return _SHOWN.repr(value)


def _load_metadata(meta_path: Path) -> dict[str, Any]:
    """Return the rosbag2_bagfile_information mapping, validated enough to name what is wrong."""
    bag = meta_path.parent
    if not meta_path.is_file():
        raise BagMetadataError(
            f'{bag}: no metadata.yaml (not a rosbag2 bag, or its recorder died before writing '
            'it; `ros2 bag reindex` rebuilds one)')
    try:
        document = yaml.load(meta_path.read_text(), Loader=_YamlLoader)
    except (OSError, UnicodeDecodeError) as exc:
        raise BagMetadataError(f'{meta_path}: unreadable metadata: {_one_line(exc)}') from None
    except (yaml.YAMLError, ValueError, IndexError, TypeError, OverflowError,
            RecursionError) as exc:
        # Besides YAMLError PyYAML raises ValueError for a date 2001-02-30, IndexError for a
        # bare '!!float', RecursionError for '[[[[...' nested too deep.
        raise BagMetadataError(f'{meta_path}: corrupt metadata (not YAML): '
                               f'{_one_line(exc)}') from None
    info = document.get('rosbag2_bagfile_information') if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise BagMetadataError(f'{meta_path}: corrupt metadata: no rosbag2_bagfile_information '
                               'mapping')
    for key in ('version', 'storage_identifier', 'relative_file_paths',
                'topics_with_message_count'):
        if key not in info:
            raise BagMetadataError(f'{meta_path}: corrupt metadata: key {key!r} missing')
    # Values are shown cut short (reprlib): YAML anchors can make a few hundred bytes a list
    # of billions of items, whose full repr would never end.
    version = info['version']
    if not isinstance(version, int) or not 1 <= version <= ROSBAG2_VERSION:
        raise BagMetadataError(f'{meta_path}: unsupported rosbag2 metadata version '
                               f'{_shown(version)} (this reader knows '
                               f'1..{ROSBAG2_VERSION})')
    storage = info['storage_identifier']
    if storage not in STORAGES:
        raise BagStorageError(f'{bag}: unknown storage {_shown(storage)} in metadata.yaml '
                              f'(this reader knows {", ".join(STORAGES)})')
    mode = info.get('compression_mode') or ''
    mode = mode.lower() if isinstance(mode, str) else _shown(mode)
    fmt = info.get('compression_format') or ''
    if mode not in ('', 'none') and fmt != 'zstd':
        raise BagStorageError(f'{bag}: unsupported compression {_shown(fmt)} (mode '
                              f"{mode!r}); only 'zstd' is supported")
    files = info['relative_file_paths']
    if not isinstance(files, list) or not files:
        raise BagMetadataError(f'{meta_path}: corrupt metadata: relative_file_paths lists '
                               'no storage file')
    if not all(isinstance(f, str) for f in files):
        raise BagMetadataError(f'{meta_path}: corrupt metadata: relative_file_paths must be '
                               f'file names, got {_shown(files)}')
    if missing := [str(f) for f in files if not (bag / Path(str(f)).name).is_file()]:
        raise BagMetadataError(f'{bag}: storage file {", ".join(missing)} listed in '
                               'metadata.yaml is missing')
    if not isinstance(info['topics_with_message_count'], list):
        raise BagMetadataError(f'{meta_path}: corrupt metadata: topics_with_message_count is '
                               'not a list')
    for entry in info['topics_with_message_count']:
        topic = entry.get('topic_metadata') if isinstance(entry, dict) else None
        if not (isinstance(topic, dict) and isinstance(topic.get('name'), str)
                and isinstance(topic.get('type'), str)
                and isinstance(entry.get('message_count'), int)):
            raise BagMetadataError(f'{meta_path}: corrupt metadata: an entry of '
                                   'topics_with_message_count lacks a topic name, type or '
                                   f'message_count: {_shown(entry)}')
    return info


def _has_mcap_footer(file: Path) -> bool:
    with file.open('rb') as stream:
        if stream.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
            return True  # not MCAP at all: let the check name that
        return _mcap_closed(stream, stream.seek(0, os.SEEK_END))


def _mcap_closed(stream, size: int) -> bool:
    """Tell whether an MCAP file of ``size`` bytes ends with the closing magic.

    A writer that died leaves none.
    """
    stream.seek(max(0, size - len(_MCAP_MAGIC)))
    return size >= 2 * len(_MCAP_MAGIC) + 9 and stream.read() == _MCAP_MAGIC


def _check_storage_file(file: Path, storage: str) -> None:
    """Fail clearly on a truncated or foreign storage file before rosbags trips on it."""
    size = file.stat().st_size
    with file.open('rb') as stream:
        head = stream.read(100)
        if storage == 'mcap':
            if not head.startswith(_MCAP_MAGIC):
                raise BagCorruptError(f'{file}: not an MCAP file (bad magic)')
            if not _mcap_closed(stream, size):
                raise BagCorruptError(
                    f'{file}: truncated MCAP file ({size} bytes, no footer) in a bag marked '
                    'closed')
            return
    if not head.startswith(_SQLITE_MAGIC):
        raise BagCorruptError(f'{file}: not an sqlite3 database (bad header)')
    if len(head) < 100:
        raise BagCorruptError(f'{file}: truncated sqlite3 database ({size} bytes, less than '
                              'its 100-byte header)')
    page_size = struct.unpack_from('>H', head, 16)[0]
    page_size = 65536 if page_size == 1 else page_size
    pages = struct.unpack_from('>I', head, 28)[0]
    # The in-header page count is valid when its change counter matches (sqlite >= 3.7).
    if head[24:28] == head[92:96] and pages and size < pages * page_size:
        raise BagCorruptError(f'{file}: truncated sqlite3 database ({size} bytes, its header '
                              f'says {pages * page_size})')


# ------------------------------------------------------------------------------- recovery
def _open_recovered(path: Path, storage: str, files: list[Path],
                    info: dict[str, Any]) -> BagReader:
    """Read a bag whose writer did not close it, up to its last complete record."""
    checkpoint = ({t['topic_metadata']['name']: int(t.get('message_count', 0))
                   for t in info['topics_with_message_count']}
                  if 'topics_with_message_count' in info else None)
    stamp = (info.get('custom_data') or {}).get(CHECKPOINT_TIME_KEY)
    when = (time.strftime(' at %Y-%m-%d %H:%M:%S', time.localtime(int(stamp) / 1e9))
            if stamp and str(stamp).isdigit() else '')
    stack = contextlib.ExitStack()
    cuts: list[str] = []
    if storage == 'mcap':
        conns, messages = [], []
        for file in files:
            scan = _scan_mcap(file)
            offset = len(conns)
            conns.extend(c._replace(id=c.id + offset) for c in scan.connections)
            messages.extend((c + offset, t, d) for c, t, d in scan.messages)
            if scan.cut:
                cuts.append(f'{scan.cut} at the end of {file.name} '
                            f'({scan.size - scan.good_end} bytes)')
        messages.sort(key=lambda m: m[1])  # stable: equal stamps keep their write order
        counts: dict[int, int] = {}
        for cid, _, _ in messages:
            counts[cid] = counts.get(cid, 0) + 1
        conns = [c._replace(msgcount=counts.get(c.id, 0)) for c in conns]
        by_id = {c.id: c for c in conns}

        def raw_messages(wanted: Sequence[Connection], start: int | None,
                         stop: int | None) -> Iterator[tuple[Connection, int, bytes]]:
            ids = {c.id for c in wanted}
            for cid, stamp_ns, data in messages:
                if cid in ids and (start is None or stamp_ns >= start) and \
                        (stop is None or stamp_ns < stop):
                    yield by_id[cid], stamp_ns, data

        stamps = [m[1] for m in messages]
    else:
        tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix='moirl-bag-')))
        readers = []
        for file in files:
            copy = _rolled_back_copy(file, tmp)
            reader = _rosbags_reader(copy)
            try:
                reader.open()
            except (ReaderError, OSError, *_PARSE_ERRORS) as exc:  # a text column not UTF-8
                stack.close()
                raise BagCorruptError(f'{file}: unreadable after recovery: '
                                      f'{_one_line(exc)}') from None
            stack.callback(reader.close)
            readers.append(reader)
        conns = [c for r in readers for c in r.connections]

        def raw_messages(wanted: Sequence[Connection], start: int | None,
                         stop: int | None) -> Iterator[tuple[Connection, int, bytes]]:
            for reader in readers:
                mine = [c for c in wanted if c.owner is reader.storage]
                if mine:
                    yield from reader.messages(mine, start, stop)

        stamps = sorted(t for r in readers for _, t, _ in r.messages())
    _check_connection_names(path, conns, stack)
    reader = BagReader(path, storage, files, conns, raw_messages, stack,
                       ros_distro=info.get('ros_distro'),
                       start_ns=stamps[0] if stamps else None,
                       end_ns=stamps[-1] if stamps else None)
    reader.notes = _recovery_notes(reader, checkpoint, when, cuts)
    for note in reader.notes:
        warnings.warn(note, BagRecoveredWarning, stacklevel=3)
    return reader


def _recovery_notes(reader: BagReader, checkpoint: dict[str, int] | None, when: str,
                    cuts: list[str]) -> list[str]:
    """Return what a recovered bag holds and what was cut, one line each."""
    held = f'{reader.message_count} messages'
    after = 0
    demo_topics = [t.name for t in reader.topics.values() if t.msgtype == DEMONSTRATION_TYPE]
    if demo_topics:
        demos = list(reader.messages(topics=demo_topics))
        if demos:
            try:
                label = f", the last '{demos[-1].message.id}'"
            except BagError:
                label = ''
            held += f' with {len(demos)} complete demonstrations{label}'
            after = sum(1 for _ in reader.messages(start_ns=demos[-1].timestamp_ns + 1))
        else:
            held += ' with no complete demonstration'
            after = reader.message_count
    since = ('' if checkpoint is None else
             f'; its last checkpoint{when} had {sum(checkpoint.values())} messages')
    notes = [f'{reader.path}: bag was not closed by its writer (killed?); read up to its last '
             f'complete record: {held}{since}']
    if after and demo_topics:
        notes.append(f'{reader.path}: cut: an unfinished demonstration ({after} messages after '
                     'the last complete one; read_demonstrations ignores them)')
    for cut in cuts:
        notes.append(f'{reader.path}: cut: {cut}')
    if checkpoint is not None:
        notes.append(f'{reader.path}: cut: whatever was written after the last checkpoint and '
                     'had not reached the disk')
    return notes


@dataclasses.dataclass
class _McapScan:
    connections: list[Connection]
    messages: list[tuple[int, int, bytes]]  # (channel id, log time ns, data)
    size: int
    good_end: int
    cut: str


def _scan_mcap(file: Path) -> _McapScan:
    """Every complete message of an MCAP file with or without summary/footer."""
    data = file.read_bytes()
    if not data.startswith(_MCAP_MAGIC):
        raise BagCorruptError(f'{file}: not an MCAP file (bad magic)')
    schemas: dict[int, tuple[str, str, str]] = {}
    channels: dict[int, tuple[str, int, str, bytes]] = {}
    messages: list[tuple[int, int, bytes]] = []
    pos = good_end = len(_MCAP_MAGIC)
    cut = ''
    while pos < len(data):
        if pos + 9 > len(data):
            cut = 'an incomplete record header'
            break
        op = data[pos]
        (length,) = struct.unpack_from('<Q', data, pos + 1)
        body, end = pos + 9, pos + 9 + length
        if end > len(data):
            cut = f'an incomplete {_MCAP_OPS.get(op, f"0x{op:02x}")} record'
            break
        if op == 0x02:  # footer: the writer closed the file after all
            good_end = len(data)
            break
        try:
            if op == 0x06:
                _scan_chunk(data[body:end], schemas, channels, messages)
            else:
                _scan_record(op, data, body, end, schemas, channels, messages)
        except (struct.error, ValueError, IndexError, UnicodeDecodeError, BagCorruptError) as exc:
            cut = f'an undecodable {_MCAP_OPS.get(op, f"0x{op:02x}")} record ({exc})'
            break
        pos = good_end = end
    connections = []
    for cid, (topic, schema_id, encoding, metadata) in sorted(channels.items()):
        name, schema_encoding, text = schemas.get(schema_id, ('', '', ''))
        fmt = {'ros2msg': MessageDefinitionFormat.MSG,
               'ros2idl': MessageDefinitionFormat.IDL}.get(schema_encoding,
                                                           MessageDefinitionFormat.NONE)
        connections.append(Connection(
            cid, topic, name, MessageDefinition(fmt, text), '', 0,
            ConnectionExtRosbag2(encoding, _channel_qos(metadata)), None))
    known = set(channels)
    return _McapScan(connections, [m for m in messages if m[0] in known], len(data), good_end,
                     cut)


_MCAP_OPS = {0x01: 'header', 0x03: 'schema', 0x04: 'channel', 0x05: 'message',
             0x06: 'chunk', 0x07: 'message index', 0x08: 'chunk index', 0x0B: 'statistics',
             0x0C: 'metadata', 0x0E: 'summary offset', 0x0F: 'data end'}


def _scan_chunk(chunk: bytes, schemas: dict, channels: dict, messages: list) -> None:
    _, _, size, crc = struct.unpack_from('<QQQI', chunk, 0)
    pos = 28
    (n,) = struct.unpack_from('<I', chunk, pos)
    compression = chunk[pos + 4:pos + 4 + n].decode()
    pos += 4 + n
    (csize,) = struct.unpack_from('<Q', chunk, pos)
    try:  # rosbags' own decoder: none, lz4 or zstd, size and CRC checked
        payload = mcap_decompress(chunk[pos + 8:pos + 8 + csize], compression, size, crc)
    except ReaderError as exc:
        raise BagCorruptError(_one_line(exc)) from None
    pos = 0
    while pos < len(payload):
        op = payload[pos]
        (length,) = struct.unpack_from('<Q', payload, pos + 1)
        body, end = pos + 9, pos + 9 + length
        if end > len(payload):
            raise BagCorruptError('record exceeds its chunk')
        _scan_record(op, payload, body, end, schemas, channels, messages)
        pos = end


def _scan_record(op: int, data: bytes, pos: int, end: int, schemas: dict, channels: dict,
                 messages: list) -> None:
    def string(at: int) -> tuple[str, int]:
        (n,) = struct.unpack_from('<I', data, at)
        return data[at + 4:at + 4 + n].decode(), at + 4 + n

    if op == 0x05:
        cid, _, log_time, _ = struct.unpack_from('<HIQQ', data, pos)
        messages.append((cid, log_time, data[pos + 22:end]))
    elif op == 0x03:
        (sid,) = struct.unpack_from('<H', data, pos)
        name, at = string(pos + 2)
        encoding, at = string(at)
        text, _ = string(at)
        schemas[sid] = (name, encoding, text)
    elif op == 0x04:
        cid, sid = struct.unpack_from('<HH', data, pos)
        topic, at = string(pos + 4)
        encoding, at = string(at)
        (n,) = struct.unpack_from('<I', data, at)
        channels[cid] = (topic, sid, encoding, data[at + 4:at + 4 + n])


def _mcap_string_map(data: bytes) -> dict[str, str]:
    """Return the entries of an MCAP Map<string, string> (without its byte-length prefix).

    Raises:
        struct.error, UnicodeDecodeError: the bytes are not such a map.
    """
    pos, values = 0, {}
    while pos < len(data):
        (n,) = struct.unpack_from('<I', data, pos)
        key = data[pos + 4:pos + 4 + n].decode()
        pos += 4 + n
        (n,) = struct.unpack_from('<I', data, pos)
        values[key] = data[pos + 4:pos + 4 + n].decode()
        pos += 4 + n
    return values


def _channel_qos(metadata: bytes) -> list[Qos]:
    """offered_qos_profiles from an MCAP channel's metadata map."""
    try:
        return parse_qos(_mcap_string_map(metadata).get('offered_qos_profiles', ''))
    except (struct.error, UnicodeDecodeError, ReaderError, KeyError, TypeError):
        return []


def _rolled_back_copy(file: Path, tmp: Path) -> Path:
    """Return a copy of an sqlite3 file whose hot journal (a write cut mid-way) is rolled back.

    The copy keeps the original untouched; sqlite rolls back on the first read.
    """
    copy = tmp / file.name
    shutil.copyfile(file, copy)
    for suffix in ('-journal', '-wal', '-shm'):
        if (side := file.with_name(file.name + suffix)).exists():
            shutil.copyfile(side, tmp / side.name)
    try:
        with contextlib.closing(sqlite3.connect(copy)) as conn:
            conn.execute('SELECT count(*) FROM sqlite_master').fetchone()
    except (sqlite3.Error, UnicodeDecodeError) as exc:  # a schema text not UTF-8
        raise BagCorruptError(f'{file}: unrecoverable sqlite3 storage: {_one_line(exc)}') \
            from None
    return copy


# ------------------------------------------------------------------------------- summaries
@dataclasses.dataclass(frozen=True)
class BagInfo:
    """What ``moirl bag info`` prints."""

    path: Path
    storage: str
    files: tuple[str, ...]
    topics: tuple[BagTopic, ...]
    message_count: int
    start_ns: int | None
    end_ns: int | None
    duration_s: float
    demonstrations: int
    ros_distro: str | None
    notes: tuple[str, ...]

    def format(self) -> str:  # noqa: A003  (public API)
        """Human-readable summary, like ``ros2 bag info``."""
        def stamp(ns: int | None) -> str:
            if ns is None:
                return '-'
            # Integer arithmetic: ns / 1e9 printed with 9 decimals is off in the last digits.
            sec, frac = divmod(ns, 1_000_000_000)
            return (time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(sec))
                    + f'.{frac:09d} ({sec}.{frac:09d})')

        width = max([len(t.name) for t in self.topics] + [5])
        tw = max([len(t.msgtype) for t in self.topics] + [4])
        lines = [f'Bag:             {self.path}',
                 f'Storage:         {self.storage} ({", ".join(self.files)})',
                 f'Duration:        {self.duration_s:.3f} s',
                 f'Start:           {stamp(self.start_ns)}',
                 f'End:             {stamp(self.end_ns)}',
                 f'Messages:        {self.message_count}',
                 f'Demonstrations:  {self.demonstrations}',
                 'Topics:']
        for t in self.topics:
            extra = f'  (cannot decode: {t.undecodable})' if t.undecodable else ''
            lines.append(f'  {t.name:<{width}}  {t.msgtype:<{tw}}  {t.count:>8}{extra}')
        lines.extend(f'Note: {n}' for n in self.notes)
        return '\n'.join(lines)


def bag_info(path: str | os.PathLike) -> BagInfo:
    """Topics, types, counts, duration and number of demonstrations of a bag.

    Raises:
        BagError: see :func:`open_bag`.
    """
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', BagRecoveredWarning)  # they are in .notes
        reader = open_bag(path)
    with reader:
        topics = tuple(sorted(reader.topics.values(), key=lambda t: t.name))
        return BagInfo(reader.path, reader.storage, tuple(f.name for f in reader.files), topics,
                       reader.message_count, reader.start_ns, reader.end_ns, reader.duration_s,
                       sum(t.count for t in topics if t.msgtype == DEMONSTRATION_TYPE),
                       reader.ros_distro, tuple(reader.notes))


def read_demonstrations(path: str | os.PathLike, *,
                        topic: str = DEMONSTRATION_TOPIC) -> list[object]:
    """Every Demonstration of ``topic``, deserialised (rosbags objects), in bag order.

    Raises:
        BagTopicError: the topic is missing or empty.
        BagMessageTypeError: the topic carries another type.
        BagError: see :func:`open_bag`.
    """
    with open_bag(path) as reader:
        _check_topic(reader, topic, DEMONSTRATION_TYPE)
        demos = [m.message for m in reader.messages(topics=[topic])]
        if not demos:
            raise BagCorruptError(f'{reader.path}: the metadata lists '
                                  f'{reader.topics[topic].count} message(s) on {topic}, but '
                                  'none can be read from the storage')
        return demos


def _check_topic(reader: BagReader, topic: str, msgtype: str) -> None:
    info = reader.topics.get(topic)
    if info is None:
        others = ', '.join(sorted(reader.topics)) or 'none'
        raise BagTopicError(f'{reader.path}: no topic {topic} in the bag (it has {others})')
    if info.msgtype != msgtype:
        raise BagMessageTypeError(f'{reader.path}: topic {topic} carries {info.msgtype}, '
                                  f'expected {msgtype}')
    if info.count == 0:
        raise BagTopicError(f'{reader.path}: topic {topic} holds no messages')


def message_to_dict(message: Any) -> Any:
    """Return a rosbags message object (or field value) as plain Python data, recursively.

    The result compares with :func:`moirl_ros.msg_utils.message_to_dict` of the same rclpy
    message with ``==`` (floats exactly): dicts by field name, lists for arrays.
    """
    if dataclasses.is_dataclass(message) and not isinstance(message, type):
        # rosbags' generated classes list constants as 'ClassVar[...]' string annotations,
        # which dataclasses keeps as fields: skip them, and the __msgtype__ tag.
        return {f.name: message_to_dict(getattr(message, f.name))
                for f in dataclasses.fields(message)
                if not f.name.startswith('__') and not str(f.type).startswith('ClassVar')}
    if isinstance(message, np.ndarray):
        return message.tolist()
    if isinstance(message, (list, tuple)):
        return [message_to_dict(item) for item in message]
    if isinstance(message, np.generic):
        return message.item()
    return message


# ------------------------------------------------------------------------------- replay timing
def replay_schedule(timestamps_ns: Sequence[int], *, rate: float = 1.0, start_s: float = 0.0,
                    bag_start_ns: int | None = None) -> list[tuple[int, float]]:
    """When to send each recorded message, as ``ros2 bag play --rate R --start-offset S`` does.

    Playback starts ``start_s`` seconds into the bag; messages before that are not sent. The
    message recorded at t is sent ``(t - bag_start - start_s) / rate`` seconds after playback
    starts.

    Args:
        timestamps_ns: recorded times, in bag (time) order.
        rate: speed factor, > 0 (10: ten times faster).
        start_s: offset into the bag, >= 0.
        bag_start_ns: time of the bag's first message (default: the first timestamp).

    Returns:
        (index into ``timestamps_ns``, send offset s) for every message to send.

    Raises:
        ValueError: rate <= 0 or start_s < 0.
    """
    _check_replay_args(rate, start_s)
    if not len(timestamps_ns):
        return []
    origin = (timestamps_ns[0] if bag_start_ns is None else bag_start_ns) + round(start_s * 1e9)
    return [(i, (t - origin) / 1e9 / rate) for i, t in enumerate(timestamps_ns) if t >= origin]


def _check_replay_args(rate: float, start_s: float) -> None:
    if not rate > 0 or not np.isfinite(rate):
        raise ValueError(f'replay rate must be a positive number, got {rate}')
    if not start_s >= 0 or not np.isfinite(start_s):
        raise ValueError(f'replay start offset must be >= 0 s, got {start_s}')


@dataclasses.dataclass(frozen=True)
class ReplayProgress:
    """Where a replay is: reported about once per ``progress_interval_s``."""

    sent: int
    total: int
    bag_time_s: float
    bag_duration_s: float
    loop: int


@dataclasses.dataclass(frozen=True)
class ReplayStats:
    """How a replay went: count sent vs expected, and how late messages left."""

    sent: int
    expected: int
    loops: int
    wall_s: float
    late_median_s: float
    late_p99_s: float
    late_max_s: float
    interrupted: bool

    def format(self) -> str:  # noqa: A003  (public API)
        """One line."""
        return (f'sent {self.sent}/{self.expected} messages in {self.wall_s:.3f} s'
                f' ({self.loops} loop{"s" if self.loops != 1 else ""}); lateness median '
                f'{self.late_median_s * 1e3:.3f} ms, p99 {self.late_p99_s * 1e3:.3f} ms, max '
                f'{self.late_max_s * 1e3:.3f} ms' + (' (interrupted)' if self.interrupted else ''))


def replay(reader: BagReader, publish: Callable[[BagMessage], object], *,
           topics: Iterable[str] | None = None, rate: float = 1.0, start_s: float = 0.0,
           loop: bool = False, should_stop: Callable[[], bool] = lambda: False,
           progress: Callable[[ReplayProgress], None] | None = None,
           progress_interval_s: float = 1.0,
           publish_time: Callable[[int], object] | None = None,
           time_period_s: float = 0.01,
           clock: Callable[[], float] = time.monotonic) -> ReplayStats:
    """Call ``publish`` for each message of the bag at its recorded time scaled by ``rate``.

    Streams the bag (constant memory); deadlines are absolute, so lateness never accumulates.
    The DDS side (rclpy publishers) lives in :mod:`moirl_ros.bag_commands`.

    Args:
        reader: open bag.
        publish: called with each message at its send time.
        topics: only these topics (default: all).
        rate, start_s: see :func:`replay_schedule`.
        loop: start over at the end until ``should_stop``.
        should_stop: polled between messages and while waiting; True ends the replay, as
            KeyboardInterrupt does.
        progress: called about every ``progress_interval_s`` and at the end.
        progress_interval_s: progress period, s.
        publish_time: called with the bag time (ns) every ``time_period_s`` of wall time while
            the bag plays, from its start (what ``ros2 bag play --clock`` puts on /clock);
            each loop starts it over.
        time_period_s: its period, s (> 0).
        clock: monotonic clock, s.

    Returns:
        The counts and lateness of the replay.
    """
    _check_replay_args(rate, start_s)
    if publish_time is not None and not (time_period_s > 0 and np.isfinite(time_period_s)):
        raise ValueError(f'time period must be a positive number, got {time_period_s}')
    topic_list = None if topics is None else list(topics)
    bag_start = reader.start_ns or 0
    origin = bag_start + round(start_s * 1e9)
    per_loop = _expected_count(reader, topic_list, origin)
    duration = reader.duration_s
    lateness: list[float] = []
    sent = loops = 0
    bag_time = 0.0
    interrupted = False
    began = clock()
    next_report = began + progress_interval_s
    try:  # Ctrl-C ends the replay as should_stop does, with the counts so far
        while True:
            loops += 1
            loop_start = next_time = clock()
            for msg in reader.messages(topics=topic_list, start_ns=origin):
                deadline = loop_start + (msg.timestamp_ns - origin) / 1e9 / rate
                now = clock()
                while True:
                    if publish_time is not None and now >= next_time:
                        publish_time(origin + round((now - loop_start) * rate * 1e9))
                        next_time += time_period_s
                        if next_time <= now:  # after a stall: a period from now, not a burst
                            next_time = now + time_period_s
                    if now >= deadline or interrupted:
                        break
                    interrupted = should_stop()
                    wake = deadline if publish_time is None else min(deadline, next_time)
                    time.sleep(min(max(wake - now, 0.0), 0.05))
                    now = clock()
                if interrupted or should_stop():
                    interrupted = True
                    break
                publish(msg)
                lateness.append(now - deadline)
                sent += 1
                bag_time = (msg.timestamp_ns - bag_start) / 1e9
                if progress is not None and now >= next_report:
                    next_report = now + progress_interval_s
                    progress(ReplayProgress(sent, per_loop * loops, bag_time, duration, loops))
            if interrupted or not loop or per_loop == 0:
                break
    except KeyboardInterrupt:
        interrupted = True
    expected = per_loop * loops
    if progress is not None:
        progress(ReplayProgress(sent, expected, bag_time, duration, loops))
    late = np.asarray(lateness) if lateness else np.zeros(1)
    return ReplayStats(sent, expected, loops, clock() - began, float(np.median(late)),
                       float(np.percentile(late, 99)), float(late.max()), interrupted)


def _expected_count(reader: BagReader, topics: list[str] | None, origin: int) -> int:
    """Messages at or after ``origin`` (all of them without a start offset: no read needed)."""
    if reader.start_ns is None or origin <= reader.start_ns:
        if topics is None:
            return reader.message_count
        return sum(reader.topics[t].count for t in topics)
    return sum(1 for _ in reader.messages(topics=topics, start_ns=origin))


# ------------------------------------------------------------------------------- small helpers
def _one_line(exc: BaseException | str) -> str:
    """Return an exception's message on one line (rosbags and YAML messages may span several)."""
    text = ' '.join(str(exc).split())
    return text or type(exc).__name__


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + '.tmp')
    with tmp.open('w', encoding='utf8') as stream:
        stream.write(text)
        stream.flush()
        os.fsync(stream.fileno())
    tmp.replace(path)
    _fsync_dir(path.parent)


def _fsync_file(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@functools.lru_cache(maxsize=1)
def _apsw_error() -> type[BaseException]:
    try:
        import apsw
    except ImportError:  # rosbags' sqlite3 reader needs it; without it nothing raises it
        return sqlite3.Error
    return apsw.Error
