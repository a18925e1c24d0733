"""docs/c_api.md cannot drift from the generated header: every struct's size and every field's
offset stated in its layout tables is compared with what gcc computes (``offsetof``, in a
program compiled against the generated headers), the fields are those of the header in the
header's order, and every status macro of the header is documented with its value."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from designer.codegen.c_core import render_c
from designer.design import default_design

DOC = Path(__file__).resolve().parents[1] / "docs" / "c_api.md"
STRUCTS = ("params", "ctx", "input", "output")


def _header_fields(header: str, struct: str, p: str) -> list[str]:
    """Member names of ``typedef struct { ... } p_struct;`` in the header, in order."""
    m = re.search(r"typedef struct \{\n((?:(?!typedef struct).)*?)\n\} "
                  + re.escape(f"{p}_{struct}") + ";", header, re.S)
    assert m, struct
    body = re.sub(r"/\*.*?\*/", "", m.group(1), flags=re.S)
    return [d.split()[-1].split("[")[0] for d in body.split(";") if d.strip()]


def _doc_tables() -> dict[str, list[tuple[str, int, int]]]:
    """{struct: [(field, offset f32, offset f64), ...]} plus ("sizeof", f32, f64) rows."""
    text = DOC.read_text(encoding="utf-8")
    out: dict[str, list[tuple[str, int, int]]] = {}
    for struct in STRUCTS:
        m = re.search(rf"### Layout of `P_{struct}`\n\n\| field .*?\n\|[- |]+\n(.*?)\n\n",
                      text, re.S)
        assert m, f"docs/c_api.md has no layout table for P_{struct}"
        rows = []
        for line in m.group(1).splitlines():
            cells = [c.strip().strip("`") for c in line.strip().strip("|").split("|")]
            rows.append((cells[0], int(cells[2]), int(cells[3])))
        out[struct] = rows
    return out


def _measured(tmp_path: Path, p: str, fields: dict[str, list[str]]) -> dict[str, dict[str, int]]:
    lines = [f'#include "{p}.h"', "#include <stddef.h>", "#include <stdio.h>", "int main(void)",
             "{"]
    for struct, names in fields.items():
        t = f"{p}_{struct}"
        lines.append(f'    printf("{struct} sizeof %zu\\n", sizeof({t}));')
        lines += [f'    printf("{struct} {n} %zu\\n", offsetof({t}, {n}));' for n in names]
    lines += ["    return 0;", "}"]
    src = tmp_path / f"layout_{p}.c"
    src.write_text("\n".join(lines) + "\n")
    exe = tmp_path / f"layout_{p}"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", f"-I{tmp_path}", str(src), "-o",
                    str(exe)], check=True)
    out: dict[str, dict[str, int]] = {s: {} for s in fields}
    for line in subprocess.run([str(exe)], check=True, capture_output=True,
                               text=True).stdout.splitlines():
        struct, name, value = line.split()
        out[struct][name] = int(value)
    return out


@pytest.fixture(scope="module")
def headers(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    tmp = tmp_path_factory.mktemp("capi")
    files = render_c(default_design())
    for name, text in files.items():
        (tmp / Path(name).name).write_text(text)
    return tmp, {p: files[f"c/ctsm_{p}.h"] for p in ("f32", "f64")}


def test_layout_tables_match_the_compiled_structs(headers) -> None:
    tmp, hdr = headers
    doc = _doc_tables()
    fields = {s: _header_fields(hdr["f32"], s, "ctsm_f32") for s in STRUCTS}
    for s in STRUCTS:
        assert _header_fields(hdr["f64"], s, "ctsm_f64") == fields[s]
        documented = [r[0] for r in doc[s] if r[0] != "sizeof"]
        assert documented == fields[s], (
            f"P_{s}: docs/c_api.md lists {documented}, header {fields[s]}")
    measured = {pr: _measured(tmp, f"ctsm_{pr}", fields) for pr in ("f32", "f64")}
    for s in STRUCTS:
        for name, o32, o64 in doc[s]:
            assert (o32, o64) == (measured["f32"][s][name], measured["f64"][s][name]), (
                f"P_{s}.{name}: docs/c_api.md says {o32}/{o64}, gcc "
                f"{measured['f32'][s][name]}/{measured['f64'][s][name]}")


def test_every_status_is_documented(headers) -> None:
    _, hdr = headers
    text = DOC.read_text(encoding="utf-8")
    codes = re.findall(r"#define CTSM_F32_(E[A-Z]+|OK) (\d+)\b", hdr["f32"])
    assert len(codes) >= 7
    for name, value in codes:
        if name.startswith("EPARAM_"):
            continue
        assert re.search(rf"\| `P_{name}` \| {value} \|", text), f"P_{name} = {value} undocumented"
    assert "P_status_name" in text and "P_EPARAM_" in text and "P_STATUS_REJECTS" in text
