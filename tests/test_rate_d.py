"""The D term (controller.rate_d, rate_d_cutoff): its keys are validated at load, its
discretisation is a low-passed derivative, the Small-signal row sees its phase lead, and
`designer tune --rate-d` searches it.  (The C step against the reference with a D term is in
test_law_reference.py.)"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest

import designer.tune as tune
from designer.analysis.linear_zone import gyro_loop, loop_margin, phase_margin, small_signal
from designer.design import (
    AXES,
    DesignError,
    default_design,
    design_from_dict,
    design_to_toml,
)
from designer.law import alpha_filter, rate_d_terms, rate_derivative
from designer.tune import TuneError, TuneSpec

D = default_design()


def _with(**controller) -> object:
    return replace(D, controller=replace(D.controller, **controller))


def test_defaults_are_the_paper_law_and_old_files_still_load() -> None:
    assert D.controller.rate_d == (0.0, 0.0, 0.0) and D.controller.rate_d_cutoff == 30.0
    data = tomllib.loads(design_to_toml(D))
    assert data["controller"]["rate_d"] == [0.0, 0.0, 0.0]
    del data["controller"]["rate_d"], data["controller"]["rate_d_cutoff"]
    assert design_from_dict(data, "old.toml").controller == D.controller


@pytest.mark.parametrize("key, value, words", [
    ("rate_d", "[0.5, -0.1, 0.0]", ">= 0 (0: no D term)"),
    ("rate_d", "[0.5, 0.5]", "controller.rate_d"),
    ("rate_d_cutoff", "0.0", "controller.rate_d_cutoff"),
    ("rate_d_cutoff", "-30.0", "controller.rate_d_cutoff"),
    ("rate_d_cutoff", "300.0", "<= loop.rate_hz / 2"),
])
def test_bad_values_are_refused_naming_the_key(key: str, value: str, words: str) -> None:
    data = tomllib.loads(design_to_toml(D))
    data["controller"]["rate_d"] = [0.5, 0.0, 0.0]  # the D term on: its cut-off is used
    data["controller"][key] = tomllib.loads(f"v = {value}")["v"]
    with pytest.raises(DesignError) as e:
        design_from_dict(data, "x.toml")
    assert f"controller.{key}" in str(e.value) and words in str(e.value)


def test_the_cut_off_s_nyquist_rule_applies_only_while_the_d_term_is_on() -> None:
    """A 50 Hz loop with no D term loads whatever rate_d_cutoff says (it is not used)."""
    data = tomllib.loads(design_to_toml(D))
    data["loop"].update(rate_hz=50.0, dt_max=0.05)
    assert design_from_dict(data, "x.toml").controller.rate_d_cutoff == 30.0  # > 25 Hz
    data["controller"]["rate_d"] = [0.5, 0.0, 0.0]
    with pytest.raises(DesignError, match=r"rate_d_cutoff = 30\.0: must be <= loop\.rate_hz / 2"):
        design_from_dict(data, "x.toml")


def test_discrete_derivative_of_a_ramp_converges_to_its_slope() -> None:
    """The property the D term relies on: r'_f = (r - r_f) / (h + tau_d) with r_f the
    backward-Euler low-pass of r is the derivative through 1 / (1 + tau_d s), exact in the
    steady state of a ramp, with the low-pass's time constant."""
    h, tau_d, slope = 0.004, rate_d_terms(_with(rate_d=(1.0, 1.0, 1.0)))[0][1], 3.0
    assert tau_d == pytest.approx(1.0 / (2.0 * math.pi * 30.0))
    r_f, out = 0.0, []
    for k in range(400):
        r = slope * k * h
        out.append(rate_derivative(r, r_f, h, tau_d))
        r_f = alpha_filter(r_f, r, h, tau_d)
    assert out[-1] == pytest.approx(slope, rel=1e-12)
    # backward-Euler first-order step response of the derivative: 1 - (tau_d / (h + tau_d))^k
    q = tau_d / (h + tau_d)
    assert np.allclose(np.array(out) / slope, 1.0 - q ** np.arange(400), rtol=0, atol=1e-12)


def test_gyro_loop_without_d_is_the_bisected_phase_margin_and_lead_raises_it() -> None:
    """gyro_loop with rate_d = 0 is the loop phase_margin bisects; the D term adds phase."""
    from designer.analysis.linear_zone import GYRO_CUTOFF_HZ
    from designer.law import output_time_constants
    d = _with(linear_zone=(0.02, 0.2))
    d = replace(d, vehicle=replace(d.vehicle, motor_time_constant=0.05))
    w = np.logspace(-1, 3, 40001)
    kp, kd = 60.0, 12.0
    lags = (0.05, output_time_constants(d)[0], 1.0 / (2.0 * math.pi * GYRO_CUTOFF_HZ))
    wc0, pm0 = phase_margin(kp, kd, lags, 1.5 * d.dt)
    wc, pm = loop_margin(gyro_loop(d, 0, kp, kd, w), w)
    assert wc == pytest.approx(wc0, rel=1e-3) and pm == pytest.approx(pm0, abs=0.05)
    led = _with(linear_zone=(0.02, 0.2), rate_d=(0.5, 0.0, 0.0))
    led = replace(led, vehicle=replace(led.vehicle, motor_time_constant=0.05))
    _, pm_d = loop_margin(gyro_loop(led, 0, kp, kd, w), w)
    assert pm_d > pm0 + 5.0


def test_small_signal_row_sees_the_lead_on_its_axis_only() -> None:
    base = replace(_with(linear_zone=(0.02, 0.2)),
                   vehicle=replace(D.vehicle, motor_time_constant=0.05))
    led = replace(base, controller=replace(base.controller, rate_d=(0.5, 0.0, 0.0)))
    r0, r1 = small_signal(base), small_signal(led)
    assert r1[1] == r0[1] and r1[2] == r0[2]
    assert r1[0]["pm"] > r0[0]["pm"] + 5.0
    # ideal plant: (1 + k_dd) p^2 + kd p + kp, the closed-loop pole moves to that polynomial's
    roots = np.roots([1.5, r0[0]["kd"], r0[0]["kp"]])
    assert r1[0]["pole"] == pytest.approx(-roots.real.max())


def test_tune_rate_d_axes_space_start_and_apply() -> None:
    s = replace(_with(rate_d=(0.0, 0.0, 0.4)), source="start.toml")
    assert not any(k.startswith("rated_") for k in tune.search_space(s, TuneSpec()))
    spec = TuneSpec(rate_d_axes=("roll", "yaw"))
    space = tune.search_space(s, spec)
    assert space["rated_roll"] == tune.RATE_D_RANGE and "rated_pitch" not in space
    p = tune.start_params(s, space)
    assert p["rated_roll"] == tune.RATE_D_RANGE[0] and p["rated_yaw"] == 0.4
    d = tune.apply_params(s, p | {"rated_roll": 0.3, "rated_yaw": 0.9})
    assert d.controller.rate_d == (0.3, 0.0, 0.9)
    wide = tune.search_space(s, replace(spec, rate_d_axes=AXES, rate_d_range=(0.1, 2.0)))
    assert all(wide[f"rated_{a}"] == (0.1, 2.0) for a in AXES)
    for bad, match in (({"rate_d_axes": ("up",)}, "--rate-d"),
                       ({"rate_d_axes": ("yaw", "yaw")}, "--rate-d"),
                       ({"rate_d_range": (1.0, 0.5)}, "rated_roll")):
        with pytest.raises(TuneError, match=match):
            tune.search_space(s, replace(spec, **bad))
