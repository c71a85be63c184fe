"""moirl_ros.bags reads bags as ROS 2 Jazzy's ``ros2 bag record`` writes them (MCAP and sqlite3).

No rosbag2 can be installed here, so test/support/ros2_bag_record.py writes the bag containers
itself (MCAP records and sqlite3 tables by hand, rosbags only for CDR), following rosbag2's own
source, read in the ros2/rosbag2 repository:

- rosbag2_storage_sqlite3/src/rosbag2_storage_sqlite3/sqlite_storage.cpp: initialize() (the
  CREATE TABLE statements of schema version 4, the schema row), create_topic() (topics and
  message_definitions rows), update_metadata() (metadata rows), write_messages() (transactions);
  rosbag2_storage_sqlite3/include/rosbag2_storage_sqlite3/sqlite_storage.hpp
  (kDBSchemaVersion_ = 4) and sqlite_pragmas.hpp, src/.../sqlite_wrapper.cpp (write pragmas).
- rosbag2_storage_mcap/src/mcap_storage.cpp: writer options (profile ros2, noChunkCRC, no
  compression), create_topic() (one schema per type with the definition's encoding, channel
  metadata offered_qos_profiles and topic_type_hash, message encoding cdr), write() (sequence 0),
  update_metadata() (Metadata record 'rosbag2'); mcap_vendor/CMakeLists.txt (libmcap v1.4.0)
  and foxglove/mcap cpp/mcap/include/mcap/writer.inl (chunk, message index, summary layout).
- rosbag2_storage/include/rosbag2_storage/yaml.hpp (metadata v9: key order, QoS as a list),
  rosbag2_storage/src/rosbag2_storage/qos.cpp and include/rosbag2_storage/qos.hpp
  (serialize_rclcpp_qos_vector, string policies from v9), bag_metadata.hpp, metadata_io.cpp,
  message_definition.hpp (empty_message_definition_for).
- rosbag2_cpp/src/rosbag2_cpp/writers/sequential_writer.cpp (init_metadata, storage metadata at
  open and close, NAME_0 file names, empty definition for a type it cannot find) and
  rosbag2_cpp/src/rosbag2_cpp/message_definitions/local_message_definition_source.cpp (ros2msg
  concatenation with '=' * 80 and 'MSG: pkg/Name' separators).
- Real metadata.yaml resources: rosbag2_tests/resources/sqlite3/
  bag_with_topics_and_service_events_and_action/metadata.yaml (v9, QoS list, history unknown,
  depth 0) and rosbag2_tests/resources/{mcap,sqlite3}/bag_with_topics_and_service_events/
  metadata.yaml (v8, ``custom_data: ~``).

Each recorded session holds /joint_states, /moirl/scene and /moirl/demonstration (the project's
types), /foreign/thing (a type registered nowhere, its definition only in the bag) and an action
feedback topic, for which Jazzy's rosbag2 stores an empty definition.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
import re
import sqlite3
import struct
import subprocess
import sys
import textwrap
import zlib

from moirl_msgs.msg import Demonstration, Scene
from moirl_ros import bag_commands, bags, conversions
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import (BagMessageTypeError, InvalidDemonstrationError,
                                   InvalidOptionsError, InvalidSceneError)
from moirl_ros.core.tasks import get_task
from moirl_ros.learning import DemonstrationLearner
from moirl_ros.msg_utils import message_to_dict
import numpy as np
import pytest
from rosbags.interfaces import QosDurability, QosHistory, QosReliability
from rosbags.typesys import get_types_from_msg
from sensor_msgs.msg import JointState
from support import bag_messages as m
from support import ros2_bag_record as rec
import yaml

MOIRL = os.path.join(os.path.dirname(sys.executable), 'moirl')
STREAM = 40  # joint states per demonstration
DEMOS = 2
LATENCY_NS = 180_000  # publisher's send time -> recorder's receive time
THING = 'foreign_pkg/msg/Thing'
THING_MSG = ('# Registered nowhere: only the bag knows this type.\n'
             'int32 count\nfloat64[] values\nstring label\n')
THING_HASH = 'RIHS01_' + '5a' * 32
FEEDBACK = 'foreign_pkg/action/Move_FeedbackMessage'  # Jazzy stores no definition for it
FEEDBACK_HASH = 'RIHS01_' + 'c3' * 32
FEEDBACK_TOPIC = '/arm/move/_action/feedback'
#: As a recorder discovers them: the order of the storage's topics (and channel ids).
TOPICS = {
    '/foreign/thing': THING,
    bags.JOINT_STATES_TOPIC: bags.JOINT_STATE_TYPE,
    bags.DEMONSTRATION_TOPIC: bags.DEMONSTRATION_TYPE,
    FEEDBACK_TOPIC: FEEDBACK,
    bags.SCENE_TOPIC: bags.SCENE_TYPE,
}
LATCHED = rec.OfferedQos(durability='transient_local')
SUFFIX = {'mcap': '.mcap', 'sqlite3': '.db3'}
JS_HASH = 'RIHS01_a13ee3a330e346c9d87b5aa18d24e116' '90752bd33a0350f11c5882bc9179260e'
CASES = {  # storage, chunk size
    'mcap': ('mcap', rec.MCAP_DEFAULT_CHUNK_SIZE),
    'mcap-small-chunks': ('mcap', 2048),  # storage config chunkSize: many chunks
    'sqlite3': ('sqlite3', 0),
}


def thing_store():
    store = rec.typestore()
    if THING not in store.fielddefs:
        store.register(get_types_from_msg(THING_MSG, THING))
    return store


def thing(j: int) -> bytes:
    store = thing_store()
    msg = store.types[THING](count=j, values=np.array([j / 3.0, -j * 1e-300]), label=f'j{j}')
    return bytes(store.serialize_cdr(msg, THING))


def record_session(path: Path, storage: str, chunk_size: int = rec.MCAP_DEFAULT_CHUNK_SIZE
                   ) -> list[tuple[str, int, bytes]]:
    """Write a teaching session as ``ros2 bag record -a`` writes it; return what it was fed."""
    written = []
    with rec.Ros2BagRecord(path, storage=storage, chunk_size=chunk_size,
                           custom_data={'operator': 'lab-3'}) as bag:
        bag.add_topic('/foreign/thing', THING, definition=('ros2msg', THING_MSG),
                      hash_=THING_HASH, qos=[rec.OfferedQos(reliability='best_effort')])
        bag.add_topic(bags.JOINT_STATES_TOPIC, bags.JOINT_STATE_TYPE)
        bag.add_topic(bags.DEMONSTRATION_TOPIC, bags.DEMONSTRATION_TYPE, qos=[LATCHED])
        bag.add_topic(FEEDBACK_TOPIC, FEEDBACK, hash_=FEEDBACK_HASH)  # not on the ament index
        bag.add_topic(bags.SCENE_TOPIC, bags.SCENE_TYPE, qos=[LATCHED, LATCHED])

        def put(topic: str, raw: bytes, t: int) -> None:
            bag.write(topic, raw, t, t - LATENCY_NS)
            written.append((topic, t, bytes(raw)))

        for k in range(DEMOS):
            for j in range(STREAM):
                t = m.joint_state_time(k, j) + 1_000
                put(bags.JOINT_STATES_TOPIC, rec.wire_cdr(m.joint_state(k, j)), t)
                if j % 8 == 3:
                    put('/foreign/thing', thing(j), t + 1_000_000)
                    put(FEEDBACK_TOPIC, b'\x00\x01\x00\x00' + struct.pack('<if', j, 0.5), t + 7)
            t = m.demo_time(k, STREAM)
            put(bags.SCENE_TOPIC, rec.wire_cdr(m.scene(k)), t + 40_000)
            put(bags.DEMONSTRATION_TOPIC, rec.wire_cdr(m.demonstration(k)), t + 90_000)
    return written


@pytest.fixture(scope='module', params=list(CASES))
def session(request, tmp_path_factory):
    storage, chunk = CASES[request.param]
    path = tmp_path_factory.mktemp(request.param) / 'rosbag2_2024_06_21-10_15_00'
    written = record_session(path, storage, chunk)
    return path, storage, written


def by_time(written):
    return sorted(written, key=lambda w: w[1])


# ------------------------------------------------------------------------------- opening
def test_open_bag_gives_every_topic_with_its_type_count_qos_and_the_bag_times(session):
    path, storage, written = session
    with bags.open_bag(path) as reader:
        assert reader.storage == storage
        assert [f.name for f in reader.files] == [f'{path.name}_0{SUFFIX[storage]}']
        assert reader.ros_distro == 'jazzy'
        assert reader.notes == []
        counts = {t: sum(1 for w in written if w[0] == t) for t in TOPICS}
        assert {n: (t.msgtype, t.count) for n, t in reader.topics.items()} == \
            {n: (TOPICS[n], counts[n]) for n in TOPICS}
        assert counts[bags.JOINT_STATES_TOPIC] == DEMOS * STREAM and counts[FEEDBACK_TOPIC] == 10
        assert reader.message_count == len(written)
        stamps = [w[1] for w in written]
        assert (reader.start_ns, reader.end_ns) == (min(stamps), max(stamps))
        assert reader.duration_s == (max(stamps) - min(stamps)) / 1e9
        demo_qos = reader.topics[bags.DEMONSTRATION_TOPIC].qos
        assert [(q.reliability, q.durability, q.history, q.depth) for q in demo_qos] == \
            [(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, QosHistory.UNKNOWN, 0)]
        assert len(reader.topics[bags.SCENE_TOPIC].qos) == 2  # two publishers offered
        assert reader.topics['/foreign/thing'].qos[0].reliability == QosReliability.BEST_EFFORT
        assert reader.topics[bags.JOINT_STATES_TOPIC].qos[0].durability == \
            QosDurability.VOLATILE
        assert {n: t.undecodable for n, t in reader.topics.items() if t.undecodable} == {
            FEEDBACK_TOPIC: f'no definition of {FEEDBACK} in the bag or on this system'}


def test_every_message_comes_back_byte_for_byte_in_time_order(session):
    path, _, written = session
    with bags.open_bag(path) as reader:
        got = [(msg.topic, msg.timestamp_ns, bytes(msg.raw)) for msg in reader]
        assert got == by_time(written)
        lo, hi = m.joint_state_time(1, 5), m.joint_state_time(1, 30)
        window = [(msg.timestamp_ns, bytes(msg.raw)) for msg in reader.messages(
            topics=[bags.JOINT_STATES_TOPIC, FEEDBACK_TOPIC], start_ns=lo, stop_ns=hi)]
        assert window == [(t, raw) for topic, t, raw in by_time(written)
                          if topic in (bags.JOINT_STATES_TOPIC, FEEDBACK_TOPIC) and lo <= t < hi]
        assert len(window) == 25 + 3


def test_demonstrations_scenes_and_joint_states_decode_field_for_field(session):
    path, _, _ = session
    got = bags.read_demonstrations(path)
    assert [bags.message_to_dict(d) for d in got] == \
        [message_to_dict(m.demonstration(k)) for k in range(DEMOS)]  # floats exact
    assert [d.id for d in got] == ['demo-0000', 'demo-0001']
    with bags.open_bag(path) as reader:
        scenes = [bags.message_to_dict(s.message) for s in reader.messages(
            topics=[bags.SCENE_TOPIC])]
        assert scenes == [message_to_dict(m.scene(k)) for k in range(DEMOS)]
        states = list(reader.messages(topics=[bags.JOINT_STATES_TOPIC]))
        assert [bags.message_to_dict(s.message) for s in states] == \
            [message_to_dict(m.joint_state(k, j)) for k in range(DEMOS) for j in range(STREAM)]


def test_a_type_only_the_bag_defines_decodes_one_without_definition_does_not(session):
    path, _, written = session
    with bags.open_bag(path) as reader:
        assert reader.can_deserialize(THING) and not reader.can_deserialize(FEEDBACK)
        things = list(reader.messages(topics=['/foreign/thing']))
        assert [(t.message.count, t.message.values.tolist(), t.message.label) for t in things] \
            == [(j, [j / 3.0, -j * 1e-300], f'j{j}') for _ in range(DEMOS)
                for j in range(STREAM) if j % 8 == 3]
        feedback = next(reader.messages(topics=[FEEDBACK_TOPIC]))
        assert bytes(feedback.raw) == next(w[2] for w in written if w[0] == FEEDBACK_TOPIC)
        with pytest.raises(BagMessageTypeError, match=re.escape(FEEDBACK)):
            feedback.message  # noqa: B018 (the property decodes)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.parametrize('encoding', ['', 'ros2msg', 'unknown'])
def test_a_type_stored_without_definition_in_each_rosbag2_spelling_is_listed_not_decoded(
        tmp_path, storage, encoding):
    """A type stored without definition, in each rosbag2 spelling, is listed, not decoded.

    A type rosbag2 found no definition of, as its versions store it: Jazzy's
    SequentialWriter an empty encoding (empty_message_definition_for), the older
    LocalMessageDefinitionSource 'ros2msg' with no text for a type name it does not understand
    (action types, rosbag2 issue #1528), the later one 'unknown' (its Format::UNKNOWN).
    """
    path = tmp_path / 'actions'
    with rec.Ros2BagRecord(path, storage=storage) as bag:
        bag.add_topic(FEEDBACK_TOPIC, FEEDBACK, definition=(encoding, ''), hash_=FEEDBACK_HASH)
        bag.add_topic(bags.DEMONSTRATION_TOPIC, bags.DEMONSTRATION_TYPE, qos=[LATCHED])
        bag.write(FEEDBACK_TOPIC, b'\x00\x01\x00\x00' + struct.pack('<if', 7, 0.5), m.T0_NS)
        bag.write(bags.DEMONSTRATION_TOPIC, rec.wire_cdr(m.demonstration(3)), m.T0_NS + 1)
    (file,) = [p for p in path.iterdir() if p.suffix in ('.mcap', '.db3')]
    for target in (path, file):
        with bags.open_bag(target) as reader:
            topic = reader.topics[FEEDBACK_TOPIC]
            assert (topic.msgtype, topic.count) == (FEEDBACK, 1)
            assert topic.undecodable == f'no definition of {FEEDBACK} in the bag or on this system'
            with pytest.raises(BagMessageTypeError, match='no definition'):
                next(reader.messages(topics=[FEEDBACK_TOPIC])).message  # noqa: B018
        assert [bags.message_to_dict(d) for d in bags.read_demonstrations(target)] == \
            [message_to_dict(m.demonstration(3))]
        assert bags.bag_info(target).demonstrations == 1


# ------------------------------------------------------------------------------- bag info
def test_bag_info_and_the_moirl_bag_info_cli_report_the_demonstrations(session):
    path, storage, written = session
    info = bags.bag_info(path)
    assert info.demonstrations == DEMOS
    assert info.ros_distro == 'jazzy' and info.storage == storage
    assert info.message_count == len(written) and info.notes == ()
    assert [t.name for t in info.topics] == sorted(TOPICS)
    proc = subprocess.run([MOIRL, 'bag', 'info', str(path)], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert out == info.format() + '\n'
    assert f'Storage:         {storage} ({info.files[0]})' in out
    assert f'Messages:        {len(written)}\n' in out
    assert 'Demonstrations:  2\n' in out
    assert re.search(r'^  /moirl/demonstration +moirl_msgs/msg/Demonstration +2$', out, re.M)
    assert re.search(r'^  /joint_states +sensor_msgs/msg/JointState +80$', out, re.M)
    assert re.search(r'^  /foreign/thing +foreign_pkg/msg/Thing +10$', out, re.M)
    assert re.search(rf'^  {FEEDBACK_TOPIC} +{FEEDBACK} +10  \(cannot decode: no definition',
                     out, re.M)


def test_a_bare_storage_file_opens_as_ros2_bag_opens_it(session):
    path, _, written = session
    (file,) = [p for p in path.iterdir() if p.suffix in ('.mcap', '.db3')]
    with bags.open_bag(file) as reader:
        assert reader.ros_distro == 'jazzy'       # from the file itself: no metadata.yaml
        assert {n: t.count for n, t in reader.topics.items()} == \
            {n: sum(1 for w in written if w[0] == n) for n in TOPICS}
        assert [(msg.topic, msg.timestamp_ns, bytes(msg.raw)) for msg in reader] == \
            by_time(written)
    assert [d.id for d in bags.read_demonstrations(file)] == ['demo-0000', 'demo-0001']


# ------------------------------------------------------------------------------- replay
def test_replay_sends_every_message_in_order_on_the_recorded_schedule(session):
    path, _, written = session
    sent = []
    with bags.open_bag(path) as reader:
        stats = bags.replay(reader, sent.append, rate=1e9)  # ten seconds in ten nanoseconds
        assert (stats.sent, stats.expected, stats.loops, stats.interrupted) == \
            (len(written), len(written), 1, False)
        assert [(s.topic, s.timestamp_ns, bytes(s.raw)) for s in sent] == by_time(written)
        # --rate 4 --start 5: what is sent and when, as ros2 bag play schedules it
        stamps = [w[1] for w in by_time(written)]
        schedule = bags.replay_schedule(stamps, rate=4.0, start_s=5.0,
                                        bag_start_ns=reader.start_ns)
        origin = reader.start_ns + 5_000_000_000
        assert schedule == [(i, (t - origin) / 1e9 / 4.0) for i, t in enumerate(stamps)
                            if t >= origin]
        assert len(schedule) == len(written) // 2
        # moirl replay publishes the installed types with the recorded QoS, skips the others
        assert bag_commands.message_class(bags.JOINT_STATE_TYPE) is JointState
        assert bag_commands.message_class(bags.DEMONSTRATION_TYPE) is Demonstration
        assert bag_commands.message_class(bags.SCENE_TYPE) is Scene
        assert bag_commands.message_class(THING) is None
        assert bag_commands.message_class(FEEDBACK) is None
        from rclpy.qos import QoSDurabilityPolicy, QoSReliabilityPolicy
        demo = bag_commands.publisher_qos(reader.topics[bags.DEMONSTRATION_TOPIC])
        assert (demo.reliability, demo.durability) == (QoSReliabilityPolicy.RELIABLE,
                                                       QoSDurabilityPolicy.TRANSIENT_LOCAL)
        # rosbag2 stores depth 0 (unknown): a late irl_node still gets every demonstration
        assert demo.depth == 100
        js = bag_commands.publisher_qos(reader.topics[bags.JOINT_STATES_TOPIC])
        assert (js.reliability, js.durability, js.depth) == (
            QoSReliabilityPolicy.RELIABLE, QoSDurabilityPolicy.VOLATILE, 1000)


# ------------------------------------------------------------------------------- learning
@pytest.fixture(scope='module')
def kuka_demonstration():
    """Return the Kuka expert's demonstration as the demo recorder publishes it.

    As in test_bag_roundtrip.
    """
    task = get_task('kuka')
    traj = task.demonstration()
    names = list(task.robot.joint_names)
    scene = conversions.scene_to_msg(task.scene)
    demo = conversions.demonstration_to_msg(traj, scene_msg=scene, joint_names=names,
                                            demo_id='recorded-0001')
    demo.header.stamp.sec, demo.header.stamp.nanosec = 1_700_000_000, 987_654_321
    learner = DemonstrationLearner(task='kuka', seed=0)
    learner.add(demo)
    return demo, scene, learner.run()


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_moirl_learn_bag_learns_from_the_recorded_demonstration_as_from_the_message(
        tmp_path, storage, kuka_demonstration):
    demo, scene, online = kuka_demonstration
    path = tmp_path / 'kuka_session'
    with rec.Ros2BagRecord(path, storage=storage) as bag:
        bag.add_topic(bags.SCENE_TOPIC, bags.SCENE_TYPE, qos=[LATCHED])
        bag.add_topic(bags.DEMONSTRATION_TOPIC, bags.DEMONSTRATION_TYPE, qos=[LATCHED])
        bag.add_topic(FEEDBACK_TOPIC, FEEDBACK, hash_=FEEDBACK_HASH)
        bag.write(FEEDBACK_TOPIC, b'\x00\x01\x00\x00\x00\x00\x00\x00', 1_700_000_001_000_000_000)
        bag.write(bags.SCENE_TOPIC, rec.wire_cdr(scene), 1_700_000_002_000_000_000)
        bag.write(bags.DEMONSTRATION_TOPIC, rec.wire_cdr(demo), 1_700_000_002_000_100_000)
    (stored,) = bags.read_demonstrations(path)
    assert bags.message_to_dict(stored) == message_to_dict(demo)
    out = tmp_path / 'learned.json'
    proc = subprocess.run([MOIRL, 'learn', '--bag', str(path), '--seed', '0', '--rollouts', '0',
                           '--json', str(out)], capture_output=True, text=True, timeout=300,
                          check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    learned = json.loads(out.read_text())
    assert learned['weights'] == online.weights_by_name()  # same seed, same weights, exactly
    assert learned['iterations'] == online.iterations
    # The bag's scene carries no hidden weights: the table says so instead of 'nan'.
    assert learned['cost_ratio'] is None
    assert 'n/a (the scene has no expert_weights)' in proc.stdout, proc.stdout


def _demonstration_bag(path, scene, demos):
    with rec.Ros2BagRecord(path, storage='mcap') as bag:
        bag.add_topic(bags.SCENE_TOPIC, bags.SCENE_TYPE, qos=[LATCHED])
        bag.add_topic(bags.DEMONSTRATION_TOPIC, bags.DEMONSTRATION_TYPE, qos=[LATCHED])
        bag.write(bags.SCENE_TOPIC, rec.wire_cdr(scene), 1_700_000_002_000_000_000)
        for i, demo in enumerate(demos):
            bag.write(bags.DEMONSTRATION_TOPIC, rec.wire_cdr(demo),
                      1_700_000_003_000_000_000 + i * 1_000_000_000)


def test_moirl_learn_bag_skips_a_demonstration_irl_node_would_reject(tmp_path,
                                                                     kuka_demonstration):
    demo, scene, online = kuka_demonstration
    task = get_task('kuka')
    traj = task.demonstration()
    names = list(task.robot.joint_names)

    def variant(demo_id, xs, us):
        return conversions.demonstration_to_msg(
            Trajectory(xs=xs, us=us, dt=traj.dt), scene_msg=scene, joint_names=names,
            demo_id=demo_id)

    slip = variant('slip', traj.xs[:5], traj.us[:4])                    # 5 knots
    long = variant('long', np.vstack([traj.xs, traj.xs[1:]]), np.vstack([traj.us, traj.us]))
    path = tmp_path / 'session'
    _demonstration_bag(path, scene, [slip, demo, long])
    out = tmp_path / 'learned.json'
    proc = subprocess.run([MOIRL, 'learn', '--bag', str(path), '--seed', '0', '--rollouts', '0',
                           '--max-knots', '150', '--json', str(out)], capture_output=True,
                          text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert ("demonstration 'slip' skipped: it has 5 knots; at least 10 are needed (min_knots)"
            in proc.stderr), proc.stderr
    assert (f"demonstration 'long' skipped: it has {2 * traj.horizon + 1} knots; at most 150 "
            'are learned from (max_knots)' in proc.stderr), proc.stderr
    learned = json.loads(out.read_text())
    # The rejected ones change nothing: the weights of the good demonstration alone, exactly.
    assert learned['weights'] == online.weights_by_name()
    assert learned['iterations'] == online.iterations

    # Through the API without on_rejected: a warning per skipped demonstration.
    from moirl_ros import api
    with pytest.warns(UserWarning) as caught:
        report = api.learn_bag(path, seed=0, n_rollouts=0, max_knots=150)
    assert [str(w.message).split(':')[0] for w in caught] == [
        "demonstration 'slip' skipped", "demonstration 'long' skipped"]
    assert report.result.weights_by_name() == online.weights_by_name()

    # Nothing to learn from: exit 2, naming the first demonstration's reason.
    only_bad = tmp_path / 'only_bad'
    _demonstration_bag(only_bad, scene, [slip])
    proc = subprocess.run([MOIRL, 'learn', '--bag', str(only_bad), '--rollouts', '0'],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert ('none of the 1 demonstration(s) on /moirl/demonstration could be learned from; '
            "the first, 'slip': it has 5 knots; at least 10 are needed" in proc.stderr), (
        proc.stderr)
    # Scored against a scene file: its own scene gives a ratio; another scene is refused
    # before learning, naming both.
    config = Path(__file__).resolve().parent.parent / 'config'
    report = api.learn_bag(path, seed=0, n_rollouts=0, max_knots=150,
                           scene=str(config / 'kuka.yaml'), on_rejected=lambda *_: None)
    assert np.isfinite(report.evaluation.cost_ratio)
    proc = subprocess.run([MOIRL, 'learn', '--bag', str(path), '--rollouts', '0',
                           '--scene', str(config / 'kuka_changed.yaml')],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert ("scene 'kuka_changed' has other boxes or another goal than scene 'kuka' of "
            "demonstration 'slip'" in proc.stderr and 'iter ' not in proc.stdout), proc.stderr
    # So is the same scene on another robot (the Panda at its own start).
    panda = yaml.safe_load((config / 'kuka.yaml').read_text())
    panda['robot'] = 'panda'
    panda.pop('start', None)
    (tmp_path / 'panda.yaml').write_text(yaml.safe_dump(panda))
    with pytest.raises(InvalidSceneError, match=r"scene 'kuka' has robot 'panda', but "
                       r"demonstration 'slip' was recorded on 'iiwa14'"):
        api.learn_bag(path, n_rollouts=0, max_knots=150, scene=str(tmp_path / 'panda.yaml'),
                      on_rejected=lambda *_: None)
    # Limits out of range: exit 2 before the bag is learned from.
    proc = subprocess.run([MOIRL, 'learn', '--bag', str(path), '--max-knots', '5'],
                          capture_output=True, text=True, timeout=300, check=False)
    assert (proc.returncode == 2
            and '--max-knots must be >= --min-knots (10), got 5' in proc.stderr), proc.stderr


def test_demonstration_learner_rejects_knot_counts_out_of_its_limits(kuka_demonstration):
    demo, _, _ = kuka_demonstration
    with pytest.raises(InvalidOptionsError,
                       match=r'DemonstrationLearner: min_knots must be >= 3, got 2'):
        DemonstrationLearner(task='kuka', min_knots=2)
    with pytest.raises(InvalidOptionsError,
                       match=r'max_knots must be >= min_knots \(30\), got 20'):
        DemonstrationLearner(task='kuka', min_knots=30, max_knots=20)
    learner = DemonstrationLearner(task='kuka', max_knots=100)
    with pytest.raises(InvalidDemonstrationError,
                       match=r'it has 101 knots; at most 100 are learned from \(max_knots\)'):
        learner.add(demo)
    # Nothing accepted: no learner, the id unseen (the same message is taken once allowed).
    assert learner.learner is None and not learner.seen_ids and not learner.busy
    assert DemonstrationLearner(task='kuka', max_knots=101).add(demo) is not None


# ------------------------------------------------------------------------------- metadata
def expected_metadata_yaml(storage: str) -> str:
    """metadata.yaml of a 2-message /joint_states bag, as Jazzy's ros2 bag record writes it."""
    file = f'js_0{SUFFIX[storage]}'
    return f"""rosbag2_bagfile_information:
  version: 9
  storage_identifier: {storage}
  duration:
    nanoseconds: 4000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 2
  topics_with_message_count:
    - topic_metadata:
        name: /joint_states
        type: sensor_msgs/msg/JointState
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: volatile
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: {JS_HASH}
      message_count: 2
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - {file}
  files:
    - path: {file}
      starting_time:
        nanoseconds_since_epoch: 1700000000000000000
      duration:
        nanoseconds: 4000000
      message_count: 2
  custom_data:
    operator: lab-3
  ros_distro: jazzy"""


def storage_metadata(path: Path, storage: str) -> list[str]:
    """Return the serialized metadata rosbag2 keeps inside the storage file, oldest first."""
    (file,) = [p for p in path.iterdir() if p.suffix in ('.mcap', '.db3')]
    if storage == 'sqlite3':
        with contextlib.closing(sqlite3.connect(f'{file.as_uri()}?mode=ro', uri=True)) as db:
            rows = db.execute('SELECT metadata_version, metadata FROM metadata ORDER BY id')
            return [text for version, text in rows if version == 9]
    return [fields['serialized_metadata'] for op, fields in mcap_records(file.read_bytes())
            if op == 0x0C and fields['name'] == 'rosbag2']


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_verbatim_rosbag2_v9_metadata_yaml_is_read(tmp_path, storage):
    path = tmp_path / 'js'
    with rec.Ros2BagRecord(path, storage=storage, custom_data={'operator': 'lab-3'}) as bag:
        bag.add_topic(bags.JOINT_STATES_TOPIC, bags.JOINT_STATE_TYPE)
        for j in range(2):
            bag.write(bags.JOINT_STATES_TOPIC, rec.wire_cdr(m.joint_state(0, j)),
                      m.joint_state_time(0, j))
    text = (path / 'metadata.yaml').read_text()
    assert text == expected_metadata_yaml(storage)
    opened, closed = storage_metadata(path, storage)
    assert closed == textwrap.dedent(text.split('\n', 1)[1])  # the same, unwrapped
    assert 'nanoseconds_since_epoch: 9223372036854775807' in opened  # before any message
    assert 'topics_with_message_count:\n  []' in opened
    info = bags.bag_info(path)
    assert (info.ros_distro, info.message_count, info.demonstrations) == ('jazzy', 2, 0)
    assert (info.start_ns, info.end_ns) == (m.joint_state_time(0, 0), m.joint_state_time(0, 1))
    assert info.duration_s == 0.004
    with bags.open_bag(path) as reader:
        assert [bags.message_to_dict(x.message) for x in reader] == \
            [message_to_dict(m.joint_state(0, j)) for j in range(2)]


# ------------------------------------------------------------------------------- the fixture
def mcap_records(data: bytes) -> list[tuple[int, dict]]:
    """(opcode, fields) of the top-level records of an MCAP file (a minimal spec reader)."""
    assert data[:8] == data[-8:] == rec.MCAP_MAGIC
    out, pos = [], 8
    while pos < len(data) - 8:
        op, length = data[pos], struct.unpack_from('<Q', data, pos + 1)[0]
        body = data[pos + 9:pos + 9 + length]
        fields: dict = {'offset': pos, 'body': body}
        if op == 0x01:
            n = struct.unpack_from('<I', body)[0]
            fields.update(profile=body[4:4 + n].decode(), library=body[8 + n:].decode())
        elif op == 0x0C:
            n = struct.unpack_from('<I', body)[0]
            fields['name'] = body[4:4 + n].decode()
            pos2 = 8 + n
            k = struct.unpack_from('<I', body, pos2)[0]
            key = body[pos2 + 4:pos2 + 4 + k].decode()
            v = struct.unpack_from('<I', body, pos2 + 4 + k)[0]
            fields[key] = body[pos2 + 8 + k:pos2 + 8 + k + v].decode()
        out.append((op, fields))
        pos += 9 + length
    return out


def test_the_fixture_has_rosbag2s_storage_layout(session):
    """The writer under the other tests lays files out as rosbag2 does (what they rely on)."""
    path, storage, written = session
    (file,) = [p for p in path.iterdir() if p.suffix in ('.mcap', '.db3')]
    assert file.name == f'{path.name}_0{file.suffix}'
    definition = rec.full_text(bags.JOINT_STATE_TYPE)[1]
    header = rec.msg_file('std_msgs/msg/Header').read_text()
    assert definition.startswith(rec.msg_file(bags.JOINT_STATE_TYPE).read_text() + '\n'
                                 + '=' * 80 + '\nMSG: std_msgs/Header\n' + header + '\n'
                                 + '=' * 80 + '\nMSG: builtin_interfaces/Time\n')
    if storage == 'sqlite3':
        with contextlib.closing(sqlite3.connect(f'{file.as_uri()}?mode=ro', uri=True)) as db:
            sql = [s for (s,) in db.execute('SELECT sql FROM sqlite_master ORDER BY rowid')]
            assert sql == [s.rstrip(';') for s in rec.SQLITE_CREATE]
            assert db.execute('SELECT * FROM schema').fetchall() == [(4, 'jazzy')]
            assert [n for (n,) in db.execute('SELECT name FROM topics ORDER BY id')] == \
                list(TOPICS)
            assert db.execute('SELECT topic_type, encoding FROM message_definitions '
                              'ORDER BY id').fetchall() == [
                (THING, 'ros2msg'), (bags.JOINT_STATE_TYPE, 'ros2msg'),
                (bags.DEMONSTRATION_TYPE, 'ros2msg'), (FEEDBACK, ''),
                (bags.SCENE_TYPE, 'ros2msg')]
            assert db.execute('SELECT encoded_message_definition FROM message_definitions '
                              'WHERE topic_type = ?', (bags.JOINT_STATE_TYPE,)).fetchone() == \
                (definition,)
            assert db.execute('SELECT count(*) FROM messages').fetchone() == (len(written),)
        return
    data = file.read_bytes()
    records = mcap_records(data)
    ops = ''.join(f'{op:02x}' for op, _ in records)
    assert re.fullmatch(r'010c(06(07)+)+0c0f(03){5}(04){5}0b(08)+0d0d(0e){5}02', ops), ops
    assert (records[0][1]['profile'], records[0][1]['library']) == ('ros2', 'libmcap 1.4.0')
    assert records[1][1]['offset'] == 42  # as in a real bag: magic + header, then metadata
    footer = records[-1][1]
    summary_start, offsets_start, crc = struct.unpack('<QQI', footer['body'])
    assert crc == zlib.crc32(data[summary_start:footer['offset'] + 9 + 16])
    assert data[summary_start - 13] == 0x0F  # DataEnd ends the data section
    assert offsets_start > summary_start


def test_demonstration_learner_takes_a_replay_once_and_refuses_other_content_under_its_id(
        kuka_demonstration):
    demo, scene, _ = kuka_demonstration
    learner = DemonstrationLearner(task='kuka')
    assert learner.add(demo) is not None
    assert learner.add(demo) is None                       # a transient_local replay
    other = conversions.demonstration_from_msg(demo)[0]
    changed = conversions.demonstration_to_msg(
        Trajectory(xs=other.xs[:60], us=other.us[:59], dt=other.dt), scene_msg=scene,
        joint_names=list(demo.trajectory.joint_names), demo_id=demo.id)
    with pytest.raises(InvalidDemonstrationError,
                       match=r"its id 'recorded-0001' is that of a demonstration already "
                             r'learned from, with other content'):
        learner.add(changed)
    assert learner.learner.n_demonstrations == 1 and learner.seen_ids == {demo.id}


def test_learning_state_saves_a_demonstration_with_a_long_id(tmp_path):
    from moirl_ros.learning_state import LearningState
    state = LearningState(tmp_path / 'state')
    state.save_demonstration(0, 'x' * 300 + '/../y', b'first')
    state.save_demonstration(1, '', b'second')
    assert state.load_demonstrations() == [b'first', b'second']
    names = sorted(p.name for p in (tmp_path / 'state' / 'demonstrations').iterdir())
    assert names == [f'0000-{"x" * 100}.cdr', '0001-demo.cdr']
