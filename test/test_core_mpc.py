"""The model-predictive controller on the Kuka task (ROS-free, real Crocoddyl)."""

from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import InvalidDemonstrationError, InvalidWeightsError
from moirl_ros.core.mpc import ModelPredictiveController
from moirl_ros.core.tasks import get_task
import numpy as np
import pinocchio as pin
import pytest


@pytest.fixture(scope='module')
def task():
    return get_task('kuka')


def controller(task, *, knots=10, min_horizon_s=0.2, **options):
    ocp = task.make_ocp(horizon=knots, dt=task.duration_s / knots)
    ocp.set_weights(task.expert_weights)
    return ModelPredictiveController(ocp, duration_s=task.duration_s,
                                     min_horizon_s=min_horizon_s, **options)


def test_a_stalled_controller_pauses_the_task_clock(task):
    """Ticks later than max_tick_gap_s advance the task by max_tick_gap_s only."""
    mpc = controller(task, max_tick_gap_s=0.05)
    mpc.prepare(task.x0)
    assert mpc.step(task.x0, now_s=10.0).time_left_s == pytest.approx(task.duration_s)
    assert mpc.step(task.x0, now_s=10.02).time_left_s == pytest.approx(task.duration_s - 0.02)
    assert mpc.step(task.x0, now_s=10.52).time_left_s == pytest.approx(task.duration_s - 0.07)
    assert mpc.step(task.x0, now_s=10.53).time_left_s == pytest.approx(task.duration_s - 0.08)
    assert mpc.clock_wait_s == pytest.approx(0.45)
    # A clock that goes back (a reset simulation) holds the task where it is.
    assert mpc.step(task.x0, now_s=3.0).time_left_s == pytest.approx(task.duration_s - 0.08)
    assert mpc.step(task.x0, now_s=3.01).time_left_s == pytest.approx(task.duration_s - 0.09)
    mpc.restart()
    assert mpc.clock_wait_s == 0.0
    assert mpc.step(task.x0, now_s=20.0).time_left_s == pytest.approx(task.duration_s)
    with pytest.raises(ValueError, match='max_tick_gap_s must be > 0 or None'):
        ModelPredictiveController(mpc.ocp, duration_s=1.0, max_tick_gap_s=0.0)


def test_horizon_shrinks_to_the_task_end_then_recedes(task):
    mpc = controller(task)
    mpc.prepare(task.x0)
    assert mpc.last.time_left_s == pytest.approx(task.duration_s)
    # The first tick starts the task clock, whenever it comes after prepare().
    assert mpc.step(task.x0, now_s=100.0).time_left_s == pytest.approx(task.duration_s)
    assert mpc.step(task.x0, now_s=100.4).time_left_s == pytest.approx(task.duration_s - 0.4)
    assert mpc.ocp.dt == pytest.approx((task.duration_s - 0.4) / 10)
    assert mpc.step(task.x0, now_s=105.0).time_left_s == pytest.approx(0.2)


def test_weights_change_in_place(task):
    mpc = controller(task)
    problem = mpc.ocp.problem
    w = np.array(task.expert_weights) * 2.0
    mpc.set_weights(w)
    assert mpc.ocp.problem is problem
    np.testing.assert_array_equal(mpc.ocp.weights, w)
    with pytest.raises(InvalidWeightsError, match='negative'):
        mpc.set_weights(-w)
    with pytest.raises(InvalidWeightsError, match='every weight is 0: there is no cost'):
        mpc.set_weights(0.0 * w)
    np.testing.assert_array_equal(mpc.ocp.weights, w)  # the rejected ones changed nothing


def test_position_error_is_the_largest_joint_distance_from_the_plan(task):
    mpc = controller(task)
    x = np.r_[task.scene.start, np.zeros(7)]
    step = mpc.prepare(x)
    assert step.position_error(x) == 0.0
    later = 0.5 * step.plan.dt
    q_later = 0.5 * (step.plan.xs[0, :7] + step.plan.xs[1, :7])   # linear between knots
    moved = np.r_[q_later + np.r_[0.3, np.zeros(6)], np.full(7, 9.0)]  # velocities ignored
    assert step.position_error(moved, later) == pytest.approx(0.3)


def test_bad_state_is_rejected(task):
    mpc = controller(task)
    with pytest.raises(InvalidDemonstrationError, match='14 finite numbers'):
        mpc.step(np.full(14, np.nan), now_s=0.0)
    with pytest.raises(InvalidDemonstrationError, match='14 finite numbers'):
        mpc.step(np.zeros(7), now_s=0.0)


@pytest.mark.parametrize('stall_s', [0.0, 0.5])
def test_closed_loop_reaches_the_goal_without_collision(task, stall_s):
    """Real-time iteration against the arm's own dynamics (Pinocchio ABA at 1 kHz).

    With stall_s, the controller stalls that long after its second tick while the arm is held
    where it is (as sim_node holds it without commands): the task clock waits.
    """
    mpc = controller(task, max_tick_gap_s=0.1)
    model, data = task.model, task.model.createData()
    q, v, t = task.scene.start.copy(), np.zeros(model.nv), 0.0
    mpc.prepare(np.r_[q, v])
    states = []
    for tick in range(150 + int(stall_s * 100)):  # 1.5 s at 100 Hz, and the stall
        if tick == 2 and stall_s:
            v = np.zeros(model.nv)
            for _ in range(int(stall_s * 100)):
                t += 0.01
                states.append(np.r_[q, v])
        step = mpc.step(np.r_[q, v], now_s=t)
        plan_time = t
        for _ in range(10):
            tau = step.torque(np.r_[q, v], t - plan_time)
            v = v + 1e-3 * pin.aba(model, data, q, v, tau)
            q = q + 1e-3 * v
            t += 1e-3
        states.append(np.r_[q, v])
    pin.framesForwardKinematics(model, data, q)
    assert np.linalg.norm(data.oMf[task.robot.ee_frame_id].translation - task.scene.goal) < 0.02
    xs = np.array(states)
    traj = type(task.demonstration())(xs=xs, us=np.zeros((len(xs) - 1, model.nv)), dt=0.01)
    assert task.collisions(traj) == 0


def test_prepare_starts_from_a_guide_stretched_to_the_task(task):
    """The demonstration as the first solve's initial guess.

    One SQP iteration from it stays at it (it is the optimum of these weights), one from
    standing still does not; a guide of another size is refused.
    """
    demo = task.demonstration()
    guided, cold = controller(task, knots=50), controller(task, knots=50)
    guided.first_iterations = cold.first_iterations = 1
    plan = guided.prepare(task.x0, guide=demo).plan
    stand = cold.prepare(task.x0).plan
    on_demo = demo.xs[::2]                                  # 100 knots -> the plan's 50
    np.testing.assert_allclose(plan.xs[0], task.x0)
    assert np.abs(plan.xs - on_demo).max() < 0.05
    assert np.abs(stand.xs - on_demo).max() > 0.2
    # A guide of another duration is stretched over the task's (not cut at its length).
    slow = Trajectory(xs=demo.xs, us=demo.us, dt=2 * demo.dt)
    plan = guided.prepare(task.x0, guide=slow).plan
    assert np.abs(plan.xs - on_demo).max() < 0.05
    with pytest.raises(InvalidDemonstrationError, match='guide has 7 states'):
        guided.prepare(task.x0, guide=Trajectory(xs=demo.xs[:, :7], us=demo.us, dt=demo.dt))


def test_the_hold_pays_the_terminal_terms_as_a_rate(task):
    """The hold pays the terminal terms as a rate.

    After the task time every terminal term is added to its running twin at the rate
    w_T / hold_horizon_s; new weights during the hold get it too; restart() takes it off;
    hold_terminal_cost=False keeps the task's weights.
    """
    mpc = controller(task)
    names = list(mpc.ocp.feature_names)
    w = np.array(task.expert_weights, dtype=float)
    run_goal, term_goal = names.index('running/goal'), names.index('terminal/goal')
    mpc.prepare(task.x0)
    mpc.step(task.x0, now_s=0.0)
    assert not mpc.holding
    np.testing.assert_array_equal(mpc.ocp.weights, w)
    mpc.step(task.x0, now_s=task.duration_s)                 # the task time is over
    assert mpc.holding
    held = mpc.ocp.weights
    assert held[run_goal] == pytest.approx(w[run_goal] + w[term_goal] / mpc.hold_horizon_s)
    terminal = [i for i, n in enumerate(names) if n.startswith('terminal/')]
    ureg = names.index('running/ureg')                       # no terminal twin
    np.testing.assert_array_equal(held[terminal + [ureg]], w[terminal + [ureg]])
    mpc.set_weights(2 * w)
    np.testing.assert_allclose(mpc.ocp.weights, 2 * held)
    mpc.restart()
    assert not mpc.holding
    np.testing.assert_array_equal(mpc.ocp.weights, 2 * w)
    plain = ModelPredictiveController(mpc.ocp, duration_s=task.duration_s,
                                      hold_terminal_cost=False)
    plain.prepare(task.x0)
    plain.step(task.x0, now_s=0.0)
    plain.step(task.x0, now_s=task.duration_s)
    assert not plain.holding
    np.testing.assert_array_equal(plain.ocp.weights, 2 * w)
