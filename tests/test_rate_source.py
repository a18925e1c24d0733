"""The observer's rate in the law (controller.rate_source = "observer").

Properties relied on (docs/derivation.md, "The observer's rate in the manifold"): the key is
per axis, "gyro" (the paper's law) by default, and refused naming the key for anything else;
the observer's error dynamics do not depend on the control, so once eq. 5 has converged the
law with gamma0 flies as the law with the gyro (the guarantee is the paper's from then on);
on a noisy plant it takes the gyro noise out of the torque; and the Small-signal gain row
computes such an axis's loop with the linearised observer in it, by a margin routine that
agrees with the closed form of the gyro loop.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from designer.analysis.linear_zone import (
    GYRO_CUTOFF_HZ,
    GYRO_NOISE_REF,
    check_small_signal,
    loop_margin,
    observer_gains,
    phase_margin,
)
from designer.backend import NumpyOps
from designer.design import (
    DesignError,
    default_design,
    design_from_dict,
    design_to_toml,
    load_design,
)
from designer.law import OBS_EXP, rate_from_observer
from designer.sim.kernel import simulate_compiled
from designer.sim.run import log_comparable, plant_config
from designer.sim.scenarios import get_scenario

D = default_design()
SMOOTH = Path(__file__).resolve().parents[1] / "docs" / "sih_smooth" / "design.toml"
ZONED = replace(D, controller=replace(D.controller, linear_zone=(0.02, 0.2)))


def _rate(d, source):
    return replace(d, controller=replace(d.controller, rate_source=source))


def test_default_is_the_gyro_and_the_key_round_trips():
    assert D.controller.rate_source == ("gyro", "gyro", "gyro")
    assert rate_from_observer(D) == (False, False, False)
    d = _rate(D, ("observer", "gyro", "observer"))
    back = design_from_dict(tomllib.loads(design_to_toml(d)))
    assert back.controller.rate_source == ("observer", "gyro", "observer")
    assert rate_from_observer(back) == (True, False, True)
    data = tomllib.loads(design_to_toml(D))
    del data["controller"]["rate_source"]  # files written before the key existed
    assert design_from_dict(data).controller.rate_source == ("gyro",) * 3


@pytest.mark.parametrize("value, words", [
    (["gyro", "estimate", "gyro"], "every element must be one of \"gyro\", \"observer\""),
    (["gyro", "observer"], "must be an array of 3 strings"),
    ("observer", "must be an array of 3 strings"),
    ([1.0, 2.0, 3.0], "must be a string"),
])
def test_bad_values_are_refused_naming_the_key(value, words):
    data = tomllib.loads(design_to_toml(D))
    data["controller"]["rate_source"] = value
    with pytest.raises(DesignError) as exc:
        design_from_dict(data)
    assert "controller.rate_source" in str(exc.value) and words in str(exc.value)


def test_once_the_observer_has_converged_it_flies_as_the_gyro_law():
    """Noise-free rigid plant, 20/-20/15 deg start: the two laws differ while eq. 5
    converges, then agree to the observer's discretisation residual (measured ~1e-4 N m
    of torque, 5e-7 rad of attitude error, from 2 s on)."""
    sc = get_scenario("stabilisation")
    cfg = plant_config("ideal-rigid")
    tr = {rs: simulate_compiled(_rate(ZONED, (rs,) * 3), sc, cfg, n=1, seed=0,
                                record=True).traj for rs in ("gyro", "observer")}
    t = tr["gyro"].t
    early, late = t < 0.5, t > 2.0
    dtq = np.abs(tr["gyro"].torque[:, 0] - tr["observer"].torque[:, 0])
    derr = np.abs(tr["gyro"].error[:, 0] - tr["observer"].error[:, 0])
    peak = np.abs(tr["gyro"].torque[:, 0]).max(axis=0)
    assert np.all(dtq[early].max(axis=0) > 1e-3 * peak)  # the key changes the law
    assert np.all(dtq[late].max(axis=0) < 1e-3 * peak)
    assert np.all(derr[late].max(axis=0) < 1e-5)
    assert np.all(np.abs(tr["observer"].error[-1, 0]) < 1e-5)  # it converges


def test_it_takes_the_gyro_noise_out_of_the_torque():
    """PX4 SIH's gyro noise (0.14/0.07/0.03 rad/s per sample), the smooth SIH variant
    (docs/sih_smooth/design.toml, 50 ms motors): the roll and pitch torque's total variation
    falls by more than 10x (measured 41x, 28x), the attitude error grows by less than 30 %
    (measured 16-18 %)."""
    d = load_design(SMOOTH)
    sc, cfg = get_scenario("hover"), plant_config("sih")
    got = {}
    for rs in ("gyro", "observer"):
        dd = _rate(d, (rs, rs, "gyro"))
        got[rs] = log_comparable(simulate_compiled(dd, sc, cfg, n=1, seed=0, record=True), dd)
    ratio = got["gyro"]["torque_tv"][:2] / got["observer"]["torque_tv"][:2]
    grow = got["observer"]["err_rms_deg"][:2] / got["gyro"]["err_rms_deg"][:2]
    print(f"torque TV gyro/observer {ratio}, error RMS observer/gyro {grow}")
    assert np.all(ratio > 10.0)
    assert np.all(grow < 1.3)


def test_loop_margin_agrees_with_the_closed_form():
    """The margin routine of the observer loop, on the gyro loop's (kp + kd s)/s^2 with
    lags and delay, gives phase_margin's bisected crossover and margin."""
    kp, kd, lags, delay = 30.0, 11.0, (0.05, 0.0, 1.0 / (2 * math.pi * 40.0)), 0.006
    w = np.logspace(-2, math.log10(math.pi / 0.004), 4000)
    s = 1j * w
    resp = (kp + kd * s) / s**2 * np.exp(-delay * s)
    for t in lags:
        resp = resp / (1 + t * s)
    wc, pm = loop_margin(resp, w)
    wc0, pm0 = phase_margin(kp, kd, lags, delay)
    assert wc == pytest.approx(wc0, rel=2e-3) and pm == pytest.approx(pm0, abs=0.1)
    assert math.isnan(loop_margin(0.5 / (1 + s), w)[0])  # never crosses 1


def test_observer_gains_are_the_slopes_of_the_innovations():
    o = D.observer
    lam0, lam1 = o.rho[0] * o.L ** (1 / 3), o.rho[1] * math.sqrt(o.L)
    l0, l1 = observer_gains(D)
    s, dx = GYRO_NOISE_REF, 1e-7
    sig = lambda x, a: float(NumpyOps.sig(x, float(a)))  # noqa: E731
    c0 = lambda x: lam0 * sig(x, OBS_EXP[0])  # noqa: E731
    assert l0 == pytest.approx((c0(s + dx) - c0(s - dx)) / (2 * dx), rel=1e-5)
    y = lam0 * s ** (2 / 3)
    c1 = lambda x: lam1 * sig(x, OBS_EXP[1])  # noqa: E731
    assert l1 == pytest.approx((c1(y + dx) - c1(y - dx)) / (2 * dx), rel=1e-5)


def test_the_small_signal_row_computes_observer_axes_with_the_observer():
    d = replace(ZONED, vehicle=replace(ZONED.vehicle, motor_time_constant=0.05))
    gyro = check_small_signal(d)
    obs = check_small_signal(_rate(d, ("observer", "gyro", "gyro")))
    assert "roll (rate: observer)" in obs.value and "pitch (rate: observer)" not in obs.value
    assert "observer" in obs.rule and f"{GYRO_CUTOFF_HZ:g} Hz" in obs.rule
    # the gyro axes' figures are unchanged, the roll axis's is another loop's
    assert gyro.value.split("; pitch")[1] == obs.value.split("; pitch")[1].split(
        "; the observer's rate")[0]
    assert gyro.value.split("; pitch")[0] != obs.value.split("; pitch")[0]


def test_the_row_warns_of_the_observers_rate_error_under_a_load_step():
    """On an observer axis the row reports how far gamma0 strays from eta' while eq. 5
    learns the FTDO row's load step (rate_error_peak, the same discretised observer) and
    WARNs above the rate zone: measured 6.5 rad/s on the smooth SIH variant (L 0.5) against
    eps_r 0.5 (its SIH hover with the 117 g load diverges, where with the gyro the roll error
    peaks at 15.7 deg).  A gyro-only design says nothing of it."""
    from designer.analysis.linear_zone import rate_error_bound
    from designer.analysis.observer import rate_error_peak

    d = load_design(SMOOTH)
    assert "observer's rate" not in check_small_signal(d).value
    obs = _rate(d, ("observer", "observer", "gyro"))
    row, peak = check_small_signal(obs), rate_error_peak(obs)
    assert rate_error_bound(obs) == obs.controller.linear_zone[1] == 0.5
    assert 5.0 < peak < 8.0 and f"up to {peak:.3g} rad/s" in row.value
    assert row.verdict.name == "WARN" and "roll, pitch (rate_source" in row.fix
    assert rate_error_bound(ZONED) == 0.2 and rate_error_bound(D) == pytest.approx(0.07)
