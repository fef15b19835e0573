"""The book's table of shipped weights (``book/results/learned_fk.md``), generated from their metadata
(``gspfk/pretrained/*.json``).

    python -m tools.pretrained_table

Prints a Markdown table: for each shipped model, the command that made it, its training wall time
and machine, and its Table 3 row on 100,000 fresh Table 1 poses, with the paper's row where the
paper has one. ``tests/test_readme.py`` checks that the page holds exactly this table.
"""

from __future__ import annotations

import importlib

from gspfk.paper import TABLE3

HEADER = (
    "| weights | made by | train time, machine | trans Md / Mn mm | < 0.5 / < 1 mm | rot Md / Mn deg "
    "| < 0.5 / < 1 deg | paper (Table 3) |\n|---|---|---|---|---|---|---|---|"
)


def _row3(m: dict) -> tuple[str, str, str, str]:
    return (
        f"{m['trans_median_mm']:.3f} / {m['trans_mean_mm']:.3f}",
        f"{m['trans_acc_0.5mm']:.1f}% / {m['trans_acc_1mm']:.1f}%",
        f"{m['rot_median_deg']:.3f} / {m['rot_mean_deg']:.3f}",
        f"{m['rot_acc_0.5deg']:.1f}% / {m['rot_acc_1deg']:.1f}%",
    )


def table() -> str:
    weights = importlib.import_module("gspfk.learning.weights")
    lines = [HEADER]
    for name, info in sorted(weights.PRETRAINED.items()):
        m, mach = info["metrics"], info.get("machine", {})
        # the authors' network is the paper's GCT-FKP as their code builds it: the paper's row is its row
        paper = TABLE3.get("gct-fkp" if info["model"] == "gct-fkp-authors" else info["model"])
        p = "-"
        if paper is not None:
            p = f"{paper['trans_median_mm']} / {paper['trans_mean_mm']} mm, "
            p += f"{paper['rot_median_deg']} / {paper['rot_mean_deg']} deg"
        where = f"{info['train_wall_s'] / 60:.1f} min, {mach.get('cores', '?')} cores {mach.get('cpu', '?')}"
        lines.append(f"| `{name}` | `{info['command']}` | {where} | " + " | ".join(_row3(m)) + f" | {p} |")
    return "\n".join(lines)


START, END = "<!-- pretrained-table -->", "<!-- /pretrained-table -->"
#: the page that holds the table, relative to the repository root
PAGE = "book/results/learned_fk.md"


def readme_block(readme_text: str) -> str:
    """What a page holds between its two markers."""
    a, b = readme_text.index(START) + len(START), readme_text.index(END)
    return readme_text[a:b].strip()


def main(argv=None) -> None:
    import argparse
    from pathlib import Path

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--write-page", action="store_true", help=f"replace the table in {PAGE}")
    a = ap.parse_args(argv)
    text = table()
    if a.write_page:
        readme = Path(__file__).resolve().parents[1] / PAGE
        s = readme.read_text()
        i, j = s.index(START) + len(START), s.index(END)
        readme.write_text(s[:i] + "\n" + text + "\n" + s[j:])
    print(text)


if __name__ == "__main__":
    main()
