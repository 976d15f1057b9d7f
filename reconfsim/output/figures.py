"""How reconfsim draws: figures with fixed margins, lines decimated to what a pixel column can
show, PNG files written atomically; and the clearance figure every arm kind draws. The figures of
each kind are in :mod:`reconfsim.docked.figures`, :mod:`reconfsim.mission.figures`,
:mod:`reconfsim.mechanism.figures` and :mod:`reconfsim.studies.figures`.

Speed: figures are drawn on ``matplotlib.figure.Figure`` with the Agg canvas (no pyplot, no
window), with fixed margins instead of a layout pass, and each line is decimated to at most
:data:`MAX_POINTS` vertices that keep every local minimum and maximum (a min/max envelope per
bucket): at 110 dpi a 7-inch axis has ~700 pixel columns, so the picture is the same.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .store import write_bytes_atomic

# Vertices per plotted line: twice the axis width in pixels at 110 dpi, so the min/max envelope
# per pixel column is kept.
MAX_POINTS = 2000
DPI = 110
# A dash pattern per line, for lines that lie on top of each other (Fig. 7's torques, the
# mission's): cycled with the colours.
DASHES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 2)))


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


def figure(nrows: int = 1):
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


class Reused:
    """``figure(nrows)`` that returns the same Figure for each row count, its axes cleared of
    the previous plot: the axes and their ticks are built once, ~30 % of a figure's time."""

    def __init__(self):
        self._figures: dict[int, tuple] = {}

    def __call__(self, nrows: int = 1):
        if nrows not in self._figures:
            self._figures[nrows] = figure(nrows)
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


def save(fig, path: Path) -> None:
    # zlib level 1: half the encoding time of the default 6 (15 vs 29 ms), files ~16 % larger
    write_bytes_atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=DPI,
                                                    pil_kwargs={"compress_level": 1}))


def plot(ax, t, y, semilogy: bool = False, **kw):
    t, y = decimate(t, y)
    return (ax.semilogy if semilogy else ax.plot)(t, y, **kw)


def lines(ax, t, ys, labels, ylabel, title=None):
    for y, label in zip(ys, labels):
        plot(ax, t, y, label=label)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=8)  # "best" searches the lines: ~15 % of a draw
    if title:
        ax.set_title(title, fontsize=10, y=1.0)  # a fixed y skips the title's layout pass


# Dotted line on the clearance figure: the margin the planner keeps (planner.MARGINS) [m].
CLEARANCE_MARGIN = 0.05


def clearance_figure(run: dict, folder: Path) -> list[Path]:
    """Satellite and self clearance [m] (signed: below 0 is penetration), if the run has them."""
    if "clearance_satellite" not in run:
        return []
    t = run["t"]
    fig, (ax,) = figure(1)
    lines(ax, t, [run["clearance_satellite"], run["clearance_self"]],
           ["to the satellite", "self (arm-arm)"], "signed distance [m]",
           "Clearance (coal; < 0: penetration depth)")
    ax.axhline(0.0, color="r", lw=0.8)
    ax.axhline(CLEARANCE_MARGIN, color="k", ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    path = folder / "clearance.png"
    save(fig, path)
    return [path]


