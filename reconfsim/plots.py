"""The paper's figures (Figs. 4-8) and the validation plots, as PNG files, written atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .results import write_bytes_atomic


def _figure(nrows: int = 1):
    import matplotlib

    matplotlib.use("Agg")  # files only; never open a window
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, 1, figsize=(7.0, 2.6 + 1.6 * nrows), sharex=True,
                             squeeze=False)
    return fig, axes[:, 0]


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    write_bytes_atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=110))
    plt.close(fig)


def _lines(ax, t, ys, labels, ylabel, title=None):
    for y, label in zip(ys, labels):
        ax.plot(t, y, label=label)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)


def energy_figures(run: dict, folder: Path) -> list[Path]:
    """K(t) - K0 and |Phi|(t) of a free (Sec. 3.1) run."""
    folder.mkdir(parents=True, exist_ok=True)
    t, K = run["t"], run["kinetic_energy"]
    fig, (ax1, ax2) = _figure(2)
    ax1.plot(t, K - K[0])
    ax1.set_ylabel("K - K0 [J]")
    ax1.set_title(f"Kinetic energy, Eq. (20): K0 = {K[0]:.3g} J, std K = {K.std():.2e} J "
                  "(paper: 2.4e-5 J)", fontsize=10)
    ax1.grid(True, alpha=0.3)
    rows = run["constrained_directions"]
    ax2.semilogy(t, np.maximum(np.linalg.norm(run["phi"][:, rows], axis=1), 1e-18))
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
    early = t <= min(TRANSIENT_S, t[-1])
    _lines(ax1, t[early], [tau[early, i] for i in active], [joints[i] for i in active],
           "tau [N m]", f"Fig. 7: active joint torques, first {t[early][-1]:g} s")
    ax1.set_xlabel("t [s]")
    for i in active:  # same colours as the first panel, no second legend
        ax2.plot(t, tau[:, i])
    _lines(ax2, t, [], [], "tau [N m]", f"whole run, torque axis scaled to t > {TRANSIENT_S:g} s")
    late = tau[~early][:, active]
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

    def coord_figure(kind: str, fname: str, title: str, unit: str):
        idx = [i for i, n in enumerate(names) if n.startswith(kind)]
        if not idx:
            return
        fig, (ax,) = _figure(1)
        for i in idx:
            line, = ax.plot(t, psi[:, i], label=names[i])
            ax.axhline(psi_d[i], ls=":", color="k", lw=0.8)
            if "psi_setpoint" in run:  # a path: psi_d(t), dashed
                ax.plot(t, run["psi_setpoint"][:, i], ls="--", lw=0.8, color=line.get_color())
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
        ax.semilogy(t, np.maximum(np.abs(psi_hat[:, i] - psi[:, i]), 1e-16), label=n)
    _lines(ax, t, [], [], "|psi_hat - psi| [m, rad]", "Estimator error, Eq. (13)")
    ax.set_xlabel("t [s]")
    paths.append(folder / "estimator_error.png")
    _save(fig, paths[-1])

    fig, (ax,) = _figure(1)
    rows = run["constrained_directions"]
    ax.semilogy(t, np.maximum(np.linalg.norm(run["phi"][:, rows], axis=1), 1e-18))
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
