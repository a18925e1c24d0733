"""report.html: its markdown tables become HTML tables cell for cell, checked in the converter
and, on a real `designer report`, in a headless browser (Debian's chromium) that renders it."""

from __future__ import annotations

import io
import json
import os
import shutil
import struct
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from html.parser import HTMLParser
from pathlib import Path

import pytest
from fixtures_shared import builtin_checks_reused

from designer.cli import check_table, main
from designer.sim.report import CHECK_COLUMNS, _md_table, md_to_html

HEADERS = [h for _, h in CHECK_COLUMNS]


class Tables(HTMLParser):
    """Every <table> of a page as rows of (tag, text) cells, and each table's preceding <h2>."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[list[list[tuple[str, str]]]] = []
        self.titles: list[str] = []
        self._h2: str | None = None
        self._last_h2 = ""
        self._cell: list[str] | None = None
        self._tag = ""

    def handle_starttag(self, tag: str, attrs: list) -> None:
        if tag == "h2":
            self._h2 = ""
        elif tag == "table":
            self.tables.append([])
            self.titles.append(self._last_h2)
        elif tag == "tr" and self.tables:
            self.tables[-1].append([])
        elif tag in ("th", "td"):
            self._cell, self._tag = [], tag

    def handle_endtag(self, tag: str) -> None:
        if tag == "h2" and self._h2 is not None:
            self._last_h2, self._h2 = self._h2.strip(), None
        elif tag in ("th", "td") and self._cell is not None:
            self.tables[-1][-1].append((self._tag, "".join(self._cell).strip()))
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)
        if self._h2 is not None:
            self._h2 += data


def parse_tables(page: str) -> Tables:
    t = Tables()
    t.feed(page)
    return t


def check_table_of(t: Tables) -> list[list[tuple[str, str]]]:
    assert "Checks" in t.titles, t.titles
    return t.tables[t.titles.index("Checks")]


# ---------------------------------------------------------------- the converter, no browser

TRICKY = {"check": "Tricky | name", "verdict": "WARN",
          "value": r"|d''| <= L, h*mu + 1, mu*Abs(un_0), a \ b, `x`, [l](u), <b>no tag</b>",
          "fix": "_keep_ **these** &amp; a\\|b", "rule": "|s0|/nu <= 1 s"}


def test_check_table_columns_are_designer_checks(builtin_checks) -> None:
    """`designer check` prints CHECK, VERDICT, DETAILS (the value, then the fix); the report
    has the same columns in that order, and the rule after them."""
    rows = [r.to_dict() for r in builtin_checks]
    assert check_table(rows).splitlines()[0].split() == ["CHECK", "VERDICT", "DETAILS"]
    assert HEADERS == ["CHECK", "VERDICT", "VALUE", "FIX", "RULE"]


def test_check_table_columns_and_cells_survive_markdown(builtin_checks) -> None:
    rows = [r.to_dict() for r in builtin_checks] + [TRICKY]
    t = parse_tables(md_to_html("## Checks\n\n" + _md_table(rows) + "\n"))
    table = check_table_of(t)
    assert [c for _, c in table[0]] == HEADERS and {tag for tag, _ in table[0]} == {"th"}
    assert len(table) == len(rows) + 1
    for row, cells in zip(rows, table[1:], strict=True):
        assert [tag for tag, _ in cells] == ["td"] * len(HEADERS)
        assert [c for _, c in cells] == [" ".join(row[k].split()) for k, _ in CHECK_COLUMNS]


# ---------------------------------------------------------------- a real report in chromium

CHROMIUM = shutil.which("chromium")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium not installed (Debian: apt-get install -y chromium; "
    ".ci/run installs it)")

# run in the page once it and its figures are loaded: where the browser drew the check table's cells
PROBE = """<script>
window.addEventListener('load', function () {
  const h2 = [...document.querySelectorAll('h2')].find(e => e.textContent.trim() === 'Checks');
  const table = h2.nextElementSibling;
  const box = e => e.getBoundingClientRect();
  const heads = [...table.querySelectorAll('thead th')];
  const out = {
    tag: table.tagName,
    headers_left_to_right: heads.slice().sort((a, b) => box(a).left - box(b).left)
      .map(e => e.textContent.trim()),
    header_left: heads.map(e => box(e).left),
    header_width: heads.map(e => box(e).width),
    row_left: [...table.querySelectorAll('tbody tr')].map(r => [...r.cells].map(c => box(c).left)),
    table_right: box(table).right,
    viewport: document.documentElement.clientWidth,
    images: [...document.images].map(i => [i.naturalWidth, i.getAttribute('src')]),
  };
  const pre = document.createElement('pre');
  pre.id = 'probe';
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def chromium(*args: str, profile: Path) -> subprocess.CompletedProcess:
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={profile}", "--window-size=1280,2400", *args]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=180,
                       env={**os.environ, "HOME": str(profile)})
    assert r.returncode == 0, r.stderr[-2000:]
    return r


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory: pytest.TempPathFactory, builtin_checks) -> Path:
    """`designer simulate` (one short scenario: the stabilisation's first 2 s, with figures)
    then `designer report`, both in-process (the page is under test, not the process), the
    built-in design's check rows those of the session."""
    root = tmp_path_factory.mktemp("report")
    out, sc = root / "sim", root / "short.toml"
    sc.write_text('[scenario]\nname = "short"\nduration = 2.0\n'
                  'initial_attitude = [20.0, -20.0, 15.0]\n')
    with builtin_checks_reused(builtin_checks), _captured() as (stdout, stderr):
        code = main(["simulate", "--scenario", str(sc), "--controllers", "ctsmbaadc,px4",
                     "--plant", "euler", "-q", "--out", str(out)])
        assert code == 0, stderr.getvalue()
        stdout.seek(0)
        stdout.truncate()
        code = main(["report", "--out", str(out)])
        assert code == 0, stderr.getvalue()
    assert stdout.getvalue().split() == [str(out / "report.md"), str(out / "report.html")]
    return out


@contextmanager
def _captured() -> Iterator[tuple[io.StringIO, io.StringIO]]:
    """sys.stdout and sys.stderr into strings (a module fixture has no capsys)."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        yield out, err


@needs_chromium
def test_report_html_rendered_by_chromium(report_dir: Path, tmp_path: Path,
                                          builtin_checks) -> None:
    page = tmp_path / "probed.html"  # a copy beside the figures, with the probe appended
    html = (report_dir / "report.html").read_text(encoding="utf-8")
    assert html.count("</body>") == 1
    page.write_text(html.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    (tmp_path / "figures").symlink_to(report_dir / "figures")
    dom = chromium("--dump-dom", page.as_uri(), profile=tmp_path / "profile").stdout

    t = parse_tables(dom)
    table = check_table_of(t)
    assert [c for _, c in table[0]] == HEADERS
    expected = [r.to_dict() for r in builtin_checks]
    assert len(table) == len(expected) + 1
    for row, cells in zip(expected, table[1:], strict=True):
        assert [c for _, c in cells] == [" ".join(row[k].split()) for k, _ in CHECK_COLUMNS]
    assert any("|" in c for row in table for _, c in row)  # e.g. |diff|: the pipes are kept
    for rows in t.tables:  # every table of the page, the simulation's too
        assert len(rows) >= 2 and len({len(r) for r in rows}) == 1, rows
        for row in rows:
            for _, cell in row:
                assert "\\|" not in cell, cell
    assert t.titles.count("Simulation") == 1  # Table II of the one scenario

    probe = json.loads(dom.split('<pre id="probe">', 1)[1].split("</pre>", 1)[0]
                       .replace("&quot;", '"').replace("&amp;", "&"))
    assert probe["tag"] == "TABLE"
    assert probe["headers_left_to_right"] == HEADERS  # as drawn, left to right
    assert all(w > 20 for w in probe["header_width"]), probe["header_width"]
    for lefts in probe["row_left"]:  # every row's cells under their headers
        assert lefts == pytest.approx(probe["header_left"], abs=1.0)
    assert probe["table_right"] <= probe["viewport"]  # no sideways scrolling
    assert probe["images"] and all(w > 100 for w, _ in probe["images"]), probe["images"]


@needs_chromium
def test_report_html_screenshot(report_dir: Path, tmp_path: Path) -> None:
    shot = tmp_path / "report.png"
    chromium(f"--screenshot={shot}", (report_dir / "report.html").as_uri(),
             profile=tmp_path / "profile")
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])
    assert (width, height) == (1280, 2400)
    import matplotlib.image

    pixels = matplotlib.image.imread(shot)
    assert pixels.std() > 0.05  # something was drawn (text, table borders, figures)
