"""docs/c_api.md cannot drift from the generated headers: every struct's size and every field's
offset stated in its layout tables is compared with what gcc computes (``offsetof``, in a
program compiled against the generated headers), the fields are those of the header in the
header's order, and every status macro of the header is documented with its value.  The same
for the section "Any law" and the core of every built-in law (designer.laws.LAWS): its
P_params and P_output tables (fields, types, offsets, sizes, EPARAM codes and ranges), its
sizes and options in the table of the built-in laws, its P_input and P_ctx those of the
paper's core, and its status codes exactly those the section's table lists."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from designer.codegen import generate_law_files
from designer.codegen.c_core import render_c
from designer.codegen.output import write_tree
from designer.design import default_design
from designer.laws import LAWS

DOC = Path(__file__).resolve().parents[1] / "docs" / "c_api.md"
STRUCTS = ("params", "ctx", "input", "output")


def _header_decls(header: str, struct: str, p: str) -> list[tuple[str, str, str | None]]:
    """(C type, member name, array size or None) of ``typedef struct { ... } p_struct;``."""
    m = re.search(r"typedef struct \{\n((?:(?!typedef struct).)*?)\n\} "
                  + re.escape(f"{p}_{struct}") + ";", header, re.S)
    assert m, struct
    body = re.sub(r"/\*.*?\*/", "", m.group(1), flags=re.S)
    out = []
    for d in (d.strip() for d in body.split(";") if d.strip()):
        dm = re.fullmatch(r"(\w+)\s+(\w+)(?:\[(\w+)\])?", d)
        assert dm, f"{p}_{struct}: cannot read the member declaration {d!r}"
        out.append((dm.group(1), dm.group(2), dm.group(3)))
    return out


def _header_fields(header: str, struct: str, p: str) -> list[str]:
    """Member names of ``typedef struct { ... } p_struct;`` in the header, in order."""
    return [name for _, name, _ in _header_decls(header, struct, p)]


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


# ----------------------------------------------------------------------------- Any law

LAW_STRUCTS = ("params", "output")
# The rules beyond a row's range the front end adds (docs/c_api.md states them in prose).
EXTRA_RULES = {"torque_authority": ">= torque_max", "dt_max": ">= dt_min"}


def _any_law() -> str:
    """The section "## Any law" of docs/c_api.md (up to the next level-2 heading)."""
    text = DOC.read_text(encoding="utf-8")
    m = re.search(r"^## Any law\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert m, 'docs/c_api.md has no section "## Any law"'
    return m.group(1) + "\n\n"


def _cells(line: str) -> list[str]:
    return [c.strip().replace("`", "") for c in line.strip().strip("|").split("|")]


def _table_after(text: str, heading: str) -> list[dict[str, str]]:
    """The rows of the first markdown table after the line ``heading``, as {column: cell}."""
    m = re.search(rf"^{re.escape(heading)}\n(?:.*\n)*?(\|.*\n)\|[- |]+\n((?:\|.*\n)*)", text,
                  re.M)
    assert m, f'docs/c_api.md, "Any law": no table after {heading!r}'
    cols = _cells(m.group(1))
    rows = []
    for line in m.group(2).splitlines():
        cells = _cells(line)
        assert len(cells) == len(cols), f"{heading}: {line!r} has {len(cells)} cells"
        rows.append(dict(zip(cols, cells, strict=True)))
    return rows


def _law_table(name: str, struct: str) -> list[dict[str, str]]:
    return _table_after(_any_law(), f"#### `{name}`: `P_{struct}`")


def _builtin_rows() -> dict[str, dict[str, str]]:
    return {r["law"]: r for r in _table_after(_any_law(), "### The built-in laws")}


def _macro(header: str, m: str, name: str) -> str:
    found = re.search(rf"^#define {m}_{name} (\S+)", header, re.M)
    assert found, f"{m}_{name} not in the header"
    return found.group(1)


@pytest.fixture(scope="module")
def law_headers(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, dict]]:
    """{law: (folder of its C files, {"f32": header text, "f64": header text})}."""
    tmp = tmp_path_factory.mktemp("laws")
    out = {}
    for name, law in LAWS.items():
        files = generate_law_files(law, default_design(), {"omega": (10, 10, 5)})
        write_tree(files, tmp / name)
        c = tmp / name / "c"
        out[name] = (c, {pr: (c / f"{name}_{pr}.h").read_text(encoding="utf-8")
                         for pr in ("f32", "f64")})
    return out


def test_any_law_lists_every_builtin_law() -> None:
    text = _any_law()
    assert set(_builtin_rows()) == set(LAWS), "the table of the built-in laws != designer.laws"
    for name in LAWS:
        assert f"### Law `{name}`\n" in text, f"no section for the law {name}"
    for needle in ("P_LAW", "P_params_default", "P_params_validate", "P_init",
                   "P_set_params", "P_reset", "P_step", "P_status_name", "P_STATUS_REJECTS",
                   "P_EPARAM_", "torque_norm", "ff_mask", "P_ESTATE", "P_EINCONSISTENT",
                   "torque_authority >= torque_max", "dt_max >= dt_min"):
        assert needle in text, f'"Any law" does not mention {needle}'


@pytest.mark.parametrize("name", list(LAWS))
def test_law_layout_tables_match_the_compiled_structs(law_headers, name: str) -> None:
    folder, hdr = law_headers[name]
    p32, p64 = f"{name}_f32", f"{name}_f64"
    decls = {s: _header_decls(hdr["f32"], s, p32) for s in STRUCTS}
    for s in STRUCTS:  # the same members and sizes in both precisions (macros P_-named)
        same = [[(n, (k or "").replace(pr.upper(), "P")) for _, n, k in
                 _header_decls(hdr[pr[-3:]], s, pr)] for pr in (p32, p64)]
        assert same[0] == same[1], f"{name}: P_{s} differs between f32 and f64"
    fields = {s: [n for _, n, _ in decls[s]] for s in STRUCTS}
    paper = _doc_tables()
    for s in ("input", "ctx"):  # the paper's structs (ctx: the same members, the law's sizes)
        documented = [r[0] for r in paper[s] if r[0] != "sizeof"]
        assert fields[s] == documented, f"{name}: P_{s} is {fields[s]}, the paper's {documented}"
    measured = {pr: _measured(folder, f"{name}_{pr}", fields) for pr in ("f32", "f64")}
    for field, o32, o64 in paper["input"]:
        assert (measured["f32"]["input"][field], measured["f64"]["input"][field]) == (o32, o64), (
            f"{name}: P_input.{field} is not where the paper's core has it")
    for s in LAW_STRUCTS:
        rows = _law_table(name, s)
        documented = [r["field"] for r in rows if r["field"] != "sizeof"]
        assert documented == fields[s], (
            f"{name}: docs/c_api.md lists P_{s} {documented}, the header {fields[s]}")
        for (ctype, field, size), row in zip(decls[s], rows, strict=False):
            assert ctype == f"{p32}_real", f"{name}: P_{s}.{field} is a {ctype}"
            assert row["type"] == (f"P_real[{size}]" if size else "P_real"), (
                f"{name}: P_{s}.{field}: docs/c_api.md says {row['type']}, the header [{size}]")
        assert rows[-1]["field"] == "sizeof", f"{name}: P_{s} table has no sizeof row"
        for row in rows:
            f = row["field"]
            doc = (int(row["offset f32"]), int(row["offset f64"]))
            gcc = (measured["f32"][s][f], measured["f64"][s][f])
            assert doc == gcc, f"{name}: P_{s}.{f}: docs/c_api.md says {doc}, gcc {gcc}"
    summary = _builtin_rows()[name]
    got = (measured["f32"]["ctx"]["sizeof"], measured["f64"]["ctx"]["sizeof"])
    assert (int(summary["sizeof(P_ctx) f32"]), int(summary["sizeof(P_ctx) f64"])) == got, (
        f"{name}: sizeof(P_ctx) is {got}")


@pytest.mark.parametrize("name", list(LAWS))
def test_law_sizes_name_and_options_are_documented(law_headers, name: str) -> None:
    _, hdr = law_headers[name]
    h, m = hdr["f32"], f"{name}_f32".upper()
    row = _builtin_rows()[name]
    assert _macro(h, m, "LAW") == f'"{name}"'
    for macro in ("STATE_SIZE", "DERIVED_SIZE", "EPARAM_LAST"):
        assert row[f"P_{macro}"] == _macro(h, m, macro), (
            f"{name}: docs/c_api.md says P_{macro} {row[f'P_{macro}']}, header "
            f"{_macro(h, m, macro)}")
    title = re.search(rf"^ \* {name}_f32: (.*) \({name}\), quadrotor", h, re.M)
    assert title and row["title"] == title.group(1), f"{name}: title"
    opts = re.search(r"Compile-time options: (.*?)\.\n", h)
    assert opts and row["compile-time options"] == opts.group(1), f"{name}: options"


@pytest.mark.parametrize("name", list(LAWS))
def test_law_status_and_parameter_codes_are_documented(law_headers, name: str) -> None:
    _, hdr = law_headers[name]
    m = f"{name}_f32".upper()
    h = hdr["f32"]
    codes = dict(re.findall(rf"^#define {m}_(E[A-Z]+|OK) (\d+)\b", h, re.M))
    table = _table_after(_any_law(), "### What every law core shares with the paper's")
    documented = {r["code"].removeprefix("P_"): r["value"] for r in table}
    assert codes == documented, f"{name}: status codes {codes}, docs/c_api.md {documented}"
    assert _macro(h, m, "EPARAM_FIRST") == "16"
    rules = re.findall(rf"^#define {m}_EPARAM_(\w+) (\d+)  /\* (\w+): finite, >= (\S+) and "
                       r"<= ([^\s,]+)(?:, (.*?))? \*/$", h, re.M)
    eparams = [n for n in re.findall(rf"^#define {m}_EPARAM_(\w+) ", h, re.M)
               if n not in ("FIRST", "LAST")]
    assert [r[0] for r in rules] == eparams, f"{name}: unreadable EPARAM comment"
    rows = [r for r in _law_table(name, "params") if r["field"] != "sizeof"]
    assert [(r["field"].upper(), r["P_EPARAM_"]) for r in rows] == [r[:2] for r in rules], (
        f"{name}: EPARAM codes")
    for row, (_, _, field, lo, hi, _) in zip(rows, rules, strict=True):
        assert row["field"] == field and row["range"] == f"[{lo}, {hi}]", (
            f"{name}: {field}: docs/c_api.md range {row['range']}, header [{lo}, {hi}]")
    # torque_authority >= torque_max where the law has torque_max (every built-in law)
    expected = {f: r for f, r in EXTRA_RULES.items()
                if f != "torque_authority" or "torque_max" in [r[2] for r in rules]}
    extras = {r[2]: r[5] for r in rules if r[5]}
    assert set(extras) == set(expected) and all(
        extras[f].startswith(r) for f, r in expected.items()), (
        f"{name}: rules beyond the ranges {extras}, docs/c_api.md states {expected}")
