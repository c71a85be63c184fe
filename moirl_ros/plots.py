"""Matplotlib figures (Agg backend: no display needed)."""

from __future__ import annotations

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402


#: The learner's own per-iteration feature distance (IterationRecord.feature_distance). MO-IRL's
#: is its merit m2 over the demonstration's own norm, both per-feature normalised, so neither
#: the m2 nor the raw distance that `moirl learn` prints; the baselines' is the raw one.
_RAW_DISTANCE_LABEL = 'feature distance of the OC solution, ||Phi* - Phi|| / ||Phi*||'
SAMPLE_DISTANCE_LABELS = {
    'mo': 'feature distance of the sample, m2 / ||Phi*|| (per-feature normalised)',
    'is': _RAW_DISTANCE_LABEL, 'pi2': _RAW_DISTANCE_LABEL}


def _generalisation(ev) -> str:
    """' (n/N from other starts ok)' for a title, or '' without generalisation rollouts."""
    if not ev.generalization:
        return ''
    ok = sum(r.success for r in ev.generalization)
    return f' ({ok}/{len(ev.generalization)} from other starts ok)'


def _scene(ax, scene) -> None:
    for ob in scene.obstacles:
        ax.add_patch(plt.Circle(ob.centre, ob.radius + ob.margin, color='0.85', zorder=0))
        ax.add_patch(plt.Circle(ob.centre, ob.radius, color='0.55', zorder=1))
    ax.plot(*scene.goal, 's', color='tab:green', ms=10, zorder=5)
    ax.set_aspect('equal')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')


def plot_learning(report, path) -> None:
    """Like the paper's Fig. 1 for one point-mass task.

    (top) the sampled trajectory set, (bottom) OC rollouts with the learned weights, the
    demonstration in green, rollouts that collide in red; plus the per-iteration cost gap and
    m2.
    """
    task = report.task
    if hasattr(task, 'ee_positions'):          # an arm: end-effector paths (Kuka)
        plot_learning_arm(report, path)
        return
    scene = task.scene
    demo = report.demonstration
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    ax = axes[0]
    _scene(ax, scene)
    samples = report.result.samples[0] if report.result.samples else ()
    for i, tr in enumerate(samples):
        c = plt.cm.viridis(i / max(len(samples) - 1, 1))
        ax.plot(tr.xs[:, 0], tr.xs[:, 1], '-', color=c, lw=1)
    ax.plot(demo.xs[:, 0], demo.xs[:, 1], '--', color='tab:green', lw=2, label='demonstration')
    ax.set_title(f'{task.name}: sampled trajectories ({len(samples)})')
    ax.legend(loc='lower right', fontsize=8)
    ax = axes[1]
    _scene(ax, scene)
    ev = report.evaluation
    for r in (ev.rollout, *ev.generalization):
        ok = r.collisions == 0
        ax.plot(r.trajectory.xs[:, 0], r.trajectory.xs[:, 1], '-',
                color='tab:blue' if ok else 'tab:red', lw=1.2)
        ax.plot(*r.start[:2], 'o', color='k', ms=3)
    ax.plot(demo.xs[:, 0], demo.xs[:, 1], '-', color='tab:green', lw=2.5)
    ax.set_title(f'rollouts, learned weights{_generalisation(ev)}')
    ax = axes[2]
    hist = report.result.history
    it = [r.iteration for r in hist]
    ax.semilogy(it, [max(abs(r.cost_gap), 1e-12) for r in hist], 'o-', label='|cost gap|')
    ax.semilogy(it, [r.feature_distance for r in hist], 's-',
                label=SAMPLE_DISTANCE_LABELS[report.algorithm])
    ax.set_xlabel('iteration')
    ax.set_title(f'cost ratio {ev.cost_ratio:.4f}')
    ax.legend(fontsize=8)
    ax.grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_iterations(curves: dict, path, *, title: str = '', labels: dict | None = None) -> None:
    """Like the paper's Fig. 2.

    Per iteration, (left) the feature deviation of the OC trajectory, (middle) its cost
    difference to the demonstration under the learned weights, (right) under the hidden
    weights. Iterative learners are lines with a dashed vertical line where they stop; a
    one-shot learner (PI2-IRL, a single point) is a red dashed horizontal line, as in the
    paper.

    Args:
        curves: algorithm -> {'iteration', 'feature_distance', 'cost_gap',
            'expert_cost_gap'}, each a (K,) sequence (moirl_ros.reproduce.Curves.to_json).
        path: PNG file.
        title: figure title.
        labels: algorithm -> legend label.
    """
    import numpy as np
    labels = labels or {}
    keys = (('feature_distance', r'$\|\Phi^\star - \tilde\Phi\| / \|\Phi^\star\|$'),
            ('cost_gap', r'$|w^T(\Phi^\star - \tilde\Phi)| / w^T\Phi^\star$'),
            ('expert_cost_gap', r'$w^{\star T}(\tilde\Phi - \Phi^\star) \times 10^4$'))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    colours = {'mo': 'tab:blue', 'is': 'tab:orange', 'pi2': 'tab:red'}
    for ax, (key, ylabel) in zip(axes, keys):
        # The hidden-weight cost gap keeps its sign (below 0: the rollout is cheaper under w*
        # than the demonstration, another local optimum): a symmetric log scale shows both.
        signed = key == 'expert_cost_gap'
        values = [np.asarray(c[key], dtype=float) for c in curves.values()]
        for (algo, c), y in zip(curves.items(), values):
            it = np.asarray(c['iteration'], dtype=float)
            y = y if signed else np.where(np.abs(y) > 0, np.abs(y), np.nan)
            colour = colours.get(algo)
            label = labels.get(algo, algo)
            if it.size == 1:
                ax.axhline(y[0], ls='--', color=colour or 'tab:red', label=label)
                continue
            ax.plot(it, y, 'o-', ms=3, color=colour, label=label)
            ax.axvline(it[-1], ls=':', color=colour or '0.5', lw=1)
        if signed:
            magnitudes = np.abs(np.concatenate(values)) if values else np.zeros(0)
            magnitudes = magnitudes[np.isfinite(magnitudes) & (magnitudes > 0)]
            floor = magnitudes.min() if magnitudes.size else 1.0
            ax.set_yscale('symlog', linthresh=10.0 ** np.floor(np.log10(floor)))
            ax.axhline(0.0, color='0.3', lw=0.8)
        else:
            ax.set_yscale('log')
        ax.set_xlabel('iteration')
        ax.set_ylabel(ylabel)
        ax.grid(True, which='both', alpha=0.3)
    axes[0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


#: Projections of the arm figure: (title, world axes shown).
_ARM_VIEWS = (('top view', (0, 1)), ('side view', (0, 2)))


def _boxes(ax, boxes, axes) -> None:
    """Boxes projected on the world axes (i, j): the convex hull of their 8 corners."""
    import numpy as np
    from scipy.spatial import ConvexHull
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    for box in boxes:
        corners = box.position + (signs * box.half_extents) @ box.rotation.T   # (8, 3)
        pts = corners[:, list(axes)]
        hull = pts[ConvexHull(pts).vertices]
        ax.add_patch(plt.Polygon(hull, color='0.6', alpha=0.6, zorder=1))
        ax.text(*pts.mean(axis=0), box.name, fontsize=7, ha='center', va='center', zorder=2)


def plot_learning_arm(report, path) -> None:
    """Like the paper's Fig. 1 for an arm task (Kuka).

    End-effector paths in a top (x-y) and a side (x-z) projection with the boxes. Top row:
    the sampled trajectories and the demonstration (green); bottom row: OC rollouts with the
    learned weights from the demonstration's start and the generalisation starts (blue, red
    when colliding) and the demonstration; right: per-iteration cost gap and feature
    distance, and the learned weights normalised by their maximum.
    """
    import numpy as np
    task = report.task
    ev = report.evaluation
    demo_p = task.ee_positions(report.demonstration)
    goal = np.asarray(task.scene.goal)
    fig, axes = plt.subplots(2, 3, figsize=(16, 9.5))
    samples = report.result.samples[0] if report.result.samples else ()
    for col, (view, ij) in enumerate(_ARM_VIEWS):
        for row in (0, 1):
            ax = axes[row, col]
            _boxes(ax, task.scene.boxes, ij)
            if row == 0:
                for k, tr in enumerate(samples):
                    p = task.ee_positions(tr)
                    ax.plot(p[:, ij[0]], p[:, ij[1]], '-', lw=1,
                            color=plt.cm.viridis(k / max(len(samples) - 1, 1)))
                ax.set_title(f'{task.name} ({task.robot.name}), {view}: sampled trajectories '
                             f'({len(samples)})')
            else:
                for r in (ev.rollout, *ev.generalization):
                    p = task.ee_positions(r.trajectory)
                    ax.plot(p[:, ij[0]], p[:, ij[1]], '-', lw=1.2,
                            color='tab:blue' if r.collisions == 0 else 'tab:red')
                    ax.plot(p[0, ij[0]], p[0, ij[1]], 'o', color='k', ms=3)
                ax.set_title(f'{view}: rollouts, learned weights{_generalisation(ev)}')
            ax.plot(demo_p[:, ij[0]], demo_p[:, ij[1]], '--' if row == 0 else '-',
                    color='tab:green', lw=2.2, label='demonstration')
            ax.plot(goal[ij[0]], goal[ij[1]], '*', color='tab:green', ms=14, zorder=5)
            ax.set_aspect('equal', adjustable='datalim')
            ax.set_xlabel('xyz'[ij[0]] + ' [m]')
            ax.set_ylabel('xyz'[ij[1]] + ' [m]')
    axes[0, 0].legend(loc='best', fontsize=8)
    ax = axes[0, 2]
    hist = report.result.history
    it = [r.iteration for r in hist]
    ax.semilogy(it, [max(abs(r.cost_gap), 1e-12) for r in hist], 'o-', label='|cost gap|')
    ax.semilogy(it, [r.feature_distance for r in hist], 's-',
                label=SAMPLE_DISTANCE_LABELS[report.algorithm])
    ax.set_xlabel('iteration')
    ax.set_title(f'cost ratio {ev.cost_ratio:.4f}, collisions {ev.collisions}')
    ax.legend(fontsize=8)
    ax.grid(True, which='both', alpha=0.3)
    ax = axes[1, 2]
    w = report.result.normalized_weights()
    ax.barh(range(len(w)), [max(v, 1e-8) for v in w.values()], color='tab:blue')
    ax.set_yticks(range(len(w)), [n.replace('obstacle_', 'ob_').replace('iiwa_', '')
                                  for n in w], fontsize=6)
    ax.set_xscale('log')
    ax.invert_yaxis()
    ax.set_title('learned weights / max')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_render(image, path, *, legend: dict, title: str = '') -> None:
    """Plot an offscreen render with its colour legend, so the PNG explains itself.

    Args:
        image: (H, W, 3) uint8 RGB render (sim_bridge.mujoco_sim.MujocoSim.image).
        path: output PNG.
        legend: label -> RGB(A) colour in [0, 1], one per drawn path, in drawing order.
        title: figure title.
    """
    from matplotlib.lines import Line2D
    h, w = image.shape[:2]
    fig, ax = plt.subplots(figsize=(w / 100, h / 100 + 0.4))
    ax.imshow(image)
    ax.set_axis_off()
    handles = [Line2D([], [], color=tuple(c[:3]), lw=3, label=label)
               for label, c in legend.items()]
    if handles:
        ax.legend(handles=handles, loc='upper right', fontsize=9, framealpha=0.85)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout(pad=0.2)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def render_task_paths(path, task, q, paths: dict, *, colours=None, title: str = '') -> None:
    """Render a MuJoCo offscreen picture of an arm task, with a legend (:func:`plot_render`).

    The picture: the arm at q, the boxes, the goal and end-effector paths.

    Args:
        path: output PNG.
        task: an arm task (robot, scene boxes and goal).
        q: (nq,) configuration the arm is drawn in.
        paths: label -> (N, 3) end-effector positions, drawn in order.
        colours: RGBA per path; default sim_bridge.mujoco_sim.PATH_COLOURS in turn.

    Raises:
        RenderError: no OpenGL backend.
    """
    from moirl_ros.robots import Scene
    from sim_bridge.mujoco_sim import PATH_COLOURS, MujocoSim
    colours = list(colours or PATH_COLOURS[:len(paths)])
    sim = MujocoSim(task.robot, Scene(boxes=tuple(task.scene.boxes), goal=task.scene.goal),
                    q0=q)
    image = sim.image(paths=list(paths.values()), colours=colours, width=800, height=600)
    plot_render(image, path, legend=dict(zip(paths, colours)), title=title)


def plot_teaching_demo(path, task, status, arrays, *,
                       colours=('tab:green', 'tab:blue')) -> None:
    """Plot the teaching demo's figure.

    MO-IRL's learning curves as irl_node published them, and the demonstrated and executed
    end-effector paths in a top and a side projection.

    Args:
        path: output PNG.
        task: the Kuka task (boxes, goal).
        status: moirl_msgs/IrlStatus messages in order (iteration, m2, cost_gap,
            step_accepted).
        arrays: 'demo_ee' and 'exec_ee', (N, 3) end-effector positions.
        colours: matplotlib colours of the demonstration and the execution.
    """
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    its = [s.iteration for s in status]
    ax = axes[0]
    ax.semilogy(its, [max(s.m2, 1e-12) for s in status], 'o-',
                # Not irl_node's logged 'feature distance', which is m2 / ||Phi*||.
                label='m2: normalised ||Phi* - Phi||')
    ax.semilogy(its, [max(abs(s.cost_gap), 1e-12) for s in status], 's-',
                label='|cost gap| (relative; converged below 1 %)')
    for s in status:
        if not s.step_accepted:
            ax.axvline(s.iteration, color='r', alpha=0.2)
    ax.set_xlabel('MO-IRL iteration')
    ax.set_title('learning curves (red: rejected steps)')
    ax.legend(fontsize='small')
    demo_colour, exec_colour = colours
    for ax, (view, ij) in zip(axes[1:], _ARM_VIEWS):
        _boxes(ax, task.scene.boxes, ij)
        ax.plot(*arrays['demo_ee'][:, ij].T, '-', color=demo_colour, lw=2,
                label='demonstration (expert)')
        ax.plot(*arrays['exec_ee'][:, ij].T, '--', color=exec_colour, lw=2,
                label='executed (learned)')
        ax.plot(task.scene.goal[ij[0]], task.scene.goal[ij[1]], '*', color=demo_colour, ms=15,
                label='goal')
        ax.set_aspect('equal', adjustable='datalim')
        ax.set_xlabel('xyz'[ij[0]] + ' [m]')
        ax.set_ylabel('xyz'[ij[1]] + ' [m]')
        ax.set_title(f'end-effector paths, {view}')
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
