"""The report of ``gspfk reproduce`` as Markdown and HTML: the table renderers of Tables 3, 6 and 7
(Tables 4 and 5: :func:`gspfk.paper.table4_markdown`, :func:`gspfk.paper.table5_markdown`) and a
self-contained page."""

from __future__ import annotations

import base64
import re
from pathlib import Path

from ..paper import SECTION_4_3, TABLE3
from .ablations import record_markdown

__all__ = [
    "ROTATION_KEYS",
    "TRANSLATION_KEYS",
    "ablation_markdown",
    "cells",
    "committed_study_markdown",
    "header",
    "html_page",
    "table3_markdown",
]

TRANSLATION_KEYS = ("trans_median_mm", "trans_mean_mm", "trans_acc_0.5mm", "trans_acc_1mm")
ROTATION_KEYS = ("rot_median_deg", "rot_mean_deg", "rot_acc_0.5deg", "rot_acc_1deg")


LABELS = {
    "trans_median_mm": "Md mm", "trans_mean_mm": "Mn mm", "trans_acc_0.5mm": "<0.5 mm %", "trans_acc_1mm": "<1 mm %",
    "rot_median_deg": "Md deg", "rot_mean_deg": "Mn deg", "rot_acc_0.5deg": "<0.5 deg %", "rot_acc_1deg": "<1 deg %",
}  # fmt: skip


def header(keys) -> str:
    return " | ".join(LABELS[k] for k in keys)


def cells(m: dict, keys) -> str:
    return " | ".join(f"{m[k]:.2f}" if "median" in k or "mean" in k else f"{m[k]:.1f}" for k in keys)


def table3_markdown(t3: dict) -> str:
    """Table 3 as Markdown: our rows (a saved ``table3`` step: ``rows`` name -> metrics, command,
    training minutes), then the paper's."""
    lines = [f"| model | source | {header(TRANSLATION_KEYS + ROTATION_KEYS)} | made by |", "|" + "---|" * 11]
    for name, r in t3["rows"].items():
        lines.append(
            f"| {name} | ours | {cells(r['metrics'], TRANSLATION_KEYS + ROTATION_KEYS)} | {r['command']}, "
            f"{r['train_wall_min']:.0f} min training |"
        )
    for name, m in TABLE3.items():
        lines.append(f"| {name} | paper | {cells(m, TRANSLATION_KEYS + ROTATION_KEYS)} | Table 3 |")
    return "\n".join(lines)


def ablation_markdown(runs: list[dict], paper: dict, keys, names) -> str:
    """Tables 6 and 7 as Markdown: per model our runs (seed, steps, minutes, ``keys``), the seed
    spread where a model was trained more than once, and the paper's row."""
    lines = [f"| model | source | seed | steps | train min | {header(keys)} |", "|" + "---|" * (5 + len(keys))]
    for name in names:
        mine = [r for r in runs if r["model"] == name]
        for r in mine:
            row = cells(r["metrics"], keys)
            lines.append(f"| {name} | ours | {r['seed']} | {r['steps']} | {r['train_wall_s'] / 60:.1f} | {row} |")
        if len(mine) > 1:
            spread = {k: max(r["metrics"][k] for r in mine) - min(r["metrics"][k] for r in mine) for k in keys}
            lines.append(f"| {name} | ours, seed spread (max - min) | | | | {cells(spread, keys)} |")
        if name in paper:
            lines.append(f"| {name} | paper ({SECTION_4_3['epochs']} epochs) | | | | {cells(paper[name], keys)} |")
    return "\n".join(lines)


def html_page(markdown_text: str, out: Path) -> str:
    """A self-contained HTML page of a Markdown report (tables, and ``out``'s PNG figures inline)."""
    import mistune

    body = mistune.create_markdown(plugins=["table"])(markdown_text)

    def embed(m):  # a self-contained page: images inline as base64
        src = out / m.group(1)
        if not src.is_file():
            return m.group(0)
        data = base64.b64encode(src.read_bytes()).decode()
        return f'src="data:image/png;base64,{data}"'

    body = re.sub(r'src="([^"]+\.png)"', embed, body)
    style = (
        "body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:13px;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 7px}"
        "th{background:#f2f2f2}img{max-width:100%}code{background:#f6f6f6;padding:0 3px}"
    )
    head = f'<meta charset="utf-8"><title>gspfk reproduce</title><style>{style}</style>'
    return f"<!doctype html><html><head>{head}</head><body>{body}</body></html>\n"


def committed_study_markdown() -> list[str]:
    """The multi-seed study shipped with the package (``python -m benchmarks.bench_ablations``),
    beside the short runs above: it trains nothing here."""
    try:
        study = record_markdown()
    except FileNotFoundError:
        return []
    return ["## Tables 6 and 7: the committed multi-seed study", "", study, ""]
