"""A study's figures: a heatmap per metric over two grid keys, or a scatter matrix of the
metrics against the varied keys and, for random draws (a Monte Carlo study), a histogram of
each metric (PNG files, written atomically)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..output.figures import DPI, figure, save

# The metrics a sweep maps, when the table has them (summary.json names).
SWEEP_METRICS = ("settling_time_s", "peak_torque_Nm", "max_abs_final_error", "peak_dock_force_N",
                 "min_sigma_A_theta",
                 "final_ee_error_m", "max_phi_docked",        # a mission's
                 "max_residual", "energy_balance_rel")        # a mechanism's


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
        return [heatmap(study, cols, m, folder / f"heatmap_{m}.png") for m in names]
    out = [_scatter_matrix(study, cols, names, numeric, folder / "scatter_matrix.png")]
    if study.random:
        out.append(histograms(study, cols, names, folder / "histograms.png"))
    return out


def spread(cols: dict, metrics=SWEEP_METRICS) -> dict[str, dict]:
    """Per metric over the points that completed: count, mean, std, min, the 5th, 50th and 95th
    percentiles and max (SI units, as the metric)."""
    ok = np.array([s == "ok" for s in cols.get("status", [])], dtype=bool)
    out = {}
    for m in metrics:
        if m not in cols or not ok.any():
            continue
        x = _finite_or_nan(cols[m])[ok]
        x = x[np.isfinite(x)]
        if len(x):
            p5, p50, p95 = np.percentile(x, [5, 50, 95])
            out[m] = {"n": int(len(x)), "mean": float(x.mean()), "std": float(x.std(ddof=1))
                      if len(x) > 1 else 0.0, "min": float(x.min()), "p5": float(p5),
                      "median": float(p50), "p95": float(p95), "max": float(x.max())}
    return out


def histograms(study, cols: dict, metrics: list[str], path: Path) -> Path:
    """A histogram per metric over the completed points, its mean and the 5-95 % band marked."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    stats = spread(cols, metrics)
    shown = [m for m in metrics if m in stats and stats[m]["max"] > stats[m]["min"]]  # varied
    fig = Figure(figsize=(3.2 * max(1, len(shown)), 2.8), dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, max(1, len(shown)), squeeze=False)[0]
    ok = np.array([s == "ok" for s in cols["status"]])
    for ax, m in zip(axes, shown):
        x = _finite_or_nan(cols[m])[ok]
        x = x[np.isfinite(x)]
        st = stats[m]
        ax.hist(x, bins=min(20, max(5, len(x) // 5)), color="C0", alpha=0.8)
        ax.axvline(st["mean"], color="k", lw=1.0, label=f"mean {st['mean']:.4g}")
        ax.axvspan(st["p5"], st["p95"], color="C1", alpha=0.15, label="5-95 %")
        ax.set_xlabel(m if st["n"] == int(ok.sum()) else f"{m} ({st['n']} of {int(ok.sum())} "
                      "have one)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("points", fontsize=8)
    failed = int((~ok).sum())
    fig.suptitle(f"{study.name}: {int(ok.sum())} draws" + (f" ({failed} failed or partial, "
                                                            "not shown)" if failed else ""),
                 fontsize=10)
    fig.tight_layout()
    save(fig, path)
    return path


def stop_label(status: str, message: str) -> str:
    """A cell's short reason for a point that did not complete: "end stop" and the joint,
    "step size", "contact", "singular", or the status ("error", "partial")."""
    head = (message or "").split(":")[0].strip()
    if head == "end stop":
        return "end stop\n" + message.split(": ", 1)[1].split(" ")[0]
    for key, label in (("step size", "step size"), ("control rate", "control rate"),
                       ("contact", "contact"),
                       ("singular", "singular"), ("interrupted", "interrupted")):
        if key in (message or "").lower()[:80]:
            return label
    return status


def heatmap_cells(study, cols: dict, metric: str) -> tuple[np.ndarray, list[list[str]]]:
    """(values (rows: first grid key, columns: second), each cell's text): the value, and under
    it the reason a run stopped early (:func:`stop_label`; its figures cover the run until the
    stop); "not settled" for a settling time that never came, "-" for another missing value."""
    (kx, xs), (ky, ys) = list(study.grid.items())[1], list(study.grid.items())[0]
    grid = np.full((len(ys), len(xs)), np.nan)
    text = [["" for _ in xs] for _ in ys]
    values = _finite_or_nan(cols[metric])
    n = len(values)
    for x, y, v, status, message in zip(cols[kx], cols[ky], values,
                                        cols.get("status", ["ok"] * n),
                                        cols.get("message", [""] * n)):
        i, j = ys.index(y), xs.index(x)
        if np.isfinite(v):
            grid[i, j] = v
        lines = [f"{v:.3g}"] if np.isfinite(v) else []
        if status != "ok":
            lines.append(stop_label(status, message))
        elif not lines:
            lines.append("not\nsettled" if metric == "settling_time_s" else "-")
        text[i][j] = "\n".join(lines)
    return grid, text


def heatmap(study, cols: dict, metric: str, path: Path) -> Path:
    (kx, xs), (ky, ys) = list(study.grid.items())[1], list(study.grid.items())[0]
    from matplotlib.patches import Rectangle

    grid, text = heatmap_cells(study, cols, metric)
    fig, (ax,) = figure(1)
    fig.set_size_inches(7.0, 5.2)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.11, top=0.87)
    image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    fig.colorbar(image, ax=ax, label=metric)
    # a grid may vary a string (sim.integrator = ["rk4", "radau"]): ":g" is for numbers only
    ax.set_xticks(range(len(xs)), [f"{x:g}" if isinstance(x, (int, float)) else str(x) for x in xs])
    ax.set_yticks(range(len(ys)), [f"{y:g}" if isinstance(y, (int, float)) else str(y) for y in ys])
    ax.set_xlabel(kx)
    ax.set_ylabel(ky)
    ax.set_facecolor("0.85")  # stopped or not settled cells
    finite = grid[np.isfinite(grid)]
    middle = 0.5 * (finite.min() + finite.max()) if finite.size else 0.0
    for i in range(len(ys)):
        for j in range(len(xs)):
            v = grid[i, j]
            ax.text(j, i, text[i][j], ha="center", va="center",
                    fontsize=7 if "\n" not in text[i][j] else 6,
                    color="w" if np.isfinite(v) and v < middle else "k")
            if not np.isfinite(v) and "settled" not in text[i][j]:  # stopped: hatched grey
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="///",
                                       ec="0.6", lw=0))
    mark = study.mark
    title = (f"{study.name}: {metric}\n(a stopped run's cell names why, hatched without a value"
             + ("; plain grey: never settled" if metric == "settling_time_s" else "") + ")")
    if kx in mark and ky in mark and mark[kx] in xs and mark[ky] in ys:
        ax.add_patch(Rectangle((xs.index(mark[kx]) - 0.5, ys.index(mark[ky]) - 0.5), 1, 1,
                               fill=False, ec="r", lw=2.5))
        title += f"\nred: {study.mark_label or 'marked point'}"
    ax.set_title(title, fontsize=9, y=1.0)
    save(fig, path)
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
    save(fig, path)
    return path
