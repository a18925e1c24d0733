"""One-page report (markdown + HTML) of a simulation output folder.

``write_report`` reads what :func:`designer.sim.run.run_simulation` (``results.json``,
``table2_*.md``, ``tuning.md``, ``figures/``) and :func:`designer.sim.montecarlo.run_montecarlo`
(``montecarlo.md``) wrote into ``out_dir``, adds the caller's check table, and writes
``report.md`` and ``report.html``.  Missing parts are reported as missing, not invented.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import markdown

from designer.design import Design

# the columns of `designer check` (its DETAILS are the value and the fix), then the rule
CHECK_COLUMNS = (("check", "CHECK"), ("verdict", "VERDICT"), ("value", "VALUE"),
                 ("fix", "FIX"), ("rule", "RULE"))

_MD_SPECIAL = re.compile(r"([\\`*_\[\]|])")  # backslash-escaped in a table cell
_HTML_LIKE = re.compile(r"<(?=[A-Za-z/!?])|&(?=#?\w+;)")  # would start a tag or an entity


def md_cell(value: object) -> str:
    """``value`` as the text of one markdown table cell: its characters that markdown would
    read as a cell boundary (``|``), emphasis, code, a link or HTML are escaped."""
    s = _MD_SPECIAL.sub(r"\\\1", " ".join(str(value).split()))
    return _HTML_LIKE.sub(lambda m: "&lt;" if m.group() == "<" else "&amp;", s)


def _md_table(rows: list[dict]) -> str:
    known = [k for k, _ in CHECK_COLUMNS]
    cols = list(CHECK_COLUMNS) + [(k, k.upper()) for k in dict.fromkeys(
        k for r in rows for k in r) if k not in known]
    lines = ["| " + " | ".join(h for _, h in cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(md_cell(r.get(k, "")) for k, _ in cols) + " |" for r in rows]
    return "\n".join(lines)


def md_to_html(md: str) -> str:
    """The report's markdown as HTML (Python-Markdown with pipe tables)."""
    return markdown.markdown(md, extensions=["tables"], output_format="html")


def write_report(design: Design, out_dir: Path, check_rows: list[dict] | None = None) -> Path:
    """Write ``report.md`` and ``report.html`` into ``out_dir``; return the markdown path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    parts = [
        "# CTSMBAADC design report", "",
        f"Design `{design.source}` (digest `{design.digest()}`), loop {design.loop.rate_hz:g} "
        f"Hz, inertia {list(design.vehicle.inertia)} kg m², torque_max "
        f"{list(design.vehicle.torque_max)} N m.", "",
        "## Checks", "",
    ]
    parts += [_md_table(check_rows), ""] if check_rows else ["No check rows were given.", ""]
    res_path = out_dir / "results.json"
    if res_path.exists():
        data = json.loads(res_path.read_text(encoding="utf-8"))
        # the preset flown (results.json of an older run: only the model type, plant.kind)
        plant = data.get("plant_label") or f"`{data.get('plant', {}).get('kind')}`"
        parts += ["## Simulation", "",
                  f"Plant: {plant}, seed {data.get('seed')}.  Scenarios: "
                  + "; ".join(f"**{md_cell(k)}**: {md_cell(v)}"
                            for k, v in data.get("scenarios", {}).items()),
                  ""]
        for name in data.get("scenarios", {}):
            t = out_dir / f"table2_{name}.md"
            if t.exists():
                parts += [t.read_text(encoding="utf-8"), ""]
        tuning = out_dir / "tuning.md"
        if tuning.exists():
            parts += ["## " + tuning.read_text(encoding="utf-8").lstrip("# "), ""]
        mc = out_dir / "montecarlo.md"
        if mc.exists():
            parts += ["## Monte-Carlo", "", mc.read_text(encoding="utf-8"), ""]
        figs = data.get("figures", [])
        if figs:
            parts += ["## Figures", ""]
            for f in figs:  # one paragraph each
                parts += [f'![{Path(f).stem}]({f} "{Path(f).stem}")', ""]
    else:
        parts += ["## Simulation", "", "No simulation results in this folder "
                  "(run the simulation first).", ""]
        mc = out_dir / "montecarlo.md"
        if mc.exists():
            parts += ["## Monte-Carlo", "", mc.read_text(encoding="utf-8"), ""]
    md = "\n".join(parts)
    md_path = out_dir / "report.md"
    md_path.write_text(md, encoding="utf-8")
    page = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>CTSMBAADC report</title>"
        "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto}"
        "table{border-collapse:collapse;margin:1em 0;font-size:90%}"
        "td,th{border:1px solid #bbb;padding:3px 6px;vertical-align:top}"
        "th{background:#eee;text-align:left}img{max-width:100%}</style></head><body>\n"
        + md_to_html(md) + "</body></html>\n"
    )
    (out_dir / "report.html").write_text(page, encoding="utf-8")
    return md_path
