"""moirl_ros.bags on real rosbag2 files: round trips, metadata, bad bags, kill -9, timing."""

from __future__ import annotations

import json
import os
from pathlib import Path
import re
import shutil
import signal
import sqlite3
import statistics
import subprocess
import sys
import time

from moirl_msgs.msg import Demonstration
from moirl_ros import bag_commands, bags, cli
from moirl_ros.core.errors import (
    BagCorruptError,
    BagError,
    BagMessageTypeError,
    BagMetadataError,
    BagStorageError,
    BagTopicError,
)
from moirl_ros.msg_utils import message_to_dict
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import wait_for
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from support import bag_messages as m
import yaml

HERE = Path(__file__).resolve().parent
STREAM = 40  # joint states per demonstration in these tests


def write_demo_bag(path: Path, storage: str, n: int = 2) -> Path:
    with bags.DemonstrationBag(path, storage=storage) as bag:
        for k in range(n):
            assert bag.append(m.joint_stream(k, STREAM), serialize_message(m.demonstration(k)),
                              serialize_message(m.scene(k)),
                              timestamp_ns=m.demo_time(k, STREAM)) == k + 1
    return path


# ------------------------------------------------------------------------------- round trip
@pytest.mark.parametrize('storage', bags.STORAGES)
def test_demonstrations_round_trip_field_for_field(tmp_path, storage):
    path = write_demo_bag(tmp_path / 'demos', storage, n=3)
    got = bags.read_demonstrations(path)
    assert [bags.message_to_dict(d) for d in got] == \
        [message_to_dict(m.demonstration(k)) for k in range(3)]  # floats exact: == on floats
    with bags.open_bag(path) as reader:
        assert reader.notes == []
        order = [(msg.topic, msg.timestamp_ns) for msg in reader]
        assert [t for t, _ in order].count(bags.JOINT_STATES_TOPIC) == 3 * STREAM
        assert [s for _, s in order] == sorted(s for _, s in order)
        # Each group: its joint states, then Scene, then the Demonstration that closes it.
        assert [t for t, _ in order[STREAM:STREAM + 2]] == [bags.SCENE_TOPIC,
                                                            bags.DEMONSTRATION_TOPIC]
        for msg in reader.messages(topics=[bags.JOINT_STATES_TOPIC]):
            k, j = divmod((msg.timestamp_ns - m.T0_NS) // m.JS_PERIOD_NS, 2500)
            want = m.joint_state(k, j)
            # (Bytes are not compared: serialize_message leaves junk in CDR padding.)
            assert bags.message_to_dict(msg.message) == message_to_dict(want)
            assert message_to_dict(deserialize_message(msg.raw, JointState)) == \
                message_to_dict(want)
        scenes = list(reader.messages(topics=[bags.SCENE_TOPIC]))
        assert [bags.message_to_dict(s.message) for s in scenes] == \
            [message_to_dict(m.scene(k)) for k in range(3)]
        # The raw Demonstration bytes also decode with rclpy (what irl_node receives).
        demo_raw = next(iter(reader.messages(topics=[bags.DEMONSTRATION_TOPIC]))).raw
        assert message_to_dict(deserialize_message(demo_raw, Demonstration)) == \
            message_to_dict(m.demonstration(0))


def test_rosbags_message_objects_round_trip(tmp_path):
    store = bags.make_typestore()
    types = store.types
    status = types['moirl_msgs/msg/IrlStatus']
    fields = {'header': types['std_msgs/msg/Header'](types['builtin_interfaces/msg/Time'](1, 2),
                                                     'w'),
              'iteration': 3, 'step_accepted': True, 'alpha': 0.1, 'm1': 1 / 3, 'm2': 2e-308,
              'window_size': 4, 'demonstrations': 1, 'converged': False, 'message': 'é',
              'wall_time_s': 0.5}
    # IrlStatus may grow fields: fill any others with their type's zero.
    for name, _ in store.fielddefs['moirl_msgs/msg/IrlStatus'][1]:
        fields.setdefault(name, 0)
    msg = status(**fields)
    with bags.BagWriter(tmp_path / 'status', storage='sqlite3') as bag:
        bag.add_topic('/moirl/irl_status', 'moirl_msgs/msg/IrlStatus')
        bag.write_message('/moirl/irl_status', msg, 5)
    with bags.open_bag(tmp_path / 'status') as reader:
        (got,) = list(reader)
        assert got.timestamp_ns == 5
        assert bags.message_to_dict(got.message) == bags.message_to_dict(msg)


# ------------------------------------------------------------------------------- metadata
def _installed_hash(msgtype: str) -> str | None:
    """Return the RIHS01 hash rosidl generated for msgtype, if present.

    From its type description .json.
    """
    package, _, name = msgtype.split('/')
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        path = Path(prefix, 'share', package, 'msg', f'{name}.json')
        if path.is_file():
            doc = json.loads(path.read_text())
            return next(h['hash_string'] for h in doc['type_hashes'] if h['type_name'] == msgtype)
    return None


@pytest.mark.parametrize('storage', bags.STORAGES)
def test_metadata_is_rosbag2_version_9_with_type_descriptions(tmp_path, storage):
    path = write_demo_bag(tmp_path / 'demos', storage, n=1)
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == storage
    assert info['relative_file_paths'] == [f'demos.{"mcap" if storage == "mcap" else "db3"}']
    assert info['message_count'] == STREAM + 2
    assert info['custom_data'][bags.STATE_KEY] == bags.STATE_CLOSED
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == {bags.JOINT_STATES_TOPIC, bags.SCENE_TOPIC, bags.DEMONSTRATION_TOPIC}
    checked = 0
    for topic in topics.values():
        meta = topic['topic_metadata']
        assert meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'].startswith('RIHS01_')
        if (want := _installed_hash(meta['type'])) is not None:
            assert meta['type_description_hash'] == want, meta['type']  # what rosidl computes
            checked += 1
        (qos,) = meta['offered_qos_profiles']  # version 9: a list of mappings with names
        assert qos['reliability'] == 'reliable' and qos['history'] == 'keep_last'
    assert checked == 3
    assert topics[bags.DEMONSTRATION_TOPIC]['topic_metadata']['offered_qos_profiles'][0][
        'durability'] == 'transient_local'
    # The full definitions are in the storage: a reader with no types of its own decodes it.
    with AnyReader([path]) as reader:
        conn = next(c for c in reader.connections if c.topic == bags.DEMONSTRATION_TOPIC)
        assert 'MSG: moirl_msgs/Scene' in conn.msgdef.data
        (_, _, raw), = list(reader.messages(connections=[conn]))
        assert reader.deserialize(raw, conn.msgtype).id == 'demo-0000'


# ------------------------------------------------------------------------------- bad bags
def _closed_bag(tmp_path: Path, storage: str) -> Path:
    return write_demo_bag(tmp_path / f'bad_{storage}', storage, n=2)


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])


def truncated_mcap(tmp_path):
    path = _closed_bag(tmp_path, 'mcap')
    _truncate(path / f'{path.name}.mcap')
    return path


def truncated_sqlite3(tmp_path):
    path = _closed_bag(tmp_path, 'sqlite3')
    _truncate(path / f'{path.name}.db3')
    return path


def missing_metadata(tmp_path):
    path = _closed_bag(tmp_path, 'mcap')
    (path / 'metadata.yaml').unlink()
    return path


def corrupt_metadata(tmp_path):
    path = _closed_bag(tmp_path, 'mcap')
    (path / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9, [oops\n')
    return path


def metadata_without_topics(tmp_path):
    path = _closed_bag(tmp_path, 'mcap')
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())
    del meta['rosbag2_bagfile_information']['topics_with_message_count']
    (path / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    return path


def unknown_storage(tmp_path):
    path = _closed_bag(tmp_path, 'sqlite3')
    text = (path / 'metadata.yaml').read_text()
    (path / 'metadata.yaml').write_text(text.replace('storage_identifier: sqlite3',
                                                     'storage_identifier: rosbag_v2'))
    return path


def empty_demonstration_topic(tmp_path):
    path = tmp_path / 'empty'
    with bags.DemonstrationBag(path, storage='mcap') as bag:
        bag.write_joint_state(serialize_message(m.joint_state(0, 0)), m.joint_state_time(0, 0))
    return path


def no_demonstration_topic(tmp_path):
    path = tmp_path / 'none'
    with bags.BagWriter(path) as bag:
        bag.add_topic('/joint_states', bags.JOINT_STATE_TYPE)
    return path


def wrong_demonstration_type(tmp_path):
    path = tmp_path / 'wrong'
    with bags.BagWriter(path, storage='sqlite3') as bag:
        bag.add_topic(bags.DEMONSTRATION_TOPIC, 'std_msgs/msg/String')
        bag.write(bags.DEMONSTRATION_TOPIC, serialize_message(String(data='demo')), 1)
    return path


BAD_BAGS = [
    # (maker, error, the problem as the error line says it, `bag info` fails too)
    (truncated_mcap, BagCorruptError, 'truncated MCAP file', True),
    (truncated_sqlite3, BagCorruptError, 'truncated sqlite3 database', True),
    (missing_metadata, BagMetadataError, 'no metadata.yaml', True),
    (corrupt_metadata, BagMetadataError, 'corrupt metadata (not YAML)', True),
    (metadata_without_topics, BagMetadataError, "key 'topics_with_message_count' missing", True),
    (unknown_storage, BagStorageError, "unknown storage 'rosbag_v2'", True),
    (empty_demonstration_topic, BagTopicError, 'topic /moirl/demonstration holds no messages',
     False),
    (no_demonstration_topic, BagTopicError, 'no topic /moirl/demonstration in the bag', False),
    (wrong_demonstration_type, BagMessageTypeError,
     'topic /moirl/demonstration carries std_msgs/msg/String, expected '
     'moirl_msgs/msg/Demonstration', False),
]


@pytest.mark.parametrize('maker, error, problem, info_fails', BAD_BAGS,
                         ids=[b[0].__name__ for b in BAD_BAGS])
def test_bad_bag_gives_one_clear_error_line(tmp_path, capsys, maker, error, problem,
                                            info_fails):
    path = maker(tmp_path)
    with pytest.raises(error) as caught:
        bags.read_demonstrations(path)
    text = str(caught.value)
    assert '\n' not in text
    assert text.startswith(str(path)), text  # names the bag (or its file inside it)
    assert problem in text, text
    assert isinstance(caught.value, BagError)
    # The command line prints that one line (cli.py prints MoirlErrors the same way).
    assert cli.main(['bag', 'info', str(path)]) == (2 if info_fails else 0)
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ([f'moirl bag: error: {text}'] if info_fails else [])


def test_overwritten_mcap_bytes_give_a_bag_error_or_the_demonstrations(tmp_path):
    """Bytes overwritten anywhere (a disk fault, a bad copy) give a bag error or still read.

    rosbags' MCAP parsing raises whatever it meets (OverflowError, UnicodeDecodeError, ...);
    each becomes a BagError that names the bag, or the bag still reads.
    """
    path = _closed_bag(tmp_path, 'mcap')
    storage = path / f'{path.name}.mcap'
    pristine = storage.read_bytes()
    rng = np.random.default_rng(0)
    outcomes = []
    for _ in range(40):
        data = bytearray(pristine)
        start, n = int(rng.integers(len(data))), int(rng.choice([1, 8, 200]))
        data[start:start + n] = rng.integers(0, 256, size=len(data[start:start + n]),
                                             dtype=np.uint8).tobytes()
        storage.write_bytes(bytes(data))
        try:
            outcomes.append(len(bags.read_demonstrations(path)))
        except BagError as exc:
            assert str(exc).startswith(str(path)) and '\n' not in str(exc), exc
            outcomes.append(type(exc).__name__)
    assert 'BagCorruptError' in outcomes, outcomes


def test_foreign_type_in_sqlite3_bag_is_skipped_and_named_on_replay(tmp_path, capsys):
    """A bag rosbags writes (sqlite3) with a topic of a type nobody here has installed."""
    store = get_typestore(Stores.ROS2_JAZZY)
    widget = 'foreign_pkg/msg/Widget'
    store.register({
        **get_types_from_msg('string label\nfloat64[] sizes\nstd_msgs/Header header', widget),
        **{t: d for t, d in bags.make_typestore().fielddefs.items() if t.startswith('moirl_')}})
    path = tmp_path / 'foreign'
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        demo = writer.add_connection(bags.DEMONSTRATION_TOPIC, bags.DEMONSTRATION_TYPE,
                                     typestore=store)
        widgets = writer.add_connection('/widgets', widget, typestore=store)
        header = store.types['std_msgs/msg/Header'](store.types['builtin_interfaces/msg/Time'](
            0, 0), '')
        for i in range(5):
            msg = store.types[widget](f'w{i}', np.array([i / 3.0]), header)
            writer.write(widgets, 1_000 + i * 1_000_000, store.serialize_cdr(msg, widget))
        writer.write(demo, 10_000_000, serialize_message(m.demonstration(0)))
    info = bags.bag_info(path)
    assert {(t.name, t.msgtype, t.count) for t in info.topics} == {
        ('/widgets', widget, 5), (bags.DEMONSTRATION_TOPIC, bags.DEMONSTRATION_TYPE, 1)}
    assert info.demonstrations == 1
    with bags.open_bag(path) as reader:  # its definition is in the bag: it decodes here
        sizes = [list(x.message.sizes) for x in reader.messages(topics=['/widgets'])]
        assert sizes == [[i / 3.0] for i in range(5)]
    assert bag_commands.message_class(widget) is None
    assert cli.main(['replay', str(path), '--rate', '100', '--progress', '0']) == 0
    out = capsys.readouterr()
    assert 'skipping /widgets (foreign_pkg/msg/Widget, 5 messages)' in out.err
    assert 'sent 1/1 messages' in out.out
    for option, value, error in (('--clock', '0', 'must be > 0, got 0'),
                                 ('--rate', 'inf', 'must be a finite number, got inf'),
                                 ('--start', '-1', 'must be >= 0, got -1'),
                                 ('--subscribers', '0', 'must be >= 1, got 0'),
                                 ('--progress', 'x', "'x' is not a number")):
        with pytest.raises(SystemExit) as exit_:
            cli.main(['replay', str(path), option, value])
        assert exit_.value.code == 2
        assert f'argument {option}: {error}' in capsys.readouterr().err
    assert cli.main(['replay', str(path), '--start', '100']) == 2
    assert '--start 100 s is past the end of the bag (0.010 s long)' in capsys.readouterr().err


# ------------------------------------------------------------------------------- bags of ros2
ROS2_QOS = ('- history: keep_last\n  depth: 10\n  reliability: reliable\n  durability: volatile\n'
            '  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n'
            '    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n'
            '  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n'
            '  avoid_ros_namespace_conventions: false')


def ros2_metadata(path: Path, *, version: int, storage: str, file: str, count: int,
                  start: int, duration: int, hash_: str) -> None:
    """metadata.yaml as `ros2 bag record` writes it (Jazzy: version 9; Humble: 5)."""
    qos = ('\n' + '\n'.join(' ' * 12 + line for line in ROS2_QOS.splitlines())
           if version >= 9 else ' "' + ROS2_QOS.replace('\n', '\\n') + '"')
    extra = (f'        type_description_hash: {hash_}\n' if version >= 7 else '')
    (path / 'metadata.yaml').write_text(f"""rosbag2_bagfile_information:
  version: {version}
  storage_identifier: {storage}
  duration:
    nanoseconds: {duration}
  starting_time:
    nanoseconds_since_epoch: {start}
  message_count: {count}
  topics_with_message_count:
    - topic_metadata:
        name: /joint_states
        type: sensor_msgs/msg/JointState
        serialization_format: cdr
        offered_qos_profiles:{qos}
{extra}      message_count: {count}
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - {file}
  files:
    - path: {file}
      starting_time:
        nanoseconds_since_epoch: {start}
      duration:
        nanoseconds: {duration}
      message_count: {count}
  custom_data: ~
  ros_distro: {"jazzy" if version >= 9 else "humble"}
""")


@pytest.mark.parametrize('flavour', ['jazzy_sqlite3', 'humble_sqlite3', 'jazzy_mcap'])
def test_reads_bags_shaped_like_ros2_bag_record(tmp_path, flavour):
    """rosbag2's own layout: `<name>_0.<ext>`, its sqlite3 schema, its metadata.yaml."""
    path = tmp_path / 'rosbag2_2026_12_14-03_00_00'
    path.mkdir()
    stream = m.joint_stream(0, 25)
    store = bags.make_typestore()
    hash_ = store.hash_rihs01(bags.JOINT_STATE_TYPE)
    start, duration = stream[0][0], stream[-1][0] - stream[0][0]
    if flavour == 'jazzy_mcap':
        with bags.BagWriter(tmp_path / 'src') as bag:  # rosbags' MCAP, as rosbag2's plugin
            bag.add_topic('/joint_states', bags.JOINT_STATE_TYPE,
                          qos=parse_qos(yaml.safe_load(ROS2_QOS)))
            for stamp, raw in stream:
                bag.write('/joint_states', raw, stamp)
        file = f'{path.name}_0.mcap'
        shutil.move(tmp_path / 'src' / 'src.mcap', path / file)
        ros2_metadata(path, version=9, storage='mcap', file=file, count=len(stream),
                      start=start, duration=duration, hash_=hash_)
    else:
        jazzy = flavour == 'jazzy_sqlite3'
        file = f'{path.name}_0.db3'
        db = sqlite3.connect(path / file)
        # rosbag2_storage_sqlite3's schema (Jazzy: version 4; Humble: 3, no definitions).
        db.executescript(
            'CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);'
            'CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, '
            'metadata TEXT NOT NULL);'
            'CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,'
            ' serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL'
            + (', type_description_hash TEXT NOT NULL);' if jazzy else ');')
            + ('CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT '
               'NULL, encoding TEXT NOT NULL, encoded_message_definition TEXT NOT NULL, '
               'type_description_hash TEXT NOT NULL);' if jazzy else '')
            + 'CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, '
            'timestamp INTEGER NOT NULL, data BLOB NOT NULL);'
            'CREATE INDEX timestamp_idx ON messages (timestamp ASC);')
        db.execute('INSERT INTO schema VALUES(?, ?)', (4 if jazzy else 3,
                                                       'jazzy' if jazzy else 'humble'))
        if jazzy:
            db.execute('INSERT INTO topics VALUES(1, ?, ?, ?, ?, ?)',
                       ('/joint_states', bags.JOINT_STATE_TYPE, 'cdr', ROS2_QOS, hash_))
            db.execute('INSERT INTO message_definitions VALUES(1, ?, ?, ?, ?)',
                       (bags.JOINT_STATE_TYPE, 'ros2msg',
                        store.generate_msgdef(bags.JOINT_STATE_TYPE, ros_version=2)[0], hash_))
        else:
            db.execute('INSERT INTO topics VALUES(1, ?, ?, ?, ?)',
                       ('/joint_states', bags.JOINT_STATE_TYPE, 'cdr', ROS2_QOS))
        db.executemany('INSERT INTO messages(topic_id, timestamp, data) VALUES(1, ?, ?)', stream)
        db.commit()
        db.close()
        ros2_metadata(path, version=9 if jazzy else 5, storage='sqlite3', file=file,
                      count=len(stream), start=start, duration=duration, hash_=hash_)
    info = bags.bag_info(path)
    assert [(t.name, t.count, t.undecodable) for t in info.topics] == \
        [('/joint_states', 25, '')]
    assert info.topics[0].qos[0].depth == 10
    assert info.ros_distro == ('humble' if flavour == 'humble_sqlite3' else 'jazzy')
    with bags.open_bag(path) as reader:
        got = [(msg.timestamp_ns, bags.message_to_dict(msg.message)) for msg in reader]
    assert got == [(m.joint_state_time(0, j), message_to_dict(m.joint_state(0, j)))
                   for j in range(25)]


# ------------------------------------------------------------------------------- kill -9
@pytest.mark.parametrize('storage', bags.STORAGES)
def test_kill_9_mid_demonstration_keeps_earlier_ones_and_says_what_was_cut(tmp_path, storage):
    path = tmp_path / 'killed'
    log = tmp_path / 'victim.log'
    with log.open('w') as out:
        victim = subprocess.Popen([sys.executable, str(HERE / 'support' / 'bag_writer_victim.py'),
                                   str(path), storage, '3'], stdout=out, stderr=subprocess.STDOUT)
    try:
        def streaming() -> bool:
            assert victim.poll() is None, log.read_text()
            return 'STREAMING' in log.read_text()

        wait_for(streaming, timeout=30, what='the victim to stream its 4th demonstration')
        time.sleep(0.05)  # let it get further into the stream, wherever the kill lands
    finally:
        victim.send_signal(signal.SIGKILL)
        victim.wait()
    assert victim.returncode == -signal.SIGKILL
    assert 'COMMITTED 3' in log.read_text()

    with pytest.warns(bags.BagRecoveredWarning) as warned:
        demos = bags.read_demonstrations(path)
    assert [bags.message_to_dict(d) for d in demos] == \
        [message_to_dict(m.demonstration(k)) for k in range(3)]
    notes = [str(w.message) for w in warned]
    info = bags.bag_info(path)
    assert list(info.notes) == notes
    text = '\n'.join(notes)
    assert f'{path}: bag was not closed by its writer' in text
    assert "3 complete demonstrations, the last 'demo-0002'" in text
    cut = re.search(r'cut: an unfinished demonstration \((\d+) messages after', text)
    assert cut and int(cut.group(1)) >= 200, text  # the victim checkpointed 200 of them
    assert info.demonstrations == 3
    counts = {t.name: t.count for t in info.topics}
    assert counts[bags.JOINT_STATES_TOPIC] == 3 * 120 + int(cut.group(1))
    with pytest.warns(bags.BagRecoveredWarning) as reopened:
        reader = bags.open_bag(path)
    assert [str(w.message) for w in reopened] == notes  # every open says the same
    with reader:  # the unfinished one's joint states are intact too
        stream = list(reader.messages(topics=[bags.JOINT_STATES_TOPIC]))[3 * 120:]
        assert [bags.message_to_dict(x.message) for x in stream[:5]] == \
            [message_to_dict(m.joint_state(3, j)) for j in range(5)]
    # `moirl bag info` prints the notes.
    assert all(n in info.format() for n in notes)
    if storage == 'mcap':  # the bare storage file (no metadata.yaml) recovers the same way
        with pytest.warns(bags.BagRecoveredWarning) as bare:
            reader = bags.open_bag(path / 'killed.mcap')
        bare_text = '\n'.join(str(w.message) for w in bare)
        assert 'not closed by its writer' in bare_text
        assert 'cut: an unfinished demonstration' in bare_text
        with reader:
            assert reader.topics[bags.DEMONSTRATION_TOPIC].count == 3
            assert reader.message_count == sum(counts.values())


# ------------------------------------------------------------------------------- replay timing
def test_replay_schedule_keeps_recorded_spacing_scaled_by_rate():
    stamps = [1_000_000_000 + i * 20_000_000 for i in range(51)]  # 50 Hz for 1 s
    for rate in (1.0, 10.0):
        schedule = bags.replay_schedule(stamps, rate=rate)
        assert [i for i, _ in schedule] == list(range(51))
        spacing = np.diff([t for _, t in schedule])
        assert np.allclose(spacing, 0.02 / rate, rtol=0.05)
        assert schedule[0][1] == 0.0
    late = bags.replay_schedule(stamps, rate=2.0, start_s=0.5)
    assert late[0] == (25, 0.0) and late[-1] == (50, 0.25)
    with pytest.raises(ValueError, match='rate'):
        bags.replay_schedule(stamps, rate=0.0)
    with pytest.raises(ValueError, match='start'):
        bags.replay_schedule(stamps, start_s=-1.0)


@pytest.mark.parametrize('rate, every', [(1.0, 5), (10.0, 25)])
def test_replay_sends_at_recorded_times_scaled_by_rate(tmp_path, rate, every):
    """The replay loop in real time with a plain sink (the DDS version: test_bag_replay.py).

    51 joint states, 20 ms apart at rate 1 and 100 ms apart at rate 10: 20 and 10 ms of wall
    time between sends (the bench measures 0.4 ms spacing under load).
    """
    path = tmp_path / 'stream'
    stream = m.joint_stream(0, every * 50 + 1)[::every]
    with bags.BagWriter(path) as bag:
        bag.add_topic('/joint_states', bags.JOINT_STATE_TYPE)
        for stamp, raw in stream:
            bag.write('/joint_states', raw, stamp)
    sent: list[tuple[float, int]] = []
    progress: list[bags.ReplayProgress] = []
    with bags.open_bag(path) as reader:
        stats = bags.replay(reader, lambda msg: sent.append((time.monotonic(), msg.timestamp_ns)),
                            rate=rate, progress=progress.append, progress_interval_s=0.05)
    assert stats.sent == stats.expected == len(stream) and not stats.interrupted
    assert progress[-1].sent == len(stream)
    want = every * m.JS_PERIOD_NS / 1e9 / rate
    recorded = (np.array([s for _, s in sent]) - sent[0][1]) / 1e9 / rate
    measured = np.array([t for t, _ in sent]) - sent[0][0]
    assert statistics.median(np.diff(measured)) == pytest.approx(want, rel=0.05)
    assert np.polyfit(recorded, measured, 1)[0] == pytest.approx(1.0, rel=0.05)
    assert measured[-1] == pytest.approx(recorded[-1], rel=0.05)


def test_replay_publishes_the_bag_time_at_its_period(tmp_path):
    """publish_time (moirl replay --clock) publishes the bag time at its period.

    The bag time from the first message on, every period of wall time, i.e. period x rate of
    bag time, and none after the last message.
    """
    path = tmp_path / 'stream'
    stream = m.joint_stream(0, 25 * 20 + 1)[::25]          # 21 states over 2 s of bag time
    with bags.BagWriter(path) as bag:
        bag.add_topic('/joint_states', bags.JOINT_STATE_TYPE)
        for stamp, raw in stream:
            bag.write('/joint_states', raw, stamp)
    times: list[int] = []
    with bags.open_bag(path) as reader:
        stats = bags.replay(reader, lambda msg: None, rate=10.0, publish_time=times.append,
                            time_period_s=0.005)
        with pytest.raises(ValueError, match='time period must be a positive number'):
            bags.replay(reader, lambda msg: None, publish_time=times.append, time_period_s=0)
    assert stats.sent == len(stream)
    bag_s = (np.array(times) - stream[0][0]) / 1e9
    # Bounds of one period (0.05 s of bag time, 5 ms of wall time): a busy machine delays a
    # tick by a few ms of wall time, tens of ms of bag time at rate 10.
    assert 0 <= bag_s[0] < 0.05 and np.all(np.diff(bag_s) > 0)
    assert statistics.median(np.diff(bag_s)) == pytest.approx(0.05, rel=0.2)
    assert bag_s[-1] <= (stream[-1][0] - stream[0][0]) / 1e9 + 0.05  # the last message's
    assert len(times) == pytest.approx(2.0 / 0.05, rel=0.2)


def _joint_state_bag(path: Path, n: int, every: int) -> list[tuple[int, bytes]]:
    stream = m.joint_stream(0, every * (n - 1) + 1)[::every]
    with bags.BagWriter(path) as bag:
        bag.add_topic('/joint_states', bags.JOINT_STATE_TYPE)
        for stamp, raw in stream:
            bag.write('/joint_states', raw, stamp)
    return stream


def test_replay_interrupted_by_ctrl_c_returns_its_counts_so_far(tmp_path):
    path = tmp_path / 'stream'
    _joint_state_bag(path, 20, 5)
    sent = []

    def publish(msg):
        if len(sent) == 7:
            raise KeyboardInterrupt      # Ctrl-C while publishing the 8th
        sent.append(msg)
    with bags.open_bag(path) as reader:
        stats = bags.replay(reader, publish, rate=100.0)
    assert stats.interrupted and stats.sent == 7 and stats.expected == 20 and stats.loops == 1


@pytest.mark.parametrize('inherit_ignored', [False, True], ids=['terminal', 'background-job'])
def test_moirl_replay_clock_stops_on_sigint_with_its_counts(tmp_path, inherit_ignored):
    """SIGINT mid-replay, with --clock: exit 0, the messages sent so far, no traceback.

    'background-job': started with SIGINT ignored, as `cmd &` in a script starts it (Python
    then raises no KeyboardInterrupt; rclpy's handler shuts the context down under a publish).
    """
    path = tmp_path / 'stream'
    stream = _joint_state_bag(path, 200, 5)                   # 200 states over 4 s
    log = tmp_path / 'replay.log'
    with open(log, 'w') as out:
        proc = subprocess.Popen(
            [sys.executable, '-m', 'moirl_ros.cli', 'replay', str(path), '--clock',
             '--progress', '0.1'], stdout=out, stderr=subprocess.STDOUT,
            preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
            if inherit_ignored else None)
        try:
            wait_for(lambda: proc.poll() is None and re.search(
                r'moirl replay: [1-9]\d*/200 messages', log.read_text()),
                timeout=30, what='the replay to send')
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=15)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    text = log.read_text()
    assert proc.returncode == 0, text
    assert 'Traceback' not in text, text
    summary = re.search(r'moirl replay: sent (\d+)/(\d+) messages .*\(interrupted\)', text)
    assert summary, text
    assert 0 < int(summary.group(1)) < len(stream) and int(summary.group(2)) == len(stream)


def test_record_refuses_an_invalid_topic_name_before_creating_the_bag(tmp_path, capsys):
    for name in ('not a topic', '/a//b'):
        out = tmp_path / 'never'
        assert cli.main(['record', str(out), '--topics', name]) == 2
        err = capsys.readouterr().err
        assert f'--topics: {name!r} is not a valid topic name' in err
        assert ', at /' not in err and '.c:' not in err, err   # not rcl's source location
        assert not out.exists()
    assert bag_commands._full_topic_name('chatter') == '/chatter'   # as the graph lists it


def test_bag_info_prints_start_and_end_to_the_nanosecond(tmp_path):
    info = bags.bag_info(write_demo_bag(tmp_path / 'bag', 'mcap'))
    text = info.format()
    for label, ns in (('Start:', info.start_ns), ('End:', info.end_ns)):
        line = next(ln for ln in text.splitlines() if ln.startswith(label))
        # Exact, where ns / 1e9 with 9 decimals would be off in the last digits.
        assert line.endswith(f'({ns // 10**9}.{ns % 10**9:09d})'), line
