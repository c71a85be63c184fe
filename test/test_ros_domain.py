"""moirl_ros.ros_domain: runs on one machine get domains no other run holds."""

import contextlib
import os

import pytest

from moirl_ros import ros_domain


def test_reservations_never_share_a_domain_nor_take_the_by_hand_one():
    own = int(os.environ['ROS_DOMAIN_ID'])          # this test run's reservation
    held = []
    with contextlib.ExitStack() as stack:
        with pytest.raises(RuntimeError, match='every ROS domain in 1-100 is reserved'):
            while True:          # until every free domain is held (this run's own is held)
                held.append(stack.enter_context(ros_domain.local_domain()))
                assert os.environ['ROS_DOMAIN_ID'] == str(held[-1])
    assert len(set(held)) == len(held) and set(held) <= set(range(1, 101))
    assert ros_domain.BY_HAND_DOMAIN not in held
    assert own not in held and os.environ['ROS_DOMAIN_ID'] == str(own)   # restored
    assert len(held) >= 90               # other runs on the machine may hold a few
    # Released with the with: one can be reserved again.
    with ros_domain.local_domain() as again:
        assert 1 <= again <= 100


def test_a_given_domain_is_used_as_it_is():
    own = os.environ['ROS_DOMAIN_ID']
    with ros_domain.local_domain('7') as domain:
        assert domain == 7 and os.environ['ROS_DOMAIN_ID'] == '7'
    assert os.environ['ROS_DOMAIN_ID'] == own
