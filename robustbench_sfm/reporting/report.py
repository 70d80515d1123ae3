"""`rbsfm report`: tables, figures and a leaderboard page, rendered from the
result cards (and the previews beside them) alone; nothing is re-measured.

Per dataset and split:
- tables (tables()): the leaderboard (clean metrics, µRMSE natural, mCE-15 /
  mRR-15, PGD, pgd_gt, flips, t_err clean / under corruption, K error, fps,
  J/frame, parameters, attack-effect flags), the corruption table (clean + the
  15 at severity 5), PGD, pgd_gt and flip tables (RMSE by eps), severities,
  pose (t_err per corruption), and the paper's Table 9 form;
- each table as Markdown (escaped), CSV and LaTeX (booktabs, best bold,
  second underlined);
- figures (figures.py): heatmaps, flip bars, severity curves, PGD lines, the
  pose heatmap, trajectories and qualitative panels;
- index.html (leaderboard_page.py), one self-contained sortable page.
Aggregates come from aggregates.py; an incomplete one is shown as such.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from corruptions import NAMES as CORRUPTIONS

from ..results import flatten_card, load_cards_list
from ..suites import FLIP_EPSILONS
from . import figures
from .aggregates import robustness_table

METRIC = "rmse"
LOWER_IS_BETTER = {"mce_15": True, "mrr_15": False, "a1": False}


def row_label(df: pd.DataFrame) -> pd.Series:
    short = df["checkpoint_sha256"].fillna("").astype(str).str[:8]
    return df["model"].astype(str) + np.where(short != "", " (" + short + ")", "")


def _pivot(df: pd.DataFrame, name: str, metric: str = METRIC) -> pd.DataFrame | None:
    part = df[df["perturbation"] == name]
    if part.empty or metric not in part:
        return None
    return part.pivot_table(index="row", columns="level", values=metric, aggfunc="mean")


def tables(df: pd.DataFrame, metric: str = METRIC, baseline_model: str = "monodepth2") -> dict[str, pd.DataFrame]:
    """The tables of one dataset / split; rows are labelled model (checkpoint)."""
    df = df.copy()
    df["row"] = row_label(df)
    out: dict[str, pd.DataFrame] = {}
    clean = df[df["perturbation"] == "clean"].groupby("row")[metric].mean() if metric in df else pd.Series(dtype=float)
    corr = df[(df["kind"] == "corruption") & (df["level"] == 5.0)]
    if len(corr) and metric in corr:
        t = corr.pivot_table(index="row", columns="perturbation", values=metric, aggfunc="mean")
        t = t.reindex(columns=[c for c in CORRUPTIONS if c in t.columns])
        t.insert(0, "clean", clean.reindex(t.index))
        complete = t[list(CORRUPTIONS)].notna().all(axis=1) if set(CORRUPTIONS) <= set(t.columns) else pd.Series(False, t.index)
        t["mean-15"] = t[[c for c in CORRUPTIONS if c in t.columns]].mean(axis=1).where(complete)
        if t.drop(columns=["clean", "mean-15"]).notna().any().any():  # a split without depth GT has no RMSE
            out["corruptions"] = t
    for name in ("pgd", "pgd_gt"):
        t = _pivot(df, name, metric)
        if t is not None:
            t.insert(0, 0.0, clean.reindex(t.index))
            out[name] = t
    flip = df[df["perturbation"].isin(["flip_h", "flip_v"])]
    if len(flip) and metric in flip:
        t = flip.pivot_table(index="row", columns=["perturbation", "level"], values=metric, aggfunc="mean")
        for d in ("flip_h", "flip_v"):
            if d in t.columns.get_level_values(0):
                sub = t[d].reindex(columns=list(FLIP_EPSILONS))
                t[(d, "mean")] = sub.mean(axis=1).where(sub.notna().all(axis=1))
        out["flip"] = t.sort_index(axis=1)
    sev = df[df["kind"] == "corruption"]
    if len(sev) and sev["level"].nunique() > 1 and metric in sev:
        out["severities"] = sev.pivot_table(index=["row", "perturbation"], columns="level", values=metric,
                                            aggfunc="mean")
    if "t_err" in df and df["t_err"].notna().any():
        pose = df[df["kind"].isin(["clean", "corruption"]) & df["t_err"].notna()]
        pose = pose[(pose["kind"] == "clean") | (pose["level"] == 5.0)]
        t = pose.pivot_table(index="row", columns="perturbation", values="t_err", aggfunc="mean")
        out["pose"] = t.reindex(columns=[c for c in ["clean", *CORRUPTIONS] if c in t.columns])
    out["leaderboard"] = leaderboard(df, out, clean, baseline_model)
    table9 = out["leaderboard"][[c for c in ("µRMSE natural", "µRMSE flip H", "µRMSE flip V", "mCE-15", "mRR-15")
                                 if c in out["leaderboard"]]]
    if table9.shape[1]:
        out["table9"] = table9
    return out


def leaderboard(df: pd.DataFrame, t: dict, clean: pd.Series, baseline_model: str) -> pd.DataFrame:
    agg = robustness_table(df, baseline_model)
    agg["row"] = row_label(agg)
    agg = agg.set_index("row")
    board = pd.DataFrame(index=sorted(set(df["row"])))
    for col, metric in (("clean RMSE", "rmse"), ("clean abs rel", "abs_rel"), ("clean a1", "a1")):
        if metric in df:
            board[col] = df[df["perturbation"] == "clean"].groupby("row")[metric].mean()
    board["µRMSE natural"] = agg["mu_rmse_natural"]
    board["mCE-15"] = agg["mce_15"]
    board["mRR-15"] = agg["mrr_15"]
    for name in ("pgd", "pgd_gt"):
        if name in t:
            for eps in (4.0, 16.0):
                if eps in t[name].columns:
                    board[f"{name}@{eps:g}"] = t[name][eps]
    board["µRMSE flip H"] = agg["mu_rmse_flip_h"]
    board["µRMSE flip V"] = agg["mu_rmse_flip_v"]
    if "t_err" in df:
        board["t_err clean"] = df[df["perturbation"] == "clean"].groupby("row")["t_err"].mean()
        board["t_err natural"] = agg["t_err_natural"]
    if "fx_abs_err" in df:
        board["|fx| err % clean"] = df[df["perturbation"] == "clean"].groupby("row")["fx_abs_err"].mean()
    eff = df[df["kind"] == "efficiency"]
    for col, metric in (("fps depth", "fps_depth_b1"), ("J/frame depth", "j_per_frame_depth")):
        if metric in eff:
            board[col] = eff.groupby("row")[metric].mean()
    if {"params_depth", "params_pose"} <= set(eff.columns):
        board["params (M)"] = eff.groupby("row")[["params_depth", "params_pose"]].mean().sum(axis=1, min_count=1) / 1e6
    flagged = df[df["flags"].fillna("") != ""].groupby("row")["flags"].count()
    board["flagged cards"] = flagged.reindex(board.index).fillna(0).astype(int)
    board = board.dropna(axis=1, how="all")
    # rank by depth robustness, else clean depth, else (pose-only splits) pose robustness
    key = next((k for k in ("µRMSE natural", "clean RMSE", "t_err natural", "t_err clean")
                if k in board and board[k].notna().any()), "clean RMSE")
    board = board.sort_values(key, na_position="last") if key in board else board
    ranked = board[key].notna() if key in board else pd.Series(False, board.index)
    board.insert(0, "rank", [str(i) for i in range(1, int(ranked.sum()) + 1)] + ["–"] * int((~ranked).sum()))
    board.attrs["sort_key"] = key
    board.attrs["incomplete"] = {r: v for r, v in agg["incomplete"].items() if v} if "incomplete" in agg else {}
    return board


# ------------------------------------------------------------------ text formats
def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    if isinstance(v, (float, np.floating)):
        return f"{v:.3f}"
    return str(v)


def _col(c) -> str:
    if isinstance(c, tuple):
        return " ".join(_col(x) for x in c)
    return f"{c:g}" if isinstance(c, float) else str(c)


def md_escape(s) -> str:
    return str(s).replace("\\", "\\\\").replace("|", "\\|").replace("<", "&lt;").replace(">", "&gt;") \
        .replace("*", "\\*").replace("_", "\\_").replace("`", "\\`")


def markdown(t: pd.DataFrame) -> str:
    lines = ["| model | " + " | ".join(md_escape(_col(c)) for c in t.columns) + " |", "|---" * (len(t.columns) + 1) + "|"]
    for idx, row in t.iterrows():
        lines.append(f"| {md_escape(_col(idx))} | " + " | ".join(md_escape(_fmt(v)) for v in row.values) + " |")
    return "\n".join(lines)


def latex_escape(s) -> str:
    out = str(s)
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("$", r"\$"), ("#", r"\#"), ("_", r"\_"),
                 ("{", r"\{"), ("}", r"\}"), ("~", r"\textasciitilde{}"), ("^", r"\textasciicircum{}"),
                 ("µ", r"$\mu$")):
        out = out.replace(a, b) if a != "\\" else out.replace(a, "\0")
    return out.replace("\0", r"\textbackslash{}")


def latex(t: pd.DataFrame, higher_is_better=("a1", "mRR-15", "fps depth")) -> str:
    """booktabs; per numeric column the best value bold, the second underlined."""
    cols = list(t.columns)
    marks: dict = {}
    for c in cols:
        vals = pd.to_numeric(t[c], errors="coerce")
        if vals.notna().sum() < 2 or c in ("rank", "flagged cards"):
            continue
        order = vals.sort_values(ascending=not any(h in _col(c) for h in higher_is_better)).dropna().index
        marks[(order[0], c)], marks[(order[1], c)] = "textbf", "underline"
    lines = [r"\begin{tabular}{l" + "r" * len(cols) + "}", r"\toprule",
             "model & " + " & ".join(latex_escape(_col(c)) for c in cols) + r" \\", r"\midrule"]
    for idx, row in t.iterrows():
        cells = []
        for c, v in zip(cols, row.values, strict=True):
            s = latex_escape(_fmt(v))
            cells.append(f"\\{marks[(idx, c)]}{{{s}}}" if (idx, c) in marks else s)
        lines.append(latex_escape(_col(idx)) + " & " + " & ".join(cells) + r" \\")
    return "\n".join(lines + [r"\bottomrule", r"\end{tabular}"]) + "\n"


# ------------------------------------------------------------------ rendering
def human_title(part: pd.DataFrame) -> str:
    kind = str(part["dataset_kind"].dropna().iloc[0]) if "dataset_kind" in part and part["dataset_kind"].notna().any() \
        else str(part["dataset"].iloc[0]).split("@")[0]
    names = {"synthetic": "Synthetic world", "kitti": "KITTI raw", "kitti-odom": "KITTI odometry", "ddad": "DDAD",
             "folder": "Folder"}
    size = part["dataset_size"].dropna().iloc[0] if "dataset_size" in part and part["dataset_size"].notna().any() else None
    return f"{names.get(kind, kind)}, split {part['split'].iloc[0]}" + (f", {size.replace('x', '×')}" if size else "")


def _figures(t: dict, part: pd.DataFrame, cards: list[dict], results: Path, out: Path, safe: str, title: str) -> list:
    made = []
    if "corruptions" in t and figures.available(t["corruptions"].drop(columns="mean-15")):
        made.append(("RMSE under the 15 corruptions (severity 5)",
                     figures.heatmap(t["corruptions"].drop(columns="mean-15"), f"RMSE, corruptions: {title}",
                                     out / f"heatmap_corruptions_{safe}")))
    for name, what in (("pgd", "the paper's PGD"), ("pgd_gt", "pgd_gt (label-based)")):
        if name in t and figures.available(t[name]):
            made.append((f"RMSE under {what} by eps", figures.heatmap(t[name], f"RMSE, {what}: {title}",
                                                                      out / f"heatmap_{name}_{safe}")))
            series = {str(r): ([float(c) for c in t[name].columns], t[name].loc[r].tolist()) for r in t[name].index}
            made.append((f"{what}: RMSE vs eps", figures.lines(series, f"{what}: {title}", "eps (0-255)",
                                                                out / f"lines_{name}_{safe}")))
    if "flip" in t and figures.available(t["flip"]):
        made.append(("Flip attacks", figures.flip_bars(t["flip"], f"flip attacks: {title}", out / f"bars_flip_{safe}")))
    if "severities" in t:
        s = t["severities"]
        series = {f"{r} {p}": ([float(c) for c in s.columns], s.loc[(r, p)].tolist()) for r, p in s.index}
        made.append(("RMSE by severity", figures.lines(series, f"severities: {title}", "severity",
                                                       out / f"lines_severity_{safe}")))
    if "pose" in t and figures.available(t["pose"]):
        made.append(("t_err (%) under the corruptions", figures.heatmap(t["pose"], f"t_err: {title}",
                                                                        out / f"heatmap_pose_{safe}", "t_err (%)")))
    made += _preview_figures(cards, results, out, safe, title)
    return made


def _preview_figures(cards: list[dict], results: Path, out: Path, safe: str, title: str) -> list:
    """Qualitative panels and trajectories from the previews the runs saved beside their cards."""
    made = []
    by_model: dict = {}
    for c in cards:
        if c.get("preview") and c.get("_path"):
            by_model.setdefault((c["model"]["name"], c["model"].get("checkpoint_sha256")), []).append(c)
    wanted = ("clean", "gaussian_noise", "fog", "snow", "pgd", "pgd_gt", "flip_h")
    for (model, sha), group in sorted(by_model.items(), key=lambda kv: str(kv[0])):
        group = sorted(group, key=lambda c: (c["perturbation"]["name"] not in wanted, c["perturbation"]["name"],
                                             -(c["perturbation"].get("level") or 0)))
        rows, tracks, gt = [], {}, None
        seen = set()
        for c in group:
            name = c["perturbation"]["name"]
            try:
                with np.load(Path(c["_path"]).with_name(c["preview"])) as z:
                    data = {k: z[k] for k in z.files}
            except (OSError, ValueError):
                continue
            label = name if c["perturbation"].get("level") is None else f"{name}@{c['perturbation']['level']:g}"
            if name in wanted and name not in seen and "inputs" in data and len(rows) < 6:
                seen.add(name)
                rows.append((label, data["inputs"][0], data["disparity"][0].astype(np.float32)))
            if "pred_xyz" in data and len(tracks) < 5:
                tracks[label] = data["pred_xyz"]
                gt = data["gt_xyz"]
        tag = f"{safe}_{''.join(ch if ch.isalnum() else '_' for ch in model)}_{str(sha)[:8]}"
        if rows:
            made.append((f"{model}: inputs and disparities",
                         figures.qualitative_panel(rows, f"{model}: {title}", out / f"panel_{tag}")))
        if tracks and gt is not None:
            made.append((f"{model}: trajectories (top view)",
                         figures.trajectories(tracks, gt, f"{model}: {title}", out / f"trajectory_{tag}")))
    return made


def load_published() -> dict:
    import json

    return json.loads((Path(__file__).with_name("published.json")).read_text())


def render_report(results: str = "results", out: str = "reports", baseline_model: str = "monodepth2") -> list[Path]:
    """Render everything from the cards under ``results`` into ``out``."""
    from ..errors import InputError
    from .page import render_page

    errors: list = []
    cards = load_cards_list(results, errors, with_paths=True)
    for path, reason in errors:
        print(f"rbsfm report: warning: skipped unreadable card {path}: {reason}", file=sys.stderr)
    if not cards:
        damaged = f"; {len(errors)} unreadable" if errors else ""
        raise InputError(f"no result cards under {results}/{damaged} (run `rbsfm run` first)")
    df = pd.DataFrame([flatten_card(c) for c in cards])
    # cards of randomly initialised bundled models are listed, never ranked
    unranked = df[df["weights"] == "random"]
    ranked = df.drop(unranked.index)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [out_dir / "cards.csv"]
    df.to_csv(written[0], index=False)
    md = ["# robustbench-sfm report", "",
          f"Rendered from {len(df)} result cards in `{md_escape(results)}/`; cells are RMSE in metres unless named.", ""]
    sections = []
    for (dataset, split), part in ranked.groupby(["dataset", "split"]):
        t = tables(part, baseline_model=baseline_model)
        title = human_title(part)
        safe = "".join(c if c.isalnum() else "_" for c in f"{dataset}_{split}")[:80]
        keys = set(part["key"])
        figs = _figures(t, part, [c for c in cards if c["key"] in keys], Path(results), out_dir, safe, title)
        written += [p for _, paths in figs for p in paths]
        md += [f"## {md_escape(title)}", "", f"Dataset key `{md_escape(dataset)}`.", ""]
        for name, table in sorted(t.items(), key=lambda kv: kv[0] != "leaderboard"):
            stem = out_dir / f"{name}_{safe}"
            flat = table.copy()
            flat.columns = [_col(c) for c in flat.columns]
            flat.to_csv(stem.with_suffix(".csv"))
            stem.with_suffix(".tex").write_text(latex(table))
            written += [stem.with_suffix(".csv"), stem.with_suffix(".tex")]
            md += [f"### {name}", "", markdown(table), ""]
        incomplete = t["leaderboard"].attrs.get("incomplete", {})
        if incomplete:
            md += ["Incomplete aggregates (not averaged over what happens to exist):", ""]
            md += [f"- {md_escape(r)}: " + "; ".join(f"{md_escape(k)} lacks {md_escape(', '.join(map(str, v[:4])))}"
                                                     + ("…" if len(v) > 4 else "") for k, v in inc.items())
                   for r, inc in incomplete.items()]
            md.append("")
        md += [f"![{md_escape(cap)}]({paths[0].name})" for cap, paths in figs] + [""]
        sections.append({"dataset": dataset, "split": split, "title": title, "tables": t, "figures": figs,
                         "cards": part})
    if len(unranked):
        names = sorted(set(unranked["model"].astype(str)))
        md += ["## Not ranked", "", f"{len(unranked)} card(s) of {md_escape(', '.join(names))} ran with random weights "
               "(`--random-weights`): listed here, never ranked.", ""]
    (out_dir / "leaderboard.md").write_text("\n".join(md))
    page = render_page(sections, unranked, load_published(), results=str(results), errors=errors)
    (out_dir / "index.html").write_text(page)
    return written + [out_dir / "leaderboard.md", out_dir / "index.html"]
