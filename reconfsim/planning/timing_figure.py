"""The figure of a time-optimal timing (``plan --time-optimal --figure FILE.png``): s(t) of each
segment and s.(s) against the limit curve (the largest s. each point allows) of the optimum,
and the written timing's feedforward torques against the motors' efforts, along the path's
time. SI units; motors in theta order."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def timing_figure(tp, sc, path: Path) -> Path:
    """Draw ``tp`` (a :class:`reconfsim.planning.time_optimal.TimedPlan`) of scenario ``sc``
    to ``path`` (written atomically)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..output.figures import DPI, save

    opt = tp.optimal
    motors = sc.arm.active
    fig = Figure(figsize=(8.0, 9.5), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1)
    offset = 0.0
    for k, seg in enumerate(opt.segments):
        label = f"segment {k + 1}"
        axes[0].plot(offset + seg.t, seg.points.s + k, label=label)
        line, = axes[1].plot(seg.points.s + k, seg.sd, label=f"{label}: s.")
        axes[1].plot(seg.points.s + k, seg.limit, "--", color=line.get_color(), lw=0.8,
                     label=f"{label}: limit curve")
        offset += seg.duration
    offset = 0.0
    for k, seg in enumerate(tp.written.segments):  # the torques the written scenario applies
        t_mid = offset + np.repeat(seg.t, 2)[1:-1]
        tau = np.empty((2 * len(seg.t) - 2, len(motors)))
        tau[0::2], tau[1::2] = seg.torque_start, seg.torque_end
        for j, m in enumerate(motors):
            axes[2].plot(t_mid, tau[:, j] / opt.effort[j], lw=0.9,
                         color=f"C{j}", label=m if k == 0 else None)
        offset += seg.duration
    axes[0].set(xlabel="t [s]", ylabel="s (segment index + s)",
                title=f"{sc.name}: time-optimal timing, {opt.duration:.3f} s "
                      f"(lower bound {opt.lower_bound:.3f} s)")
    axes[1].set(xlabel="s (segment index + s)", ylabel="s. [1/s]",
                title="path speed against the limit curve (motors' effort, joints' speed)")
    for level in (1.0, -1.0):
        axes[2].axhline(level, color="k", lw=0.6)
        axes[2].axhline(level * (1 - tp.headroom), color="k", lw=0.6, ls=":")
    axes[2].set(xlabel="t [s]", ylabel="tau / effort",
                title=f"the written timing's feedforward ({tp.written.duration:.3f} s, "
                      f"{100 * (1 - tp.headroom):g} % of each effort: dotted) against the limits")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[1].legend(fontsize=7)
    axes[2].legend(fontsize=7, ncol=len(motors))
    save(fig, Path(path))
    return Path(path)
