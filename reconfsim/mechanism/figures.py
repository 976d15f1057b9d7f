"""A mechanism run's figures: its coordinates, its energy balance, its closures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..output.figures import figure, lines, save


def mechanism_figures(run: dict, folder: Path) -> list[Path]:
    """coordinates.png (the reference's coordinates when there is one, else the joints'),
    energy.png (K, U, W and E - E0) and closures.png (|g| and the numerical rank of A)."""
    folder.mkdir(parents=True, exist_ok=True)
    t = run["t"]
    paths = []

    if "testset_q" in run:
        q, names, what = run["testset_q"], run["testset_names"], "reference coordinates"
    else:
        q, names, what = run["q"], run["joint_names"], "joint coordinates"
    fig, (ax,) = figure(1)
    lines(ax, t, q.T, [str(n) for n in names], "q [rad, m]", f"Coordinates ({what})")
    if "testset_reference_q" in run:  # the published values, where the reference gives them
        ax.plot(np.full(len(names), run["testset_reference_t"]), run["testset_reference_q"],
                "k+", ms=9, label="reference")
        ax.legend(loc="best", fontsize=8)
    ax.set_xlabel("t [s]")
    paths.append(folder / "coordinates.png")
    save(fig, paths[-1])

    fig, (ax1, ax2) = figure(2)
    U = run["potential_energy"]
    lines(ax1, t, [run["kinetic_energy"], U - U[0], run["work"], run["dissipated"]],
           ["K", "U - U(0)", "W (torques)", "D (dampers)"], "energy [J]",
           "Energy: K + U + D - W is conserved")
    ax2.plot(t, run["energy_balance"])
    ax2.set_ylabel("E - E(0) [J]")
    ax2.set_xlabel("t [s]")
    ax2.grid(True, alpha=0.3)
    paths.append(folder / "energy.png")
    save(fig, paths[-1])

    fig, (ax1, ax2) = figure(2)
    ax1.semilogy(t, np.maximum(np.linalg.norm(run["residual"], axis=1), 1e-18))
    lines(ax1, t, [], [], "|g| [m, rad]", "Closure residual and numerical rank of A")
    ax2.step(t, run["rank"], where="post")
    ax2.set_ylabel("rank A")
    ax2.set_xlabel("t [s]")
    ax2.grid(True, alpha=0.3)
    paths.append(folder / "closures.png")
    save(fig, paths[-1])
    return paths
