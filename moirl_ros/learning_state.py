"""Durable state of the IRL node: learned weights and received demonstrations.

Every write goes to a temporary file in the same directory, is flushed to disk and renamed into
place, so a node killed at any moment leaves either the previous or the new file, never a torn
one. Layout of ``state_dir``::

    weights.json                       {"iteration": n, "feature_names": [...], "values": [...],
                                        "last_iteration": n', "duration_s": s,
                                        "demonstrations": k, "finished": null or why,
                                        "version": v, "demonstration_id": id,
                                        "versions": [{"version": v, "parent": p,
                                                      "iteration": n, "values": [...],
                                                      "duration_s": s, "demonstrations": k,
                                                      "demonstration_id": id,
                                                      "stamp_ns": t}, ...]}
    demonstrations/<index>-<id>.cdr    the serialised moirl_msgs/Demonstration, as received

The weights and their version history are one file, so one write keeps them consistent. A
weights.json written before versions existed has neither "version" nor "versions": its
weights read as version 1.
"""

from __future__ import annotations

from collections.abc import Sequence
import json
import os
import pathlib
import re
import tempfile

from moirl_ros.core.errors import MoirlError


class StateError(MoirlError, OSError):
    """The IRL state directory cannot be read or written."""


#: Characters of a demonstration's id in its file name.
MAX_ID_IN_NAME = 100


def atomic_write(path: pathlib.Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.', suffix='.tmp')
    try:
        with os.fdopen(fd, 'wb') as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        pathlib.Path(tmp).unlink(missing_ok=True)
        raise


class LearningState:
    """The state directory of one irl_node.

    Args:
        state_dir: directory; created if missing.
    """

    def __init__(self, state_dir: str | os.PathLike):
        try:
            self.root = pathlib.Path(state_dir).expanduser()
        except RuntimeError as exc:             # '~user' of no such user
            raise StateError(f'cannot expand IRL state directory {state_dir!r}: {exc}') from exc
        self.demo_dir = self.root / 'demonstrations'
        try:
            self.demo_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StateError(f'cannot create IRL state directory {self.root}: {exc}') from exc

    @property
    def weights_path(self) -> pathlib.Path:
        return self.root / 'weights.json'

    def save_weights(self, *, iteration: int, feature_names: Sequence[str],
                     values: Sequence[float], last_iteration: int | None = None,
                     duration_s: float = 0.0, demonstrations: int = 0,
                     finished: str | None = None, version: int = 1,
                     versions: Sequence[dict] = (), demonstration_id: str = '') -> None:
        """Persist the current weights and the kept versions.

        Args:
            iteration: the iteration that produced them.
            last_iteration: the latest iteration run (a rejected one may follow
                ``iteration``); a restart numbers on from it. Default ``iteration``.
            feature_names: (m,) their names.
            values: (m,) the weights.
            duration_s: the duration of the task they are for (CostWeights.duration_s).
            demonstrations: how many demonstrations they were learned from (the first k
                received: later ones wait for learning).
            finished: why learning over those demonstrations stopped, or None while it runs:
                a restart continues unfinished learning and leaves finished learning be.
            version: the version number of these weights.
            versions: the kept versions, oldest first (dicts of the layout above).
            demonstration_id: the demonstration that started the latest learning ('' none).
        """
        last = iteration if last_iteration is None else last_iteration
        record = {'iteration': int(iteration), 'feature_names': list(feature_names),
                  'values': [float(v) for v in values], 'last_iteration': int(last),
                  'duration_s': float(duration_s),
                  'demonstrations': int(demonstrations), 'finished': finished,
                  'version': int(version), 'demonstration_id': str(demonstration_id),
                  'versions': [dict(v) for v in versions]}
        atomic_write(self.weights_path, json.dumps(record, indent=1).encode())

    def load_weights(self) -> dict | None:
        """Return the saved weights record, or None if there is none.

        Raises:
            StateError: the file exists but is not a valid weights record.
        """
        if not self.weights_path.exists():
            return None
        try:
            record = json.loads(self.weights_path.read_text())
            n = len(record['feature_names'])
            if n != len(record['values']):
                raise ValueError('feature_names and values differ in length')
            versions = record.setdefault('versions', [])
            if not versions:  # written before versions were kept: its weights are version 1
                record['version'] = 1
                versions.append({
                    'version': 1, 'parent': 0, 'iteration': int(record['iteration']),
                    'values': list(record['values']),
                    'duration_s': float(record.get('duration_s', 0.0)),
                    'demonstrations': int(record.get('demonstrations', 0)),
                    'demonstration_id': '', 'stamp_ns': 0})
            for entry in versions:
                if len(entry['values']) != n:
                    raise ValueError(f'version {entry["version"]} has {len(entry["values"])} '
                                     f'values for {n} features')
                int(entry['version']), int(entry['parent']), int(entry['iteration'])
            if int(record['version']) not in {int(v['version']) for v in versions}:
                raise ValueError(f'current version {record["version"]} is not among the kept')
            record.setdefault('demonstration_id', '')
            return record
        except (ValueError, KeyError, TypeError) as exc:
            raise StateError(f'{self.weights_path}: not a weights record ({exc})') from exc

    def save_demonstration(self, index: int, demo_id: str, serialized: bytes) -> None:
        """Persist one received demonstration (its CDR bytes)."""
        # The id only labels the file (the bytes hold it whole): cut to keep names well
        # under the 255 bytes a file system allows.
        safe = re.sub(r'[^A-Za-z0-9_.-]', '_', demo_id)[:MAX_ID_IN_NAME] or 'demo'
        atomic_write(self.demo_dir / f'{index:04d}-{safe}.cdr', serialized)

    def load_demonstrations(self) -> list[bytes]:
        """Return the saved demonstrations' CDR bytes, in the order they were received."""
        return [p.read_bytes() for p in sorted(self.demo_dir.glob('[0-9]*.cdr'))]

    def clear(self) -> None:
        """Forget weights and demonstrations (the node's ~/reset)."""
        self.weights_path.unlink(missing_ok=True)
        for path in self.demo_dir.glob('*.cdr'):
            path.unlink()
