"""Seeded random scenes: same seed same scenes, experts that succeed, impossible ones refused."""

from moirl_ros.core import scenes
from moirl_ros.core.errors import InvalidOptionsError, InvalidSceneError
from moirl_ros.core.tasks import kuka
import numpy as np
import pytest


def test_point_mass_scenes_are_seeded_and_their_experts_succeed():
    a = scenes.random_tasks('pm', np.random.default_rng(3), 4)
    b = scenes.random_tasks('pm', np.random.default_rng(3), 4)
    other = scenes.random_tasks('pm', np.random.default_rng(4), 4)
    assert [t.scene.to_dict() for t in a.tasks] == [t.scene.to_dict() for t in b.tasks]
    assert [t.scene.to_dict() for t in a.tasks] != [t.scene.to_dict() for t in other.tasks]
    assert (a.draws, a.expert_failed, a.impossible) == (b.draws, b.expert_failed, b.impossible)
    assert a.draws == 4 + a.expert_failed + a.impossible
    names = {t.feature_names for t in a.tasks}
    assert names == {tuple(scenes.nominal_expert('pm'))}
    for task in a.tasks:
        assert task.success(task.demonstration())
        start, goal = np.array(task.scene.start), np.array(task.scene.goal)
        # The first disc lies across the straight line from start to goal.
        first = task.scene.obstacles[0]
        c = np.array(first.centre)
        u = (goal - start) / np.linalg.norm(goal - start)
        off = c - start - ((c - start) @ u) * u
        assert np.linalg.norm(off) < first.radius


def test_impossible_point_mass_limits_are_refused_with_the_counts():
    with pytest.raises(InvalidSceneError, match=r'drew 0 of 2 pm scenes in 6 draws: the '
                       r'expert failed in \d+, \d+ were impossible'):
        scenes.random_tasks('pm', np.random.default_rng(0), 2, radius=(4.5, 5.0), max_draws=6)


def test_bad_arguments_are_refused():
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidOptionsError, match="unknown scene task 'pm1'"):
        scenes.random_tasks('pm1', rng, 1)
    with pytest.raises(InvalidOptionsError, match=r"pm scenes take no limit \['boxes'\]"):
        scenes.random_tasks('pm', rng, 1, boxes=(1, 2))
    with pytest.raises(InvalidOptionsError, match='n must be >= 0'):
        scenes.random_tasks('pm', rng, -1)
    with pytest.raises(InvalidOptionsError, match=r"expert weights miss \['running/goal'\]"):
        w = scenes.nominal_expert('pm')
        del w['running/goal']
        scenes.random_tasks('pm', rng, 1, expert_weights=w)
    with pytest.raises(InvalidOptionsError, match='sigma must be'):
        scenes.perturbed_expert(scenes.nominal_expert('pm'), rng, sigma=-1.0)


def test_perturbed_experts_are_log_normal_and_seeded():
    w = scenes.nominal_expert('kuka')
    a = scenes.perturbed_expert(w, np.random.default_rng(1))
    assert a == scenes.perturbed_expert(w, np.random.default_rng(1))
    assert set(a) == set(w) and all(a[k] > 0 for k in a) and a != w
    assert scenes.perturbed_expert(w, np.random.default_rng(1), sigma=0.0) == w


def test_kuka_scenes_are_seeded_block_the_free_path_and_keep_the_features():
    a = scenes.random_tasks('kuka', np.random.default_rng(5), 1)
    b = scenes.random_tasks('kuka', np.random.default_rng(5), 1)
    assert [kuka.scene_to_dict(t.scene) for t in a.tasks] == [
        kuka.scene_to_dict(t.scene) for t in b.tasks]
    task = a.tasks[0]
    assert task.feature_names == tuple(scenes.nominal_expert('kuka'))
    assert 1 <= len(task.scene.boxes) <= 4
    assert task.success(task.demonstration())
    # The expert without the boxes would go through one of them: they matter.
    free = kuka.KukaTask(kuka.KukaScene(name='free', start=task.scene.start,
                                        goal=task.scene.goal, boxes=(),
                                        expert_weights=task.scene.expert_weights))
    assert task.collisions(free.demonstration()) > 0
