"""Matplotlib figures (Agg backend: no display needed)."""

from __future__ import annotations

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402


def _scene(ax, scene) -> None:
    for ob in scene.obstacles:
        ax.add_patch(plt.Circle(ob.centre, ob.radius + ob.margin, color='0.85', zorder=0))
        ax.add_patch(plt.Circle(ob.centre, ob.radius, color='0.55', zorder=1))
    ax.plot(*scene.goal, 's', color='tab:green', ms=10, zorder=5)
    ax.set_aspect('equal')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')


def plot_learning(report, path) -> None:
    """Like the paper's Fig. 1 for one point-mass task: (top) the sampled trajectory set,
    (bottom) OC rollouts with the learned weights, the demonstration in green, rollouts that
    collide in red; plus the per-iteration cost gap and m2."""
    task = report.task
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
    ax.set_title(f'rollouts, learned weights ({100 * ev.generalization_success_rate:.0f} % ok)')
    ax = axes[2]
    hist = report.result.history
    it = [r.iteration for r in hist]
    ax.semilogy(it, [max(abs(r.cost_gap), 1e-12) for r in hist], 'o-', label='cost gap')
    ax.semilogy(it, [r.feature_distance for r in hist], 's-', label='feature distance')
    ax.set_xlabel('iteration')
    ax.set_title(f'cost ratio {ev.cost_ratio:.4f}')
    ax.legend(fontsize=8)
    ax.grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

