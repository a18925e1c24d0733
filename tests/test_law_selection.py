"""How a design file and the command line choose a law and give it its gains: the design's
``law`` key, the law sections ``[<law>]`` and their ranges, the built-in design's digest, user
laws from a .py file or an entry point (designer.laws.loading), and ``--law`` in the parser."""

from __future__ import annotations

import argparse
import importlib.metadata
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from designer import cli_parser
from designer.design import (
    DEFAULT_LAW,
    DesignError,
    default_design,
    design_from_dict,
    design_to_toml,
    load_design,
)
from designer.laws import LAWS
from designer.laws.base import SIGNALS, Law, disturbance_bound
from designer.laws.loading import (
    GROUP,
    LawError,
    builtin_names,
    init_toml,
    law_of,
    law_tables,
    load,
    resolve,
)

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_TOML = design_to_toml(default_design())

# A plain PD attitude law written with the back-end ops and designer.laws.base's pieces: per
# axis u = J (-kp e - kd r - f(eta') + eta_d''), saturated.  NAME is filled in per test.
PD_LAW = '''
from designer.law import Layout, gyroscopic_coefficients
from designer.laws.base import (INERTIA, TORQUE_MAX, TORQUE_OUTPUTS, Law, axes_param,
                                model_torque, tracking_errors)

KP = axes_param("NAME", "kp", "proportional gain per axis (1/s^2)", 0.01, 1e4, "KP",
                "P gain, {i}", "Proportional gain on the angle error.", "1/s^2", 3)
KD = axes_param("NAME", "kd", "derivative gain per axis (1/s)", 0.01, 1e3, "KD",
                "D gain, {i}", "Gain on the rate error.", "1/s", 3)


def values(design, given):
    return {"kp": (16.0, 16.0, 9.0), "kd": (8.0, 8.0, 6.0)}


def derive(B, p):
    return {"kp": p["kp"], "kd": p["kd"], "J": p["J"], "a": gyroscopic_coefficients(p["J"]),
            "torque_max": p["torque_max"]}


def step(B, opts, x, sig, h, p):
    e, r = tracking_errors(B, sig)
    acc = [-p["kp"][i] * e[i] - p["kd"][i] * r[i] for i in range(3)]
    u, u_sat = model_torque(B, acc, sig, p)
    return {}, {"torque": u_sat, "torque_cmd": u}


LAW = Law(name="NAME", title="Plain PD", params=(KP, KD, INERTIA, TORQUE_MAX),
          state=Layout(()), outputs=Layout(TORQUE_OUTPUTS), options=lambda design: {},
          init=lambda B, opts, sig: {}, step=step, values=values, derive=derive,
          derived=Layout((("kp", 3, ""), ("kd", 3, ""), ("J", 3, ""), ("a", 3, ""),
                          ("torque_max", 3, ""))))
'''


def pd_file(folder: Path, name: str = "pd", file: str = "pd_law.py") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / file
    path.write_text(PD_LAW.replace("NAME", name))
    return path


def design_text(head: str = "", tail: str = "") -> str:
    """The default design's TOML with top-level lines before it and sections after it."""
    return head + "\n" + DEFAULT_TOML + "\n" + tail


def write(folder: Path, text: str, name: str = "design.toml") -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def section_rows(law: Law) -> list:
    return [p for p in law.params if p.value is None and p.design_key.startswith(f"{law.name}.")]


# ----------------------------------------------------------------------------- law key


def test_a_file_without_law_is_the_papers(tmp_path):
    design, law = load(write(tmp_path, DEFAULT_TOML))
    assert design.law == DEFAULT_LAW == "ctsmbaadc" and law is None
    assert design == default_design()
    assert load(None) == (default_design(), None)
    assert load_design(write(tmp_path, DEFAULT_TOML)).law == DEFAULT_LAW


@pytest.mark.parametrize("name", sorted(LAWS))
def test_a_file_names_its_law(tmp_path, name):
    design, law = load(write(tmp_path, design_text(f'law = "{name}"')))
    assert design.law == name and law is LAWS[name]
    assert design.digest() != default_design().digest()


def test_an_explicit_ctsmbaadc_is_the_default(tmp_path):
    design, law = load(write(tmp_path, design_text('law = "ctsmbaadc"')))
    assert law is None and design == default_design()
    assert design.digest() == default_design().digest()


def test_law_option_replaces_the_files_law(tmp_path):
    path = write(tmp_path, design_text('law = "bssmc"'))
    design, law = load(path, "tc")
    assert design.law == "tc" and law is LAWS["tc"]
    design, law = load(path, "ctsmbaadc")
    assert design.law == "ctsmbaadc" and law is None
    design, law = load(None, "anftsmc")
    assert design.law == "anftsmc" and law is LAWS["anftsmc"]


@pytest.mark.parametrize(("head", "expected"), [
    ("law = 3", "law = 3: must be a law's name"),
    ('law = "Big Law"', 'law = "Big Law": must be a law\'s name (a lower-case identifier'),
    ('law = ".py"', 'law = ".py": must be a law\'s name'),
    ("[law]\nname = 'x'", "[law] is a table: law is a top-level key"),
])
def test_a_malformed_law_key_is_refused(tmp_path, head, expected):
    path = write(tmp_path, design_text(head))
    for call in (lambda: load(path), lambda: load_design(path)):
        with pytest.raises(DesignError) as err:
            call()
        assert str(err.value).startswith(f"{path}: ") and expected in str(err.value)


def test_law_inside_a_section_is_refused_with_the_hint(tmp_path):
    text = DEFAULT_TOML.replace("[module]", '[module]\nlaw = "bssmc"', 1)
    with pytest.raises(DesignError, match=r"unknown key module.law = \"bssmc\": .*put it "
                       r"before the first \[section\]"):
        load(write(tmp_path, text))


def test_an_unregistered_law_name_is_refused_naming_the_file(tmp_path):
    path = write(tmp_path, design_text('law = "nolaw"'))
    with pytest.raises(LawError) as err:
        load(path)
    msg = str(err.value)
    assert msg.startswith(f'{path}: law = "nolaw": no such law')
    assert all(n in msg for n in builtin_names()) and GROUP in msg


# ----------------------------------------------------------------------------- law sections


def test_a_law_section_sets_its_rows(tmp_path):
    path = write(tmp_path, design_text('law = "bssmc"', "[bssmc]\nomega = [3, 4.5, 2]\nk = 2\n"))
    design, law = load(path)
    assert design.law_values == (("bssmc.k", (2.0, 2.0, 2.0)), ("bssmc.omega", (3.0, 4.5, 2.0)))
    assert design.law_value("bssmc.omega") == (3.0, 4.5, 2.0)
    assert design.law_value("bssmc.phi") is None
    assert law.design_values(design) == {"omega": (3.0, 4.5, 2.0), "k": (2.0, 2.0, 2.0)}
    # the file's omega wins over the rule's, phi is still the rule's
    v = law.param_vector(design, {"omega": (9.0, 9.0, 9.0)})
    split = law.param_layout.split(v)
    assert split["omega"] == [3.0, 4.5, 2.0] and split["k"] == [2.0, 2.0, 2.0]
    assert np.array_equal(split["phi"], disturbance_bound(design) / 40.0)
    assert split["J"] == list(design.vehicle.inertia)
    # without the rule's omega: the file's feeds the rule
    assert law.param_vector(design) == v


def test_a_design_setting_every_row_needs_no_rule(tmp_path):
    path = write(tmp_path, design_text("", "[tc]\nomega = 2.5\n"))
    design, _ = load(path)
    tc = LAWS["tc"]
    assert design.law == DEFAULT_LAW  # a section of a law the file does not fly
    v = tc.param_layout.split(tc.param_vector(design))
    assert v["omega"] == [2.5, 2.5, 2.5]
    assert np.array_equal(v["coef"], tc.values(design, {"omega": (2.5,) * 3})["coef"])
    with pytest.raises(KeyError, match="equal-effort rule"):
        tc.param_vector(default_design())


def test_every_registered_laws_section_is_accepted_whatever_the_law(tmp_path):
    tail = "".join(f"[{name}]\n" for name in LAWS)
    design, law = load(write(tmp_path, design_text('law = "tc"', tail)))
    assert law is LAWS["tc"] and design.law_values == ()
    design, _ = load(write(tmp_path, design_text("", "[px4_cascade]\nyaw_weight = 0.5\n"
                                                 "rate_d = [0.002, 0.004]\n"), "b.toml"))
    assert design.law_values == (("px4_cascade.rate_d", (0.002, 0.004)),
                                 ("px4_cascade.yaw_weight", (0.5,)))
    pv = LAWS["px4_cascade"].param_layout.split(LAWS["px4_cascade"].param_vector(design))
    assert pv["yaw_weight"] == [0.5] and pv["rate_d"] == [0.002, 0.004]
    assert pv["att_p"] == [4.0, 4.0, 2.8]


ROWS = [(name, p) for name, law in LAWS.items() for p in section_rows(law)]


@pytest.mark.parametrize(("name", "p"), ROWS, ids=[f"{n}.{p.name}" for n, p in ROWS])
def test_a_law_rows_range_is_enforced_at_both_ends(tmp_path, name, p):
    """Each end accepted; just beyond refused, naming the key, the value and the rule."""
    key = f"{name}.{p.name}"
    for end in (p.lo, p.hi):
        vals = [end] * p.size
        design, _ = load(write(tmp_path, design_text("", f"[{name}]\n{p.name} = {vals}\n")))
        assert design.law_value(key) == tuple(vals)
    for beyond in (math.nextafter(p.lo, -math.inf), math.nextafter(p.hi, math.inf)):
        i = p.size - 1
        vals = [p.lo] * p.size
        vals[i] = beyond
        path = write(tmp_path, design_text("", f"[{name}]\n{p.name} = {vals!r}\n"))
        with pytest.raises(DesignError) as err:
            load(path)
        where = f"{key}[{i}]" if p.size > 1 else key
        assert str(err.value) == (
            f"{path}: {where} = {beyond!r}: must be >= {p.lo:g} and <= {p.hi:g}, the range of "
            f"{p.doc} (what the law's C core and its PX4 parameter <PREFIX>_{p.px4}"
            f"{p.suffixes[i]} accept)")
        # one number for every element: the key alone
        path = write(tmp_path, design_text("", f"[{name}]\n{p.name} = {beyond!r}\n"))
        with pytest.raises(DesignError, match=re.escape(f"{key} = {beyond!r}: must be >= ")):
            load(path)


@pytest.mark.parametrize(("tail", "expected"), [
    ("[bssmc]\nzeta = 1\n",
     "unknown key bssmc.zeta = 1: allowed keys in [bssmc] are omega, k, phi"),
    ("[bssmc_sign]\nphi = 1\n",
     "unknown key bssmc_sign.phi = 1: allowed keys in [bssmc_sign] are omega, k"),
    ("[bssmc]\nJ = [1, 1, 1]\n", "unknown key bssmc.J = [1, 1, 1]: allowed keys in [bssmc]"),
    ("[bssmx]\nomega = 1\n", "unknown section [bssmx]: allowed sections are [vehicle]"),
    ("[bssmc]\nomega = [1, 2]\n",
     "bssmc.omega = [1, 2]: must be a number or an array of 3 numbers"),
    ("[bssmc]\nomega = \"fast\"\n", 'bssmc.omega = "fast": must be a number or an array of 3'),
    ("[bssmc]\nomega = true\n", "bssmc.omega = true: must be a number or an array of 3"),
    ("[bssmc]\nomega = [1, \"x\", 2]\n", 'bssmc.omega[1] = "x": must be a number'),
    ("[bssmc]\nomega = nan\n", "bssmc.omega = nan: must be finite"),
    ("[bssmc]\nomega = [1, inf, 2]\n", "bssmc.omega[1] = inf: must be finite"),
    ("[px4_cascade]\nyaw_weight = [0.5, 0.5]\n",
     "px4_cascade.yaw_weight = [0.5, 0.5]: must be a number\n"),
    ("HEAD bssmc = 3", "bssmc = 3: must be a table [bssmc]"),
])
def test_a_bad_law_section_is_refused(tmp_path, tail, expected):
    head = tail.removeprefix("HEAD ") if tail.startswith("HEAD ") else ""
    path = write(tmp_path, design_text(head, "" if head else tail))
    with pytest.raises(DesignError) as err:
        load(path)
    msg = str(err.value) + "\n"
    assert msg.startswith(f"{path}: ") and expected in msg, msg


def test_law_sections_are_unknown_to_a_loader_not_told_of_the_laws(tmp_path):
    path = write(tmp_path, design_text("", "[bssmc]\nomega = 1\n"))
    with pytest.raises(DesignError, match=r"unknown section \[bssmc\]"):
        load_design(path)
    assert load_design(path, law_tables()).law_value("bssmc.omega") == (1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="clash"):
        design_from_dict({}, "x", {"vehicle": ()})


# ----------------------------------------------------------------------------- digest


def test_the_builtin_designs_digest_is_generateds(tmp_path):
    """generated/ embeds the digest: the law fields at their defaults leave it unchanged."""
    header = (ROOT / "generated" / "c" / "ctsm_f32.h").read_text()
    embedded = re.search(r"design hash ([0-9a-f]{16})", header).group(1)
    assert default_design().digest() == embedded
    assert "law" not in default_design().to_dict()
    assert "law_values" not in default_design().to_dict()
    assert load(write(tmp_path, DEFAULT_TOML))[0].digest() == embedded
    assert load(write(tmp_path, design_text('law = "ctsmbaadc"')))[0].digest() == embedded
    # a law section, or another law, is other content
    one = load(write(tmp_path, design_text("", "[bssmc]\nomega = 2\n")))[0]
    assert one.digest() != embedded and one.to_dict()["law_values"] == {"bssmc.omega": [2.0] * 3}
    # a section's value is its content, not how the file spells it
    same = load(write(tmp_path, design_text("", "[bssmc]\nomega = [2, 2.0, 2]\n")))[0]
    assert same.digest() == one.digest()


def test_round_trip_with_law_and_sections(tmp_path):
    path = write(tmp_path, design_text('law = "bssmc"', "[bssmc]\nomega = [3, 4, 5]\n"
                                       "[tc]\nomega = 2\n"))
    design, law = load(path)
    text = design_to_toml(design, {law.name: law.params})
    assert "\n# phi = ...  # boundary layer width phi per axis (rad/s), within [1e-09, 10000]" \
        in text
    back, _ = load(write(tmp_path, text, "back.toml"))
    assert back == design and back.digest() == design.digest()
    assert load(write(tmp_path, design_to_toml(design), "plain.toml"))[0] == design


# ----------------------------------------------------------------------------- user laws


def test_a_user_law_file_is_resolved_and_flies(tmp_path):
    law = resolve(str(pd_file(tmp_path)))
    assert isinstance(law, Law) and law.name == "pd" and law.title == "Plain PD"
    assert resolve("pd_law.py", tmp_path).name == "pd"  # relative to base
    # its graph: u = J (-kp e - kd r - f(eta') + eta_d'') with the rule's gains
    g = law.graphs(default_design())
    pv = law.param_vector(default_design())
    sig = np.zeros(SIGNALS.size)
    sig[SIGNALS.offset("eta")] = 0.01  # roll error 0.01 rad
    sig[SIGNALS.offset("eta_dot") + 1] = -0.02  # pitch rate error
    out = np.array(g.step(np.zeros(0), sig, 0.0025, g.derive(pv))[1]).ravel()
    J = np.array(default_design().vehicle.inertia)
    want = J * np.array([-16.0 * 0.01, -8.0 * -0.02, 0.0])
    assert np.allclose(out[:3], want, rtol=1e-15, atol=1e-18)


def test_a_design_file_names_a_user_law_and_sets_its_section(tmp_path, monkeypatch):
    pd_file(tmp_path / "laws")
    path = write(tmp_path / "d", design_text('law = "../laws/pd_law.py"', "[pd]\nkp = 25\n"
                                             "[bssmc]\nk = 3\n"))
    monkeypatch.chdir(ROOT)  # a file's law is relative to its folder, not the cwd
    design, law = load(path)
    assert law.name == "pd" and design.law == "../laws/pd_law.py"
    assert law_of(design).name == "pd" and law_of(load(None, "tc")[0]) is LAWS["tc"]
    assert law_of(default_design()) is None
    assert law.param_layout.split(law.param_vector(design))["kp"] == [25.0] * 3
    assert design.law_value("bssmc.k") == (3.0,) * 3
    # its section is only known while it is the law
    with pytest.raises(DesignError, match=r"unknown section \[pd\]"):
        load(path, "bssmc")
    # the range of a user law's row
    bad = write(tmp_path / "d", design_text('law = "../laws/pd_law.py"', "[pd]\nkd = 1e4\n"),
                "bad.toml")
    with pytest.raises(DesignError, match=re.escape("pd.kd = 10000.0: must be >= 0.01 and <= "
                                                    "1000")):
        load(bad)


def test_law_option_file_is_relative_to_the_cwd_and_stored_relative_to_the_design(
        tmp_path, monkeypatch):
    pd_file(tmp_path)
    path = write(tmp_path / "sub", DEFAULT_TOML)
    monkeypatch.chdir(tmp_path)
    design, law = load(path, "pd_law.py")
    assert law.name == "pd" and design.law == "../pd_law.py"
    again = write(tmp_path / "sub", design_to_toml(design), "again.toml")
    assert load(again)[1].name == "pd"
    design, law = load(None, "pd_law.py")
    assert design.law == "pd_law.py" and law.name == "pd" and law_of(design).name == "pd"


def _raises(spec: str, base: Path, *parts: str) -> str:
    with pytest.raises(LawError) as err:
        resolve(spec, base)
    msg = str(err.value)
    assert msg.startswith(f"law {spec!r}: "), msg
    for part in parts:
        assert part in msg, (part, msg)
    assert "Traceback" not in msg
    return msg


def test_user_law_errors_name_the_spec_and_the_rule(tmp_path):
    assert issubclass(LawError, DesignError) and issubclass(LawError, ValueError)
    _raises("missing.py", tmp_path, f"no such file {tmp_path / 'missing.py'}")
    (tmp_path / "law.txt").write_text("LAW = 1\n")
    _raises("law.txt", tmp_path, "is not a .py file")
    (tmp_path / "dir.py").mkdir()
    _raises("dir.py", tmp_path, "is not a .py file")
    _raises("nolaw", tmp_path, "no such law", "bssmc", GROUP)
    (tmp_path / "boom.py").write_text("raise ValueError('boom at import')\n")
    before = set(sys.modules)
    _raises("boom.py", tmp_path, "importing", "failed: ValueError: boom at import")
    assert set(sys.modules) == before  # the half-imported module is not left behind
    (tmp_path / "syntax.py").write_text("def (:\n")
    _raises("syntax.py", tmp_path, "failed: SyntaxError: ")
    (tmp_path / "exits.py").write_text("raise SystemExit(3)\n")
    _raises("exits.py", tmp_path, "failed: SystemExit: 3")
    (tmp_path / "empty.py").write_text("X = 1\n")
    _raises("empty.py", tmp_path, "defines no LAW", "designer.laws.base.Law")
    (tmp_path / "three.py").write_text("LAW = 3\n")
    _raises("three.py", tmp_path, "is a int, not a designer.laws.base.Law")
    for name, why in (("bssmc", "a built-in law's name"), ("ctsmbaadc", "a built-in law's"),
                      ("vehicle", "a design file's own key"), ("law", "a design file's own"),
                      ("PD", "must be a lower-case identifier of at most 16 characters"),
                      ("p" * 17, "must be a lower-case identifier"),
                      ("9pd", "[a-z][a-z0-9_]{0,15}")):
        pd_file(tmp_path, name, f"named_{len(name)}_{name}.py")
        _raises(f"named_{len(name)}_{name}.py", tmp_path, f"{name!r}", why)


def test_a_design_files_bad_law_is_reported_with_the_file(tmp_path):
    path = write(tmp_path, design_text('law = "missing.py"'))
    with pytest.raises(LawError) as err:
        load(path)
    assert str(err.value) == (f'{path}: law = "missing.py": no such file '
                              f"{tmp_path / 'missing.py'}")
    with pytest.raises(LawError, match=r"^--law nope\.py: no such file"):
        load(path, "nope.py")


def test_two_imports_of_one_file_are_separate_modules(tmp_path):
    path = pd_file(tmp_path)
    a, b = resolve(str(path)), resolve(str(path))
    assert a.name == b.name == "pd" and a.step.__module__ != b.step.__module__


# ----------------------------------------------------------------------------- entry points


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """An installed package ``pd_plugin`` and the entry points ``entry_points`` lists."""
    pkg = tmp_path / "site"
    pkg.mkdir()
    pd_file(pkg, "pd", "pd_plugin.py")
    (pkg / "pd_plugin_bad.py").write_text("NOT_A_LAW = object()\nraise_it = None\n")
    (pkg / "pd_plugin_boom.py").write_text("import no_such_module_here\n")
    monkeypatch.syspath_prepend(str(pkg))
    eps: list[importlib.metadata.EntryPoint] = []

    def entry_points(**select):
        assert select.get("group") == GROUP
        return [ep for ep in eps if ep.group == GROUP and ep.name == select.get("name", ep.name)]

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)

    def add(name: str, value: str) -> None:
        eps.append(importlib.metadata.EntryPoint(name, value, GROUP))

    return add


def test_an_entry_point_law_is_resolved(plugin, tmp_path):
    plugin("pd", "pd_plugin:LAW")
    law = resolve("pd")
    assert isinstance(law, Law) and law.name == "pd"
    path = write(tmp_path, design_text('law = "pd"', "[pd]\nkd = [1, 2, 3]\n"))
    design, got = load(path)
    assert got.name == "pd" and design.law == "pd"
    assert got.param_layout.split(got.param_vector(design))["kd"] == [1.0, 2.0, 3.0]
    assert resolve("bssmc") is LAWS["bssmc"]  # a registered name comes first


def test_entry_point_errors(plugin, tmp_path):
    plugin("other", "pd_plugin:LAW")
    _raises("other", tmp_path, "gives a law named 'pd'", "must be its law's name")
    plugin("bad", "pd_plugin_bad:NOT_A_LAW")
    _raises("bad", tmp_path, "is a object, not a designer.laws.base.Law")
    plugin("boom", "pd_plugin_boom:LAW")
    _raises("boom", tmp_path, "importing its entry point pd_plugin_boom:LAW",
            "ModuleNotFoundError: No module named 'no_such_module_here'")
    plugin("twice", "pd_plugin:LAW")
    plugin("twice", "pd_plugin_bad:LAW")
    _raises("twice", tmp_path, "2 entry points in group designer.laws have this name")


# ----------------------------------------------------------------------------- init, CLI


def test_init_writes_the_law_and_its_section(tmp_path, monkeypatch):
    assert init_toml(None) == DEFAULT_TOML == init_toml("x.toml", "ctsmbaadc")
    text = init_toml("design.toml", "bssmc")
    assert text.startswith(DEFAULT_TOML.split("\n\n")[0] + '\n\nlaw = "bssmc"  #')
    assert "[bssmc]\n# omega = ...  # bandwidth omega per axis (rad/s)" in text
    design, law = load(write(tmp_path, text))
    assert law is LAWS["bssmc"] and design.law_values == ()
    pd_file(tmp_path)
    monkeypatch.chdir(tmp_path)
    text = init_toml("sub/design.toml", "pd_law.py")
    assert 'law = "../pd_law.py"' in text and "[pd]\n# kp = ..." in text
    design, law = load(write(tmp_path / "sub", text))
    assert law.name == "pd" and design.law == "../pd_law.py"


def test_the_parsers_law_names_are_the_builtin_laws():
    assert cli_parser.LAW_NAMES == builtin_names()
    assert builtin_names()[0] == DEFAULT_LAW and set(LAWS) <= set(builtin_names())


@pytest.mark.parametrize("argv", [
    ["init", "x.toml"], ["check", "d.toml"], ["generate", "d.toml"], ["verify", "gen"],
    ["simulate", "d.toml"], ["tune", "d.toml"], ["laws"],
])
def test_every_command_takes_law(argv):
    parser = cli_parser.build_parser({k: (lambda a: 0) for k in (
        "init", "check", "generate", "verify", "simulate", "tune", "report", "laws", "log", "fly")})
    assert parser.parse_args(argv).law is None
    assert parser.parse_args([*argv, "--law", "my_law.py"]).law == "my_law.py"
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    help_text = sub.choices[argv[0]].format_help()
    assert all(n in " ".join(help_text.split()) for n in builtin_names())

