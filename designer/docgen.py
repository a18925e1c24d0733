"""docs/reference.md, generated from the code: the design keys, the check rows, the command line.

Every table comes from the structures the program itself uses: the design schema and the
loader's rule tables (:mod:`designer.design`, the comments of ``designer init``'s file), the
law's run-time parameters from the one parameter table (:mod:`designer.parameters`: layout,
C and PX4 range, PX4 names), the checks (:data:`designer.analysis.CHECKS`, each function's
docstring being ``"<row>: <rule>"``) and the argument parser (:mod:`designer.cli_parser`).

    python -m designer.docgen            # print it
    python -m designer.docgen --update   # rewrite docs/reference.md

``tests/test_reference_doc.py`` fails when the file differs from this output.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections import defaultdict
from dataclasses import fields
from pathlib import Path
from typing import Any

from designer import analysis, design
from designer.cli_parser import build_parser
from designer.codegen import px4
from designer.parameters import BY_NAME, CTSMBAADC_PARAMS, FRAME_BOUNDS, STALE_TIMEOUT_RANGE

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "docs" / "reference.md"
DERIVATION = ROOT / "docs" / "derivation.md"
UPDATE_COMMAND = "python -m designer.docgen --update"

# One unit token: kg, N, m, s, rad, Hz, optionally 1/..., /s or /rad, ^n (rad/s^3, kg m^2, 1/s).
_UNIT_TOKEN = re.compile(r"(1/)?(kg|N|m|s|rad|Hz)(/(s|rad))?(\^\d)?")
_SHAPE = re.compile(r"\[([^\]]*)\]:?\s*")


# ----------------------------------------------------------------------------- helpers


def cell(text: str) -> str:
    """Text for a markdown table cell: pipes escaped, line breaks joined."""
    return " ".join(text.split()).replace("|", "\\|")


def table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return out


def anchor(heading: str) -> str:
    """GitHub's anchor of a markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _value(v: Any) -> str:
    """A default as it is written in the TOML file."""
    if isinstance(v, tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, str):
        return f'"{v}"'
    return repr(float(v))


def split_comment(comment: str) -> tuple[str, str, str]:
    """``designer init``'s comment of a key as (shape, unit, text): a leading ``[a, b, c]``
    names the elements, then a unit before the first comma when it is one (``kg m^2``,
    ``rad/s^3``, ``dimensionless``), then the rest."""
    shape = ""
    m = _SHAPE.match(comment)
    if m:
        shape, comment = m.group(1), comment[m.end():]
    head, _, rest = comment.partition(", ")
    if head == "dimensionless" or all(_UNIT_TOKEN.fullmatch(t) for t in head.split()):
        return shape, head, rest
    return shape, "", comment


def derivation_sections() -> dict[str, str]:
    """``section.key`` -> the heading of docs/derivation.md that names it in backticks."""
    found: dict[str, str] = {}
    if not DERIVATION.is_file():
        return found
    for line in DERIVATION.read_text(encoding="utf-8").splitlines():
        if line.startswith("## "):
            heading = line[3:]
            for key in re.findall(r"`([a-z_]+\.[A-Za-z_]+)[^`]*`", heading):
                found.setdefault(key, heading)
    return found


# ----------------------------------------------------------------------------- design keys


def _type(sname: str, key: str, default: Any, shape: str) -> str:
    if (sname, key) in design._NUMBER_OR_AXES:
        return "number, or 3 numbers [roll, pitch, yaw]"
    if isinstance(default, tuple):
        kind = "strings" if all(isinstance(x, str) for x in default) else "numbers"
        return f"{len(default)} {kind}" + (f" [{shape}]" if shape else "")
    return "string" if isinstance(default, str) else "number"


def _load_rule(sname: str, key: str, default: Any) -> str:
    """What the loader refuses, from its rule tables (structure, not stability)."""
    k = (sname, key)
    rules = []
    if not isinstance(default, str) and not (isinstance(default, tuple)
                                             and isinstance(default[0], str)):
        rules.append("finite")
    if k in design._CHOICES:
        rules.append("one of " + ", ".join(f'"{c}"' for c in design._CHOICES[k]))
    if k in design._ELEMENT_CHOICES:
        rules.append("each one of " + ", ".join(f'"{c}"' for c in design._ELEMENT_CHOICES[k]))
    if k in design._NAME_RULES:
        pattern, rule = design._NAME_RULES[k]
        rules.append(f"{rule} (`{pattern}`)")
    if k in design._NONNEGATIVE_AT_LOAD:
        rules.append(f"every element >= 0 (0: {design._NONNEGATIVE_AT_LOAD[k]})")
    if k in design._POSITIVE_AT_LOAD:
        rules.append("> 0")
    table = [q for q in CTSMBAADC_PARAMS if q.design_key == f"{sname}.{key}"]
    if table:
        rules.append(f"<= {table[0].hi:g} (the C core's and the PX4 parameter's range, "
                     f"[{table[0].lo:g}, {table[0].hi:g}])")
    if f"{sname}.{key}" in FRAME_BOUNDS:
        hi, unit = FRAME_BOUNDS[f"{sname}.{key}"]
        rules.append(f"<= {hi:g} {unit} (plausibility)")
    if k == ("loop", "stale_timeout"):
        rules.append(f"<= {STALE_TIMEOUT_RANGE[1]:g} (the PX4 parameter's range)")
    rules += CROSS_RULES.get(k, [])
    return "; ".join(rules)


# The loader's rules between keys (design.design_from_dict, after the per-key tables);
# tests/test_reference_doc.py loads a design breaking each one and expects the refusal.
CROSS_RULES: dict[tuple[str, str], list[str]] = {
    ("loop", "rate_hz"): [f"within [{design.MIN_RATE_HZ:g}, {design.MAX_RATE_HZ:g}] Hz (the "
                          f"checks simulate {design.CHECK_HORIZON_S:g} s at the loop rate)",
                          "1/rate_hz within [dt_min, dt_max]"],
    ("loop", "dt_min"): ["<= loop.dt_max"],
    ("controller", "torque_cutoff"): ["every element <= loop.rate_hz / 2 (Nyquist)"],
    ("controller", "rate_d_cutoff"): ["<= loop.rate_hz / 2 (Nyquist) while controller.rate_d "
                                      "is on"],
}


def _px4_names() -> dict[str, list[px4.Px4Param]]:
    """Design key -> the PX4 parameters of the built-in design's module that carry it."""
    by_block: dict[str, list[px4.Px4Param]] = defaultdict(list)
    for p in px4.px4_params(design.default_design()):
        if p.field is not None:
            by_block[p.field.split("[", 1)[0]].append(p)
    return {BY_NAME[block].design_key: params for block, params in by_block.items()}


def design_section() -> list[str]:
    defaults = design.default_design()
    params = _px4_names()
    see = derivation_sections()
    out = [
        "## Design file",
        "",
        "`designer init` writes the built-in design (the paper's Section IV.A vehicle and "
        "Table I gains) as a commented TOML file.  Every section and key is required except "
        "those marked optional (the default is then used); an unknown section or key is an "
        "error.  The loader checks structure (type, shape, finite, the rules below) and "
        "refuses with exit 2, naming the file, key, value and rule; physical and stability "
        "conditions are `designer check`'s rows.  A key with a PX4 parameter can be changed "
        "on the vehicle (the names below with the built-in `module.param_prefix`, CTSM); the "
        "others are compiled into the generated code (regenerate to change them).",
        "",
    ]
    for sname, cls in design.SECTIONS.items():
        comments = design._COMMENTS[sname]
        out += [f"### `[{sname}]`", "", comments["_"].replace("\n# ", " "), ""]
        rows = []
        for f in fields(cls):
            default = getattr(getattr(defaults, sname), f.name)
            shape, unit, text = split_comment(comments[f.name])
            full = f"{sname}.{f.name}"
            if full in see:
                text += f" ([derivation](derivation.md#{anchor(see[full])}))"
            names = params.get(full, [])
            px4_cell = ", ".join(f"`{p.name}`" for p in names) if names else "compiled in"
            rows.append([
                f"`{f.name}`",
                _type(sname, f.name, default, shape),
                f"`{_value(default)}`",
                unit,
                "optional" if (sname, f.name) in design.OPTIONAL_KEYS else "required",
                _load_rule(sname, f.name, default),
                px4_cell,
                text,
            ])
        out += table(["key", "type", "default", "unit", "required", "refused at load unless",
                      "PX4 parameter", "meaning"], rows)
        out.append("")
    return out


def params_section() -> list[str]:
    """The law's run-time parameters: what the C core's ``P_init`` and the PX4 module accept."""
    rows = []
    for p in CTSMBAADC_PARAMS:
        names = [f"{p.px4}{s}" for s in p.suffixes]
        rows.append([f"`{p.name}`", str(p.size), p.design_key, p.rule,
                     ", ".join(f"`<P>_{n}`" for n in names), f"[{p.lo:g}, {p.hi:g}]",
                     p.unit or "", p.doc])
    return [
        "### Run-time parameters",
        "",
        "The generated core's parameter struct (`P_params`, `docs/c_api.md`), in layout order, "
        "from one table (`designer/parameters.py`): each field has one range, which `P_init` "
        "applies (status `EPARAM` outside it), module.yaml declares for the PX4 parameter "
        "`<P>_<name>` (`<P>` = `module.param_prefix`), and the design loader applies to the "
        "design key (a value above it is refused when the file is read, one below it is a "
        "check FAIL or refused by the generator).",
        "",
        *table(["field", "size", "from the design", "C rule (`P_init`)", "PX4 parameters",
                "PX4 range", "PX4 unit", "meaning"], rows),
        "",
    ]


# ----------------------------------------------------------------------------- checks


def check_rows() -> list[tuple[str, str, str]]:
    """(row, rule, needs) of every check in ``designer check``'s order, from the docstrings."""
    rows = []
    for check in analysis.CHECKS:
        doc = " ".join((check.__doc__ or "").split())
        name, sep, rule = doc.partition(": ")
        if not sep:
            raise ValueError(f"{check.__module__}.{check.__name__}: the docstring must start "
                             "with '<row name>: <rule>'")
        needs = analysis._NEEDS.get(check, ("", ()))[1]
        rows.append((name, rule, ", ".join(needs)))
    return rows


def checks_section() -> list[str]:
    rows = [[str(i), r, rule, needs or "–"] for i, (r, rule, needs) in
            enumerate(check_rows(), 1)]
    return [
        "## Check rows",
        "",
        "`designer check` runs these in this order and prints one row each, PASS, WARN or "
        "FAIL, with the value measured and, on a WARN or FAIL, the fix (`-v`: every row's "
        "rule and fix; `--json`).  A FAIL makes `check` exit 1 and `generate`, `simulate` and "
        "`report` refuse the design (unless `--ignore-checks`).  A closed-loop row whose "
        "preconditions fail is not run and FAILs, saying so.",
        "",
        *table(["#", "row", "rule", "runs only if these pass"], rows),
        "",
    ]


# ----------------------------------------------------------------------------- command line


def _metavar(a: argparse.Action) -> str:
    if a.nargs == 0:
        return ""
    if a.metavar is not None:
        mv = a.metavar if isinstance(a.metavar, tuple) else (a.metavar,)
    elif a.choices is not None:
        mv = ("{" + ",".join(map(str, a.choices)) + "}",)
    else:
        mv = (a.dest.upper(),)
    if isinstance(a.nargs, int):
        mv = mv if len(mv) == a.nargs else mv * a.nargs
        return " ".join(mv)
    if a.nargs == "+":
        return f"{mv[0]} [{mv[0]} ...]"
    if a.nargs == "?" and not a.option_strings:
        return f"[{mv[0]}]"
    return mv[0]


def _synopsis(a: argparse.Action) -> str:
    """One argument as the usage line writes it: ``[-o DIR]``, ``[DESIGN]``, ``ULOG [ULOG ...]``."""
    mv = _metavar(a)
    if a.option_strings:
        opt = f"{a.option_strings[0]}{' ' + mv if mv else ''}"
        return opt if a.required else f"[{opt}]"
    return mv


def _usage(prog: str, actions: list[argparse.Action], width: int = 96) -> str:
    """The usage line, wrapped at ``width`` (independent of the terminal and of Python's
    argparse formatter)."""
    lines, line = [], prog
    for part in map(_synopsis, actions):
        if len(line) + 1 + len(part) > width:
            lines.append(line)
            line = " " * (len(prog) + 1) + part
        else:
            line += " " + part
    return "\n".join([*lines, line])


def _help(a: argparse.Action) -> str:
    text = a.help or ""
    return text.replace("%%", "%")


def cli_section() -> list[str]:
    parser = build_parser(defaultdict(lambda: lambda args: 0))
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in sub._choices_actions}
    out = [
        "## Command line",
        "",
        f"`designer [--version] COMMAND ...`: {parser.description}",
        "",
        parser.epilog or "",
        "",
        "Without `DESIGN` every command uses the built-in design.  Results go to stdout, "
        "errors to stderr.",
        "",
        *table(["command", "what it does"], [[f"`designer {n}`", helps[n]]
                                             for n in sub.choices]),
        "",
    ]
    for name, p in sub.choices.items():
        actions = [a for a in p._actions if not isinstance(a, argparse._HelpAction)]
        out += [f"### `designer {name}`", "", "```", _usage(f"designer {name}", actions), "```",
                "", p.description or "", ""]
        rows = []
        for a in actions:
            if a.option_strings:
                what = ", ".join(f"`{o}`" for o in a.option_strings)
                mv = _metavar(a)
                rows.append([what, f"`{mv}`" if mv else "", _help(a)])
            else:
                rows.append([f"`{_synopsis(a)}`", "", _help(a)])
        out += table(["argument", "value", "meaning (and default)"], rows)
        out.append("")
    return out


# ----------------------------------------------------------------------------- page


def reference() -> str:
    """The whole of docs/reference.md."""
    lines = [
        "# Reference",
        "",
        f"<!-- Generated by `{UPDATE_COMMAND}` from the code: do not edit by hand. "
        "tests/test_reference_doc.py fails when it is out of date. -->",
        "",
        "Generated from the code (`designer/docgen.py`): the design file's keys, the rows of "
        "`designer check` and every command and option.  How the pieces fit: "
        "`docs/architecture.md`; the law: `docs/derivation.md`.",
        "",
        "- [Design file](#design-file)",
        "- [Check rows](#check-rows)",
        "- [Command line](#command-line)",
        "",
        *design_section(),
        *params_section(),
        *checks_section(),
        *cli_section(),
    ]
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m designer.docgen", description=__doc__.split(
        "\n\n", 1)[0])
    p.add_argument("--update", action="store_true", help=f"rewrite {REFERENCE.relative_to(ROOT)}")
    args = p.parse_args(argv)
    text = reference()
    if args.update:
        REFERENCE.write_text(text, encoding="utf-8")
        print(REFERENCE)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
