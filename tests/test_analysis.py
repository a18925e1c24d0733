"""Each stability check: passes on the paper's design, fails (with a fix) where it must."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from conftest import with_section

from designer.analysis import Verdict, has_failure, run_checks
from designer.analysis.discrete import settling_time, simulate_stabilisation
from designer.analysis.hurwitz import check_hurwitz, hurwitz_conditions, is_hurwitz
from designer.analysis.lemma1 import check_lemma1, exponent_chain
from designer.analysis.observer import check_observer, convergence_time
from designer.analysis.positivity import check_nonsingular, check_positivity, negative_powers
from designer.analysis.reaching import check_reaching


def test_builtin_design_all_pass_but_the_inert_reaching_law_and_the_yaw_cycle(builtin_checks):
    results = list(builtin_checks)  # run_checks(default_design()), once per test process
    verdicts = {r.check: r.verdict for r in results}
    assert verdicts.pop("Reaching time") is Verdict.WARN
    # the paper's yaw gains against 20 ms motors: a 9 Hz cycle of 7 % of torque_max
    deployed = next(r for r in results if r.check == "Deployed closed loop")
    assert verdicts.pop("Deployed closed loop") is Verdict.WARN and "yaw" in deployed.fix
    # which the harmonic balance predicts
    cycle = next(r for r in results if r.check == "Limit cycle")
    assert verdicts.pop("Limit cycle") is Verdict.WARN and "yaw" in cycle.fix
    # and the rate gain of sig^0.7 at the gyro noise level against those motors
    assert verdicts.pop("Small-signal gain") is Verdict.WARN
    assert set(verdicts.values()) == {Verdict.PASS}, results
    assert not has_failure(results)
    lemma = next(r for r in results if r.check == "Lemma 1 exponents")
    assert "0.538462" in lemma.value
    hurwitz = next(r for r in results if r.check == "Hurwitz (manifold)")
    assert "k1=40 k2=23" in hurwitz.value and "roots" in hurwitz.value


# ---- Lemma 1


@pytest.mark.parametrize("n", range(1, 7))
def test_exponent_chain_matches_closed_form(n):
    a = Fraction(7, 10)
    chain = exponent_chain(a, n)
    assert chain[-1] == a
    # closed form alpha_i = alpha / ((n - i + 1) - (n - i) alpha), derived independently
    assert chain == [a / ((n - i + 1) - (n - i) * a) for i in range(1, n + 1)]
    assert all(0 < x < 1 for x in chain)


def test_lemma1_accepts_table_one_rounding(design):
    assert check_lemma1(design).verdict is Verdict.PASS


def test_lemma1_fails_with_fix(design):
    r = check_lemma1(with_section(design, "controller", alpha1=0.6))
    assert r.verdict is Verdict.FAIL
    assert "7/13" in r.fix and "0.538462" in r.fix and "alpha2 = 0.7" in r.fix


@pytest.mark.parametrize("a2", [0.0, 1.0, 1.2, -0.3])
def test_lemma1_range(design, a2):
    assert check_lemma1(with_section(design, "controller", alpha2=a2)).verdict is Verdict.FAIL


# ---- Hurwitz


def test_hurwitz_symbolic_n2():
    b, minors = hurwitz_conditions(2)
    assert [str(m) for m in minors] == ["b2", "b1*b2"]


@pytest.mark.parametrize("n", range(1, 7))
def test_routh_hurwitz_agrees_with_numpy_roots(n):
    rng = np.random.default_rng(n)
    checked = 0
    for _ in range(300):
        b = list(rng.uniform(-1.0, 6.0, size=n))  # b_1..b_n
        coeffs = [1.0] + b[::-1]  # p^n + b_n p^(n-1) + ... + b_1
        roots = np.roots(coeffs)
        margin = np.max(roots.real)
        if abs(margin) < 1e-6:
            continue  # too close to the boundary for floating-point roots
        ok, _ = is_hurwitz(b)
        assert ok == (margin < 0), (b, roots)
        checked += 1
    assert checked > 250


def test_hurwitz_fails_on_negative_k2(design):
    r = check_hurwitz(with_section(design, "controller", k2=(23.0, -1.0, 16.5)))
    assert r.verdict is Verdict.FAIL and "pitch" in r.fix


# ---- positivity and nonsingularity


@pytest.mark.parametrize(
    ("section", "field", "value", "name"),
    [
        ("vehicle", "inertia", (0.0232, -0.0249, 0.0342), "vehicle.inertia[1]"),
        ("controller", "nu", 0.0, "controller.nu"),
        ("controller", "mu", -0.1, "controller.mu"),
        ("observer", "rho", (2.0, 0.0, 2.0), "observer.rho[1]"),
        ("observer", "L", -1.2, "observer.L"),
    ],
)
def test_positivity_names_the_field(design, section, field, value, name):
    r = check_positivity(with_section(design, section, **{field: value}))
    assert r.verdict is Verdict.FAIL and name in r.value and name in r.fix


def test_nonsingular_bases_are_positive_parameters(design):
    bases = {str(b) for b, _ in negative_powers(design)}
    # no error, rate or observer quantity is ever in a denominator
    assert not any(s in "".join(bases) for s in ("eta", "gamma"))
    assert check_nonsingular(design).verdict is Verdict.PASS


def test_nonsingular_rejects_nonpositive_exponent(design):
    r = check_nonsingular(with_section(design, "controller", alpha1=0.0))
    assert r.verdict is Verdict.FAIL


# ---- observer


def test_observer_converges_for_table_one(design):
    r = check_observer(design)
    assert r.verdict is Verdict.PASS and "convergence" in r.value


def test_observer_fails_for_small_gains(design):
    r = check_observer(with_section(design, "observer", rho=(0.5, 0.5, 0.5)))
    assert r.verdict is Verdict.FAIL and r.fix


def test_convergence_time_on_known_signal():
    t = np.linspace(0.0, 10.0, 1001)
    err = np.exp(-t)
    assert convergence_time(t, err, np.exp(-2.0)) == pytest.approx(2.0, abs=0.011)
    assert convergence_time(t, np.ones_like(t), 0.5) == float("inf")


# ---- reaching


def test_reaching_warns_on_inert_channel(design):
    r = check_reaching(design)
    assert r.verdict is Verdict.WARN and "1000 s" in r.value and "inert" in r.value


def test_reaching_passes_with_real_gain(design):
    assert check_reaching(with_section(design, "controller", nu=2.0)).verdict is Verdict.PASS


# ---- discrete closed loop


def test_stabilisation_reaches_0p1_degree_within_1p5_s(design):
    """The paper's Fig. 2 claim on the nominal model: measured 0.98 s at 400 Hz."""
    run = simulate_stabilisation(design, duration=3.0)
    ts = settling_time(run.t, np.degrees(run.eta), 0.1)
    assert ts < 1.5
    assert np.max(np.abs(np.degrees(run.eta[run.t > 1.5]))) < 0.1


def test_discrete_fails_on_persistent_saturation(design):
    results = run_checks(with_section(design, "vehicle", torque_max=(0.02, 0.02, 0.02)))
    r = next(r for r in results if r.check == "Discrete closed loop")
    assert r.verdict is Verdict.FAIL


def test_discrete_not_run_after_a_failure(design):
    results = run_checks(with_section(design, "controller", k2=(23.0, -1.0, 16.5)))
    r = next(r for r in results if r.check == "Discrete closed loop")
    assert r.verdict is Verdict.FAIL and "not run" in r.value
