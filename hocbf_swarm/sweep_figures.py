"""A sweep's figures over the axes its grid has (`swarm sweep`, `swarm report`).

The grid's keys (the seed left out) that take at least two values in the results are the
figure's axes, in the order the grid gave them: the first across (x), the second up (y), the
third one panel per value (facets); any further varying key is averaged over, and the title
says which. The default sweep (network.delay x network.loss x estimator) reads as it always
did: delay across, loss up, a panel per estimator. A grid of one varying key draws one row of
cells; of none, one cell.

Values are labelled in the units people read them in: delays and jitter in ms, loss and the
other fault probabilities in %, everything else as given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_KEYS = ["network.delay", "network.loss", "estimator"]  # sweeps from before sweep.json had a grid
_MS = ("network.delay", "network.jitter")
_PERCENT = ("network.loss", "network.duplicate", "network.reorder", "network.corrupt", "network.ge_p",
            "network.ge_r", "network.ge_1_h", "network.ge_1_k")


@dataclass(frozen=True)
class Layout:
    x: str | None
    y: str | None
    facet: str | None
    averaged: tuple[str, ...]  # further varying keys: the figures show their mean

    @property
    def keys(self) -> list[str]:
        return [k for k in (self.x, self.y, self.facet) if k is not None]


def _sort_key(value: Any) -> tuple:
    if isinstance(value, bool) or value is None:
        return (1, str(value))
    if isinstance(value, (int, float)):
        return (0, float(value))
    return (1, str(value))


def values_of(rows: list[dict[str, Any]], key: str | None) -> list[Any]:
    """The distinct values of `key` in the rows, numbers in order (None: one value, None)."""
    if key is None:
        return [None]
    return sorted({_hashable(r.get(key)) for r in rows}, key=_sort_key)


def _hashable(value: Any) -> Any:
    return tuple(_hashable(v) for v in value) if isinstance(value, list) else value


def choose_layout(rows: list[dict[str, Any]], keys: list[str]) -> Layout:
    """The figure's axes: the grid's keys that vary in the rows, in the grid's order."""
    varying = [k for k in keys if k != "seed" and len(values_of(rows, k)) > 1]
    pick = varying + [None] * 3
    return Layout(pick[0], pick[1], pick[2], tuple(varying[3:]))


def axis_label(key: str | None) -> str:
    if key is None:
        return ""
    unit = " [ms]" if key in _MS else " [%]" if key in _PERCENT else ""
    return f"{key.removeprefix('network.')}{unit}"


def tick(key: str | None, value: Any) -> str:
    if key is None or value is None:
        return ""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        scale = 1e3 if key in _MS else 100.0 if key in _PERCENT else 1.0
        return f"{value * scale:g}"
    return str(value)


def cell_means(rows: list[dict[str, Any]], layout: Layout, metric: str) -> dict[tuple, float]:
    """The metric's mean per (facet, x, y) value, over seeds and averaged keys."""
    table: dict[tuple, list[float]] = {}
    for r in rows:
        value = r.get(metric)
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            continue
        key = tuple(_hashable(r.get(k)) if k is not None else None for k in (layout.facet, layout.x, layout.y))
        table.setdefault(key, []).append(float(value))
    return {k: float(np.mean(v)) for k, v in table.items()}


def heatmaps(cells: dict[tuple, Any], rows: list[dict[str, Any]], layout: Layout, out: Path, name: str,
             colour_label: str, cmap: str, caption: str, vmin: float | None = None, vmax: float | None = None,
             text=None) -> Path:
    """One heatmap panel per facet value over x x y; `cells` maps (facet, x, y) to the value
    coloured, `text(key, value)` writes each cell's label (default: the value, 2 digits)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hocbf_swarm.world.figures import text_colour_on

    facets, xs, ys = values_of(rows, layout.facet), values_of(rows, layout.x), values_of(rows, layout.y)
    colour = {k: (v if not isinstance(v, dict) else v["value"]) for k, v in cells.items()}
    finite = [v for v in colour.values() if math.isfinite(v)]
    lo = vmin if vmin is not None else (min(finite) if finite else 0.0)
    hi = vmax if vmax is not None else (max(finite) if finite else 1.0)
    fig, axes = plt.subplots(1, len(facets), figsize=(max(3.2, 0.9 * len(xs) + 1.4) * len(facets),
                                                      max(2.4, 0.6 * len(ys) + 1.6)), squeeze=False)
    im = None
    for ax, facet in zip(axes[0], facets):
        grid = np.array([[colour.get((facet, x, y), np.nan) for x in xs] for y in ys])
        im = ax.imshow(grid, origin="lower", cmap=cmap, vmin=lo, vmax=hi, aspect="auto")
        ax.set_xticks(range(len(xs)), [tick(layout.x, x) for x in xs])
        ax.set_yticks(range(len(ys)), [tick(layout.y, y) for y in ys])
        ax.set_xlabel(axis_label(layout.x))
        if layout.facet is not None:
            ax.set_title(f"{axis_label(layout.facet)} = {tick(layout.facet, facet)}", fontsize=9)
        for (yi, xi), value in np.ndenumerate(grid):
            key = (facet, xs[xi], ys[yi])
            if key in cells and np.isfinite(value):
                label = text(key, cells[key]) if text is not None else f"{value:.2g}"
                ax.text(xi, yi, label, ha="center", va="center", fontsize=7 if text is None else 6,
                        color=text_colour_on(im.cmap(im.norm(value))))
    axes[0][0].set_ylabel(axis_label(layout.y))
    if im is not None:
        fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label=colour_label)
    averaged = f" | mean over {', '.join(layout.averaged)}" if layout.averaged else ""
    fig.suptitle(caption + averaged, fontsize=8, color="0.3")
    path = out / name
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def min_h_lines(rows: list[dict[str, Any]], layout: Layout, out: Path, caption: str) -> Path:
    """min h_ij against x, one line per facet value, at the first value of y."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    means = cell_means(rows, layout, "min_h_robot")
    xs, ys = values_of(rows, layout.x), values_of(rows, layout.y)
    numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in xs)
    at = [float(x) * (1e3 if layout.x in _MS else 100.0 if layout.x in _PERCENT else 1.0) for x in xs] \
        if numeric else list(range(len(xs)))
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for facet in values_of(rows, layout.facet):
        ax.plot(at, [means.get((facet, x, ys[0]), np.nan) for x in xs], "o-",
                label=tick(layout.facet, facet) if layout.facet is not None else "min h")
    if not numeric:
        ax.set_xticks(at, [tick(layout.x, x) for x in xs])
    ax.axhline(0.0, ls="--", color="k", lw=1)
    ax.set_xlabel(axis_label(layout.x))
    ax.set_ylabel(r"min $h_{ij}$ [m$^2$]")
    where = f" at {axis_label(layout.y)} = {tick(layout.y, ys[0])}" if layout.y is not None else ""
    ax.set_title(f"min h_ij vs {axis_label(layout.x) or 'the cell'}{where}")
    averaged = f" | mean over {', '.join(layout.averaged)}" if layout.averaged else ""
    fig.suptitle(caption + averaged, fontsize=7, color="0.3")
    if layout.facet is not None:
        ax.legend(fontsize=8, title=axis_label(layout.facet))
    ax.grid(alpha=0.3)
    short = (layout.x or "cell").split(".")[-1]
    path = out / f"fig_min_h_vs_{short}.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
