"""A stand-in for ROS 2 Jazzy's ``ros2 bag record``: bag directories as rosbag2 writes them.

No rosbag2 can be installed here, so this writes what its C++ writer writes, modelled on its
source (ros2/rosbag2, Jazzy era; see test/test_ros2_bag_compat.py for the exact paths):

* the bag directory ``NAME/`` with one storage file ``NAME_0.mcap`` or ``NAME_0.db3``
  (SequentialWriter::format_storage_uri) and a ``metadata.yaml`` of version 9, emitted the
  way yaml-cpp does (``fout << node``: block style, 2-space indent, ``""`` for empty strings,
  ``~`` for an empty custom_data, no final newline), with offered_qos_profiles as a YAML list
  (v9) of string-valued policies;
* the metadata written *into* the storage twice, at open (starting_time = max ns, no topics)
  and at close (SequentialWriter::open/close -> update_metadata): an MCAP Metadata record
  ``rosbag2`` = {serialized_metadata: YAML} / a row of the sqlite3 ``metadata`` table;
* message definitions as rosbag2_cpp's LocalMessageDefinitionSource builds them from the
  ``share/<pkg>/msg/*.msg`` files of the ament index (``ros2msg``: the root .msg text, then every
  dependency once, depth first, in sorted order, behind an 80 '=' line and ``MSG: <pkg/Name>``),
  or an empty definition (encoding '') for a type it cannot find;
* type_description_hash: the RIHS01 hashes rosidl generated into ``share/<pkg>/msg/*.json``;
* MCAP as rosbag2_storage_mcap + libmcap 1.4 write it: profile ``ros2``, chunked (768 KiB
  chunks unless ``chunk_size``), uncompressed, no chunk CRC, schema and channel records written
  into the chunk just before the channel's first message, message indexes after each chunk,
  a Metadata record closing the open chunk first, then DataEnd, a summary (schemas, channels,
  statistics, chunk and metadata indexes), summary offsets and a footer with the summary CRC;
  channel metadata ``offered_qos_profiles`` (YAML::Dump of the v9 list) and ``topic_type_hash``;
* sqlite3 as rosbag2_storage_sqlite3 writes it (schema version 4): its exact CREATE TABLE and
  INSERT statements, write pragmas journal_mode=MEMORY and synchronous=OFF, messages inserted in
  transactions of a batch each (the recorder's message cache).

Message bytes are what travels on the wire: rmw_fastrtps' own CDR (rclpy's serialize_message:
the same typesupport, padding bytes left as it leaves them) cut to the message's CDR length
(measured with a rosbags serialisation, rounded up to 4 bytes). rosbags is used only for that
and for serialising types rclpy does not have; the bag container is written here, by hand.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
import dataclasses
import json
import os
from pathlib import Path
import re
import sqlite3
import struct
import sys
from typing import Any
import zlib

import numpy as np
from rclpy.serialization import serialize_message
from rosbags.interfaces import Nodetype
from rosbags.typesys import get_types_from_msg, get_typestore, Stores

ROS_DISTRO = 'jazzy'
METADATA_VERSION = 9
SQLITE_SCHEMA_VERSION = 4
MCAP_PROFILE = 'ros2'
MCAP_LIBRARY = 'libmcap 1.4.0'
MCAP_MAGIC = b'\x89MCAP0\r\n'
MCAP_DEFAULT_CHUNK_SIZE = 768 * 1024
#: std::chrono::nanoseconds::max(): the starting time of a bag with no message yet.
MAX_NS = 2**63 - 1
#: RMW_DURATION_INFINITE as rmw_time_t {sec, nsec}.
INFINITE = (9223372036, 854775807)
#: A definition rosbag2 could not find: MessageDefinition::empty_message_definition_for.
ABSENT = ('', '')

REPO = Path(__file__).resolve().parents[2]
_SUFFIXES = {'mcap': '.mcap', 'sqlite3': '.db3'}

# rosbag2_storage_sqlite3 sqlite_storage.cpp, SqliteStorage::initialize() (schema version 4).
SQLITE_CREATE = (
    'CREATE TABLE schema(schema_version INTEGER PRIMARY KEY,ros_distro TEXT NOT NULL);',
    'CREATE TABLE metadata(id INTEGER PRIMARY KEY,metadata_version INTEGER NOT NULL,'
    'metadata TEXT NOT NULL);',
    'CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,type TEXT NOT NULL,'
    'serialization_format TEXT NOT NULL,offered_qos_profiles TEXT NOT NULL,'
    'type_description_hash TEXT NOT NULL);',
    'CREATE TABLE message_definitions(id INTEGER PRIMARY KEY,topic_type TEXT NOT NULL,'
    'encoding TEXT NOT NULL,encoded_message_definition TEXT NOT NULL,'
    'type_description_hash TEXT NOT NULL);',
    'CREATE TABLE messages(id INTEGER PRIMARY KEY,topic_id INTEGER NOT NULL,'
    'timestamp INTEGER NOT NULL, data BLOB NOT NULL);',
    'CREATE INDEX timestamp_idx ON messages (timestamp ASC);',
)
# SqlitePragmas: default_pragmas() + optimized_writing_pragmas() (the 'none' preset).
SQLITE_WRITE_PRAGMAS = (('schema_version', 'PRAGMA schema_version;'),
                        ('journal_mode', 'PRAGMA journal_mode=MEMORY;'),
                        ('synchronous', 'PRAGMA synchronous=OFF;'))


# ------------------------------------------------------------------------------- QoS
@dataclasses.dataclass(frozen=True)
class OfferedQos:
    """One publisher's offered QoS as ``ros2 bag record`` stores it (from the ROS graph).

    Jazzy's graph does not carry history or depth: recorded profiles say 'unknown' and 0.
    """

    reliability: str = 'reliable'
    durability: str = 'volatile'
    history: str = 'unknown'
    depth: int = 0
    deadline: tuple[int, int] = INFINITE
    lifespan: tuple[int, int] = INFINITE
    liveliness: str = 'automatic'
    liveliness_lease_duration: tuple[int, int] = INFINITE
    avoid_ros_namespace_conventions: bool = False

    def node(self) -> dict[str, Any]:
        """Return the YAML node of rosbag2_storage qos.cpp convert<rclcpp::QoS>::encode (v9)."""
        def time(t: tuple[int, int]) -> dict[str, int]:
            return {'sec': t[0], 'nsec': t[1]}

        return {'history': self.history, 'depth': self.depth, 'reliability': self.reliability,
                'durability': self.durability, 'deadline': time(self.deadline),
                'lifespan': time(self.lifespan), 'liveliness': self.liveliness,
                'liveliness_lease_duration': time(self.liveliness_lease_duration),
                'avoid_ros_namespace_conventions': self.avoid_ros_namespace_conventions}


# ------------------------------------------------------------------------------- yaml-cpp
_PLAIN = re.compile(r'[A-Za-z0-9_/.][A-Za-z0-9_/.=+ -]*[A-Za-z0-9_/.=+-]|[A-Za-z0-9_/.]')
_NOT_PLAIN = re.compile(r'(?i)[-+]?(\d[\d_]*\.?\d*([eE][-+]?\d+)?|\.\d+|\.inf|\.nan)|'
                        r'true|false|yes|no|on|off|y|n|null|~')


def _scalar(value: Any) -> str:
    if value is None:
        return '~'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    text = str(value)
    if text == '':
        return '""'
    if _PLAIN.fullmatch(text) and not _NOT_PLAIN.fullmatch(text):
        return text
    return json.dumps(text)  # yaml-cpp's double-quoted style (ASCII escapes alike)


def _block(node: Any, indent: int) -> list[str]:
    pad = ' ' * indent
    if isinstance(node, dict):
        lines = []
        for key, value in node.items():
            if isinstance(value, (dict, list)):
                lines.append(f'{pad}{key}:')
                # yaml-cpp puts an empty collection's flow form on the next line
                lines += _block(value, indent + 2) if value else [
                    f'{pad}  {"{}" if isinstance(value, dict) else "[]"}']
            else:
                lines.append(f'{pad}{key}: {_scalar(value)}')
        return lines
    if isinstance(node, list):
        lines = []
        for item in node:
            sub = _block(item, indent + 2) if isinstance(item, (dict, list)) and item \
                else [' ' * (indent + 2) + _scalar(item)]
            lines.append(f'{pad}- {sub[0][indent + 2:]}')
            lines += sub[1:]
        return lines
    return [pad + _scalar(node)]


def yaml_cpp_dump(node: Any) -> str:
    """``YAML::Dump(node)`` / ``stream << node`` of the nodes rosbag2 writes (no final newline)."""
    return '\n'.join(_block(node, 0))


# ------------------------------------------------------------------------------- definitions
class DefinitionNotFoundError(LookupError):
    """No .msg file of a type on the ament index (rosbag2_cpp's DefinitionNotFoundError)."""


_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'})


def ament_prefixes() -> list[Path]:
    """Where rosbag2 would look: AMENT_PREFIX_PATH, this venv, the colcon-installed moirl_msgs."""
    prefixes = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    return prefixes + [Path(sys.prefix), REPO / 'install' / 'moirl_msgs']


def share_dir(package: str) -> Path:
    """``ament_index_cpp::get_package_share_directory(package)``."""
    for prefix in ament_prefixes():
        if (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / package).is_file():
            return prefix / 'share' / package
    if package == 'moirl_msgs':  # an unbuilt checkout: its sources hold the same .msg files
        return REPO / 'msg_defs'
    raise DefinitionNotFoundError(package)


def _split(topic_type: str) -> tuple[str, str, str]:
    parts = topic_type.split('/')
    if len(parts) == 2:
        return parts[0], 'msg', parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise ValueError(f'invalid topic type {topic_type!r}')


def msg_file(topic_type: str) -> Path:
    package, namespace, name = _split(topic_type)
    path = share_dir(package) / namespace / f'{name}.msg'
    if not path.is_file():
        raise DefinitionNotFoundError(topic_type)
    return path


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        name = match.group(1)
        if name in _PRIMITIVES:
            continue
        deps.add(name if '/' in name else f'{package}/{name}')
    return sorted(deps)  # a std::set<std::string>


def full_text(root_type: str) -> tuple[str, str]:
    """Return (encoding, text) of LocalMessageDefinitionSource::get_full_text for a .msg type.

    Raises:
        DefinitionNotFoundError: a .msg file of the type or of one it uses is missing.
    """
    seen: set[str] = set()

    def append_recursive(topic_type: str, depth: int) -> str:
        if depth <= 0:
            raise RuntimeError(f'Reached max recursion depth resolving {root_type}')
        text = msg_file(topic_type).read_text()
        result = text
        for dep in _dependencies(text, _split(topic_type)[0]):
            if dep not in seen:
                seen.add(dep)
                result += '\n' + '=' * 80 + f'\nMSG: {dep}\n' + append_recursive(dep, depth - 1)
        return result

    return 'ros2msg', append_recursive(root_type, 50)


def type_hash(topic_type: str) -> str:
    """Return the RIHS01 type description hash rosidl generated for ``topic_type`` (its .json)."""
    path = msg_file(topic_type).with_suffix('.json')
    hashes = json.loads(path.read_text())['type_hashes']
    full = '/'.join(_split(topic_type))
    return next(h['hash_string'] for h in hashes if h['type_name'] == full)


# ------------------------------------------------------------------------------- CDR
_DTYPES = {'bool': np.bool_, 'byte': np.uint8, 'char': np.uint8, 'int8': np.int8,
           'uint8': np.uint8, 'int16': np.int16, 'uint16': np.uint16, 'int32': np.int32,
           'uint32': np.uint32, 'int64': np.int64, 'uint64': np.uint64,
           'float32': np.float32, 'float64': np.float64}
_STORE = None


def typestore():
    """Return rosbags' Jazzy types plus moirl_msgs from their .msg files (for CDR only)."""
    global _STORE
    if _STORE is None:
        store = get_typestore(Stores.ROS2_JAZZY)
        types: dict[str, Any] = {}
        for path in sorted((share_dir('moirl_msgs') / 'msg').glob('*.msg')):
            types.update(get_types_from_msg(path.read_text(), f'moirl_msgs/msg/{path.stem}'))
        store.register(types)
        _STORE = store
    return _STORE


def _to_rosbags(store, message: Any, msgtype: str) -> Any:
    def value(node: Nodetype, arg: Any, item: Any) -> Any:
        if node == Nodetype.BASE:
            return str(item) if arg[0] == 'string' else item
        if node == Nodetype.NAME:
            return _to_rosbags(store, item, arg)
        (sub, subarg), _ = arg
        if sub == Nodetype.BASE and subarg[0] != 'string':
            return np.array(list(item), dtype=_DTYPES[subarg[0]])
        return [value(sub, subarg, x) for x in item]

    fields = store.fielddefs[msgtype][1]
    return store.types[msgtype](**{name: value(node, arg, getattr(message, name.rstrip('_')))
                                   for name, (node, arg) in fields})


def wire_cdr(message: Any) -> bytes:
    """Return the CDR bytes a DDS subscription receives for an rclpy message.

    So also what ``ros2 bag record`` receives.

    rmw_fastrtps' serialisation (``serialize_message``, padding as it leaves it), cut to the CDR
    length: serialize_message reports its size *estimate*, the wire carries the message only.
    """
    raw = serialize_message(message)
    cls = type(message)
    msgtype = f'{cls.__module__.split(".")[0]}/msg/{cls.__name__}'
    store = typestore()
    size = len(store.serialize_cdr(_to_rosbags(store, message, msgtype), msgtype))
    size += -size % 4
    return raw[:size] + bytes(max(0, size - len(raw)))


# ------------------------------------------------------------------------------- MCAP
def _u16(v: int) -> bytes:
    return struct.pack('<H', v)


def _u32(v: int) -> bytes:
    return struct.pack('<I', v)


def _u64(v: int) -> bytes:
    return struct.pack('<Q', v)


def _str(text: str | bytes) -> bytes:
    data = text.encode() if isinstance(text, str) else text
    return _u32(len(data)) + data


def _map(mapping: dict[str, str]) -> bytes:
    body = b''.join(_str(k) + _str(v) for k, v in mapping.items())
    return _u32(len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return bytes([op]) + _u64(len(body)) + body


class McapStorage:
    """rosbag2_storage_mcap's MCAPStorage over libmcap's McapWriter (default 'none' preset)."""

    identifier = 'mcap'

    def __init__(self, path: Path, *, chunk_size: int = MCAP_DEFAULT_CHUNK_SIZE) -> None:
        self.path = path
        self.chunk_size = chunk_size
        self._file = path.open('xb')
        self._file.write(MCAP_MAGIC)
        self._file.write(_record(0x01, _str(MCAP_PROFILE) + _str(MCAP_LIBRARY)))
        self._schemas: list[tuple[int, str, str, bytes]] = []
        self._schema_ids: dict[str, int] = {}
        self._channels: list[tuple[int, int, str, str, dict[str, str]]] = []
        self._channel_ids: dict[str, int] = {}
        self._written_schemas: set[int] = set()
        self._channel_counts: dict[int, int] = {}
        self._chunk = bytearray()
        self._chunk_range = [MAX_NS, 0]
        self._message_index: dict[int, list[tuple[int, int]]] = {}
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._time_range = [0, 0]
        self._message_count = 0

    def update_metadata(self, serialized: str) -> None:
        """MCAPStorage::update_metadata: a Metadata record 'rosbag2' (closes an open chunk)."""
        self._write_chunk()
        offset = self._file.tell()
        body = _str('rosbag2') + _map({'serialized_metadata': serialized})
        self._file.write(_record(0x0C, body))
        self._metadata_indexes.append(_record(0x0D, _u64(offset) + _u64(9 + len(body))
                                              + _str('rosbag2')))

    def create_topic(self, name: str, msgtype: str, encoding: str, text: str, qos: str,
                     hash_: str) -> None:
        if msgtype not in self._schema_ids:  # one schema per type
            self._schema_ids[msgtype] = len(self._schemas) + 1
            self._schemas.append((len(self._schemas) + 1, msgtype, encoding, text.encode()))
        cid = len(self._channels) + 1
        self._channel_ids[name] = cid
        self._channels.append((cid, self._schema_ids[msgtype], name, 'cdr',
                               {'offered_qos_profiles': qos, 'topic_type_hash': hash_}))

    def write(self, batch: Sequence[tuple[str, bytes, int, int]]) -> None:
        for topic, data, recv_ns, send_ns in batch:
            self._write_message(self._channel_ids[topic], data, recv_ns, send_ns)

    def _schema_record(self, sid: int) -> bytes:
        _, name, encoding, data = self._schemas[sid - 1]
        return _record(0x03, _u16(sid) + _str(name) + _str(encoding) + _str(data))

    def _channel_record(self, cid: int) -> bytes:
        _, sid, topic, encoding, metadata = self._channels[cid - 1]
        return _record(0x04, _u16(cid) + _u16(sid) + _str(topic) + _str(encoding)
                       + _map(metadata))

    def _write_message(self, cid: int, data: bytes, log_ns: int, publish_ns: int) -> None:
        if cid not in self._channel_counts:  # first message: its schema and channel first
            sid = self._channels[cid - 1][1]
            if sid not in self._written_schemas:
                self._chunk += self._schema_record(sid)
                self._written_schemas.add(sid)
            self._chunk += self._channel_record(cid)
            self._channel_counts[cid] = 0
        offset = len(self._chunk)
        # sequence 0, log time = receive time, publish time = the publisher's send time
        self._chunk += _record(0x05, _u16(cid) + _u32(0) + _u64(log_ns) + _u64(publish_ns)
                               + data)
        if self._message_count == 0:
            self._time_range = [log_ns, log_ns]
        self._time_range = [min(self._time_range[0], log_ns), max(self._time_range[1], log_ns)]
        self._message_count += 1
        self._channel_counts[cid] += 1
        self._message_index.setdefault(cid, []).append((log_ns, offset))
        self._chunk_range = [min(self._chunk_range[0], log_ns), max(self._chunk_range[1], log_ns)]
        if len(self._chunk) >= self.chunk_size:
            self._write_chunk()

    def _write_chunk(self) -> None:
        if not self._chunk:
            return
        out = self._file
        start, end = self._chunk_range
        chunk_start = out.tell()
        size = len(self._chunk)
        out.write(_record(0x06, _u64(start) + _u64(end) + _u64(size) + _u32(0)  # noChunkCRC
                          + _str('') + _u64(size) + bytes(self._chunk)))
        chunk_length = out.tell() - chunk_start
        index_start = out.tell()
        offsets = b''
        for cid in sorted(self._message_index):
            entries = self._message_index[cid]
            if entries:
                offsets += _u16(cid) + _u64(out.tell())
                body = b''.join(_u64(t) + _u64(o) for t, o in entries)
                out.write(_record(0x07, _u16(cid) + _u32(len(body)) + body))
                entries.clear()
        self._chunk_indexes.append(_record(
            0x08, _u64(0 if start == MAX_NS else start) + _u64(end) + _u64(chunk_start)
            + _u64(chunk_length) + _u32(len(offsets)) + offsets
            + _u64(out.tell() - index_start) + _str('') + _u64(size) + _u64(size)))
        self._chunk = bytearray()
        self._chunk_range = [MAX_NS, 0]

    def close(self) -> None:
        """McapWriter::close: last chunk, DataEnd, summary, summary offsets, footer, magic."""
        self._write_chunk()
        out = self._file
        out.write(_record(0x0F, _u32(0)))  # no data section CRC (enableDataCRC is off)
        summary_start = out.tell()
        summary = bytearray()
        groups = []

        def group(op: int, records: Iterable[bytes]) -> None:
            start = summary_start + len(summary)
            for rec in records:
                summary.extend(rec)
            if summary_start + len(summary) > start:
                groups.append((op, start, summary_start + len(summary) - start))

        group(0x03, [self._schema_record(sid) for sid, *_ in self._schemas])
        group(0x04, [self._channel_record(cid) for cid, *_ in self._channels])
        counts = b''.join(_u16(c) + _u64(n) for c, n in sorted(self._channel_counts.items()))
        group(0x0B, [_record(0x0B, _u64(self._message_count) + _u16(len(self._schemas))
                             + _u32(len(self._channels)) + _u32(0)
                             + _u32(len(self._metadata_indexes))
                             + _u32(len(self._chunk_indexes)) + _u64(self._time_range[0])
                             + _u64(self._time_range[1]) + _u32(len(counts)) + counts)])
        group(0x08, self._chunk_indexes)
        group(0x0D, self._metadata_indexes)
        summary_offset_start = summary_start + len(summary)
        for op, start, length in groups:
            summary.extend(_record(0x0E, bytes([op]) + _u64(start) + _u64(length)))
        footer = bytes([0x02]) + _u64(20) + _u64(summary_start) + _u64(summary_offset_start)
        crc = zlib.crc32(bytes(summary) + footer)
        out.write(bytes(summary) + footer + _u32(crc) + MCAP_MAGIC)
        out.close()


# ------------------------------------------------------------------------------- sqlite3
class SqliteStorage:
    """rosbag2_storage_sqlite3's SqliteStorage (schema version 4, write-optimised pragmas)."""

    identifier = 'sqlite3'

    def __init__(self, path: Path) -> None:
        if path.exists():
            raise FileExistsError(path)
        self.path = path
        self._db = sqlite3.connect(path, isolation_level=None)  # autocommit, as sqlite3_exec
        for name, statement in SQLITE_WRITE_PRAGMAS:
            self._db.execute(statement).fetchall()
            self._db.execute(f'PRAGMA {name};').fetchall()
        for statement in SQLITE_CREATE:
            self._db.execute(statement)
        self._db.execute('INSERT INTO schema (schema_version, ros_distro) VALUES (?, ?)',
                         (SQLITE_SCHEMA_VERSION, ROS_DISTRO))
        self._topic_ids: dict[str, int] = {}
        self._definitions: set[str] = set()

    def update_metadata(self, serialized: str) -> None:
        self._db.execute('INSERT INTO metadata (metadata_version, metadata) VALUES (?, ?)',
                         (METADATA_VERSION, serialized))

    def create_topic(self, name: str, msgtype: str, encoding: str, text: str, qos: str,
                     hash_: str) -> None:
        cur = self._db.execute(
            'INSERT INTO topics(name, type, serialization_format, offered_qos_profiles, '
            'type_description_hash) VALUES (?, ?, ?, ?, ?)', (name, msgtype, 'cdr', qos, hash_))
        self._topic_ids[name] = cur.lastrowid
        if msgtype not in self._definitions:
            self._db.execute(
                'INSERT INTO message_definitions (topic_type, encoding, '
                'encoded_message_definition, type_description_hash) VALUES (?, ?, ?, ?)',
                (msgtype, encoding, text, hash_))
            self._definitions.add(msgtype)

    def write(self, batch: Sequence[tuple[str, bytes, int, int]]) -> None:
        """SqliteStorage::write_messages: one transaction per batch."""
        self._db.execute('BEGIN TRANSACTION;')
        self._db.executemany('INSERT INTO messages (timestamp, topic_id, data) VALUES (?, ?, ?);',
                             [(recv, self._topic_ids[topic], data)
                              for topic, data, recv, _ in batch])
        self._db.execute('COMMIT;')

    def close(self) -> None:
        self._db.close()


# ------------------------------------------------------------------------------- recorder
@dataclasses.dataclass
class _Topic:
    name: str
    msgtype: str
    qos: tuple[OfferedQos, ...]
    type_hash: str
    count: int = 0


class Ros2BagRecord:
    """``ros2 bag record -s STORAGE -o PATH [--custom-data K=V ...]``, fed by hand.

    Use as a context manager: ``add_topic`` as the recorder discovers topics, ``write`` per
    received message (receive time, bytes as received), and the exit closes the bag as Ctrl-C
    does (storage metadata, storage file summary, metadata.yaml).

    Args:
        path: bag directory to create (must not exist).
        storage: 'mcap' (Jazzy's default) or 'sqlite3'.
        custom_data: ``--custom-data`` key/values, in metadata.yaml and the storage metadata.
        chunk_size: MCAP chunk size (storage config ``chunkSize``; default libmcap's 768 KiB).
        cache_batch: messages per storage write (the recorder's message cache flushes).
        topic_order: order of topics_with_message_count (rosbag2 iterates an unordered_map;
            default: reverse order of discovery).
    """

    def __init__(self, path: str | os.PathLike, *, storage: str = 'mcap',
                 custom_data: dict[str, str] | None = None,
                 chunk_size: int = MCAP_DEFAULT_CHUNK_SIZE, cache_batch: int = 100,
                 topic_order: Sequence[str] | None = None) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True)  # SequentialWriter::open refuses an existing directory
        self.file_name = f'{self.path.name}_0{_SUFFIXES[storage]}'
        file = self.path / self.file_name
        self.storage = (McapStorage(file, chunk_size=chunk_size) if storage == 'mcap'
                        else SqliteStorage(file))
        self.custom_data = dict(custom_data or {})
        self.topics: dict[str, _Topic] = {}
        self.topic_order = topic_order
        self._batch: list[tuple[str, bytes, int, int]] = []
        self._cache_batch = cache_batch
        self._range: list[int] | None = None
        self.storage.update_metadata(yaml_cpp_dump(self.metadata()))  # SequentialWriter::open

    def add_topic(self, name: str, msgtype: str, *, qos: Sequence[OfferedQos] = (OfferedQos(),),
                  definition: tuple[str, str] | None = None, hash_: str | None = None) -> None:
        """Subscribe to a topic: its definition from the ament index unless given.

        Args:
            definition: (encoding, text) to store instead, e.g. ``ABSENT`` (what rosbag2 writes
                for a type whose .msg it cannot find).
            hash_: its type_description_hash (default: rosidl's, from the type's .json).
        """
        if definition is None:
            try:
                definition = full_text(msgtype)
            except DefinitionNotFoundError:
                definition = ABSENT
        if hash_ is None:
            hash_ = type_hash(msgtype)
        qos_text = yaml_cpp_dump([q.node() for q in qos])  # serialize_rclcpp_qos_vector(v9)
        self.storage.create_topic(name, msgtype, definition[0], definition[1], qos_text, hash_)
        self.topics[name] = _Topic(name, msgtype, tuple(qos), hash_)

    def write(self, topic: str, data: bytes, recv_ns: int, send_ns: int | None = None) -> None:
        """Write a message as received: its bytes and the recorder's receive time (ns)."""
        self.topics[topic].count += 1
        recv_ns = int(recv_ns)
        self._range = [recv_ns, recv_ns] if self._range is None else [
            min(self._range[0], recv_ns), max(self._range[1], recv_ns)]
        self._batch.append((topic, bytes(data), recv_ns,
                            recv_ns if send_ns is None else int(send_ns)))
        if len(self._batch) >= self._cache_batch:
            self._flush()

    def _flush(self) -> None:
        if self._batch:
            self.storage.write(self._batch)
            self._batch = []

    def metadata(self) -> dict[str, Any]:
        """rosbag2_storage::BagMetadata as yaml.hpp convert<BagMetadata>::encode (v9) makes it."""
        start, end = self._range if self._range else (MAX_NS, MAX_NS)
        count = sum(t.count for t in self.topics.values())
        names = list(self.topic_order or reversed(list(self.topics)))
        topics = [{'topic_metadata': {'name': t.name, 'type': t.msgtype,
                                      'serialization_format': 'cdr',
                                      'offered_qos_profiles': [q.node() for q in t.qos],
                                      'type_description_hash': t.type_hash},
                   'message_count': t.count}
                  for t in (self.topics[n] for n in names)]
        return {'version': METADATA_VERSION, 'storage_identifier': self.storage.identifier,
                'duration': {'nanoseconds': end - start},
                'starting_time': {'nanoseconds_since_epoch': start},
                'message_count': count, 'topics_with_message_count': topics,
                'compression_format': '', 'compression_mode': '',
                'relative_file_paths': [self.file_name],
                'files': [{'path': self.file_name,
                           'starting_time': {'nanoseconds_since_epoch': start},
                           'duration': {'nanoseconds': end - start}, 'message_count': count}],
                'custom_data': self.custom_data or None, 'ros_distro': ROS_DISTRO}

    def close(self) -> None:
        """SequentialWriter::close: flush, storage metadata, metadata.yaml, storage closed."""
        self._flush()
        metadata = self.metadata()
        self.storage.update_metadata(yaml_cpp_dump(metadata))
        (self.path / 'metadata.yaml').write_text(
            yaml_cpp_dump({'rosbag2_bagfile_information': metadata}))
        self.storage.close()

    def __enter__(self) -> Ros2BagRecord:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
