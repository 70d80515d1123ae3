"""The two table writers every text output uses: plain text (the CLI's listings, `rbsfm compare`,
`rbsfm check`) and Markdown (those two and the report's tables), with one escaping. No pandas or
numpy here: the listings import this without them."""
from __future__ import annotations


def md_escape(s) -> str:
    return str(s).replace("\\", "\\\\").replace("|", "\\|").replace("<", "&lt;").replace(">", "&gt;") \
        .replace("*", "\\*").replace("_", "\\_").replace("`", "\\`")


def markdown_table(header: list, rows: list[list]) -> str:
    """The one Markdown table writer (tables, `rbsfm compare`, `rbsfm check`): every cell escaped (md_escape)."""
    lines = ["| " + " | ".join(md_escape(h) for h in header) + " |", "|---" * len(header) + "|"]
    lines += ["| " + " | ".join(md_escape(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def text_table(header: list, rows: list[list], rule: bool = False) -> str:
    """The one plain-text table writer (the CLI's listings, `rbsfm compare`, `rbsfm check`): columns padded
    to their widest cell, two spaces apart, trailing blanks dropped; ``rule``: a dashed line under the header."""
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows, strict=True)]
    lines = [list(header), *([["-" * w for w in widths]] if rule else []), *rows]
    return "\n".join("  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in lines)
