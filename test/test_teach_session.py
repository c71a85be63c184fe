"""moirl_ros.teach.session: who holds the arm through the teaching cycle, and corrections."""

from __future__ import annotations

from moirl_ros.teach.session import Mode, TeachSession
import pytest


class Recorded:
    """Actions that record the requests the session makes, in order."""

    def __init__(self):
        self.calls: list[str] = []

    def __getattr__(self, name):
        def call(*args):
            self.calls.append(name + (f'({args[0]})' if args else ''))
        return call


@pytest.fixture
def session():
    clock = iter(float(t) for t in range(100, 200))
    return TeachSession(Recorded(), clock=lambda: next(clock))


def test_a_take_is_recorded_with_the_person_holding_the_arm(session):
    assert session.record().accepted
    assert session.mode is Mode.RECORDING
    assert session.actions.calls == ['guide_enable(True)', 'record_start']
    assert not session.record().accepted          # already recording
    assert session.stop().accepted
    assert session.mode is Mode.GUIDING
    assert session.actions.calls[-1] == 'record_stop'
    assert not session.stop().accepted            # nothing to stop


def test_execute_hands_the_arm_to_the_mpc_from_the_start(session):
    session.record()
    assert not session.execute().accepted         # a take in progress
    session.stop()
    session.actions.calls.clear()
    assert session.execute().accepted
    assert session.actions.calls == ['guide_enable(False)', 'sim_reset', 'mpc_enable(True)']
    assert session.mode is Mode.EXECUTING
    session.actions.calls.clear()
    assert session.reset().accepted
    assert session.actions.calls == ['mpc_enable(False)', 'sim_reset']
    assert session.mode is Mode.IDLE


def test_a_correction_is_recorded_and_its_latency_measured(session):
    session.execute()
    session.on_active_weights(50.0, [1.0, 2.0])   # what the MPC acts on before
    session.actions.calls.clear()
    assert session.grab().accepted
    assert session.mode is Mode.CORRECTING
    assert session.actions.calls == ['mpc_enable(False)', 'guide_enable(True)', 'record_start']
    session.actions.calls.clear()
    assert session.release().accepted             # at clock 100
    assert session.actions.calls == ['record_stop', 'guide_enable(False)', 'mpc_enable(True)']
    assert session.mode is Mode.EXECUTING
    # The old weights again (the MPC re-enabled) and a stamp before the release: not it.
    assert session.on_active_weights(100.5, [1.0, 2.0]) is None
    assert session.on_active_weights(99.0, [3.0, 2.0]) is None
    assert session.on_active_weights(100.75, [3.0, 2.0]) == pytest.approx(0.75)
    assert session.on_active_weights(101.0, [4.0, 2.0]) is None   # measured once
    assert session.correction_latencies == [pytest.approx(0.75)]
    assert 'last 0.75 s' in session.latency_text()


def test_grabbing_while_idle_guides_without_recording(session):
    assert session.grab().accepted
    assert session.mode is Mode.GUIDING
    assert session.actions.calls == ['guide_enable(True)']
    assert not session.grab().accepted
    assert not session.release().accepted         # no correction to end
    assert session.record().accepted              # the person already holds the arm
    assert session.actions.calls[-1] == 'record_start'
    assert 'guide_enable(True)' not in session.actions.calls[1:]
