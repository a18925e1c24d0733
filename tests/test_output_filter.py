"""The output low-pass (controller.torque_cutoff), the observer's motor model
(observer.torque_input = "motors") and the small-signal loop they enter.

Properties relied on (docs/derivation.md, "Output low-pass"): the generated step applies PX4's
AlphaFilter u_f+ = u_f + h/(h + tau_f) (u_sat - u_f), tau_f = 1/(2 pi f_c), to the saturated
demand on the axes with a cut-off and the saturated demand itself on the others; a cut-off of 0
is the paper's law bit for bit; the state starts (and is re-initialised) at zero; the design
rejects negative and super-Nyquist cut-offs naming the key; and the Small-signal check's phase
margin is that of the stated loop transfer function, so the filter's lag lowers it.  With the
motor model the observer no longer learns the motor lag as a disturbance, which removes the
hover limit cycle the finite-time observer otherwise holds against 50 ms motors at soft gains.
"""

from __future__ import annotations

import cmath
import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from designer import law
from designer.analysis.linear_zone import phase_margin, small_signal
from designer.attitude import quaternion_from_euler
from designer.build import CController
from designer.design import DesignError, default_design, design_from_dict, design_to_toml
from designer.sim.cstep import library

D = default_design()
CUT = (0.0, 10.0, 2.0)


def _cut(d=D, cut=CUT):
    return replace(d, controller=replace(d.controller, torque_cutoff=cut))


def _fly(design, steps: int = 200) -> list[dict[str, np.ndarray]]:
    """The compiled f64 step on a yaw/roll set-point step, the vehicle held still."""
    c = CController(library(design, "f64"), "f64")
    assert c.init() == 0
    q = quaternion_from_euler(np.zeros(3))
    q_sp = quaternion_from_euler(np.radians([10.0, -5.0, 30.0]))
    return [c.step(q, np.zeros(3), q_sp, design.dt) for _ in range(steps)]


def test_the_step_applies_the_alpha_filter_to_the_saturated_demand():
    d = _cut()
    outs = _fly(d)
    tmax = np.array(d.vehicle.torque_max)
    tau = np.array(law.output_time_constants(d))
    a = d.dt / (d.dt + tau)
    prev = np.zeros(3)  # the state starts at zero
    worst = 0.0
    for o in outs:
        sat = np.clip(o["torque_cmd"], -tmax, tmax)
        want = np.where(tau > 0, prev + a * (sat - prev), sat)
        worst = max(worst, float(np.max(np.abs(o["torque"] - want))))
        prev = o["torque"]
    assert worst < 1e-12
    # the yaw output really lags: after 0.1 s it is still well short of the demand
    k = int(0.1 * d.loop.rate_hz)
    yaw = [o["torque"][2] for o in outs[:k]]
    cmd = [np.clip(o["torque_cmd"][2], -tmax[2], tmax[2]) for o in outs[:k]]
    assert abs(yaw[-1]) < 0.8 * max(abs(x) for x in cmd)


def test_cutoff_zero_is_the_paper_law_bit_for_bit():
    a, b = _fly(D), _fly(_cut(D, (0.0, 0.0, 0.0)))
    assert all(np.array_equal(x["torque"], y["torque"]) for x, y in zip(a, b, strict=True))
    # and a cut-off changes it
    c = _fly(_cut())
    assert not np.array_equal(a[50]["torque"], c[50]["torque"])


def test_landed_resets_the_filter_state():
    d = _cut()
    c = CController(library(d, "f64"), "f64")
    assert c.init() == 0
    q = quaternion_from_euler(np.zeros(3))
    q_sp = quaternion_from_euler(np.radians([0.0, 0.0, 30.0]))
    for _ in range(100):
        c.step(q, np.zeros(3), q_sp, d.dt)
    o = c.step(q, np.zeros(3), q_sp, d.dt, landed=True)
    assert np.all(o["torque"] == 0.0)
    x = np.array(c.ctx.x[:])
    off = law.STATE.offset("torque_f")
    assert np.all(x[off:off + 3] == 0.0)


@pytest.mark.parametrize("key, value, words", [
    ("controller.torque_cutoff", "[0.0, 0.0, -1.0]", ">= 0 (0: no output low-pass)"),
    ("controller.torque_cutoff", "[0.0, 0.0, 300.0]", "<= loop.rate_hz / 2"),
    ("observer.torque_input", '"motor"', 'one of "applied", "motors"'),
])
def test_bad_values_are_refused_naming_the_key(key, value, words):
    section, name = key.split(".")
    data = tomllib.loads(design_to_toml(D))
    data[section][name] = tomllib.loads(f"v = {value}")["v"]
    with pytest.raises(DesignError) as e:
        design_from_dict(data, "x.toml")
    assert key in str(e.value) and words in str(e.value)


def test_phase_margin_is_that_of_the_loop_transfer_function():
    # kp = 0, no lag: the rate loop crosses at kd with 90 deg
    wc, pm = phase_margin(0.0, 20.0, (), 0.0)
    assert wc == pytest.approx(20.0, rel=1e-9) and pm == pytest.approx(90.0, abs=1e-9)
    kp, kd, lags, delay = 60.0, 15.0, (0.05, 0.01, 0.004), 0.006
    wc, pm = phase_margin(kp, kd, lags, delay)
    s = 1j * wc
    L = (kp + kd * s) / s**2 * cmath.exp(-s * delay)
    for t in lags:
        L /= 1.0 + s * t
    assert abs(L) == pytest.approx(1.0, rel=1e-9)
    diff = (pm - math.degrees(cmath.phase(L)) - 180.0) % 360.0  # equal modulo a turn
    assert min(diff, 360.0 - diff) < 1e-6


def test_the_filter_lag_enters_the_small_signal_margin():
    zone = replace(D, controller=replace(D.controller, linear_zone=(0.02, 0.2)))
    without, with_ = small_signal(zone), small_signal(_cut(zone))
    assert with_[0]["pm"] == without[0]["pm"]  # roll has no cut-off
    assert with_[2]["pm"] < without[2]["pm"] - 10.0  # 2 Hz on yaw costs phase


def _soft_sih(torque_input: str):
    """The SIH vehicle with 50 ms motors, a linear zone and gains for a 42 deg margin."""
    from test_sim_sih import sih_design
    d = sih_design()
    return replace(
        d,
        vehicle=replace(d.vehicle, motor_time_constant=0.05, torque_max=(1.96, 1.96, 0.196)),
        controller=replace(d.controller, k1=(7.53, 7.53, 0.753), k2=(8.93, 8.93, 2.03),
                           linear_zone=(0.05, 0.5), torque_cutoff=(0.0, 0.0, 2.0)),
        observer=replace(d.observer, torque_input=torque_input),
    )


def test_the_motor_model_removes_the_observer_limit_cycle():
    from designer.sim.kernel import simulate_compiled
    from designer.sim.plants import PlantConfig
    from designer.sim.scenarios import hover
    cfg = PlantConfig(motor_tau_up=0.05, motor_tau_down=0.05, gyro_noise=0.0, att_noise=0.0,
                      att_delay=1)
    sc = replace(hover(), duration=8.0, initial_attitude=tuple(np.radians([2.0, -2.0, 3.0])))
    pp = {}
    for mode in ("applied", "motors"):
        tr = simulate_compiled(_soft_sih(mode), sc, cfg, record=True).traj
        late = tr.t > 5.0
        pp[mode] = np.ptp(tr.eta_dot[late, 0, :2], axis=0)  # roll, pitch rate peak to peak
    print(f"\nhover rate p-p after 5 s: applied {pp['applied']}, motors {pp['motors']} rad/s")
    assert np.all(pp["applied"] > 1e-2)  # a sustained cycle (about 1.8 Hz, 0.2 deg)
    assert np.all(pp["motors"] < 1e-4)


def test_log_comparable_measures_as_designer_log_does():
    """simulate's log-style table: torque / authority and PX4's mix, total variation per
    second after the skipped start (designer.signals' own total_variation; recomputed
    here by hand)."""
    from designer.geometry import px4_mix, quad_x, torque_authority
    from designer.sim.kernel import simulate_compiled
    from designer.sim.run import SPECTRUM_SKIP, log_comparable, plant_config
    from designer.sim.scenarios import hover

    d = _soft_sih("motors")
    res = simulate_compiled(d, replace(hover(), duration=4.0), plant_config("sih"), record=True)
    v = log_comparable(res, d)
    tr = res.traj
    m = tr.t > SPECTRUM_SKIP
    span = tr.t[m][-1] - tr.t[m][0]
    tn = tr.torque[m, 0, :] / torque_authority(d.vehicle)
    np.testing.assert_allclose(v["torque_tv"], np.abs(np.diff(tn, axis=0)).sum(axis=0) / span,
                               rtol=1e-12)
    motors = tn @ px4_mix(quad_x(d.vehicle))[:, :3].T
    assert v["motor_tv"] == pytest.approx(np.abs(np.diff(motors, axis=0)).sum() / (4 * span))
    assert np.all(v["err_rms_deg"] > 0) and np.all(v["torque_tv"] > 0)
