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


def text_table(header: list, rows: list[list], rule: bool = False, width: int | None = None) -> str:
    """The one plain-text table writer (the CLI's listings, `rbsfm compare`, `rbsfm check`): columns padded
    to their widest cell, two spaces apart, trailing blanks dropped; ``rule``: a dashed line under the header.
    ``width``: the terminal's; a table wider than it narrows its widest columns (never below their header,
    their longest word or 12 characters: a word is only broken after a hyphen) and wraps their text onto
    continuation lines within the column."""
    import textwrap

    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows, strict=True)]
    if width is not None:
        longest_word = [max((len(part) for x in col for word in str(x).split() for part in word.split("-")),
                            default=0) + 1 for col in zip(header, *rows, strict=True)]  # (+1: the hyphen)
        floor = [min(w, max(12, len(str(h)), lw)) for w, h, lw in zip(widths, header, longest_word, strict=True)]
        while sum(widths) + 2 * (len(widths) - 1) > width:
            i = max(range(len(widths)), key=lambda k: widths[k] - floor[k])
            if widths[i] <= floor[i]:
                break  # as narrow as it goes: the terminal wraps the rest
            widths[i] -= 1
    lines = [list(header), *([["-" * w for w in widths]] if rule else []), *rows]
    out = []
    for r in lines:
        cells = [textwrap.wrap(str(c), w, break_long_words=False) or [""] if len(str(c)) > w else [str(c)]
                 for c, w in zip(r, widths, strict=True)]
        for k in range(max(len(c) for c in cells)):
            out.append("  ".join((c[k] if k < len(c) else "").ljust(w) for c, w in zip(cells, widths,
                                                                                       strict=True)).rstrip())
    return "\n".join(out)
