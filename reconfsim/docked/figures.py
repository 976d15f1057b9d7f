"""A single run of the docked arm drawn: the paper's Figs. 4-8 and the estimator, residual,
docking wrench and clearance figures of a reconfiguration; K(t) of the energy test (PNG files,
written atomically, with the helpers of :mod:`reconfsim.output.figures`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..output.figures import DASHES, DPI, Reused, clearance_figure, figure, lines, plot, save


def energy_figures(run: dict, folder: Path) -> list[Path]:
    """K(t) - K0 and |Phi|(t) of a free (Sec. 3.1) run."""
    folder.mkdir(parents=True, exist_ok=True)
    t, K = run["t"], run["kinetic_energy"]
    fig, (ax1, ax2) = figure(2)
    plot(ax1, t, K - K[0])
    ax1.set_ylabel("K - K0 [J]")
    ax1.set_title(f"Kinetic energy, Eq. (20): K0 = {K[0]:.3g} J, std K = {K.std():.2e} J "
                  "(paper: 2.4e-5 J)", fontsize=10, y=1.0)
    ax1.grid(True, alpha=0.3)
    rows = run["constrained_directions"]
    plot(ax2, t, np.maximum(np.linalg.norm(run["phi"][:, rows], axis=1), 1e-18), semilogy=True)
    ax2.set_ylabel("|Phi| [m, rad]")
    ax2.set_xlabel("t [s]")
    ax2.grid(True, alpha=0.3)
    paths = [folder / "energy.png"]
    save(fig, paths[0])
    return paths + clearance_figure(run, folder)


# Fig. 7's first panel: the transient after the step in psi_d [s]; the second panel's torque axis is
# scaled to the rest of the run, so the slow phase is not one flat line under the t = 0 peak.
TRANSIENT_S = 2.0


def _torque_figure(t, tau, active, joints, path: Path) -> None:
    """Fig. 7 in two panels: the first TRANSIENT_S seconds, and the whole run scaled to t > that."""
    # a bare Figure on the Agg canvas, as the other figures: pyplot would keep each Figure
    # open (a notebook's runs pile them up) and matplotlib.use would switch the user's backend
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 5.8), dpi=DPI)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1)  # own time axes, not shared
    fig.subplots_adjust(left=0.11, right=0.97, top=0.94, bottom=0.08, hspace=0.45)
    early = t <= min(TRANSIENT_S, t[-1])
    # lines on top of each other stay apart: a dash pattern per joint, and a joint whose torque
    # is zero throughout (a motor the reconfiguration does not use) says so in the legend
    for k, i in enumerate(active):
        zero = not np.any(np.nan_to_num(tau[:, i]))
        plot(ax1, t[early], tau[early, i], ls=DASHES[k % len(DASHES)], lw=1.2,
             label=joints[i] + (" (0 throughout)" if zero else ""))
    lines(ax1, t, [], [], "tau [N m]", f"Fig. 7: active joint torques, first {t[early][-1]:g} s")
    ax1.legend(loc="lower right", fontsize=8, ncol=2)  # below the lines, which settle near 0
    ax1.set_xlabel("t [s]")
    for k, i in enumerate(active):  # same colours and dashes as the first panel, no legend
        plot(ax2, t, tau[:, i], ls=DASHES[k % len(DASHES)], lw=1.2)
    lines(ax2, t, [], [], "tau [N m]", f"whole run, torque axis scaled to t > {TRANSIENT_S:g} s")
    late = tau[~early][:, active]
    late = late[np.isfinite(late)]  # an interrupted diagnosis leaves NaN after its last sample
    if late.size:
        lo, hi = late.min(), late.max()
        pad = 0.1 * max(hi - lo, 1e-6)
        ax2.set_ylim(lo - pad, hi + pad)
    ax2.set_xlabel("t [s]")
    save(fig, path)


def reconfiguration_figures(run: dict, folder: Path) -> list[Path]:
    """Figs. 4-8 of the paper plus estimator error, constraint residual and docking wrench."""
    folder.mkdir(parents=True, exist_ok=True)
    t, names = run["t"], [str(n) for n in run["passive_names"]]
    psi, psi_hat, psi_d = run["psi"], run["psi_hat"], run["psi_target"]
    joints = [str(n) for n in run["joint_names"]]
    active = [joints.index(str(n)) for n in run["active_joints"]]
    units = [str(u) for u in run["passive_units"]]
    paths = []
    figure = Reused()  # one Figure per row count, cleared between the plots

    def coord_figure(kind: str, fname: str, title: str, unit: str):
        idx = [i for i, u in enumerate(units) if u == kind]
        if not idx:
            return
        title = title.format(", ".join(names[i] for i in idx))
        fig, (ax,) = figure(1)
        for i in idx:
            line, = plot(ax, t, psi[:, i], label=names[i])
            ax.axhline(psi_d[i], ls=":", color="k", lw=0.8)
            if "psi_setpoint" in run:  # a path: psi_d(t), dashed
                plot(ax, t, run["psi_setpoint"][:, i], ls="--", lw=0.8, color=line.get_color())
        lines(ax, t, [], [], unit, title)
        ax.set_xlabel("t [s]")
        paths.append(folder / fname)
        save(fig, paths[-1])

    # Figs. 4 and 5: the prismatic and the revolute passive joints (canonical: L, alpha)
    coord_figure("m", "fig4_lengths.png", "Fig. 4: passive lengths {} (dotted: targets)",
                 "length [m]")
    coord_figure("rad", "fig5_twists.png", "Fig. 5: passive angles {} (dotted: targets)",
                 "angle [rad]")
    for fname, key, title, unit in (
            ("fig6_active_angles.png", "q", "Fig. 6: active joint angles", "theta [rad]"),
            ("fig8_velocities.png", "v", "Fig. 8: active joint velocities", "theta' [rad/s]")):
        fig, (ax,) = figure(1)
        lines(ax, t, [run[key][:, i] for i in active], [joints[i] for i in active], unit, title)
        ax.set_xlabel("t [s]")
        paths.append(folder / fname)
        save(fig, paths[-1])
    paths.append(folder / "fig7_torques.png")
    _torque_figure(t, run["tau"], active, joints, paths[-1])

    sensed = run.get("theta_sensed")
    fig, axes = figure(1 if sensed is None else 2)
    ax = axes[0]
    for i, n in enumerate(names):
        plot(ax, t, np.maximum(np.abs(psi_hat[:, i] - psi[:, i]), 1e-16), semilogy=True,
              label=n)
    lines(ax, t, [], [], "|psi_hat - psi| [m, rad]", "Estimator error, Eq. (13)")
    if sensed is not None:  # a digital controller's encoders: what it read against the truth
        theta = run["q"][:, active]
        lines(axes[1], t, [sensed[:, k] - theta[:, k] for k in range(len(active))],
              [joints[i] for i in active], "sensed - true theta [rad]",
              "The encoders: quantization and noise the estimator and the law see")
    axes[-1].set_xlabel("t [s]")
    paths.append(folder / "estimator_error.png")
    save(fig, paths[-1])

    if "friction_force" in run:  # the joints' friction, each joint that has some
        f = run["friction_force"]
        rubbing = [i for i in range(f.shape[1]) if np.any(f[:, i] != 0.0)]
        fig, (ax,) = figure(1)
        lines(ax, t, [f[:, i] for i in rubbing], [joints[i] for i in rubbing],
              "friction [N, N m]", "Joint friction, viscous + regularized Coulomb")
        ax.set_xlabel("t [s]")
        paths.append(folder / "friction.png")
        save(fig, paths[-1])

    fig, (ax,) = figure(1)
    rows = run["constrained_directions"]
    plot(ax, t, np.maximum(np.linalg.norm(run["phi"][:, rows], axis=1), 1e-18), semilogy=True,
          label="dock" if "closure_residual" in run else None)
    if "closure_residual" in run:  # the scenario's further closures
        plot(ax, t, np.maximum(np.linalg.norm(run["closure_residual"], axis=1), 1e-18),
              semilogy=True, label="other closures")
    lines(ax, t, [], [], "|Phi| [m, rad]", "Constraint residual, Eq. (5) with SE(3) log")
    ax.set_xlabel("t [s]")
    paths.append(folder / "constraint_residual.png")
    save(fig, paths[-1])

    fig, (ax1, ax2) = figure(2)
    w = run["dock_wrench"]
    lines(ax1, t, [w[:, i] for i in range(3)], ["fx", "fy", "fz"], "force [N]",
           "Docking wrench on the EE (EE frame)")
    lines(ax2, t, [w[:, i] for i in range(3, 6)], ["mx", "my", "mz"], "moment [N m]")
    ax2.set_xlabel("t [s]")
    paths.append(folder / "dock_wrench.png")
    save(fig, paths[-1])
    return paths + clearance_figure(run, folder)
