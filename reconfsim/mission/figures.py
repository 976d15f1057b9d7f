"""The timeline of a mission: psi and psi_hat, theta, tau and the EE distance to the
current move's goal against time, the phases shaded and named, the events marked; and its
clearances (the run's figure). PNG, written atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..output.figures import DASHES, clearance_figure, figure, save

# one shade per phase kind (timed phases only: events have no duration)
SHADES = {"move": "#dbe9f6", "reconfigure": "#fde8cf", "lock": "#fbd3d3", "hold": "#e6e6e6"}
EVENT_COLORS = {"dock": "tab:green", "unlock": "tab:orange", "lock": "tab:red",
                "undock": "tab:purple"}
# The torque axis is scaled to what the moves need, leaving out this much of each reconfigure
# phase's start [s]: the step to a new target spikes there (~15 N m against the moves' ~1 N m).
SPIKE_S = 1.0


def _shade(ax, arrays: dict, summary: dict) -> None:
    for span in summary["phases"]:
        if span["t_end_s"] > span["t_start_s"]:
            ax.axvspan(span["t_start_s"], span["t_end_s"], color=SHADES.get(span["kind"], "w"),
                       lw=0, zorder=0)
    for ev in summary["events"]:
        ax.axvline(ev["time_s"], color=EVENT_COLORS.get(ev["kind"], "k"), lw=1.0, ls="--")


def _scale_torques(ax, t: np.ndarray, tau: np.ndarray, summary: dict) -> None:
    """The torque axis to the torques outside the first SPIKE_S of each reconfigure phase, the
    spike's peak named on the panel (it is clipped, not hidden)."""
    spike = np.zeros(len(t), bool)
    for span in summary["phases"]:
        if span["kind"] == "reconfigure":
            spike |= (t >= span["t_start_s"]) & (t < span["t_start_s"] + SPIKE_S)
    rest = tau[~spike]
    rest = rest[np.isfinite(rest)]
    if not spike.any() or not rest.size:
        return
    lo, hi = rest.min(), rest.max()
    pad = 0.15 * max(hi - lo, 1e-6)
    ax.set_ylim(lo - pad, hi + pad)
    peak = np.nanmax(np.abs(tau[spike]), initial=0.0)
    if peak > hi + pad or -peak < lo - pad:
        k = int(np.nanargmax(np.nanmax(np.abs(np.where(spike[:, None], tau, 0.0)), axis=1)))
        ax.text(0.99, 0.04, f"off scale: {peak:.3g} N m at t = {t[k]:.3g} s (a reconfigure "
                "step's start)", transform=ax.transAxes, ha="right", va="bottom", fontsize=7)


def timeline(arrays: dict, summary: dict, folder: Path) -> list[Path]:
    """``mission_timeline.png``: five stacked panels sharing the time axis [s]."""
    folder.mkdir(parents=True, exist_ok=True)
    t = arrays["t"]
    names = [str(n) for n in arrays["joint_names"]]
    active = [names.index(str(n)) for n in arrays["active_joints"]]
    psi_names = [str(n) for n in arrays["passive_names"]]
    fig, axes = figure(5)
    fig.set_size_inches(9.0, 12.0)
    # legends to the right of the panels, off the curves
    fig.subplots_adjust(left=0.1, right=0.86, top=0.95, bottom=0.05)
    ax_psi, ax_est, ax_th, ax_tau, ax_goal = axes
    for i, n in enumerate(psi_names):
        line, = ax_psi.plot(t, arrays["psi"][:, i], label=n)
        # the estimate is within mm of psi: dotted on top, and its error on the next panel
        ax_psi.plot(t, arrays["psi_hat"][:, i], ls=(0, (1, 2)), lw=2.0, color=line.get_color())
        error = np.abs(arrays["psi_hat"][:, i] - arrays["psi"][:, i])
        ax_est.semilogy(t, np.where(np.isfinite(error), np.maximum(error, 1e-16), np.nan),
                        color=line.get_color(), label=n)
    ax_psi.set_ylabel("psi [m, rad]\n(dotted: psi_hat)")
    ax_est.set_ylabel("|psi_hat - psi|\n[m, rad]")
    for k, i in enumerate(active):
        ax_th.plot(t, arrays["q"][:, i], label=names[i])
        ax_tau.plot(t, arrays["tau"][:, i], ls=DASHES[k % len(DASHES)], label=names[i])
    ax_th.set_ylabel("theta [rad]")
    ax_tau.set_ylabel("tau [N m]")
    _scale_torques(ax_tau, t, arrays["tau"][:, active], summary)
    d = arrays["goal_distance"]
    ax_goal.semilogy(t, np.where(np.isfinite(d), np.maximum(d, 1e-16), np.nan))
    ax_goal.set_ylabel("|p_ee - p_goal| [m]\n(move phases)")
    ax_goal.set_xlabel("t [s]")
    for ax in axes:
        _shade(ax, arrays, summary)
        ax.grid(True, alpha=0.3)
    for ax in (ax_psi, ax_th, ax_tau):
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0)
    ymax = ax_psi.get_ylim()[1]
    for span in summary["phases"]:
        if span["t_end_s"] > span["t_start_s"]:
            ax_psi.text(0.5 * (span["t_start_s"] + span["t_end_s"]), ymax, span["name"],
                        ha="center", va="bottom", fontsize=8)
    at: dict[float, list[str]] = {}  # events at one instant share a label
    for ev in summary["events"]:
        at.setdefault(round(ev["time_s"], 9), []).append(ev["kind"])
    for time_s, kinds in at.items():
        ax_goal.text(time_s, 0.98, " " + ", ".join(kinds), rotation=90, va="top", fontsize=7,
                     transform=ax_goal.get_xaxis_transform())
    ax_psi.set_title(f"{summary['scenario']}: phases shaded (blue move, orange reconfigure, "
                     "red lock wait), events dashed", fontsize=10, pad=14)
    path = folder / "mission_timeline.png"
    save(fig, path)
    return [path] + clearance_figure(arrays, folder)
