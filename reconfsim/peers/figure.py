"""The accuracy-against-cost figure of ``bench --peers``: one panel per figure of merit, one
curve per peer through its step sizes or tolerances (log-log; lower left is better)."""

from __future__ import annotations

import math
from pathlib import Path

PANELS = (("free", "std_K_over_K0", "free: std K / K0"),
          ("free", "max_phi_position_m", "free: max |Φ| position [m]"),
          ("driven", "max_psi_error", "driven: max |ψ − ψ_ref| [m, rad]"))


def accuracy_against_cost(result: dict, path: Path) -> None:
    """Write the figure (PNG) atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..output.figures import DASHES

    fig = Figure(figsize=(15, 4.6))  # no pyplot: the caller's backend and figures are its own
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(PANELS))
    peers = list(dict.fromkeys(r["peer"] for r in result["free"]["rows"]))
    for ax, (case, key, title) in zip(axes, PANELS):
        for i, peer in enumerate(peers):
            rows = [r for r in result[case]["rows"] if r["peer"] == peer and "cost_ratio" in r
                    and math.isfinite(r.get(key, math.nan)) and r[key] > 0]
            if not rows:
                continue
            ours = peer.startswith("reconfsim")
            ax.loglog([r["cost_ratio"] for r in rows], [r[key] for r in rows],
                      marker="o" if ours else "s", linestyle=DASHES[i % len(DASHES)],
                      linewidth=2.2 if ours else 1.3, label=peer)
            for r in rows:
                ax.annotate(f"{r['value']:g}", (r["cost_ratio"], r[key]), fontsize=6,
                            xytext=(3, 3), textcoords="offset points")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("wall per simulated s / reconfsim Radau (rtol 1e-5)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("error (lower is better)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, frameon=False)
    v = result["versions"]
    fig.suptitle(f"The same arm, the same torques: accuracy against cost ({result['duration_s']:g} s "
                 f"simulated; pin {v['pin']}, MuJoCo {v['mujoco']}, Drake {v['drake']})",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.1, 1, 0.95))
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)
