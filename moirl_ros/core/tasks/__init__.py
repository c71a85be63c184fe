"""Task registry: ``get_task(name, **options) -> Task``.

Tasks register by import path and are imported lazily, so a task module may be added (e.g.
'moirl_ros.core.tasks.kuka' defining ``make_task(name, **options)``) without this file
changing, and a task whose dependencies are missing does not break the others.
"""

from __future__ import annotations

import importlib
import inspect

from moirl_ros.core.errors import InvalidOptionsError, InvalidSceneError

#: name -> module path; the module defines ``make_task(name, **options) -> Task``.
TASKS: dict[str, str] = {
    'pm1': 'moirl_ros.core.tasks.pointmass',
    'pm2': 'moirl_ros.core.tasks.pointmass',
    'pm3': 'moirl_ros.core.tasks.pointmass',
    'kuka': 'moirl_ros.core.tasks.kuka',
    'kuka_changed': 'moirl_ros.core.tasks.kuka',
}

#: The tasks of a robot arm: their scenes and demonstrations travel as messages (Scene,
#: JointState, Demonstration), so the nodes and ``moirl learn --bag`` take only these.
ARM_TASKS = ('kuka', 'kuka_changed')


def check_arm_task(name: str, *, what: str = 'task') -> None:
    """Raise InvalidOptionsError unless name is one of ARM_TASKS."""
    if name not in ARM_TASKS:
        kind = 'a point-mass task with no robot' if name in TASKS else 'unknown'
        raise InvalidOptionsError(f'{what} {name!r} is {kind}: scenes and demonstrations '
                                  f'from messages need an arm task ({", ".join(ARM_TASKS)})')


def get_task(name: str, **options):
    """Build a registered task.

    Args:
        name: a registered task name (a key of TASKS).
        **options: passed to the task module's ``make_task``.

    Raises:
        InvalidSceneError: unknown name, or the task module is not available.
        InvalidOptionsError: an option that the task does not take (``joint_limits`` of a
            point-mass task, say).
    """
    if name not in TASKS:
        raise InvalidSceneError(f'unknown task {name!r}; known: {", ".join(TASKS)}')
    try:
        module = importlib.import_module(TASKS[name])
    except ModuleNotFoundError as exc:
        raise InvalidSceneError(f'task {name!r} is not available: {exc}') from exc
    taken = [p.name for p in inspect.signature(module.make_task).parameters.values()
             if p.kind is inspect.Parameter.KEYWORD_ONLY]
    unknown = sorted(set(options) - set(taken))
    if unknown:
        raise InvalidOptionsError(f'task {name!r} takes no option {", ".join(unknown)}; '
                                  f'it takes {", ".join(taken) or "none"}')
    return module.make_task(name, **options)
