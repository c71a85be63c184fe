"""moirl_ros.ros_domain: runs on one machine get domains no other run holds."""

import contextlib
import os
import subprocess
import sys

from moirl_ros import ros_domain
import pytest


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


UDP = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT',
       'FASTRTPS_DEFAULT_PROFILES_FILE': str(ros_domain.UDP_LOOPBACK_PROFILE)}


@pytest.mark.parametrize('environ, expected', [
    ({}, UDP),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}, UDP),
    ({'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'}, UDP),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}, {}),         # the user's choice
    ({'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}, {}),  # a profile of their own
    ({'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}, {}),
    ({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}, {}),        # not Fast DDS
    ({'FASTDDS_BUILTIN_TRANSPORTS': 'SHM'}, {}),               # the profile would override it
    ({'ROS_STATIC_PEERS': '192.0.2.2'}, {}),                   # SYSTEM_DEFAULT would drop it
])
def test_udp_loopback_applies_only_where_the_user_left_fast_dds_on_this_host(environ,
                                                                             expected,
                                                                             tmp_path):
    assert ros_domain.udp_loopback_environment(environ, cwd=tmp_path) == expected


def test_a_default_profile_in_the_working_directory_is_the_users_choice(tmp_path):
    (tmp_path / 'DEFAULT_FASTRTPS_PROFILES.xml').write_text('<profiles/>')
    assert ros_domain.udp_loopback_environment({}, cwd=tmp_path) == {}


PEER = """
import sys, time
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('udp_' + sys.argv[1])
got = []
if sys.argv[1] == 'pub':
    pub = node.create_publisher(String, 'udp_loopback_probe', 10)
else:
    node.create_subscription(String, 'udp_loopback_probe', got.append, 10)
deadline = time.monotonic() + 20
while time.monotonic() < deadline and not got:
    if sys.argv[1] == 'pub':
        pub.publish(String(data='hello'))
    rclpy.spin_once(node, timeout_sec=0.05)
shm = {line.split()[-1] for line in open('/proc/self/maps') if '/dev/shm/fastrtps' in line}
print(f'{sys.argv[1]} received={bool(got)} shm={sorted(shm)}', flush=True)
"""


def test_the_udp_loopback_profile_discovers_and_delivers_without_shared_memory():
    env = {**os.environ, **UDP}
    pub = subprocess.Popen([sys.executable, '-c', PEER, 'pub'], env=env, text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    sub = subprocess.run([sys.executable, '-c', PEER, 'sub'], env=env, text=True,
                         capture_output=True, timeout=60)
    pub.kill()
    _, pub_err = pub.communicate(timeout=30)
    assert sub.stdout.strip() == 'sub received=True shm=[]', (sub.stdout, sub.stderr, pub_err)
