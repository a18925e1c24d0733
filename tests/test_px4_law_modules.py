"""A PX4 module for every law (designer.codegen.px4.render_law_px4, through
designer.codegen.generate_law_files): the paper's templates around each law's f32 core.

For every built-in law: the module compiles against tests/px4_mock with PX4's warnings as
errors (both module APIs), its core copy under PX4's C flags; module.yaml declares each row of
the core's parameter table with the row's lo/hi and the core's default, and the C core's
P_init accepts lo and hi and refuses the next float beyond (f32 and f64); the module runs the
mock PX4 scenario of tests/px4_mock/harness.cpp.  Names are unique across the laws and the
paper's module (module, class, C prefix, PX4 prefix, Kconfig symbol, every parameter name of
at most 16 characters), none is PX4's own, and all seven modules build into one mock PX4 tree
in both layouts with no symbol defined twice.  A user law gets a prefix derived from its name
or refused when it is a built-in law's; the parts only the paper's core has are switched off.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from test_px4_module import C_LOCALE, CMAKE_MOCK, CXXFLAGS, MOCK, _fields, _section, mock_defines

from designer.analysis.px4_names import snapshot
from designer.backend import wrap
from designer.build import CController, CoreLayouts, compile_shared
from designer.codegen import generate_law_files
from designer.codegen.law_core import law_prefix
from designer.codegen.px4 import (
    APIS,
    PAPER_LAW,
    PARAM_NAME_MAX,
    PX4_PREFIXES,
    PX4_SHORT_MAX,
    PX4_UNITS,
    builtin_module_names,
    derived_px4_prefix,
    law_features,
    law_module_names,
    law_px4_params,
    px4_params,
    render_law_px4,
    render_px4,
)
from designer.design import Design, Module, default_design
from designer.geometry import torque_authority
from designer.law import Layout
from designer.laws import LAWS, get
from designer.laws.base import INERTIA, TORQUE_MAX, TORQUE_OUTPUTS, Law, axes_param
from designer.laws.frontend import core_graphs, core_param_vector, core_params
from designer.parameters import Param

D = default_design()
NAMES = tuple(LAWS)
# the rivals' bandwidth, which designer generate takes from the equal-effort rule
GIVEN = {"omega": (20.0, 20.0, 10.0)}


def given(law: Law) -> dict[str, tuple[float, ...]]:
    return GIVEN if "omega" in {p.name for p in law.params} else {}


def module_dir(files: dict[str, str]) -> str:
    """``px4/<module>/`` of a generated tree."""
    (cmake,) = [k for k in files if k.startswith("px4/") and k.endswith("/CMakeLists.txt")]
    return cmake.rsplit("/", 1)[0] + "/"


@pytest.fixture(scope="module")
def trees() -> dict[str, dict[str, str]]:
    """generate_law_files of every built-in law (api main, external layout)."""
    return {n: generate_law_files(get(n), D, given(get(n))) for n in NAMES}


def _definitions(text: str) -> dict[str, dict[str, Any]]:
    doc = yaml.safe_load(text)
    return {k: v for g in doc["parameters"] for k, v in g["definitions"].items()}


def _params_hpp(names: list[str], defaults: list[float] | None = None) -> str:
    """px4_parameters.hpp as PX4's build generates it from module.yaml (and, for the mock
    runtime, the defaults)."""
    text = ("#pragma once\n#include <cstdint>\nnamespace px4\n{\nenum class params : uint16_t {\n"
            + "".join(f"\t{n},\n" for n in names) + "};\n}\n")
    if defaults is not None:
        text += ("static constexpr float px4_mock_param_defaults[] = {\n"
                 + "".join(f"\t{v!r}f,\n" for v in defaults) + "};\n")
    return text


def _write(files: dict[str, str], root: Path) -> None:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)


# ----------------------------------------------------------------------------- files


@pytest.mark.parametrize("name", NAMES)
def test_files_and_names(name: str, trees: dict[str, dict[str, str]]) -> None:
    files, law = trees[name], get(name)
    names = law_module_names(law, D)
    assert names.module == f"{name}_att_control" and names.c_prefix == name == law_prefix(law, D)
    assert names.param_prefix == PX4_PREFIXES[name]
    base = f"px4/{names.module}/"
    assert module_dir(files) == base
    core = f"{name}_f32"
    assert {k[len(base):] for k in files if k.startswith(base)} == {
        "CMakeLists.txt", "Kconfig", "module.yaml", f"{names.cls}.hpp", f"{names.cls}.cpp",
        f"{core}.h", f"{core}.c", f"{core}_module.h", f"{core}_module.c",
        f"sih/{names.module}.params", "sih/airframe", "sd/etc/extras.txt"}
    assert {k for k in files if not k.startswith(base)} == {
        f"c/{name}_{p}{m}.{e}" for p in ("f32", "f64") for m in ("", "_module")
        for e in ("c", "h")}
    for ext in ("c", "h"):  # the module carries the core generated beside it
        assert files[f"{base}{core}.{ext}"] == files[f"c/{core}.{ext}"]
    cmake = files[base + "CMakeLists.txt"]
    assert f"MODULE modules__{names.module}" in cmake and f"MAIN {names.module}" in cmake
    assert f"\t\t{core}.c\n" in cmake and "\tEXTERNAL\n" in cmake
    assert f"menuconfig {names.kconfig}\n" in files[base + "Kconfig"]
    assert f"({law.title})" in files[base + "Kconfig"]
    cpp = files[base + f"{names.cls}.cpp"]
    # the work item and its perf counters are named by MODULE_NAME (PX4: the module's MAIN)
    assert "ScheduledWorkItem(MODULE_NAME, px4::wq_configurations::rate_ctrl)" in cpp
    assert 'perf_alloc(PC_ELAPSED, MODULE_NAME": cycle")' in cpp
    assert f'extern "C" __EXPORT int {names.module}_main(int argc, char *argv[])' in cpp
    assert f"{law.name.upper()} multicopter attitude controller ({law.title})," in cpp
    for text in files.values():
        assert text.endswith("\n") and " \n" not in text and "\t\n" not in text


@pytest.mark.parametrize("api", APIS)
def test_api_and_in_tree_layout(api: str) -> None:
    law = get("px4_cascade")
    files = generate_law_files(law, D, px4_api=api, px4_layout="in-tree")
    names = law_module_names(law, D)
    base = f"px4/{names.module}/"
    hpp = files[f"{base}{names.cls}.hpp"]
    if api == "main":
        assert "public ModuleBase, public ModuleParams" in hpp and "Descriptor desc;" in hpp
    else:
        assert f"public ModuleBase<{names.cls}>, public ModuleParams" in hpp
        assert "Descriptor" not in hpp
    assert "\tEXTERNAL\n" not in files[base + "CMakeLists.txt"]
    board = files[f"px4/{names.module}.px4board"]
    assert [ln for ln in board.splitlines() if not ln.startswith("#")] == [
        f"CONFIG_{names.kconfig}=y"]
    with pytest.raises(ValueError, match="px4_layout"):
        generate_law_files(law, D, px4_layout="inside")
    with pytest.raises(ValueError, match="api"):
        generate_law_files(law, D, px4_api="v1.17")


def test_math_mode_reaches_the_module_copy() -> None:
    law = get("anftsmc")
    fast = generate_law_files(law, D, GIVEN, math="fast")
    base = module_dir(fast)
    exact = generate_law_files(law, D, GIVEN)
    assert fast[f"{base}anftsmc_f32.c"] == fast["c/anftsmc_f32.c"]
    assert fast["c/anftsmc_f32.c"] != exact["c/anftsmc_f32.c"]
    # the 1 MB boards compile the exact core instead (same header): both in the module
    assert fast[f"{base}anftsmc_f32_exact.c"] == exact["c/anftsmc_f32.c"]
    assert fast[f"{base}anftsmc_f32.h"] == exact[f"{base}anftsmc_f32.h"]
    cmake = fast[f"{base}CMakeLists.txt"]
    assert "if(CONFIG_BOARD_CONSTRAINED_FLASH)\n\tset(anftsmc_att_control_core " \
        "anftsmc_f32_exact.c)\nelse()\n\tset(anftsmc_att_control_core anftsmc_f32.c)" in cmake
    assert "\t\t${anftsmc_att_control_core}\n" in cmake and "\t\tanftsmc_f32.c\n" not in cmake
    assert f"{base}anftsmc_f32_exact.c" not in exact
    assert "CONSTRAINED" not in exact[f"{base}CMakeLists.txt"]


# ----------------------------------------------------------------------------- parameters


@pytest.mark.parametrize("name", NAMES)
def test_module_yaml_is_the_parameter_table(name: str, trees: dict[str, dict[str, str]]) -> None:
    """Every element of every row of the core's table: min/max the row's lo/hi, default the
    core's value, PX4's schema rules; then the module's own EN and STALE_TMO."""
    law, files = get(name), trees[name]
    prefix = law_module_names(law, D).param_prefix
    doc = yaml.safe_load(files[module_dir(files) + "module.yaml"])
    assert doc["module_name"] == f"{name}_att_control"
    defs = _definitions(files[module_dir(files) + "module.yaml"])
    values = core_param_vector(law, D, given(law))
    expected: list[str] = []
    off = 0
    for row in core_params(law):
        for i, suffix in enumerate(row.suffixes):
            pname = f"{prefix}_{row.px4}{suffix}"
            expected.append(pname)
            d = defs[pname]
            assert d["type"] == "float" and isinstance(d["default"], float)
            assert (d["min"], d["max"]) == (row.lo, row.hi), pname
            assert d["default"] == values[off + i], pname
            assert d["min"] <= d["default"] <= d["max"]
            assert d.get("unit") == row.unit and (row.unit is None or row.unit in PX4_UNITS)
            assert isinstance(d["decimal"], int) and d["decimal"] >= row.decimal
            assert d["description"]["long"] == row.long
            assert "{i}" not in d["description"]["short"]
        off += row.size
    assert list(defs) == [*expected, f"{prefix}_EN", f"{prefix}_STALE_TMO"]
    for pname, d in defs.items():
        assert len(pname) <= PARAM_NAME_MAX and re.fullmatch(r"[0-9A-Z_]+", pname)
        short = d["description"]["short"]
        assert isinstance(short, str) and 0 < len(short) <= PX4_SHORT_MAX and "\n" not in short
    assert defs[f"{prefix}_EN"]["type"] == "boolean"
    assert defs[f"{prefix}_STALE_TMO"]["default"] == D.loop.stale_timeout
    # every core element is assigned once from its PX4 parameter, every bound enforced
    cpp = files[module_dir(files) + f"{law_module_names(law, D).cls}.cpp"]
    for p in law_px4_params(law, D, given(law)):
        if p.field is not None:
            assert cpp.count(f"\tp.{p.field} = {p.member}.get();\n") == 1, p.name
            assert f'param_in_range("{p.name}", {p.member}.get(), ' in cpp


def test_a_default_outside_its_range_is_refused() -> None:
    law = get("bssmc")
    with pytest.raises(ValueError, match=r"bssmc\.omega\[0\] = 2000\.0: outside .* BSM_OMEGA_R"):
        law_px4_params(law, D, {"omega": (2000.0, 20.0, 10.0)})


# the fields a cross-field rule ties a row to, and where they go while the row's own range is
# tested (so that only that range decides)
TIES: dict[str, dict[str, str]] = {
    "torque_authority": {"torque_max": "lo"}, "torque_max": {"torque_authority": "hi"},
    "dt_min": {"dt_max": "hi"}, "dt_max": {"dt_min": "lo"},
}


def test_every_cross_field_rule_is_tied() -> None:
    for law in LAWS.values():
        rows = {p.name for p in core_params(law)}
        for p in core_params(law):
            for other in set(re.findall(r"p->(\w+)", p.extra)) - {p.name}:
                assert other in rows and other in TIES[p.name], (law.name, p.name, other)
                assert p.name in TIES[other], (law.name, other, p.name)


def _vector_with(law: Law, p: Param, value: float) -> list[float]:
    rows = {r.name: r for r in core_params(law)}
    v = core_param_vector(law, D, given(law))
    put = {p.name: value}
    for other, end in TIES.get(p.name, {}).items():
        if other in rows:
            put[other] = getattr(rows[other], end)
    off = 0
    for r in core_params(law):
        if r.name in put:
            v[off:off + r.size] = [put[r.name]] * r.size
        off += r.size
    return v


@pytest.fixture(scope="module", params=[(n, p) for n in NAMES for p in ("f32", "f64")],
                ids=lambda c: f"{c[0]}-{c[1]}")
def law_core(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
             ) -> tuple[Law, CController, type]:
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    name, precision = request.param
    law = get(name)
    out = tmp_path_factory.mktemp(f"{name}_{precision}")
    files = generate_law_files(law, D, given(law))
    for rel in (f"c/{name}_{precision}.c", f"c/{name}_{precision}.h"):
        (out / Path(rel).name).write_text(files[rel])
    lib = compile_shared(out / f"{name}_{precision}.c", out / f"lib{name}_{precision}.so")
    g = core_graphs(law, law.options(D))
    ctrl = CController(lib, precision, name, CoreLayouts.of(g))
    return law, ctrl, np.float32 if precision == "f32" else np.float64


def test_the_core_accepts_each_range_and_refuses_beyond_it(law_core) -> None:
    """For every row of the law's table: lo and hi (rounded to the core's precision) are
    accepted, the next representable value beyond either is refused by that row's code."""
    law, ctrl, real = law_core
    assert ctrl.status_name(ctrl.init(None)).endswith("_OK")
    assert ctrl.params_default() == pytest.approx(core_param_vector(law, D, given(law)),
                                                  rel=1e-7)
    for p in core_params(law):
        lo, hi = real(p.lo), real(p.hi)
        for value in (lo, hi):
            code = ctrl.init(_vector_with(law, p, float(value)))
            assert ctrl.status_name(code).endswith("_OK"), (p.name, float(value))
        for value in (np.nextafter(lo, real(-np.inf)), np.nextafter(hi, real(np.inf))):
            code = ctrl.init(_vector_with(law, p, float(value)))
            assert ctrl.status_name(code).endswith(f"_EPARAM_{p.name.upper()}"), (
                p.name, float(value))


# ----------------------------------------------------------------------------- names


def test_names_are_unique_across_the_laws() -> None:
    """Module, class, C prefix, PX4 prefix and Kconfig symbol of the paper's module and of
    every built-in law's differ; so does every parameter name (<= 16 characters); none is
    one of PX4's own (the snapshot designer.analysis.px4_names checks the paper's against)."""
    names = builtin_module_names()
    assert set(names) == {PAPER_LAW, *NAMES} and set(PX4_PREFIXES) == set(names)
    for attr in ("module", "cls", "c_prefix", "param_prefix", "kconfig"):
        values = [getattr(n, attr) for n in names.values()]
        assert len(set(values)) == len(values), attr
    assert all(PX4_PREFIXES[k] == n.param_prefix for k, n in names.items())
    assert all(len(n.param_prefix) <= 5 for n in names.values())
    params = [p.name for p in px4_params(D)]
    for law in LAWS.values():
        params += [p.name for p in law_px4_params(law, D, given(law))]
    assert len(params) == len(set(params))
    assert max(len(p) for p in params) <= PARAM_NAME_MAX
    px4 = snapshot()
    patterns = [re.compile(re.escape(p).replace(r"\$\{i\}", r"\d+")) for p in px4.params]
    for n in names.values():
        assert n.module not in px4.modules and n.cls not in px4.classes, n
    assert not [p for p in params if any(r.fullmatch(p) for r in patterns)]


def _user(name: str, **kw: Any) -> Law:
    """A user's law: the BSSMC arithmetic under another name."""
    return dataclasses.replace(get("bssmc"), name=name, **kw)


def test_user_law_names() -> None:
    law = _user("my_law")
    n = law_module_names(law, D)
    assert (n.module, n.c_prefix, n.param_prefix) == ("my_law_att_control", "my_law", "MYLAW")
    assert derived_px4_prefix("pd_attitude") == "PDATT" and derived_px4_prefix("x2") == "X2"
    assert law_module_names(_user("my_law", px4_prefix="MINE"), D).param_prefix == "MINE"
    files = render_law_px4(law, D, GIVEN)
    assert "MYLAW_OMEGA_R:" in files["px4/my_law_att_control/module.yaml"]
    # the design's [module] names win where it sets them
    named = dataclasses.replace(D, module=Module(name="mine_ctl", c_prefix="mine",
                                                 param_prefix="MYC"))
    n = law_module_names(law, named)
    assert (n.module, n.c_prefix, n.param_prefix) == ("mine_ctl", "mine", "MYC")


@pytest.mark.parametrize(("law", "design", "message"), [
    (_user("tci"), D, r"law 'tci': its PX4 parameter prefix TCI \(derived from the law's "
     r"name\) is already the built-in law tc's \(module tc_att_control\), so the two modules "
     "could not be built into one PX4 tree"),
    (_user("my_law", px4_prefix="BSM"), D, r"PX4 parameter prefix BSM \(the law's px4_prefix\)"
     r" is already the built-in law bssmc's"),
    (_user("my_law", px4_prefix="CTSM"), D, "built-in law ctsmbaadc's"),
    (get("tc"), dataclasses.replace(D, module=Module(name="bssmc_att_control")),
     "its module name bssmc_att_control is already the built-in law bssmc's"),
    (get("tc"), dataclasses.replace(D, module=Module(param_prefix="BSS")),
     r"PX4 parameter prefix BSS \(module.param_prefix of the design\) .* bssmc_sign's"),
    (get("tc"), dataclasses.replace(D, module=Module(c_prefix="anftsmc")),
     "its C prefix anftsmc is already the built-in law anftsmc's"),
    (_user("my_law", px4_prefix="TOOLONG"), D, r"prefix 'TOOLONG' \(the law's px4_prefix\) "
     "is not 1 to 5 upper-case letters"),
    (_user("my_law", px4_prefix="A_B"), D, "is not 1 to 5"),
    (_user("my_law", title="two\nlines"), D, "title .* must be one line"),
])
def test_names_refused(law: Law, design: Design, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        render_law_px4(law, design, GIVEN)


def test_long_parameter_name_refused() -> None:
    law = _user("my_law", params=tuple(dataclasses.replace(p, px4="SWITCHGAINK") if p.name == "k"
                                       else p for p in get("bssmc").params))
    with pytest.raises(ValueError, match="MYLAW_SWITCHGAINK_R has 19 characters"):
        law_px4_params(law, D, GIVEN)


# ----------------------------------------------------------------------------- what the core offers


def test_parts_only_the_paper_has_are_off(trees: dict[str, dict[str, str]]) -> None:
    paper = "".join(v for k, v in render_px4(D, "main", include_core=False).items())
    for needle in ("control_allocator_status", "EINCONSISTENT", "observer fed",
                   "core's own reference filter", "_output.d_hat"):
        assert needle in paper
    for name in NAMES:
        files, law = trees[name], get(name)
        n = law_module_names(law, D)
        text = files[module_dir(files) + f"{n.cls}.cpp"] + files[module_dir(files) +
                                                               f"{n.cls}.hpp"]
        for needle in ("control_allocator_status", "EINCONSISTENT", "observer fed",
                       "torque_applied", "use_applied", "reference filter", "_output.d_hat"):
            assert needle not in text, (name, needle)
        g = core_graphs(law, law.options(D))
        for block, size, _ in g.outputs.blocks:  # status prints every output block
            if block != "torque_norm":
                assert f"static_cast<double>(_output.{block}[{size - 1}])" in text, block
        # every built-in law reads the reference rate: yaw_sp_move_rate is fed forward, by
        # the module layer (the .cpp passes the field, the layer decides)
        layer = files[module_dir(files) + f"{name}_f32_module.c"]
        assert "input.yaw_sp_move_rate = _vehicle_attitude_setpoint.yaw_sp_move_rate;" in text
        assert "x->rate_ff[2] = yaw_rate;" in layer and "rate_ff" not in text
        f = law_features(law, D)
        assert f.yaw_ff and f.yaw_acc_ff == (name != "px4_cascade")
        assert ("x->acc_ff[2] = m->yaw_acc;" in layer) == f.yaw_acc_ff
        assert ("_module_yaw_setpoint(m, yaw_rate" in layer) == f.yaw_acc_ff
        assert ("m->acc_max = p->torque_max[2] / p->J[2];" in layer) == f.yaw_acc_ff
        assert "torque_applied" not in layer and "use_applied" not in layer


def _pd_step(B: Any, opts: dict[str, Any], x: dict[str, Any], sig: dict[str, Any], h: Any,
             p: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    e = [wrap(B, sig["eta"][i] - sig["eta_d"][i]) for i in range(3)]
    u = [p["J"][i] * (-p["kp"][i] * e[i] - p["kd"][i] * sig["omega"][i]) for i in range(3)]
    tm = p["torque_max"]
    return {}, {"torque": [B.fmin(B.fmax(u[i], -tm[i]), tm[i]) for i in range(3)],
                "torque_cmd": u}


# A user's law that reads no reference rate or acceleration (a PD on the angle error).
PD = Law(
    name="pd_demo", title="PD on the attitude error",
    params=(axes_param("pd_demo", "kp", "angle gain", 1e-3, 1e4, "KP", "Angle gain, {i}",
                       "Gain on the ZYX angle error.", "1/s", 2),
            axes_param("pd_demo", "kd", "rate gain", 1e-3, 1e3, "KD", "Rate gain, {i}",
                       "Gain on the body rate.", None, 2),
            INERTIA, TORQUE_MAX),
    state=Layout(()), outputs=Layout(TORQUE_OUTPUTS), options=lambda d: {},
    init=lambda B, opts, sig: {}, step=_pd_step,
    values=lambda d, g: {"kp": (16.0, 16.0, 9.0), "kd": (8.0, 8.0, 6.0)})


def test_a_law_without_feed_forward_gets_none(tmp_path: Path) -> None:
    files = generate_law_files(PD, D)
    n = law_module_names(PD, D)
    assert n.param_prefix == "PDDEM"
    cpp = files[f"px4/{n.module}/{n.cls}.cpp"]
    assert not law_features(PD, D).yaw_ff
    assert "yaw_sp_move_rate" not in cpp and "ff_mask" not in cpp and "rate_ff" not in cpp
    layer = files[f"px4/{n.module}/{n.c_prefix}_f32_module.c"]
    assert "ff_mask" not in layer and "rate_ff" not in layer and "yaw_sp_move_rate" not in layer
    assert "_vehicle_attitude_setpoint_sub.update(&_vehicle_attitude_setpoint);" in cpp
    _syntax_check(files, n.module, n.cls, f"{n.c_prefix}_f32", "main", tmp_path)


# ----------------------------------------------------------------------------- compile


def _syntax_check(files: dict[str, str], module: str, cls: str, core: str, api: str,
                  tmp: Path) -> None:
    """g++ -fsyntax-only of the module with PX4's warnings as errors against the mocks and
    the real core header; gcc of its core copy under PX4's C flags."""
    for tool in ("g++", "gcc"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} not installed")
    _write(files, tmp)
    mod = tmp / "px4" / module
    inc = tmp / "include"
    inc.mkdir()
    (inc / "px4_parameters.hpp").write_text(_params_hpp(list(_definitions(
        (mod / "module.yaml").read_text()))))
    cmd = ["g++", *CXXFLAGS, f'-DMODULE_NAME="{module}"', f"-I{MOCK}", f"-I{inc}",
           *mock_defines(api), str(mod / f"{cls}.cpp")]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    cmd = ["gcc", "-std=gnu11", *[f for f in CXXFLAGS if f.startswith("-W")],
           "-Wbad-function-cast", "-Wmissing-prototypes", "-Wnested-externs",
           "-Wstrict-prototypes", "-fsyntax-only", f"-I{mod}", str(mod / f"{core}.c")]
    cmd.remove("-Wreorder")
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr


@pytest.mark.parametrize("api", APIS)
@pytest.mark.parametrize("name", NAMES)
def test_module_compiles(name: str, api: str, tmp_path: Path) -> None:
    law = get(name)
    n = law_module_names(law, D)
    files = generate_law_files(law, D, given(law), px4_api=api)
    _syntax_check(files, n.module, n.cls, f"{n.c_prefix}_f32", api, tmp_path)


def _all_modules(layout: str) -> dict[str, str]:
    """The paper's module and every law's, as one tree's px4/ files."""
    files = dict(render_px4(D, "main", external=layout == "external"))
    for law in LAWS.values():
        files.update({k: v for k, v in generate_law_files(
            law, D, given(law), px4_layout=layout).items() if k.startswith("px4/")})
    return files


@pytest.mark.parametrize("layout", ["external", "in-tree"])
def test_every_module_builds_into_one_px4_tree(layout: str, tmp_path: Path) -> None:
    """The seven modules configure and build together in the mock PX4 tree (PX4's warnings
    as errors), one px4::params enum holding all their parameters; no global symbol is
    defined by two of them."""
    for tool in ("cmake", "gcc", "g++", "nm"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} not installed")
    files = _all_modules(layout)
    out = tmp_path / "out"
    _write(files, out)
    modules = sorted({k.split("/")[1] for k in files if k.endswith("/CMakeLists.txt")})
    assert len(modules) == 1 + len(LAWS)
    names: list[str] = []
    for m in modules:
        names += list(_definitions(files[f"px4/{m}/module.yaml"]))
    assert len(names) == len(set(names))
    inc = tmp_path / "include"
    inc.mkdir()
    (inc / "px4_parameters.hpp").write_text(_params_hpp(names))
    args = [f"-DPX4_MOCK_INCLUDE_DIRS={MOCK};{inc}", "-DPX4_MOCK_DEFINITIONS="]
    if layout == "external":
        source = CMAKE_MOCK
        ext = tmp_path / "px4-external" / "src"
        for m in modules:
            shutil.copytree(out / "px4" / m, ext / "modules" / m)
        (ext / "CMakeLists.txt").write_text(
            "set(config_module_list_external\n" + "".join(f"\tmodules/{m}\n" for m in modules)
            + "\tPARENT_SCOPE\n\t)\n")
        args.append(f"-DEXTERNAL_MODULES_LOCATION={ext.parent}")
    else:
        source = tmp_path / "PX4-Autopilot"
        shutil.copytree(CMAKE_MOCK, source)
        for m in modules:
            shutil.copytree(out / "px4" / m, source / "src" / "modules" / m)
        board = tmp_path / "default.px4board"
        board.write_text('CONFIG_BOARD_TOOLCHAIN="mock"\n' + "".join(
            files[f"px4/{m}.px4board"] for m in modules))
        args.append(f"-DPX4_MOCK_BOARD={board}")
    build = tmp_path / "build"
    res = subprocess.run(["cmake", "-S", str(source), "-B", str(build), *args],
                         capture_output=True, text=True, check=False, env=C_LOCALE)
    assert res.returncode == 0, res.stdout + res.stderr
    targets = [a for m in modules for a in ("--target", f"modules__{m}")]
    res = subprocess.run(["cmake", "--build", str(build), "-j", "4", *targets],
                         capture_output=True, text=True, check=False, env=C_LOCALE)
    assert res.returncode == 0, res.stdout + res.stderr
    libs = sorted(build.rglob("libmodules__*.a"))
    assert len(libs) == len(modules)
    defined: dict[str, list[str]] = {}
    for lib in libs:
        nm = subprocess.run(["nm", "-g", "--defined-only", str(lib)], capture_output=True,
                            text=True, check=True).stdout
        for line in nm.splitlines():
            parts = line.split()
            if len(parts) == 3 and parts[1] in "TDBRC":  # strong definitions (not W/V/u)
                defined.setdefault(parts[2], []).append(lib.name)
    twice = {s: libs for s, libs in defined.items() if len(libs) > 1}
    assert not twice, twice
    assert sum(s.endswith("_f32_step") for s in defined) == len(modules)


# ----------------------------------------------------------------------------- behaviour


def _run_harness(law: Law, tmp: Path) -> dict[str, str]:
    """tests/px4_mock/harness.cpp against the law's module, its core and the mock runtime."""
    for tool in ("g++", "gcc"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} not installed")
    n = law_module_names(law, D)
    files = generate_law_files(law, D, given(law))
    base = f"px4/{n.module}/"
    for rel, text in files.items():
        if rel.startswith(base):
            (tmp / rel[len(base):]).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel[len(base):]).write_text(text)
    defs = _definitions(files[base + "module.yaml"])
    (tmp / "px4_parameters.hpp").write_text(
        _params_hpp(list(defs), [float(d["default"]) for d in defs.values()]))
    pp = n.param_prefix
    flags = [f"-I{MOCK}", f"-I{tmp}", f'-DMODULE_NAME="{n.module}"',
             f"-DPX4_MOCK_MAIN={n.module}_main", f"-DPX4_MOCK_P_K1_R={pp}_TQ_MAX_R",
             f"-DPX4_MOCK_P_EN={pp}_EN", f"-DPX4_MOCK_P_STALE={pp}_STALE_TMO",
             f"-DPX4_MOCK_P_DT_MIN={pp}_DT_MIN", f"-DPX4_MOCK_P_DT_MAX={pp}_DT_MAX"]
    sources = [tmp / f"{n.c_prefix}_f32.c", tmp / f"{n.c_prefix}_f32_module.c",
               tmp / f"{n.cls}.cpp", MOCK / "px4_mock_runtime.cpp",
               MOCK / "harness.cpp"]

    def build(extra: list[str]) -> subprocess.CompletedProcess[str]:
        objs = []
        for i, src in enumerate(sources):
            obj = tmp / f"o{i}.o"
            cc = ["gcc", "-std=gnu11"] if src.suffix == ".c" else ["g++", "-std=c++17"]
            res = subprocess.run([*cc, "-O1", "-g", *extra, *flags, "-c", str(src), "-o",
                                  str(obj)], capture_output=True, text=True, check=False)
            if res.returncode != 0:
                return res
            objs.append(str(obj))
        return subprocess.run(["g++", *extra, *objs, "-lm", "-o", str(tmp / "harness")],
                              capture_output=True, text=True, check=False)

    if build(["-fsanitize=address,undefined", "-fno-sanitize-recover=all"]).returncode != 0:
        res = build([])  # no sanitizer runtime: a plain build
        assert res.returncode == 0, res.stderr
    run = subprocess.run([str(tmp / "harness")], capture_output=True, text=True, check=False,
                         timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    out = {"_log": run.stdout}
    for line in run.stdout.splitlines():
        key, _, rest = line.partition(" ")
        if key.isupper() and key not in ("INFO", "WARN", "ERROR", "PERF"):
            out[key] = rest
    return out


def _check_yaw_feed_forward(law: Law, y: dict[str, float]) -> None:
    """harness.cpp's yaw_ff section: a level setpoint whose yaw moves at 0.02 rad/s, then a
    ramp of 2 rad/s^2, then a steady rate.  The rate is fed forward (yaw torque on a level,
    unmoving vehicle); where the module feeds the slope forward too, the model-based laws'
    u = J (... + eta_d'') drops by J_zz 2 rad/s^2 in one sample when it ends (the stale
    timeout, 40 samples) -- unless the yaw torque is saturated, where nothing can show."""
    auth = torque_authority(D.vehicle)[2]
    acc, limit = D.vehicle.inertia[2] * 2.0 / auth, D.vehicle.torque_max[2] / auth
    assert y["y0"] != 0.0  # the rate fed forward
    if not law_features(law, D).yaw_acc_ff:  # PX4's cascade: a rate only, no step of J acc
        assert y["drop"] > -0.05 * acc
    elif max(abs(y[f"y{i}"]) for i in range(5)) >= limit * (1 - 1e-6):
        assert all(y[f"y{i}"] == pytest.approx(limit, rel=1e-6) for i in range(5))
    else:
        assert y["drop"] == pytest.approx(-acc, rel=1e-3) and 38 <= y["drop_at"] <= 41


@pytest.mark.parametrize("name", NAMES)
def test_module_behaviour(name: str, tmp_path: Path) -> None:
    """The mock PX4 scenario: refusals, publication (a roll setpoint gives roll torque only),
    held and stale inputs, the non-finite gyro decoded by the core's status name, landed,
    the dt gap, the gyro watchdog, parameter bounds and a core rejection, disable, disarm,
    stop; perf counters named by the module."""
    law = get(name)
    n = law_module_names(law, D)
    core = f"{n.c_prefix}_f32".upper()
    out = _run_harness(law, tmp_path)
    log = out["_log"]
    for key in ("START_RATE_CONTROL", "START_TORQUE", "START_ATT_CONTROL", "START_BAD_FLAG"):
        assert _fields(out[key])["rc"] == [-1.0], key
    assert _fields(out["START_ALLOW_ATT"])["rc"] == [0.0]
    assert _fields(out["START"])["rc"] == [0.0]
    # advertised at start (a second generated module is refused before this one arms), gone
    # after stop
    assert out["TORQUE_ADVERTISED_AT_START"] == "1" and out["TORQUE_ADVERTISED_AFTER_STOP"] == "0"
    assert "allocator geometry: CA_ROTOR* match the design's X quad" in _section(log, "scenario")
    assert _fields(out["DISARMED_START"])["pubs"] == [0.0]
    active = _fields(out["ACTIVE"])
    assert active["pubs"] == [400.0] and out["THRUST_PUBS"] == "400"
    assert active["thrust"] == [0.0, 0.0, -0.6]
    tx, ty, tz = active["torque"]
    assert 0.0 < tx <= 1.0 and ty == 0.0 and tz == 0.0
    assert _fields(out["STALE"])["torque"][0] > 0.0
    assert _fields(out["STALE_ATTITUDE"])["torque"] == [0.0, 0.0, 0.0]
    assert _fields(out["RESUMED"])["torque"][0] > 0.0
    nonfinite = _fields(out["NONFINITE"])
    assert nonfinite["pubs"] == [1.0] and nonfinite["torque"] == [0.0, 0.0, 0.0]
    assert f"WARN failsafe: step error ({core}_ENONFINITE)" in log
    assert _fields(out["AFTER_NONFINITE"])["torque"][0] > 0.0
    assert _fields(out["LANDED"])["torque"] == [0.0, 0.0, 0.0]
    assert _fields(out["MAYBE_LANDED"])["torque"][0] > 0.0
    assert _fields(out["DT_GAP"])["pubs"] == [1.0] and "outside it 1 times" in log
    _check_yaw_feed_forward(law, {k: v[0] for k, v in _fields(out["YAW_FF"]).items()})
    timeout = _fields(out["GYRO_TIMEOUT"])
    assert out["WATCHDOG_LATE"] == "ran=1" and timeout["torque"] == [0.0, 0.0, 0.0]
    params = _section(log, "parameters")
    assert f"ERROR {n.param_prefix}_TQ_MAX_R = -1 is below its minimum 0.0001" in params
    assert f"ERROR {n.param_prefix}_STALE_TMO = 20 is above its maximum 10" in params
    assert f"parameters rejected by {n.c_prefix}_f32_set_params: {core}_EPARAM_DT_MAX" in params
    assert _fields(out["CORE_REJECTED"])["torque"][0] > 0.0
    assert f"step errors 1 (last {core}_ENONFINITE)" in params
    for key in ("DISABLED", "DISARMED"):
        f = _fields(out[key])
        assert f["pubs"] == [1.0] and f["torque"] == [0.0, 0.0, 0.0], key
    status = _section(log, "disarmed_status")
    for line in (params + status).splitlines():  # PX4 cuts log lines at about 120 characters
        if line.startswith(("INFO ", "WARN ", "ERROR ")):
            assert len(line) <= 120, line
    zero = "[ 0.0000  0.0000  0.0000]"
    assert f"INFO torque [N m]: {zero}, torque_cmd [N m]: {zero}" in status
    for counter in ("cycle", "interval", "failsafe"):
        assert f"PERF {n.module}: {counter} " in log
    assert _fields(out["STOPPED"])["rc"] == [-1.0]
