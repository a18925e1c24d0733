"""The design's vehicle in PX4's SIH (designer.codegen.sih): its parameters, the allocator
geometry the module checks at start, the two files `designer generate` writes, the clamps and
the refusals."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from conftest import with_section

from designer.codegen import generate_files, generate_law_files
from designer.codegen.px4 import _rotor_shape, law_module_names
from designer.codegen.sih import (
    HOVER_RANGE,
    RATE_RANGE,
    SihError,
    airframe_lines,
    params_file,
    render_sih,
    sih_vehicle,
)
from designer.design import default_design
from designer.geometry import G, effectiveness, quad_x
from designer.laws import LAWS

D = default_design()
BASE = "px4/ctsm_att_control/sih"


def _sih_torque(p, u: np.ndarray) -> np.ndarray:
    """SIH's quadrotor (Sih::generate_force_and_torques, SIH_VEHICLE_TYPE 0, PX4 main
    02e73e3b), transcribed: body torque and thrust along -z for motor commands u (4,)."""
    t, q, lr, lp = (p.value(n) for n in ("SIH_T_MAX", "SIH_Q_MAX", "SIH_L_ROLL", "SIH_L_PITCH"))
    return np.array([
        lr * t * (-u[0] + u[1] + u[2] - u[3]),
        lp * t * (+u[0] - u[1] + u[2] - u[3]),
        q * (+u[0] + u[1] - u[2] - u[3]),
        t * u.sum(),
    ])


def test_the_papers_vehicle():
    v = sih_vehicle(D)
    assert v.clamped == ()
    assert v.value("SIH_MASS") == 1.636
    assert (v.value("SIH_IXX"), v.value("SIH_IYY"), v.value("SIH_IZZ")) == (0.0232, 0.0249,
                                                                             0.0342)
    assert v.value("SIH_IXY") == v.value("SIH_IXZ") == v.value("SIH_IYZ") == 0.0
    assert v.value("SIH_T_MAX") == 8.0
    assert v.value("SIH_Q_MAX") == pytest.approx(0.128, abs=1e-12)  # 0.016 * 8
    assert v.value("SIH_L_ROLL") == v.value("SIH_L_PITCH") == pytest.approx(0.1591, abs=5e-5)
    assert v.value("SIH_L_ROLL") == pytest.approx(0.225 * math.sin(math.pi / 4), rel=1e-15)
    assert v.value("SIH_T_TAU") == 0.02
    assert v.value("SIH_KDW") == 0.0
    assert v.value("MPC_THR_HOVER") == pytest.approx(0.50, abs=0.005)
    assert v.value("MPC_THR_HOVER") == pytest.approx(1.636 * G / 32.0, rel=1e-15)
    assert v.value("IMU_INTEG_RATE") == v.value("IMU_GYRO_RATEMAX") == 400
    assert v.value("CA_ROTOR_COUNT") == 4
    texts = {p.name: p.text() for p in v.params}
    assert texts["SIH_L_ROLL"] == "0.15909903" and texts["SIH_Q_MAX"] == "0.128"
    assert texts["IMU_INTEG_RATE"] == "400" and texts["SIH_MASS"] == "1.636"
    assert all(len(p.name) <= 16 for p in v.params)  # PX4's parameter name limit


def test_sih_makes_the_torques_the_design_assumes():
    """SIH's force and torque equations with the derived parameters equal the design's rotor
    effectiveness (designer.geometry) for any motor command, in PX4's rotor order."""
    design = with_section(D, "vehicle", arm_length=0.31, max_motor_thrust=11.0,
                          yaw_moment_coefficient=0.021)
    for d in (D, design):
        v = sih_vehicle(d)
        eff = effectiveness(quad_x(d.vehicle))
        for u in np.random.default_rng(1).uniform(0.0, 1.0, (20, 4)):
            np.testing.assert_allclose(_sih_torque(v, u), eff @ u, rtol=1e-12, atol=1e-12)


def test_allocator_geometry_is_the_one_the_module_checks():
    """CA_ROTORn_PX/PY/KM/CT are the design's X quad, and normalised as the module's start
    check does (mean arm component, mean |KM|, mean CT) they are its expected values."""
    for d in (D, with_section(D, "vehicle", arm_length=0.4, yaw_moment_coefficient=0.03)):
        v = sih_vehicle(d)
        rotors = quad_x(d.vehicle)
        for i, r in enumerate(rotors):
            assert (v.value(f"CA_ROTOR{i}_PX"), v.value(f"CA_ROTOR{i}_PY")) == (r.px, r.py)
            assert v.value(f"CA_ROTOR{i}_KM") == r.km and v.value(f"CA_ROTOR{i}_CT") == r.ct
        px = np.array([v.value(f"CA_ROTOR{i}_PX") for i in range(4)])
        py = np.array([v.value(f"CA_ROTOR{i}_PY") for i in range(4)])
        km = np.array([v.value(f"CA_ROTOR{i}_KM") for i in range(4)])
        ct = np.array([v.value(f"CA_ROTOR{i}_CT") for i in range(4)])
        arm = (np.abs(px).sum() + np.abs(py).sum()) / 8
        for i, want in enumerate(_rotor_shape(d)):
            got = (px[i] / arm, py[i] / arm, km[i] / np.abs(km).mean(), ct[i] / ct.mean())
            expected = [float(want[k].rstrip("f")) for k in ("px", "py", "km", "ct")]
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)


def test_another_vehicle():
    d = with_section(D, "vehicle", mass=2.2, arm_length=0.3, inertia=(0.04, 0.05, 0.08),
                     max_motor_thrust=12.0, yaw_moment_coefficient=0.02,
                     motor_time_constant=0.035)
    d = with_section(d, "loop", rate_hz=250.0)
    v = sih_vehicle(d)
    assert v.clamped == ()
    assert v.value("SIH_MASS") == 2.2
    assert (v.value("SIH_IXX"), v.value("SIH_IYY"), v.value("SIH_IZZ")) == (0.04, 0.05, 0.08)
    assert v.value("SIH_T_MAX") == 12.0 and v.value("SIH_Q_MAX") == pytest.approx(0.24)
    assert v.value("SIH_L_ROLL") == pytest.approx(0.2121320, abs=1e-7)
    assert v.value("SIH_T_TAU") == 0.035
    assert v.value("MPC_THR_HOVER") == pytest.approx(2.2 * 9.80665 / 48.0)
    assert v.value("IMU_INTEG_RATE") == v.value("IMU_GYRO_RATEMAX") == 250
    assert v.value("CA_ROTOR2_PY") == pytest.approx(-0.2121320, abs=1e-7)
    assert v.value("CA_ROTOR2_KM") == -0.02 and v.value("CA_ROTOR0_CT") == 12.0


@pytest.mark.parametrize(("section", "changes", "key"), [
    ("vehicle", {"mass": 0.0}, "vehicle.mass = 0"),
    ("vehicle", {"inertia": (0.02, -0.01, 0.03)}, "vehicle.inertia[1] = -0.01"),
    ("vehicle", {"max_motor_thrust": 0.0}, "vehicle.max_motor_thrust = 0"),
    ("vehicle", {"yaw_moment_coefficient": -0.016}, "vehicle.yaw_moment_coefficient = -0.016"),
    ("vehicle", {"arm_length": 0.0}, "vehicle.arm_length = 0"),
])
def test_refused_naming_the_design_key(section, changes, key):
    d = with_section(D, section, **changes)
    with pytest.raises(SihError, match=re.escape(key) + ".*must be > 0 for PX4's SIH"):
        sih_vehicle(d)


def test_a_vehicle_that_cannot_hover_is_refused_by_generate():
    d = with_section(D, "vehicle", mass=3.5)  # 3.5 g / 32 = 1.07
    with pytest.raises(ValueError, match=r"vehicle\.mass = 3\.5 kg and "
                       r"vehicle\.max_motor_thrust = 8 N: m g / \(4 T_max\) = 1\.073 > 1"):
        generate_files(d)


@pytest.mark.parametrize(("changes", "name", "value", "said"), [
    ({"loop": {"rate_hz": 2000.0}}, "IMU_INTEG_RATE", RATE_RANGE[1], "loop.rate_hz = 2000 Hz"),
    ({"loop": {"rate_hz": 100.0}}, "IMU_GYRO_RATEMAX", RATE_RANGE[0], "loop.rate_hz = 100 Hz"),
    ({"loop": {"rate_hz": 300.0}}, "IMU_INTEG_RATE", 300, "3333 us, i.e. 300.030 Hz"),
    ({"vehicle": {"motor_time_constant": 0.001}}, "SIH_T_TAU", 0.0025,
     "vehicle.motor_time_constant = 0.001 s is shorter than SIH's step"),
    ({"vehicle": {"mass": 0.1}}, "MPC_THR_HOVER", HOVER_RANGE[0], "outside MPC_THR_HOVER's"),
    ({"vehicle": {"mass": 2.9}}, "MPC_THR_HOVER", HOVER_RANGE[1], "outside MPC_THR_HOVER's"),
    ({"vehicle": {"max_motor_thrust": 150.0}}, "CA_ROTOR1_CT", 100.0, "CA_ROTORn_CT's max"),
])
def test_clamped_and_said_in_both_files(changes, name, value, said):
    d = D
    for section, fields in changes.items():
        d = with_section(d, section, **fields)
    v = sih_vehicle(d)
    assert v.value(name) == pytest.approx(value)
    assert any(said in c for c in v.clamped), v.clamped
    for text in render_sih(d).values():
        comments = " ".join(ln[2:] for ln in text.splitlines() if ln.startswith("# "))
        assert "CLAMPED: " in comments and said in comments


def _params_rows(text: str) -> dict[str, tuple[str, str]]:
    rows = {}
    for line in text.splitlines():
        if line.startswith("#"):
            continue
        sys_id, comp, name, value, kind = line.split("\t")  # exactly QGC's five columns
        assert (sys_id, comp) == ("1", "1") and kind in ("9", "6")
        rows[name] = (value, kind)
    return rows


def _airframe_rows(text: str) -> dict[str, str]:
    rows = {}
    for line in text.splitlines():
        if line.startswith("#"):
            continue
        m = re.fullmatch(r"param set ([A-Z0-9_]+) +(-?[0-9.]+) +# .+", line)
        assert m, line
        rows[m.group(1)] = m.group(2)
    return rows


def test_the_files_generate_writes():
    files = generate_files(D)
    params, airframe = files[f"{BASE}/ctsm_att_control.params"], files[f"{BASE}/airframe"]
    assert params == params_file(D, "ctsm_att_control")
    assert airframe == airframe_lines(D, "ctsm_att_control")
    for text in (params, airframe):
        assert text.startswith("# generated by designer ") and D.digest() in text
        assert text.isascii() and text.endswith("\n")
        assert all(len(ln) <= 100 for ln in text.splitlines() if ln.startswith("#"))
    # PX4's ROMFS pruner rejects a tab after a word in a ROMFS file: the airframe has none
    assert "\t" not in airframe
    p, a = _params_rows(params), _airframe_rows(airframe)
    v = sih_vehicle(D)
    assert list(p) == list(a) == [x.name for x in v.params]
    for x in v.params:
        assert p[x.name] == (x.text(), "9" if x.kind == "float" else "6") and a[x.name] == x.text()
        assert float(x.text()) == pytest.approx(x.value, rel=1e-7)  # float32 round trip
    assert "MPC_THR_HOVER\t0.501365\t9" in params
    assert re.search(r"^param set SIH_L_ROLL +0\.15909903 ", airframe, re.M)


def test_every_law_module_gets_its_vehicle():
    law = LAWS["bssmc"]
    module = law_module_names(law, D).module
    files = generate_law_files(law, D, {"omega": (10.0, 10.0, 5.0)})
    base = f"px4/{module}/sih"
    assert set(k for k in files if k.startswith(base)) == {f"{base}/{module}.params",
                                                           f"{base}/airframe"}
    assert files[f"{base}/{module}.params"] == render_sih(D, law)[f"{base}/{module}.params"]
    assert _params_rows(files[f"{base}/{module}.params"]) == _params_rows(
        generate_files(D)[f"{BASE}/ctsm_att_control.params"])  # the same vehicle


def test_deterministic():
    assert render_sih(D) == render_sih(default_design())
