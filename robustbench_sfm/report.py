"""`rbsfm report`: tables, heatmaps and a leaderboard page, rendered from the
result cards alone (nothing is re-measured).

Per dataset and split: the natural-corruption table (RMSE at severity 5 and
µRMSE, the plain mean over the 15 corruptions), the PGD table (RMSE by eps),
the flip table (RMSE by eps, µRMSE over 1, 2, 4) and a leaderboard sorted by
µRMSE natural. Writes leaderboard.md, index.html, cards.csv and PNG
heatmaps (baselines for `rbsfm check` come from `rbsfm check --save-baseline`).
"""
from __future__ import annotations

import html
from pathlib import Path

import numpy as np
import pandas as pd

from corruptions import NAMES as CORRUPTIONS

from .results import load_cards

METRIC = "rmse"


def _label(df: pd.DataFrame) -> pd.Series:
    short = df["checkpoint_sha256"].fillna("").str[:8]
    return df["model"] + np.where(short != "", " (" + short + ")", "")


def tables(df: pd.DataFrame, metric: str = METRIC) -> dict[str, pd.DataFrame]:
    """{'corruptions', 'pgd', 'flip', 'leaderboard'} tables for one dataset/split."""
    df = df.copy()
    df["row"] = _label(df)
    out: dict[str, pd.DataFrame] = {}
    clean = df[df["perturbation"] == "clean"].groupby("row")[metric].mean()
    corr = df[df["kind"] == "corruption"]
    if len(corr):
        t = corr.pivot_table(index="row", columns="perturbation", values=metric, aggfunc="mean")
        t = t[[c for c in CORRUPTIONS if c in t.columns]]
        t.insert(0, "clean", clean.reindex(t.index))
        t["mean-15"] = t[[c for c in CORRUPTIONS if c in t.columns]].mean(axis=1)
        out["corruptions"] = t
    pgd = df[df["perturbation"] == "pgd"]
    if len(pgd):
        t = pgd.pivot_table(index="row", columns="level", values=metric, aggfunc="mean")
        t.insert(0, 0.0, clean.reindex(t.index))
        out["pgd"] = t
    flip = df[df["perturbation"].isin(["flip_h", "flip_v"])]
    if len(flip):
        t = flip.pivot_table(index="row", columns=["perturbation", "level"], values=metric, aggfunc="mean")
        for d in ("flip_h", "flip_v"):
            if d in t.columns.get_level_values(0):
                t[(d, "mean")] = t[d].mean(axis=1)
        out["flip"] = t.sort_index(axis=1)
    board = pd.DataFrame({"clean": clean})
    if "corruptions" in out:
        board["µ natural (15)"] = out["corruptions"]["mean-15"]
    if "pgd" in out:
        for eps in (4.0, 16.0):
            if eps in out["pgd"].columns:
                board[f"pgd@{eps:g}"] = out["pgd"][eps]
    if "flip" in out:
        for d in ("flip_h", "flip_v"):
            if (d, "mean") in out["flip"].columns:
                board[f"µ {d}"] = out["flip"][(d, "mean")]
    sort_by = "µ natural (15)" if "µ natural (15)" in board else "clean"
    board = board.sort_values(sort_by)
    board.insert(0, "rank", range(1, len(board) + 1))
    out["leaderboard"] = board
    return out


def _markdown(t: pd.DataFrame) -> str:
    cols = [" / ".join(map(str, c)) if isinstance(c, tuple) else (f"{c:g}" if isinstance(c, float) else str(c))
            for c in t.columns]
    lines = ["| model | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for idx, row in t.iterrows():
        vals = [("-" if pd.isna(v) else f"{v:.3f}" if isinstance(v, float) else str(v)) for v in row.values]
        lines.append(f"| {idx} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


def _heatmap(t: pd.DataFrame, title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = t.to_numpy(dtype=float)
    fig, ax = plt.subplots(figsize=(max(6, 0.7 * values.shape[1] + 2), max(2.5, 0.5 * values.shape[0] + 1.5)))
    im = ax.imshow(values, cmap="viridis_r", aspect="auto")
    ax.set_xticks(range(values.shape[1]))
    ax.set_xticklabels([f"{c:g}" if isinstance(c, float) else str(c) for c in t.columns], rotation=60, ha="right")
    ax.set_yticks(range(values.shape[0]))
    ax.set_yticklabels(t.index)
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            if np.isfinite(values[i, j]):
                ax.text(j, i, f"{values[i, j]:.2f}", ha="center", va="center", fontsize=7, color="w")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label=METRIC)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render_report(results: str = "results", out: str = "reports") -> list[Path]:
    """Render everything from the cards under ``results`` into ``out``."""
    from .errors import InputError

    import sys

    errors: list = []
    df = load_cards(results, errors)
    for path, reason in errors:
        print(f"rbsfm report: warning: skipped unreadable card {path}: {reason}", file=sys.stderr)
    if df.empty:
        damaged = f"; {len(errors)} unreadable" if errors else ""
        raise InputError(f"no result cards under {results}/{damaged} (run `rbsfm run` first)")
    # cards of randomly initialised bundled models are listed, never ranked
    unranked = df[df["weights"] == "random"] if "weights" in df else df.iloc[0:0]
    df = df.drop(unranked.index)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    df.to_csv(out_dir / "cards.csv", index=False)
    written.append(out_dir / "cards.csv")
    md = ["# robustbench-sfm report", "", f"Rendered from {len(df)} result cards in `{results}/`; metric: {METRIC} (m).", ""]
    page = ["<html><head><meta charset='utf-8'><title>robustbench-sfm leaderboard</title>",
            "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
            "td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}</style></head><body>",
            "<h1>robustbench-sfm leaderboard</h1>"]
    for (dataset, split), part in df.groupby(["dataset", "split"]):
        t = tables(part)
        safe = "".join(c if c.isalnum() else "_" for c in f"{dataset}_{split}")
        md += [f"## {dataset} / {split}", ""]
        page.append(f"<h2>{html.escape(str(dataset))} / {html.escape(str(split))}</h2>")
        for name in ("leaderboard", "corruptions", "pgd", "flip"):
            if name not in t:
                continue
            md += [f"### {name}", "", _markdown(t[name]), ""]
            page += [f"<h3>{name}</h3>", t[name].to_html(float_format=lambda v: f"{v:.3f}", na_rep="-")]
            if name in ("corruptions", "pgd"):
                png = out_dir / f"heatmap_{name}_{safe}.png"
                _heatmap(t[name], f"{METRIC}: {name}, {dataset} / {split}", png)
                written.append(png)
                page.append(f"<p><img src='{png.name}'></p>")
    if len(unranked):
        names = sorted(set(unranked["model"]))
        md += ["## Not ranked", "", f"{len(unranked)} card(s) of {', '.join(names)} ran with random weights "
               "(`--random-weights`): listed here, never ranked.", ""]
        page += ["<h2>Not ranked</h2>", f"<p>{len(unranked)} card(s) of {html.escape(', '.join(names))} ran with "
                 "random weights (<code>--random-weights</code>): never ranked.</p>"]
    (out_dir / "leaderboard.md").write_text("\n".join(md))
    (out_dir / "index.html").write_text("\n".join(page + ["</body></html>"]))
    return written + [out_dir / "leaderboard.md", out_dir / "index.html"]
