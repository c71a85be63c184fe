"""moirl_ros.teach.console: grouping, bars and the change each take made."""

from __future__ import annotations

from moirl_ros.teach.console import (bar_fraction, console_html, DECADES, feature_group,
                                     group_features, WeightVersion)
import pytest


def test_features_are_grouped_goal_regularisation_then_obstacles_per_link():
    names = ['running/obstacle_iiwa_link_7_pillar', 'terminal/goal', 'running/xreg',
             'running/obstacle_iiwa_link_4', 'running/ureg', 'running/goal',
             'running/obstacle_iiwa_link_4_pillar']
    groups = group_features(names)
    assert [g for g, _ in groups] == ['goal', 'regularisation', 'obstacles: iiwa_link_4',
                                      'obstacles: iiwa_link_7']
    assert groups[0][1] == ['terminal/goal', 'running/goal']
    assert groups[2][1] == ['running/obstacle_iiwa_link_4', 'running/obstacle_iiwa_link_4_pillar']
    assert feature_group('running/obstacle_iiwa_link_7_pillar') == (
        'obstacles: iiwa_link_7', 'running pillar')
    assert feature_group('running/obstacle_iiwa_link_4') == ('obstacles: iiwa_link_4', 'running')


def test_bars_are_logarithmic_over_the_decades_below_the_largest():
    assert bar_fraction(1.0, 1.0) == 1.0
    assert bar_fraction(10.0 ** -DECADES, 1.0) == 0.0
    assert bar_fraction(1e-3, 1.0) == pytest.approx(1.0 - 3.0 / DECADES)
    assert bar_fraction(0.0, 1.0) == 0.0
    assert bar_fraction(1e-12, 1.0) == 0.0


def test_the_console_shows_how_the_newest_take_moved_each_weight():
    v1 = WeightVersion(1, {'running/goal': 1e-2, 'running/xreg': 1e-3}, take='demo-0001')
    v2 = WeightVersion(2, {'running/goal': 2e-2, 'running/xreg': 1e-3}, take='demo-0001')
    v3 = WeightVersion(3, {'running/goal': 1e-2, 'running/xreg': 1e-3}, take='demo-0002')
    page = console_html([v1, v2, v3])
    assert 'version 3' in page and 'demo-0002' in page
    assert 'change against version 2' in page      # the last version of the take before
    assert '/2' in page and '=' in page            # goal halved, xreg unchanged
    # After an undo the console shows the version the learner went back to.
    assert 'version 1' in console_html([v1, v2, v3], current=1)


def test_no_weights_says_what_to_do():
    assert 'record a take' in console_html([])
