"""Fuzz the bag reader (moirl_ros.bags) with mutated bags, MCAP and sqlite3.

The bags are made as test_bags.py makes them (DemonstrationBag: joint states, a Scene and a
Demonstration per take), closed or cut after a checkpoint (the writer killed); each case
copies one and mutates it: bytes of its storage file flipped, inserted, deleted or cut
short (mostly near its start and end, where the headers, index and footer are),
metadata.yaml mutated, or a file removed. Opening it and deserialising every message,
as `moirl bag info`, `moirl learn --bag` and `moirl replay` do, must work or raise one
BagError naming the bag, never another exception, never a hang
(fuzz_support). The cases tried per storage are printed and summed up at the end.
"""

from __future__ import annotations

import shutil
import warnings

from fuzz_support import Cases, fuzz_settings
from hypothesis import example, given, strategies as st
from moirl_ros import bags
from moirl_ros.core.errors import BagError
import pytest
from rclpy.serialization import serialize_message
from support import bag_messages as m

STREAM = 20   # joint states per take
#: Cases per storage by default (MOIRL_FUZZ_EXAMPLES sets another number).
BAG_EXAMPLES = 150


def write_bag(path, storage: str, *, close: bool = True):
    """Two takes; ``close=False``: a copy made after a checkpoint, as if the writer died."""
    bag = bags.DemonstrationBag(path, storage=storage).open()
    for k in range(2):
        bag.append(m.joint_stream(k, STREAM), serialize_message(m.demonstration(k)),
                   serialize_message(m.scene(k)), timestamp_ns=m.demo_time(k, STREAM))
    if close:
        bag.close()
        return path
    bag.checkpoint()
    cut = path.with_name(path.name + '_cut')
    shutil.copytree(path, cut)
    bag.close()
    return cut


def read_all(path) -> int:
    """Open a bag and deserialise every message; return how many there were.

    What `moirl bag info`, `moirl learn --bag` and `moirl replay` all do first (bag_info and
    read_demonstrations are open_bag and its messages).
    """
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', bags.BagRecoveredWarning)
        with bags.open_bag(path) as reader:
            counts = {t.name: t.count for t in reader.topics.values()}
            n = 0
            for msg in reader:
                assert msg.topic in counts and msg.message is not None
                n += 1
    return n


@st.composite
def mutation(draw, size: int):
    """(kind, what) of one change to a bag of ``size`` storage bytes."""
    # Offsets near the start or the end of the file (headers, index, footer), or anywhere.
    offset = draw(st.one_of(st.integers(0, min(size, 256)),
                            st.integers(max(0, size - 512), size), st.integers(0, size)))
    kind = draw(st.sampled_from(['flip', 'flip', 'insert', 'delete', 'truncate', 'zero',
                                 'metadata', 'metadata_value', 'drop_metadata',
                                 'drop_storage']))
    if kind == 'flip':
        return kind, (offset, draw(st.integers(1, 255)))
    if kind == 'insert':
        return kind, (offset, draw(st.binary(min_size=1, max_size=16)))
    if kind in ('delete', 'zero'):
        return kind, (offset, draw(st.integers(1, 64)))
    if kind == 'metadata':
        return kind, (draw(st.integers(0, 4000)), draw(st.binary(max_size=12)),
                      draw(st.integers(0, 3)))
    if kind == 'metadata_value':
        return kind, (draw(st.sampled_from(METADATA_KEYS)), draw(st.sampled_from(VALUES)))
    return kind, offset


#: Keys of metadata.yaml whose value a case replaces, and what by (YAML text).
METADATA_KEYS = ('version', 'storage_identifier', 'relative_file_paths', 'compression_mode',
                 'compression_format', 'message_count', 'topic_metadata', 'name', 'type',
                 'serialization_format', 'offered_qos_profiles', 'nanoseconds_since_epoch',
                 'custom_data', 'ros_distro', 'files', 'path')
VALUES = ('', '~', '-1', '0', '1e400', '.nan', '99999999999999999999999', '[]', '{}', 'true',
          '[1, 2]', 'é', '!!float', '2001-02-30', '[[[[[[[[[[', '"\\ud800"')


def anchor_bomb(depth: int = 9, fan_out: int = 9) -> str:
    """Return a YAML flow value of ``fan_out ** depth`` numbers in ~40 bytes a level."""
    value = '&a0 [' + ', '.join(['0.1'] * fan_out) + ']'
    for i in range(1, depth):
        value = f'&a{i} [{value}, ' + ', '.join([f'*a{i - 1}'] * (fan_out - 1)) + ']'
    return value


def apply(bag_dir, mutations) -> None:
    """Mutate the copy of a bag in place."""
    storage = next(p for p in bag_dir.iterdir() if p.name != 'metadata.yaml')
    meta = bag_dir / 'metadata.yaml'
    for kind, what in mutations:
        if kind == 'drop_metadata':
            meta.unlink(missing_ok=True)
            continue
        if kind == 'drop_storage':
            storage.unlink(missing_ok=True)
            continue
        if kind == 'metadata_value':
            if meta.exists():
                key, value = what
                lines = [line.split(':', 1)[0] + ': ' + value
                         if line.strip().startswith(key + ':') else line
                         for line in meta.read_text(errors='replace').splitlines()]
                meta.write_text('\n'.join(lines) + '\n')
            continue
        target = meta if kind == 'metadata' else storage
        if not target.exists():
            continue
        data = bytearray(target.read_bytes())
        if kind == 'metadata':
            at, inserted, cut = what
            at = min(at, len(data))
            data[at:at + cut] = inserted
        elif kind == 'flip':
            at, mask = what
            if data:
                data[min(at, len(data) - 1)] ^= mask
        elif kind == 'insert':
            at, inserted = what
            data[at:at] = inserted
        elif kind == 'delete':
            at, n = what
            del data[at:at + n]
        elif kind == 'zero':
            at, n = what
            data[at:at + n] = bytes(len(data[at:at + n]))
        else:
            del data[what:]
        target.write_bytes(bytes(data))


@pytest.mark.parametrize('storage', bags.STORAGES)
def test_fuzz_mutated_bags(request, tmp_path_factory, storage):
    """open_bag and every message deserialised, on a mutated bag (BAG_EXAMPLES cases).

    A case copies a bag, mutates it and opens it: about 30 ms of CPU, 150-230 ms of wall
    time on this shared machine (161 cases of each storage).
    """
    cases = Cases(f'bag: {storage} mutated (open_bag, every message)',
                  request, expect=BagError, words=('bag', '.mcap', '.db3', 'metadata'))
    base = tmp_path_factory.mktemp(f'bags_{storage}')
    sources = [write_bag(base / 'closed', storage),
               write_bag(base / 'killed', storage, close=False)]
    sizes = [max(p.stat().st_size for p in s.iterdir() if p.name != 'metadata.yaml')
             for s in sources]
    intact = [read_all(s) for s in sources]
    assert intact[0] == 2 * STREAM + 4, intact
    work = tmp_path_factory.mktemp(f'fuzz_{storage}')
    n_case = iter(range(10 ** 9))

    @st.composite
    def bag_cases(draw):
        source = draw(st.integers(0, len(sources) - 1))
        return source, draw(st.lists(mutation(sizes[source]), min_size=1, max_size=3))

    @fuzz_settings(BAG_EXAMPLES)
    @given(case=bag_cases())
    @example(case=(0, [('delete', (9, 1))]))  # MCAP: a record length of ~2**56, MemoryError
    @example(case=(0, [('metadata_value', ('version', anchor_bomb()))]))  # were hangs (repr)
    @example(case=(0, [('metadata_value', ('storage_identifier', anchor_bomb()))]))
    @example(case=(0, [('metadata_value', ('compression_mode', anchor_bomb()))]))
    @example(case=(0, [('metadata_value', ('relative_file_paths', f'[{anchor_bomb()}]'))]))
    @example(case=(0, [('metadata_value', ('version', '!!float'))]))  # was an IndexError
    @example(case=(0, [('metadata_value', ('name', '[]'))]))  # a topic named []: TypeError
    @example(case=(0, [('metadata_value', ('nanoseconds_since_epoch', ''))]))  # TypeError
    @example(case=(0, [('metadata_value', ('type', '1e400'))]))  # a type inf to rosbags
    @example(case=(0, [('metadata_value', ('custom_data', '[1, 2]'))]))  # AttributeError
    @example(case=(0, [('truncate', 0), ('flip', (0, 1))]))
    @example(case=(0, [('truncate', 18)]))  # sqlite3: a header cut short was a struct.error
    @example(case=(0, [('flip', (36917, 1))]))  # mcap: a chunk offset, an OSError (EINVAL)
    @example(case=(1, [('delete', (34277, 10))]))  # sqlite3 recovered: UnicodeDecodeError
    @example(case=(1, [('flip', (15195, 128))]))  # sqlite3 recovered: a type None, TypeError
    @example(case=(1, [('flip', (15459, 1))]))  # sqlite3 recovered: a QoS string, KeyError
    @example(case=(1, [('flip', (3064, 128))]))  # sqlite3 recovered: UnicodeDecodeError
    def run(case):
        source, mutations = case
        path = work / f'bag_{next(n_case)}'
        shutil.copytree(sources[source], path)
        try:
            apply(path, mutations)
            cases.call(read_all, path)
        finally:
            shutil.rmtree(path, ignore_errors=True)
    run()
    cases.report()
