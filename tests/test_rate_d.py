"""The D term (controller.rate_d, rate_d_cutoff): its keys are validated at load, its
discretisation is a low-passed derivative, the Small-signal row sees its phase lead, a
re-initialisation with a fed-forward rate gives no derivative kick (the generated C and the
numpy reference, which agree step for step), and `designer tune --rate-d` searches it.  (The
core against the reference with a D term is in test_law_reference.py.)"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import designer.tune as tune
from designer import law
from designer.analysis.linear_zone import gyro_loop, loop_margin, phase_margin, small_signal
from designer.attitude import quaternion_from_euler
from designer.build import CController
from designer.design import (
    AXES,
    DesignError,
    default_design,
    design_from_dict,
    design_to_toml,
    load_design,
)
from designer.law import alpha_filter, rate_d_terms, rate_derivative
from designer.reference import Reference, State
from designer.sim.cstep import library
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


# a design with the D term on every axis, yaw included (k_dd 0.334, 30 Hz, 250 Hz loop)
LEAD = Path(__file__).resolve().parents[1] / "docs" / "tune_sih_lead" / "tuned.toml"


def _yaw_turn(design, step, n: int = 1010, reset_at: int = 1000, rate: float = 1.0,
              dist: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """A rigid yaw axis (J_z psi'' = u + dist) turning at ``rate`` with the yaw set-point fed
    forward (ff_mask 4, PX4's yaw_sp_move_rate), the controller re-initialised at sample
    ``reset_at``; ``step(k, q, omega, q_sp, rate_ff)`` -> outputs.  Returns (torque_cmd,
    torque) of yaw per sample."""
    h, jz = design.dt, design.vehicle.inertia[2]
    yaw, w = 0.0, rate
    cmd, tq = [], []
    for k in range(n):
        q = quaternion_from_euler(np.array([0.0, 0.0, yaw]))
        q_sp = quaternion_from_euler(np.array([0.0, 0.0, rate * k * h]))
        o = step(k == reset_at, q, np.array([0.0, 0.0, w]), q_sp, np.array([0.0, 0.0, rate]))
        cmd.append(o["torque_cmd"][2])
        tq.append(o["torque"][2])
        w += h * (o["torque"][2] + dist) / jz
        yaw += h * w
    return np.array(cmd), np.array(tq)


def _c_stepper(design, precision):
    c = CController(library(design, precision), precision)
    assert c.init(law.params_vector(design)) == 0

    def step(reset, q, om, q_sp, rff):
        if reset:
            c.reset()
        out = c.step(q, om, q_sp, design.dt, rate_ff=rff, acc_ff=np.zeros(3), ff_mask=4)
        assert c.last_status == 0
        return out
    return step


def _ref_stepper(design):
    ref, st = Reference(design), [None]

    def step(reset, q, om, q_sp, rff):
        st[0], out = ref.step(None if reset else st[0], q, om, q_sp, design.dt, ff_mask=4,
                              rate_ff=rff, acc_ff=np.zeros(3))
        return out
    return step


@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_reinitialisation_with_a_fed_forward_rate_gives_no_d_kick(precision) -> None:
    """At a re-initialisation the D term's low-pass starts at the rate error about this
    sample's reference, not about one at rest: with the yaw rate fed forward its first
    derivative is 0, where it was k_dd J rate_ff / (h + tau_d) (1.08 N m at 1 rad/s here,
    21x the steady torque).  First and next samples' demand within the steady torque; the
    C and the reference the same flight."""
    d = load_design(LEAD)
    assert d.controller.rate_d[2] > 0.0
    cmd, tq = _yaw_turn(d, _c_stepper(d, precision))
    steady = abs(tq[999])
    assert steady == pytest.approx(0.05, rel=1e-3)  # the disturbance, rejected
    print(f"\n{precision}: steady {steady:.4g} N m, after re-init {np.abs(cmd[1000:1005])}")
    assert np.all(np.abs(cmd[1000:1005]) <= steady)
    assert np.all(np.abs(cmd[:5]) <= steady)  # the first call is an initialisation too
    rcmd, rtq = _yaw_turn(d, _ref_stepper(d))
    tol = 1e-9 if precision == "f64" else 2e-4
    np.testing.assert_allclose(cmd, rcmd, rtol=0, atol=tol)
    np.testing.assert_allclose(tq, rtq, rtol=0, atol=tol)


def test_first_sample_rule_graph_and_reference_agree() -> None:
    """The whole step with the D term, the set-point fed forward and att_primed 0 or 1 (a
    first sample after an initialisation or not), the casadi graph against the reference."""
    from test_law_reference import random_cases

    d = replace(D, controller=replace(D.controller, rate_d=(0.3, 0.0, 0.8),
                                      rate_d_cutoff=25.0))
    g = law.build_graphs(d)
    der = np.array(g.derive(law.params_vector(d))).ravel()
    rng = np.random.default_rng(4)
    n = 400
    c = random_cases(rng, n)
    c["dt"] = np.full(n, d.dt)
    x = c["x"]
    x[:, law.STATE.offset("att_primed")] = rng.integers(0, 2, n)
    x[:, law.STATE.offset("att_prev"):law.STATE.offset("att_prev") + 3] = c["eta"]
    rff, aff = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    masks = rng.integers(0, 8, n)
    m3 = ((masks[:, None] >> np.arange(3)) & 1).astype(float)
    xn, out = g.step.map(n)(x.T, c["q"].T, c["omega"].T, c["q_sp"].T, c["dt"][None, :],
                            m3.T, (rff * m3).T, (aff * m3).T, np.zeros((3, n)),
                            np.zeros((1, n)), np.tile(der[:, None], (1, n)))
    xn, out = np.array(xn).T, np.array(out).T
    ref = Reference(d)
    t = law.OUTPUTS.offset("torque_cmd")
    worst = 0.0
    for i in range(n):
        st, o = ref.step(State.from_vector(x[i]), c["q"][i], c["omega"][i], c["q_sp"][i],
                         d.dt, ff_mask=int(masks[i]), rate_ff=rff[i], acc_ff=aff[i])
        worst = max(worst, float(np.max(np.abs(st.rate_f - xn[i, law.STATE.offset("rate_f"):
                                                              law.STATE.offset("rate_f") + 3]))),
                    float(np.max(np.abs(o["torque_cmd"] - out[i, t:t + 3])
                                 / np.maximum(1.0, np.abs(o["torque_cmd"])))))
    assert worst < 1e-9, worst


def _settle_time(k1: float, k2: float, kdd: np.ndarray, e0: float, h: float = 2e-4,
                 t_end: float = 2.0) -> np.ndarray:
    """Per k_dd, the time the ideal (tau_d -> 0) sliding dynamics (1 + k_dd) e'' = -k1
    sig^a1(e) - k2 sig^a2(e') of the paper's exponents take from (e0, 0) to stay within
    1e-3 e0 (classical Runge-Kutta, all k_dd at once)."""
    a1, a2 = D.controller.alpha1, D.controller.alpha2

    def sig(x, a):
        return np.sign(x) * np.abs(x) ** a

    def f(y):
        return np.stack([y[1], -(k1 * sig(y[0], a1) + k2 * sig(y[1], a2)) / (1.0 + kdd)])
    y = np.stack([np.full(kdd.shape, e0), np.zeros(kdd.shape)])
    last = np.zeros(kdd.shape)
    for k in range(round(t_end / h)):
        a = f(y)
        b = f(y + h / 2 * a)
        c = f(y + h / 2 * b)
        y = y + h / 6 * (a + 2 * b + 2 * c + f(y + h * c))
        last = np.where(np.abs(y[0]) > 1e-3 * e0, (k + 1) * h, last)
    return last


def test_the_d_term_does_not_only_slow_the_law() -> None:
    """On the ideal plant (tau_d -> 0) the D term divides both gains by 1 + k_dd: the exponents
    and Hurwitz property stay, but the speed does not only fall.  The paper's roll gains (k1 40,
    k2 23) settle from 20 deg in 1.10 s, 1.01 s at k_dd 0.5, 0.87 s at 1; in the linear zone
    [0.02, 0.2] the roll PD (zeta 1.2, overdamped) has its slowest pole at 8.44 1/s, 12.4 at
    k_dd 0.5, where pitch and yaw (zeta 0.99) slow from 13.4 to 8.9."""
    c = D.controller
    t = _settle_time(c.k1[0], c.k2[0], np.array([0.0, 0.5, 1.0]), math.radians(20.0))
    print(f"\nroll from 20 deg, k_dd 0 / 0.5 / 1: settles in {t.round(3)} s")
    assert t[1] < t[0] and t[2] < t[1]
    rows = small_signal(_with(linear_zone=(0.02, 0.2)))
    lead = small_signal(_with(linear_zone=(0.02, 0.2), rate_d=(0.5, 0.5, 0.5)))
    print("slowest pole k_dd 0:", [round(r["pole"], 3) for r in rows],
          "k_dd 0.5:", [round(r["pole"], 3) for r in lead])
    assert lead[0]["pole"] > 1.4 * rows[0]["pole"]  # roll: faster
    assert lead[1]["pole"] < rows[1]["pole"] and lead[2]["pole"] < rows[2]["pole"]


def test_the_rows_tau_d_to_0_pole_is_within_2_percent_of_the_filtered_loops() -> None:
    """The Small-signal row's pole is that of (1 + k_dd) p^2 + kd p + kp (tau_d -> 0); the
    sliding dynamics with the 30 Hz filter (tau_d 5.3 ms) have tau_d p^3 + (1 + k_dd + tau_d
    kd) p^2 + (kd + tau_d kp) p + kp (test_derivation.py), whose slowest root is within 1.3 %
    of it on docs/tune_sih_lead/tuned.toml (7.69 / 8.47 / 5.28 against 7.79 / 8.59 / 5.34 1/s)."""
    d = load_design(LEAD)
    tau_d = rate_d_terms(d)[0][1]
    for r, kdd in zip(small_signal(d), d.controller.rate_d, strict=True):
        cubic = np.roots([tau_d, 1 + kdd + tau_d * r["kd"], r["kd"] + tau_d * r["kp"], r["kp"]])
        assert np.all(cubic.real < 0.0)
        slow = -cubic.real.max()
        assert slow == pytest.approx(r["pole"], rel=0.02) and slow < r["pole"]


def test_verifys_two_references_agree_with_the_d_term_on() -> None:
    """`designer verify` compares the C with the casadi graph and with the numpy reference
    driven as P_step (designer.verify.numpy_reference: filter and core, no feed-forward) on
    random states, att_primed 0 among them: the first-sample rule moves r_f only by a
    fed-forward rate, so the two agree there too (the rule written as r_f - eta_d' did not)."""
    from designer.verify import graph_reference, numpy_reference, random_cases

    d = load_design(LEAD)
    g = law.build_graphs(d)
    cases = random_cases(d, 2000, seed=3, graphs=g)
    primed = cases.x[:, law.STATE.offset("att_primed")]
    ref_rate = cases.x[:, law.STATE.offset("ref_rate"):law.STATE.offset("ref_rate") + 3]
    assert np.any((primed == 0.0) & np.any(ref_rate != 0.0, axis=1))  # where r_f - eta_d' moved
    xg, yg = graph_reference(g, law.params_vector(d), cases)
    xn, yn = numpy_reference(d, cases)
    rf = law.STATE.offset("rate_f")
    tc = law.OUTPUTS.offset("torque_cmd")
    scale = np.maximum(1.0, np.abs(yn[:, tc:tc + 3]))
    assert np.max(np.abs(xg[:, rf:rf + 3] - xn[:, rf:rf + 3])) < 1e-9
    assert np.max(np.abs(yg[:, tc:tc + 3] - yn[:, tc:tc + 3]) / scale) < 1e-6
