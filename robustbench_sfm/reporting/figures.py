"""The report's figures (matplotlib, Agg), each written as PNG and SVG.

Heatmaps pick each cell's text colour from the cell's luminance, so numbers
stay readable on every colour; the paper's figures are models x corruptions
and models x eps heatmaps and grouped bars for the flip attacks, plus what
the extra measurements need: severity curves, PGD lines, a pose heatmap,
top-view trajectories and qualitative panels from the runs' previews.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..files import atomic_path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: margin around a saved figure: the file is cropped to what is drawn ("tight"), so rotated tick labels are
#: never cut off and no blank strip is left below them (a fixed figure size gave both)
PAD_INCHES = 0.08
DPI = 110


def _save(fig, path: Path) -> list[Path]:
    out = [path.with_suffix(".png"), path.with_suffix(".svg")]
    with atomic_path(out[0]) as tmp:  # a page that reads it sees the old figure or the new one, never half
        fig.savefig(tmp, format="png", dpi=DPI, bbox_inches="tight", pad_inches=PAD_INCHES,
                    metadata={"Software": None})
    # the same figure, the same bytes: fixed SVG ids and no date, so a re-render changes only what changed
    with _plt().rc_context({"svg.hashsalt": "rbsfm"}), atomic_path(out[1]) as tmp:
        fig.savefig(tmp, format="svg", bbox_inches="tight", pad_inches=PAD_INCHES, metadata={"Date": None})
    _plt().close(fig)
    return out


def text_colour(rgba) -> str:
    """Black on light cells, white on dark ones (relative luminance, sRGB weights)."""
    r, g, b = rgba[:3]
    return "black" if 0.2126 * r + 0.7152 * g + 0.0722 * b > 0.45 else "white"


def heatmap(t: pd.DataFrame, title: str, path: Path, label: str = "RMSE (m)", marks: dict | None = None,
            legend: str | None = None) -> list[Path]:
    """Annotated heatmap; ``marks[(row, column)]`` is appended to a cell's number
    (e.g. ▲ / ▼: resolved worse / better than the baseline model) and
    ``legend`` (what the marks mean) is printed under the title: a figure
    saved on its own still explains itself."""
    marks = marks or {}
    plt = _plt()
    values = t.to_numpy(dtype=float)
    fig, ax = plt.subplots(figsize=(max(6, 0.75 * values.shape[1] + 2.5), max(2.5, 0.5 * values.shape[0] + 1.6)))
    cmap = plt.get_cmap("magma_r")
    finite = values[np.isfinite(values)]
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    im = ax.imshow(np.ma.masked_invalid(values), cmap=cmap, aspect="auto", vmin=vmin, vmax=vmax)
    ax.set_xticks(range(values.shape[1]))
    ax.set_xticklabels([f"{c:g}" if isinstance(c, float) else str(c) for c in t.columns], rotation=60, ha="right")
    ax.set_yticks(range(values.shape[0]))
    ax.set_yticklabels([str(i) for i in t.index])
    norm = im.norm
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            v = values[i, j]
            if np.isfinite(v):
                mark = marks.get((t.index[i], t.columns[j]), "")
                ax.text(j, i, f"{v:.2f}{mark}", ha="center", va="center", fontsize=7,
                        color=text_colour(cmap(norm(v))))
    if legend:
        ax.set_title(title, pad=16)
        ax.text(0.5, 1.01, legend, transform=ax.transAxes, ha="center", va="bottom", fontsize=8)
    else:
        ax.set_title(title)
    fig.colorbar(im, ax=ax, label=label)
    fig.tight_layout()
    return _save(fig, path)


def flip_bars(t: pd.DataFrame, title: str, path: Path) -> list[Path]:
    """Grouped bars: per model, H and V at each eps (the paper's Fig. 5)."""
    plt = _plt()
    cols = [c for c in t.columns if c[1] != "mean"]
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(t) + 3), 3.6))
    width = 0.8 / max(len(cols), 1)
    x = np.arange(len(t))
    intervals = t.attrs.get("intervals", {})
    for k, col in enumerate(cols):
        y = t[col].to_numpy(dtype=float)
        err = np.array([[y[i] - iv.lo, iv.hi - y[i]] if (iv := intervals.get((r, col))) is not None and iv.available
                        else [np.nan, np.nan] for i, r in enumerate(t.index)]).T
        ax.bar(x + k * width, y, width, label=f"{col[0]} eps {col[1]:g}",
               yerr=None if np.isnan(err).all() else np.nan_to_num(err), capsize=2, error_kw={"lw": 0.8})
    ax.set_xticks(x + width * (len(cols) - 1) / 2)
    ax.set_xticklabels([str(i) for i in t.index], rotation=20, ha="right")
    ax.set_ylabel("RMSE (m)")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return _save(fig, path)


def lines(series: dict[str, tuple], title: str, xlabel: str, path: Path, ylabel: str = "RMSE (m)") -> list[Path]:
    """One line per label: (x, y) or (x, y, [(lo, hi) or None per point]), with error bars."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for label, (x, y, *rest) in series.items():
        bounds = rest[0] if rest else None
        if bounds and any(b is not None for b in bounds):
            err = np.array([[yy - b[0], b[1] - yy] if b is not None else [0.0, 0.0]
                            for yy, b in zip(y, bounds, strict=True)]).T
            ax.errorbar(x, y, yerr=err, marker="o", capsize=2, label=label)
        else:
            ax.plot(x, y, marker="o", label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def trajectories(tracks: dict[str, np.ndarray], gt: np.ndarray, title: str, path: Path) -> list[Path]:
    """Top view (x, z) of the GT and of each perturbation's aligned trajectory."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.plot(gt[:, 0], gt[:, 2], "k-", lw=2, label="GT")
    for label, xyz in tracks.items():
        ax.plot(xyz[:, 0], xyz[:, 2], lw=1, label=label)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_title(title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def qualitative_panel(rows: list[tuple[str, np.ndarray, np.ndarray]], title: str, path: Path) -> list[Path]:
    """Per perturbation: the input the model saw and its disparity (magma, as the papers show)."""
    plt = _plt()
    fig, axes = plt.subplots(len(rows), 2, figsize=(8, 1.5 * len(rows) + 0.6), squeeze=False)
    for (label, image, disp), (a, b) in zip(rows, axes, strict=True):
        a.imshow(image)
        b.imshow(disp, cmap="magma", vmin=float(np.percentile(disp, 1)), vmax=float(np.percentile(disp, 99)))
        a.set_ylabel(label, fontsize=8)
        for ax in (a, b):
            ax.set_xticks([])
            ax.set_yticks([])
    axes[0][0].set_title("input", fontsize=9)
    axes[0][1].set_title("disparity", fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def available(t: pd.DataFrame | None) -> bool:
    return t is not None and not t.empty and np.isfinite(t.to_numpy(dtype=float)).any()
