"""The Limit cycle row: harmonic balance of the discrete law against the simulator (the
generated C on the rigid plant) and against PX4 SIH flights (issue 26, item 4)."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import with_section
from scipy import special
from test_output_filter import _soft_sih
from test_sim_sih import FLOWN_YAW_HZ, sih_design

from designer.analysis import CHECKS, Verdict
from designer.analysis.limit_cycle import (
    FAIL_TORQUE_FRACTION,
    NAME,
    Odd,
    check_limit_cycle,
    cycle_numbers,
    df_constant,
    predict,
)
from designer.design import default_design, load_design
from designer.signals import welch
from designer.sim.kernel import simulate_compiled
from designer.sim.plants import PlantConfig
from designer.sim.run import SPECTRUM_SKIP, limit_cycles, plant_config
from designer.sim.scenarios import hover

DOCS = Path(__file__).resolve().parents[1] / "docs"
D = default_design()
OFFSET = tuple(math.radians(x) for x in (2.0, -2.0, 3.0))  # the Deployed row's hover start
SIH_GYRO_NOISE = (0.14, 0.07, 0.03)  # rad/s per sample (PX4 sih.cpp), the sih preset's
# the paper's vehicle in PX4 SIH (SIH_* set to Section IV.A, 20 ms motors, 250 Hz): the torque
# spectrum's broad hump, roll to yaw (issue 26)
FLOWN_HUMP_HZ = (6.1, 7.0)
# the same at 50 ms motors: the cycle survives the noise (issue 26)
FLOWN_50MS_HZ = (4.13, 3.91, 4.32)


def _motors(d, tau: float):  # noqa: ANN001, ANN202
    return with_section(d, "vehicle", motor_time_constant=tau)


def _noise_free(tau: float) -> PlantConfig:
    return PlantConfig(motor_tau_up=tau, motor_tau_down=tau, gyro_noise=0.0, att_noise=0.0,
                       att_delay=1)


def _flown_cycles(design, cfg: PlantConfig, duration: float = 10.0, seed: int = 0):  # noqa: ANN001, ANN202
    """Per axis (Hz, N m, deg) of the simulated hover's dominant torque oscillation after
    SPECTRUM_SKIP s (the ``designer log`` detector), the attitude error's at that frequency."""
    res = simulate_compiled(design, replace(hover(), duration=duration, initial_attitude=OFFSET),
                            cfg, seed=seed, record=True)
    tr = res.traj
    f, p, _ = welch(tr.t, np.degrees(tr.error[:, 0, :]), [(SPECTRUM_SKIP, duration)])
    out = []
    for a, pk in enumerate(limit_cycles(res)):
        if pk is None:
            out.append(None)
            continue
        k = int(np.argmin(np.abs(f - pk.freq)))
        deg = math.sqrt(2.0 * p[max(k - 2, 0):k + 3, a].sum() * (f[1] - f[0]))
        out.append((pk.freq, pk.amp, deg))
    return out


# ----------------------------------------------------------------------------- describing functions


@pytest.mark.parametrize("a", [0.0, 1.0 / 3.0, 0.5385, 2.0 / 3.0, 0.7, 1.0])
def test_describing_function_of_sig_alpha(a):
    """c(a) = (2/sqrt(pi)) Gamma((a+2)/2) / Gamma((a+3)/2): against the defining integral
    (1/(pi A)) int_0^2pi sig^a(A sin p) sin p dp, and c(1) = 1, c(0) = 4/pi (the relay)."""
    p = np.linspace(0.0, 2.0 * math.pi, 400001)
    for amp in (1e-3, 0.3, 7.0):
        x = amp * np.sin(p)
        n = np.trapezoid(np.sign(x) * np.abs(x) ** a * np.sin(p), p) / (math.pi * amp)
        assert n == pytest.approx(df_constant(a) * amp ** (a - 1), rel=1e-6)
        na, _ = Odd(2.5, a).gains(np.array([amp]), 0.0)
        assert na[0] == pytest.approx(2.5 * n, rel=1e-6)
    assert df_constant(1.0) == pytest.approx(1.0)
    assert df_constant(0.0) == pytest.approx(4.0 / math.pi)
    assert df_constant(a) == pytest.approx(
        2.0 / math.sqrt(math.pi) * special.gamma((a + 2) / 2) / special.gamma((a + 3) / 2))


def _brute(f: Odd, amp: float, sigma: float) -> tuple[float, float]:
    """(N_A, N_R) by a dense quadrature: phase and noise on fine uniform grids (the noise's
    Gaussian weights over +-9 s); N_R by Stein's E[f(x + s n) n] / s."""
    p = np.linspace(0.0, 2.0 * math.pi, 2001)[:-1]
    n = np.linspace(-9.0, 9.0, 2401)
    w = np.exp(-0.5 * n * n)
    w = w / w.sum()
    x = amp * np.sin(p)[:, None] + sigma * n
    fx = f.f(x)
    na = 2.0 * np.mean((fx @ w) * np.sin(p)) / amp
    nr = np.mean((fx * n) @ w) / sigma
    return float(na), float(nr)


@pytest.mark.parametrize(("f", "amp", "sigma"), [
    (Odd(1.0, 0.7), 0.1, 0.05), (Odd(1.0, 0.7), 0.02, 0.1), (Odd(3.0, 0.5385), 0.5, 0.2),
    (Odd(1.0, 0.0), 0.2, 0.1), (Odd(2.0, 1.0 / 3.0), 1.0, 0.1),
    (Odd(1.0, 0.7, 0.2), 0.5, 0.1), (Odd(1.0, 0.5385, 0.02), 0.05, 0.03),
])
def test_dual_input_gains_against_a_dense_quadrature(f, amp, sigma):
    na, nr = f.gains(np.array([amp]), sigma)
    bna, bnr = _brute(f, amp, sigma)
    assert na[0] == pytest.approx(bna, rel=0.01) and nr[0] == pytest.approx(bnr, rel=0.02)


def test_noise_bounds_the_gain_a_small_cycle_sees():
    """N_A(A, s) falls from N_R(0, s) = k a s^(a-1) 2^((a-1)/2) Gamma(a/2) / sqrt(pi) as A
    grows, and tends to the noise-free c(a) A^(a-1) for A >> s."""
    f, s = Odd(1.0, 0.7), 0.1
    na, nr = f.gains(np.logspace(-4, 2, 40) * s, s)
    top = 0.7 * s ** -0.3 * 2 ** -0.15 * special.gamma(0.35) / math.sqrt(math.pi)
    assert na[0] == pytest.approx(top, rel=1e-3) and nr[0] == pytest.approx(top, rel=1e-3)
    assert np.all(np.diff(na) < 0) and np.all(na <= top * (1 + 1e-6))
    assert na[-1] == pytest.approx(f.gains(np.array([100 * s]), 0.0)[0][0], rel=1e-3)


def test_zone_gain_is_the_linear_slope_inside_and_the_power_law_far_outside():
    f = Odd(2.0, 0.7, 0.2)
    na, nr = f.gains(np.array([0.05, 0.2, 1e4]), 0.0)
    assert na[0] == na[1] == nr[0] == pytest.approx(2.0 * 0.2 ** -0.3)
    assert na[2] == pytest.approx(2.0 * df_constant(0.7) * 1e4 ** -0.3, rel=1e-4)
    assert _brute(f, 0.7, 1e-9)[0] == pytest.approx(f.gains(np.array([0.7]), 0.0)[0][0],
                                                      rel=1e-3)


# ---------------------------------------------------------------------- against the simulator


@pytest.mark.parametrize("tau", [0.0125, 0.02, 0.05])
def test_predicts_the_noise_free_simulation_of_the_paper_design(tau):
    """Issue 26's must-show: the built-in design on the rigid plant with tau motors, no noise:
    per axis within 10 % in frequency and 0.5-2x in torque and attitude amplitude of the
    flown hover's dominant torque oscillation (measured: frequencies 1.3-3 % below, torque
    1.06-1.11x, attitude 1.1-1.2x)."""
    d = _motors(D, tau)
    flown = _flown_cycles(d, _noise_free(tau))
    pred = predict(d)
    for a in range(3):
        f, torque, deg = flown[a]
        p = pred[a]
        print(f"tau {tau} axis {a}: flown {f:.3f} Hz {torque:.4f} N m {deg:.4f} deg; "
              f"predicted {p.freq:.3f} Hz {p.torque:.4f} N m {p.attitude:.4f} deg")
        assert p.kind == "cycle" and not p.below_floor
        assert abs(p.freq / f - 1.0) < 0.10
        assert 0.5 <= p.torque / torque <= 2.0 and 0.5 <= p.attitude / deg <= 2.0


def test_predicts_the_observer_s_own_cycle_and_its_cure():
    """docs/derivation.md, "The observer's motor model": soft gains on the SIH vehicle at 50 ms
    motors hold a ~1.85 Hz roll/pitch cycle of eq. 5's relay against the motor lag, gone with
    torque_input "motors": the same from the harmonic balance (the law's powers in their
    linear zone, the observer's nonlinearities carrying the cycle)."""
    flown = _flown_cycles(_soft_sih("applied"), _noise_free(0.05), duration=8.0)
    pred = predict(_soft_sih("applied"))
    for a in (0, 1):
        assert pred[a].kind == "cycle"
        assert abs(pred[a].freq / flown[a][0] - 1.0) < 0.10
        assert 0.5 <= pred[a].attitude / flown[a][2] <= 2.0
    assert [p.kind for p in predict(_soft_sih("motors"))] == ["none"] * 3


@pytest.mark.parametrize("path", [DOCS / "tune_sih_lead" / "tuned.toml",
                                  DOCS / "sih_px4match" / "design.toml"])
def test_none_on_the_sih_designs(path):
    """Must-show: "none" on the tuned lead design and the PX4-matched design, on their own
    motors (noise-free) and on the sih preset (SIH's noise): PASS, every axis none with a
    margin above 2 (the factor on k1 and k2 that would give one)."""
    d = load_design(path)
    for plant in (None, plant_config("sih")):
        r = check_limit_cycle(d, plant)
        assert r.verdict is Verdict.PASS, r.value
        preds = predict(d, plant)
        assert [p.kind for p in preds] == ["none"] * 3, r.value
        assert all(p.margin > 2.0 for p in preds), r.value
        assert cycle_numbers(d, plant) == [None, None, None]


def test_the_sih_preset_predicts_the_paper_design_s_yaw_cycle():
    """Must-show: the built-in design on the sih preset (50 ms motors, SIH's gyro noise, PX4's
    second-order gyro filter, SIH_KDW) predicts the yaw cycle at 4-5 Hz (4.27 Hz, 0.091 N m;
    simulated 4.28-4.34 Hz, 0.084-0.091 N m over seeds 0-2; SIH flight 4.4 Hz); it survives the
    noise and takes 36 % of the yaw torque_max: FAIL."""
    pred = predict(D, plant_config("sih"))
    assert pred[2].kind == "cycle" and 4.0 <= pred[2].freq <= 5.0
    r = check_limit_cycle(D, plant_config("sih"))
    assert r.verdict is Verdict.FAIL and "yaw" in r.fix
    assert pred[2].torque > FAIL_TORQUE_FRACTION * D.vehicle.torque_max[2]


def _paper_in_sih(tau: float):  # noqa: ANN202
    """The paper's vehicle and gains at SIH's 250 Hz on the sih preset with tau motors and,
    as those flights set it (docs/sih_vehicle.md), SIH_KDW 0."""
    return (with_section(D, "loop", rate_hz=250.0),
            plant_config("sih", motor_tau_up=tau, motor_tau_down=tau, angular_damping=0.0))


def test_sih_noise_quenches_the_20ms_cycle_into_the_flown_hump():
    """Must-show: the paper's vehicle with SIH's gyro noise at 250 Hz and 20 ms motors: no
    cycle survives the noise (the noise-free one is at 8.6-9.7 Hz), and the noise-driven
    oscillation is within 15 % of the flown 6.1-7.0 Hz hump on every axis (measured 6.24 /
    5.68 / 6.44 Hz; 6.14 / 5.50 / 6.24 with the preset's former first-order gyro filter); the
    simulator with the same noise agrees over three seeds (its torque spectrum's highest bin,
    mean over the seeds, within 15 %: 6.50 / 6.33 / 6.50 Hz; amplitude 0.5-2x)."""
    d, plant = _paper_in_sih(0.02)
    assert plant.gyro_noise == SIH_GYRO_NOISE
    assert [p.kind for p in predict(d)] == ["cycle"] * 3  # the noise-free cycle
    pred = predict(d, plant)
    lo, hi = FLOWN_HUMP_HZ
    for p in pred:
        assert p.kind == "noise" and not p.below_floor
        assert 0.85 * lo <= p.freq <= 1.15 * hi, p
    sims = []
    for seed in range(3):
        res = simulate_compiled(d, replace(hover(), duration=14.0), plant, seed=seed,
                                record=True)
        f, psd, _ = welch(res.traj.t, res.traj.torque[:, 0, :], [(SPECTRUM_SKIP, 14.0)])
        band = (f >= 1.0) & (f <= 0.8 * f[-1])
        k = np.flatnonzero(band)[np.argmax(psd[band], axis=0)]
        amp = [math.sqrt(2.0 * psd[j - 2:j + 3, a].sum() * (f[1] - f[0]))
               for a, j in enumerate(k)]
        sims.append((f[k], amp))
    f_sim = np.mean([s[0] for s in sims], axis=0)
    a_sim = np.mean([s[1] for s in sims], axis=0)
    for a, p in enumerate(pred):
        print(f"axis {a}: simulated {f_sim[a]:.2f} Hz {a_sim[a]:.4f} N m; "
              f"predicted {p.freq:.2f} Hz {p.torque:.4f} N m")
        assert abs(p.freq / f_sim[a] - 1.0) < 0.15
        assert 0.5 <= p.torque / a_sim[a] <= 2.0


def test_at_50ms_the_cycle_survives_sih_noise():
    """The same vehicle at 50 ms motors: the cycle survives the noise (flown 4.13 / 3.91 /
    4.32 Hz): predicted within 10 % on every axis; the SIH design (its flight: yaw 4.35 Hz)
    likewise."""
    d, plant = _paper_in_sih(0.05)
    for p, flown in zip(predict(d, plant), FLOWN_50MS_HZ, strict=True):
        assert p.kind == "cycle" and abs(p.freq / flown - 1.0) < 0.10, p
    yaw = predict(_motors(sih_design(), 0.05), plant_config("sih"))[2]
    assert yaw.kind == "cycle" and abs(yaw.freq / FLOWN_YAW_HZ - 1.0) < 0.10


# ----------------------------------------------------------------------------- the row


def test_the_row_on_the_builtin_design():
    """Registered after the Deployed closed loop; WARN on the paper design's own 20 ms motors
    for the yaw cycle (7 % of torque_max), the roll and pitch cycles (2 %, 1 %) reported
    below the WARN level; within a second; the rule states the plant and every level."""
    names = [c.__name__ for c in CHECKS]
    assert names.index("check_limit_cycle") == names.index("check_deployed") + 1
    t0 = time.perf_counter()
    r = check_limit_cycle(D)
    assert time.perf_counter() - t0 < 1.0
    assert r.check == NAME and r.verdict is Verdict.WARN
    assert r.value.count(" cycle ") == 3 and "yaw cycle 9.02 Hz" in r.value, r.value
    assert "yaw cycle 9.02 Hz, 7% of torque_max" in r.fix and "roll cycle" not in r.fix, r.fix
    assert "linear_zone" in r.fix
    for words in ("motors 20 ms", "400 Hz", "no noise", "25% of torque_max or 0.5 deg",
                  "above 5% or 0.1 deg", "below 0.1% of torque_max and 0.001 deg"):
        assert words in r.rule, (words, r.rule)


def test_fail_pass_and_the_floor():
    """FAIL: the paper design's yaw cycle at 50 ms motors (30 % of torque_max > 25 %); a
    cycle below the floor (no motor lag: ~60 Hz, 2e-4 N m) is not reported: PASS, said so;
    gains or exponents out of range: not run."""
    r = check_limit_cycle(_motors(D, 0.05))
    assert r.verdict is Verdict.FAIL and "yaw cycle 4.41 Hz, 31% of torque_max" in r.fix, r.fix
    low = check_limit_cycle(_motors(D, 1e-6))
    assert low.verdict is Verdict.PASS and low.value.count("below the floor") == 3, low.value
    assert cycle_numbers(_motors(D, 1e-6)) == [None, None, None]
    bad = check_limit_cycle(with_section(D, "controller", k1=(-40.0, 30.0, 30.0)))
    assert bad.verdict is Verdict.FAIL and bad.value.startswith("not run")


def test_noise_driven_resonances():
    """The tune of docs/tune_sih (its SIH flight oscillates in roll at 3.33 Hz, docs/px4.md)
    on the sih preset: its noise-free 3.1 Hz cycle (0.05 deg) is quenched into a noise-driven
    roll resonance of 0.24 deg at 3.4 Hz (3.38; 3.28 with the first-order gyro filter the
    preset had before issue 26): WARN; on the default rigid plant (0.007 rad/s)
    the paper design's 9-10 Hz cycle becomes a resonance at 8-11 Hz (simulated: no detector
    peak, the spectrum's highest bins there), every axis reported."""
    tuned = load_design(DOCS / "tune_sih" / "tuned.toml")
    assert [p.kind for p in predict(tuned)] == ["cycle"] * 3
    r = check_limit_cycle(tuned, plant_config("sih"))
    assert r.verdict is Verdict.WARN and "roll noise-driven 3.38 Hz" in r.fix, r.fix
    nums = cycle_numbers(D, plant_config("rigid"))
    assert [p.kind for p in predict(D, plant_config("rigid"))] == ["noise"] * 3
    assert all(8.0 <= n[0] <= 11.0 for n in nums), nums
