"""Learning from Demonstration messages: the one code path of irl_node and `moirl learn --bag`.

ROS-free (it reads message objects by field name: rclpy messages or rosbags' objects), so
learning offline from a bag and online from topics runs the same core with the same
problems, and the same seed gives the same weights.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time

from moirl_ros import conversions
from moirl_ros.core.demo import DEFAULT_MIN_KNOTS, MAX_KNOTS, MIN_KNOTS, Trajectory
from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidOptionsError,
                                   InvalidWeightsError, MoirlError)
from moirl_ros.core.irl.moirl import MoIrl, MoIrlOptions
from moirl_ros.core.irl.result import IrlResult, IterationRecord
from moirl_ros.core.ocp import FeatureOCP, name_difference
from moirl_ros.core.tasks import check_arm_task, get_task
import numpy as np


#: Threads of Crocoddyl's per-knot evaluation in a learning problem.
LEARNING_THREADS = 1


@dataclasses.dataclass(frozen=True)
class AddTiming:
    """Where the wall time of DemonstrationLearner.add went (s).

    Attributes:
        problem_s: decoding the message, checking it and building (or reusing) its problem.
        first_solve_s: the learner's part: units and the OC solve tau_0 (Algorithm 1 line 2).
    """

    problem_s: float
    first_solve_s: float


class DemonstrationLearner:
    """MO-IRL over every Demonstration received so far.

    Args:
        task: registered task whose features apply to the demonstrations' scenes.
        options: MO-IRL options; default the task's preset (``task.irl_options()``).
        seed: seeds the learner's np.random.Generator.
        oc_max_iter: SQP iteration cap of each OC solve.
        oc_tol: SQP tolerance of each OC solve, per unit of max(w): FeatureOCP.oc's, which
            the presets were measured with (1e-6 took 2.2x the SQP iterations for the same
            learned costs on imperfect takes, docs/learning_stop.md).
        weights0: (n,) weights to start from (e.g. resumed), default the options' w0.
        callback: called with each IterationRecord.
        min_knots: fewest knots a demonstration may have (at least MIN_KNOTS).
        max_knots: most knots a demonstration may have (checked before its problem is
            built, since the problem's memory grows with the knots).

    Raises:
        InvalidOptionsError: task is not an arm task, min_knots < MIN_KNOTS,
            max_knots < min_knots or seed < 0.
    """

    def __init__(self, *, task: str = 'kuka', options: MoIrlOptions | None = None,
                 seed: int = 0, oc_max_iter: int = 100, oc_tol: float = 1e-4,
                 weights0=None, callback=None, min_knots: int = DEFAULT_MIN_KNOTS,
                 max_knots: int = MAX_KNOTS):
        check_arm_task(task)
        owner = type(self).__name__
        if min_knots < MIN_KNOTS:
            raise InvalidOptionsError.out_of_range(owner, 'min_knots', min_knots,
                                                   f'>= {MIN_KNOTS}')
        if max_knots < min_knots:
            raise InvalidOptionsError.out_of_range(owner, 'max_knots', max_knots,
                                                   f'>= min_knots ({min_knots})')
        if seed < 0:
            raise InvalidOptionsError.out_of_range(owner, 'seed', seed, '>= 0')
        self.min_knots = int(min_knots)
        self.max_knots = int(max_knots)
        self.task_name = task
        self.options = options if options is not None else get_task(task).irl_options()
        self.rng = np.random.default_rng(seed)
        self.oc_max_iter = int(oc_max_iter)
        self.oc_tol = float(oc_tol)
        self._weights0 = weights0
        self._callback = callback
        self.learner: MoIrl | None = None
        # id -> fingerprint of the trajectory learned from under that id.
        self._seen: dict[str, str] = {}
        self.duration_s = 0.0  # of the latest demonstration: the problem the weights are for
        self.add_timing: AddTiming | None = None   # of the latest demonstration added
        self._ocps: dict = {}
        # (id, trajectory, problem) of the demonstrations in the learner, in their order, and
        # of those checked and kept for later (add(learn=False)).
        self._learned: list[tuple[str, Trajectory, FeatureOCP]] = []
        self._pending: list[tuple[str, Trajectory, FeatureOCP]] = []

    def add(self, msg, *, learn: bool = True) -> Trajectory | None:
        """Learn from one moirl_msgs/Demonstration too (continuing from the current weights).

        Args:
            msg: the demonstration.
            learn: False checks it and keeps it for :meth:`learn_pending` (or
                :meth:`start_over`): the learner does not see it until then.

        Returns:
            Its trajectory, or None if a demonstration with this id was already added.

        Raises:
            InvalidDemonstrationError, InvalidSceneError, InvalidWeightsError: the message
                is malformed (no id, say), has fewer than min_knots or more than max_knots
                knots, or does not fit the task (nothing is changed then).
        """
        if not msg.id.strip():
            # The id tells a replay of a demonstration from a new one (below).
            raise InvalidDemonstrationError(
                "it has no id; give each demonstration its own (demo_recorder's id_prefix)")
        if msg.id in self._seen:
            # A transient_local replay of one we have (a restarted publisher, a late match):
            # nothing new. Other content under a used id is an error, not silently dropped
            # (e.g. demo_recorder restarted with the same id_prefix).
            trajectory, _, _ = conversions.demonstration_from_msg(msg)
            if _fingerprint(trajectory) == self._seen[msg.id]:
                return None
            raise InvalidDemonstrationError(
                f'its id {msg.id!r} is that of a demonstration already learned from, with '
                "other content; give each demonstration its own id (demo_recorder's "
                'id_prefix)')
        knots = len(msg.trajectory.points)
        if knots < self.min_knots:
            raise InvalidDemonstrationError(f'it has {knots} knots; at least {self.min_knots} '
                                            'are needed (min_knots)')
        if knots > self.max_knots:
            raise InvalidDemonstrationError(f'it has {knots} knots; at most {self.max_knots} '
                                            'are learned from (max_knots)')
        started = time.perf_counter()
        trajectory, _, scene = conversions.demonstration_from_msg(msg)
        ocp = self._ocp(scene, trajectory)
        built = time.perf_counter()
        if learn:
            self._learn(msg.id, trajectory, ocp)
        else:
            # What the learner would refuse is refused now, not when learning starts.
            kept = self._learned or self._pending
            expected = (self.learner.feature_names if self.learner is not None
                        else tuple(kept[0][2].feature_names) if kept else None)
            if expected is not None and tuple(ocp.feature_names) != expected:
                raise InvalidWeightsError(
                    "its features are not the learner's: "
                    f'{name_difference(ocp.feature_names, expected)}; the obstacle features '
                    "are named by the scene's boxes: one learner learns over scenes with the "
                    'same boxes (irl_node: ~/reset, or one node per scene)')
            self._pending.append((msg.id, trajectory, ocp))
        self._seen[msg.id] = _fingerprint(trajectory)
        self.add_timing = AddTiming(problem_s=built - started,
                                    first_solve_s=time.perf_counter() - built)
        return trajectory

    def _learn(self, demo_id: str, trajectory: Trajectory, ocp: FeatureOCP) -> None:
        """Give one checked demonstration to the learner (made on the first)."""
        if self.learner is None:
            weights0 = self._weights0
            if weights0 is not None and len(weights0) != ocp.n_features:
                weights0 = None  # saved for another feature set: start afresh
            self.learner = MoIrl(ocp.feature_names, options=self.options, rng=self.rng,
                                 weights0=weights0, callback=self._callback)
        self.learner.add_demonstration(
            trajectory, features=ocp,
            oc=ocp.oc(x0=trajectory.xs[0], max_iter=self.oc_max_iter, tol=self.oc_tol))
        self._learned.append((demo_id, trajectory, ocp))
        self.duration_s = trajectory.horizon * trajectory.dt

    @property
    def pending_ids(self) -> list[str]:
        """Ids of the demonstrations kept for later (add(learn=False)), in arrival order."""
        return [demo_id for demo_id, _, _ in self._pending]

    @property
    def n_learned(self) -> int:
        """How many demonstrations the learner learns from."""
        return len(self._learned)

    def learn_pending(self) -> list[tuple[str, Exception]]:
        """Give the kept demonstrations to the learner, in arrival order.

        Learning goes on from the current weights with a fresh ``max_iter`` budget.

        Returns:
            (id, error) of each one the learner refused (its first solve diverged, say);
            they are forgotten.
        """
        failed = []
        pending, self._pending = self._pending, []
        for demo_id, trajectory, ocp in pending:
            try:
                self._learn(demo_id, trajectory, ocp)
            except MoirlError as exc:
                self._seen.pop(demo_id, None)
                failed.append((demo_id, exc))
        return failed

    def start_over(self, weights0, *, options: MoIrlOptions | None = None
                   ) -> list[tuple[str, Exception]]:
        """Start a new learner from ``weights0`` over every demonstration, kept ones too.

        Learning over demonstrations already learned from again (e.g. from weights restored
        by an undo), with a fresh ``max_iter`` budget; each demonstration's first solve runs
        again, its problem is reused.

        Args:
            weights0: (n,) weights to start from, > 0.
            options: MO-IRL options from now on (default the current ones).

        Returns:
            (id, error) of each demonstration the new learner refused; they are forgotten.

        Raises:
            InvalidDemonstrationError: there is no demonstration.
            InvalidWeightsError: weights0 does not fit the features.
        """
        demos = self._learned + self._pending
        if not demos:
            raise InvalidDemonstrationError('no demonstration to learn from yet')
        if options is not None:
            self.options = options
        self.learner = MoIrl(demos[0][2].feature_names, options=self.options, rng=self.rng,
                             weights0=weights0, callback=self._callback)
        self._learned, self._pending = [], demos
        return self.learn_pending()

    def _ocp(self, scene, trajectory: Trajectory) -> FeatureOCP:
        # One problem per (scene, length), built once and reused by later demonstrations;
        # every demonstration is checked against its task (joint count, dt, NaN), not only
        # the one that built the problem.
        key = (_scene_key(scene), trajectory.horizon)
        task, ocp = self._ocps.get(key) or (
            conversions.task_from_scene_msg(scene, task=self.task_name), None)
        # Checked before a new problem is built: a bad demonstration builds and keeps none.
        task.check_demonstration(trajectory, any_horizon=True)
        if ocp is None:
            ocp = task.make_ocp(x0=trajectory.xs[0], horizon=trajectory.horizon)
            # Crocoddyl's default 2 OpenMP threads per problem: on a 2-core machine shared with
            # the simulation and the recorder, one thread solved the same iterates in half
            # the wall time (docs/learning_stop.md).
            ocp.problem.nthreads = LEARNING_THREADS
            self._ocps[key] = (task, ocp)
        return ocp

    @property
    def seen_ids(self) -> set[str]:
        """Ids of the demonstrations taken (learned from, or kept for later)."""
        return set(self._seen)

    @property
    def busy(self) -> bool:
        """The learner has demonstrations and learning has not finished."""
        return (self.learner is not None and self.learner.n_demonstrations > 0
                and not self.learner.done)

    def step(self) -> IterationRecord:
        """One MO-IRL iteration."""
        if self.learner is None:
            raise InvalidDemonstrationError('no demonstration to learn from yet')
        return self.learner.step()

    def run(self) -> IrlResult:
        """Iterate until the learner stops; its result with history."""
        while self.busy:
            self.step()
        return self.learner.result()


def _fingerprint(trajectory: Trajectory) -> str:
    """Return a digest of a trajectory's numbers (states, controls, dt)."""
    digest = hashlib.sha256(np.ascontiguousarray(trajectory.xs).tobytes())
    digest.update(np.ascontiguousarray(trajectory.us).tobytes())
    digest.update(np.float64(trajectory.dt).tobytes())
    return digest.hexdigest()


def _scene_key(scene) -> tuple:
    """Return a hashable identity of a Scene message's content (rclpy or rosbags object)."""
    spec = conversions.scene_from_msg(scene)
    boxes = tuple((b.name, *b.position, *b.half_extents, *np.ravel(b.rotation))
                  for b in spec.boxes)
    goal = () if spec.goal is None else tuple(spec.goal)
    return (spec.name, spec.robot_name, boxes, goal, spec.joint_names, tuple(spec.start))
