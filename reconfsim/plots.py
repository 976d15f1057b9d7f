"""The paper's figures (Figs. 4-8), the validation plots and a sweep's maps, as PNG files,
written atomically.

Speed: figures are drawn on ``matplotlib.figure.Figure`` with the Agg canvas (no pyplot, no
window), with fixed margins instead of a layout pass, and each line is decimated to at most
:data:`MAX_POINTS` vertices that keep every local minimum and maximum (a min/max envelope per
bucket): at 110 dpi a 7-inch axis has ~700 pixel columns, so the picture is the same.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .results import write_bytes_atomic

# Vertices per plotted line: twice the axis width in pixels at 110 dpi, so the min/max envelope
# per pixel column is kept.
MAX_POINTS = 2000
DPI = 110


def decimate(t: np.ndarray, y: np.ndarray, n: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced to about n samples: the first, last, and each bucket's min and max, in
    time order (peaks and crossings survive; a plot of it looks like the full line)."""
    if len(t) <= n:
        return t, y
    width = -(-len(t) // (n // 2))  # samples per bucket, so at most n // 2 buckets
    full = len(t) // width * width
    blocks = y[:full].reshape(-1, width)
    start = np.arange(0, full, width)
    idx = np.concatenate(([0, len(t) - 1], start + blocks.argmin(axis=1),
                          start + blocks.argmax(axis=1), np.arange(full, len(t))))
    idx = np.unique(idx)
    return t[idx], y[idx]


def _figure(nrows: int = 1):
    """A Figure with nrows stacked axes sharing x, with fixed margins in inches."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    height = 2.6 + 1.6 * nrows
    fig = Figure(figsize=(7.0, height), dpi=DPI)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=0.8 / 7.0, right=1 - 0.15 / 7.0, bottom=0.5 / height,
                        top=1 - 0.35 / height, hspace=0.45 / (1.6 + 0.9))
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)
    return fig, axes[:, 0]


class _Reused:
    """``_figure(nrows)`` that returns the same Figure for each row count, its axes cleared of
    the previous plot: the axes and their ticks are built once, ~30 % of a figure's time."""

    def __init__(self):
        self._figures: dict[int, tuple] = {}

    def __call__(self, nrows: int = 1):
        if nrows not in self._figures:
            self._figures[nrows] = _figure(nrows)
            return self._figures[nrows]
        fig, axes = self._figures[nrows]
        for ax in axes:
            for artist in [*ax.lines, *ax.collections, *ax.texts]:
                artist.remove()
            if ax.get_legend() is not None:
                ax.get_legend().remove()
            ax.set_title("", fontsize=10, y=1.0)
            ax.set_xlabel("")
            ax.set_ylabel("")
            ax.set_yscale("linear")
            ax.set_prop_cycle(None)  # colours start again from C0
            ax.relim()
            ax.autoscale()
        return fig, axes


def _save(fig, path: Path) -> None:
    # zlib level 1: half the encoding time of the default 6 (15 vs 29 ms), files ~16 % larger
    write_bytes_atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=DPI,
                                                    pil_kwargs={"compress_level": 1}))


def _plot(ax, t, y, semilogy: bool = False, **kw):
    t, y = decimate(t, y)
    return (ax.semilogy if semilogy else ax.plot)(t, y, **kw)


def _lines(ax, t, ys, labels, ylabel, title=None):
    for y, label in zip(ys, labels):
        _plot(ax, t, y, label=label)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=8)  # "best" searches the lines: ~15 % of a draw
    if title:
        ax.set_title(title, fontsize=10, y=1.0)  # a fixed y skips the title's layout pass


def energy_figures(run: dict, folder: Path) -> list[Path]:
    """K(t) - K0 and |Phi|(t) of a free (Sec. 3.1) run."""
    folder.mkdir(parents=True, exist_ok=True)
    t, K = run["t"], run["kinetic_energy"]
    fig, (ax1, ax2) = _figure(2)
    _plot(ax1, t, K - K[0])
    ax1.set_ylabel("K - K0 [J]")
    ax1.set_title(f"Kinetic energy, Eq. (20): K0 = {K[0]:.3g} J, std K = {K.std():.2e} J "
                  "(paper: 2.4e-5 J)", fontsize=10, y=1.0)
    ax1.grid(True, alpha=0.3)
    rows = run["constrained_directions"]
    _plot(ax2, t, np.maximum(np.linalg.norm(run["phi"][:, rows], axis=1), 1e-18), semilogy=True)
    ax2.set_ylabel("|Phi| [m, rad]")
    ax2.set_xlabel("t [s]")
    ax2.grid(True, alpha=0.3)
    paths = [folder / "energy.png"]
    _save(fig, paths[0])
    return paths + clearance_figure(run, folder)


# Fig. 7's first panel: the transient after the step in psi_d [s]; the second panel's torque axis is
# scaled to the rest of the run, so the slow phase is not one flat line under the t = 0 peak.
TRANSIENT_S = 2.0


def _torque_figure(t, tau, active, joints, path: Path) -> None:
    """Fig. 7 in two panels: the first TRANSIENT_S seconds, and the whole run scaled to t > that."""
    import matplotlib

    matplotlib.use("Agg")  # files only; never open a window
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.0, 5.8))  # own time axes, not shared
    fig.subplots_adjust(left=0.11, right=0.97, top=0.94, bottom=0.08, hspace=0.45)
    early = t <= min(TRANSIENT_S, t[-1])
    _lines(ax1, t[early], [tau[early, i] for i in active], [joints[i] for i in active],
           "tau [N m]", f"Fig. 7: active joint torques, first {t[early][-1]:g} s")
    ax1.set_xlabel("t [s]")
    for i in active:  # same colours as the first panel, no second legend
        _plot(ax2, t, tau[:, i])
    _lines(ax2, t, [], [], "tau [N m]", f"whole run, torque axis scaled to t > {TRANSIENT_S:g} s")
    late = tau[~early][:, active]
    late = late[np.isfinite(late)]  # an interrupted diagnosis leaves NaN after its last sample
    if late.size:
        lo, hi = late.min(), late.max()
        pad = 0.1 * max(hi - lo, 1e-6)
        ax2.set_ylim(lo - pad, hi + pad)
    ax2.set_xlabel("t [s]")
    _save(fig, path)


def reconfiguration_figures(run: dict, folder: Path) -> list[Path]:
    """Figs. 4-8 of the paper plus estimator error, constraint residual and docking wrench."""
    folder.mkdir(parents=True, exist_ok=True)
    t, names = run["t"], [str(n) for n in run["passive_names"]]
    psi, psi_hat, psi_d = run["psi"], run["psi_hat"], run["psi_target"]
    joints = [str(n) for n in run["joint_names"]]
    active = [i for i, n in enumerate(joints) if n.startswith("th")]
    paths = []
    _figure = _Reused()  # one Figure per row count, cleared between the plots

    def coord_figure(kind: str, fname: str, title: str, unit: str):
        idx = [i for i, n in enumerate(names) if n.startswith(kind)]
        if not idx:
            return
        fig, (ax,) = _figure(1)
        for i in idx:
            line, = _plot(ax, t, psi[:, i], label=names[i])
            ax.axhline(psi_d[i], ls=":", color="k", lw=0.8)
            if "psi_setpoint" in run:  # a path: psi_d(t), dashed
                _plot(ax, t, run["psi_setpoint"][:, i], ls="--", lw=0.8, color=line.get_color())
        _lines(ax, t, [], [], unit, title)
        ax.set_xlabel("t [s]")
        paths.append(folder / fname)
        _save(fig, paths[-1])

    coord_figure("L", "fig4_lengths.png", "Fig. 4: link lengths L1, L2 (dotted: targets)",
                 "L [m]")
    coord_figure("alpha", "fig5_twists.png", "Fig. 5: link twists alpha1, alpha2 (dotted: "
                 "targets)", "alpha [rad]")
    for fname, key, title, unit in (
            ("fig6_active_angles.png", "q", "Fig. 6: active joint angles", "theta [rad]"),
            ("fig8_velocities.png", "v", "Fig. 8: active joint velocities", "theta' [rad/s]")):
        fig, (ax,) = _figure(1)
        _lines(ax, t, [run[key][:, i] for i in active], [joints[i] for i in active], unit, title)
        ax.set_xlabel("t [s]")
        paths.append(folder / fname)
        _save(fig, paths[-1])
    paths.append(folder / "fig7_torques.png")
    _torque_figure(t, run["tau"], active, joints, paths[-1])

    fig, (ax,) = _figure(1)
    for i, n in enumerate(names):
        _plot(ax, t, np.maximum(np.abs(psi_hat[:, i] - psi[:, i]), 1e-16), semilogy=True,
              label=n)
    _lines(ax, t, [], [], "|psi_hat - psi| [m, rad]", "Estimator error, Eq. (13)")
    ax.set_xlabel("t [s]")
    paths.append(folder / "estimator_error.png")
    _save(fig, paths[-1])

    fig, (ax,) = _figure(1)
    rows = run["constrained_directions"]
    _plot(ax, t, np.maximum(np.linalg.norm(run["phi"][:, rows], axis=1), 1e-18), semilogy=True,
          label="dock" if "closure_residual" in run else None)
    if "closure_residual" in run:  # the scenario's further closures
        _plot(ax, t, np.maximum(np.linalg.norm(run["closure_residual"], axis=1), 1e-18),
              semilogy=True, label="other closures")
    _lines(ax, t, [], [], "|Phi| [m, rad]", "Constraint residual, Eq. (5) with SE(3) log")
    ax.set_xlabel("t [s]")
    paths.append(folder / "constraint_residual.png")
    _save(fig, paths[-1])

    fig, (ax1, ax2) = _figure(2)
    w = run["dock_wrench"]
    _lines(ax1, t, [w[:, i] for i in range(3)], ["fx", "fy", "fz"], "force [N]",
           "Docking wrench on the EE (EE frame)")
    _lines(ax2, t, [w[:, i] for i in range(3, 6)], ["mx", "my", "mz"], "moment [N m]")
    ax2.set_xlabel("t [s]")
    paths.append(folder / "dock_wrench.png")
    _save(fig, paths[-1])
    return paths + clearance_figure(run, folder)


# Dotted line on the clearance figure: the margin the planner keeps (planner.MARGINS) [m].
CLEARANCE_MARGIN = 0.05


def clearance_figure(run: dict, folder: Path) -> list[Path]:
    """Satellite and self clearance [m] (signed: below 0 is penetration), if the run has them."""
    if "clearance_satellite" not in run:
        return []
    t = run["t"]
    fig, (ax,) = _figure(1)
    _lines(ax, t, [run["clearance_satellite"], run["clearance_self"]],
           ["to the satellite", "self (arm-arm)"], "signed distance [m]",
           "Clearance (coal; < 0: penetration depth)")
    ax.axhline(0.0, color="r", lw=0.8)
    ax.axhline(CLEARANCE_MARGIN, color="k", ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    path = folder / "clearance.png"
    _save(fig, path)
    return [path]


# The metrics a sweep maps, when the table has them (summary.json names).
SWEEP_METRICS = ("settling_time_s", "peak_torque_Nm", "max_abs_final_error", "peak_dock_force_N",
                 "min_sigma_A_theta")


def _finite_or_nan(values) -> np.ndarray:
    return np.array([np.nan if v is None or isinstance(v, bool) else float(v) for v in values])


def sweep_figures(study, cols: dict, folder: Path) -> list[Path]:
    """A heatmap per metric for a 2-D grid (no random keys); otherwise a scatter matrix of the
    metrics against each varied key. Empty cells: the point failed or did not settle."""
    folder.mkdir(parents=True, exist_ok=True)
    names = [m for m in SWEEP_METRICS if m in cols and np.isfinite(_finite_or_nan(cols[m])).any()]
    numeric = [k for k in study.keys if all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                            for v in cols[k])]
    if not names or not numeric:
        return []
    if len(study.grid) == 2 and not study.random:
        return [_heatmap(study, cols, m, folder / f"heatmap_{m}.png") for m in names]
    return [_scatter_matrix(study, cols, names, numeric, folder / "scatter_matrix.png")]


def _heatmap(study, cols: dict, metric: str, path: Path) -> Path:
    (kx, xs), (ky, ys) = list(study.grid.items())[1], list(study.grid.items())[0]
    grid = np.full((len(ys), len(xs)), np.nan)
    values = _finite_or_nan(cols[metric])
    for x, y, v in zip(cols[kx], cols[ky], values):
        grid[ys.index(y), xs.index(x)] = v
    fig, (ax,) = _figure(1)
    fig.set_size_inches(7.0, 5.2)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.11, top=0.92)
    image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    fig.colorbar(image, ax=ax, label=metric)
    # a grid may vary a string (sim.integrator = ["rk4", "radau"]): ":g" is for numbers only
    ax.set_xticks(range(len(xs)), [f"{x:g}" if isinstance(x, (int, float)) else str(x) for x in xs])
    ax.set_yticks(range(len(ys)), [f"{y:g}" if isinstance(y, (int, float)) else str(y) for y in ys])
    ax.set_xlabel(kx)
    ax.set_ylabel(ky)
    ax.set_facecolor("0.85")  # failed or not settled cells
    finite = grid[np.isfinite(grid)]
    middle = 0.5 * (finite.min() + finite.max()) if finite.size else 0.0
    for i in range(len(ys)):
        for j in range(len(xs)):
            v = grid[i, j]
            ax.text(j, i, "-" if not np.isfinite(v) else f"{v:.3g}", ha="center", va="center",
                    fontsize=7, color="w" if np.isfinite(v) and v < middle else "k")
    mark, title = study.mark, f"{study.name}: {metric} (-: failed or not settled)"
    if kx in mark and ky in mark and mark[kx] in xs and mark[ky] in ys:
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((xs.index(mark[kx]) - 0.5, ys.index(mark[ky]) - 0.5), 1, 1,
                               fill=False, ec="r", lw=2.5))
        title += f"; red: {study.mark_label or 'marked point'}"
    ax.set_title(title, fontsize=9, y=1.0)
    _save(fig, path)
    return path


def _scatter_matrix(study, cols: dict, metrics: list[str], keys: list[str], path: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2.4 * len(keys) + 0.8, 1.9 * len(metrics) + 0.6), dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(metrics), len(keys), squeeze=False, sharex="col")
    ok = np.array([s == "ok" for s in cols["status"]])
    for i, m in enumerate(metrics):
        y = _finite_or_nan(cols[m])
        for j, k in enumerate(keys):
            ax = axes[i, j]
            x = _finite_or_nan(cols[k])
            ax.scatter(x[ok], y[ok], s=10)
            if (~ok).any():
                ax.scatter(x[~ok], y[~ok], s=12, marker="x", color="r")
            if k in study.mark:
                ax.axvline(study.mark[k], color="r", lw=0.8, ls=":")
            if study.random.get(k, (1, 1, ""))[2] == "log":
                ax.set_xscale("log")
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=7)
            if j == 0:
                ax.set_ylabel(m, fontsize=8)
            if i == len(metrics) - 1:
                ax.set_xlabel(k, fontsize=8)
    fig.suptitle(f"{study.name}: metrics against the varied keys (x: failed or partial)",
                 fontsize=10)
    fig.subplots_adjust(left=0.8 / fig.get_figwidth(), right=0.98, hspace=0.25, wspace=0.3,
                        bottom=0.5 / fig.get_figheight(), top=1 - 0.4 / fig.get_figheight())
    _save(fig, path)
    return path
