"""The timeline of a mission: psi and psi_hat, theta, tau and the EE distance to the
current move's goal against time, the phases shaded and named, the events marked; and its
clearances (the run's figure). PNG, written atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..output.figures import clearance_figure, figure, save

# one shade per phase kind (timed phases only: events have no duration)
SHADES = {"move": "#dbe9f6", "reconfigure": "#fde8cf", "lock": "#fbd3d3", "hold": "#e6e6e6"}
EVENT_COLORS = {"dock": "tab:green", "unlock": "tab:orange", "lock": "tab:red",
                "undock": "tab:purple"}


def _shade(ax, arrays: dict, summary: dict) -> None:
    for span in summary["phases"]:
        if span["t_end_s"] > span["t_start_s"]:
            ax.axvspan(span["t_start_s"], span["t_end_s"], color=SHADES.get(span["kind"], "w"),
                       lw=0, zorder=0)
    for ev in summary["events"]:
        ax.axvline(ev["time_s"], color=EVENT_COLORS.get(ev["kind"], "k"), lw=1.0, ls="--")


def timeline(arrays: dict, summary: dict, folder: Path) -> list[Path]:
    """``mission_timeline.png``: four stacked panels sharing the time axis [s]."""
    folder.mkdir(parents=True, exist_ok=True)
    t = arrays["t"]
    names = [str(n) for n in arrays["joint_names"]]
    active = [names.index(str(n)) for n in arrays["active_joints"]]
    psi_names = [str(n) for n in arrays["passive_names"]]
    fig, axes = figure(4)
    fig.set_size_inches(9.0, 10.0)
    ax_psi, ax_th, ax_tau, ax_goal = axes
    for i, n in enumerate(psi_names):
        line, = ax_psi.plot(t, arrays["psi"][:, i], label=n)
        ax_psi.plot(t, arrays["psi_hat"][:, i], ls=":", color=line.get_color())
    ax_psi.set_ylabel("psi [m, rad]\n(dotted: psi_hat)")
    for i in active:
        ax_th.plot(t, arrays["q"][:, i], label=names[i])
        ax_tau.plot(t, arrays["tau"][:, i], label=names[i])
    ax_th.set_ylabel("theta [rad]")
    ax_tau.set_ylabel("tau [N m]")
    d = arrays["goal_distance"]
    ax_goal.semilogy(t, np.where(np.isfinite(d), np.maximum(d, 1e-16), np.nan))
    ax_goal.set_ylabel("|p_ee - p_goal| [m]\n(move phases)")
    ax_goal.set_xlabel("t [s]")
    for ax in axes:
        _shade(ax, arrays, summary)
        ax.grid(True, alpha=0.3)
    for ax in (ax_psi, ax_th):
        ax.legend(loc="upper left", fontsize=7, ncol=3)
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
