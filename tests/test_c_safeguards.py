"""Two safeguards of the generated core, compiled, against the numpy oracle.

* A ``torque_max`` lowered by ``P_set_params`` in flight is never exceeded, also on an axis
  with the output low-pass (``controller.torque_cutoff``), whose state held the old, larger
  torque: the low-pass reads its state clamped to the current limit.
* The sensor-consistency gap (the attitude's change against the integrated gyro) says
  ``P_EINCONSISTENT`` after the time its window predicts for a gyro bias, not at all for a bias
  below its threshold, and the oracle's step re-initialises on the same samples with the same
  outputs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import with_section

from designer import law
from designer.attitude import body_from_euler_rates, quaternion_from_euler
from designer.build import OK, CController
from designer.design import default_design
from designer.law import params_vector
from designer.model import rk4_euler_model
from designer.reference import Reference, State
from designer.sim.cstep import library

D = with_section(default_design(), "controller", torque_cutoff=(2.0, 2.0, 2.0))
H = D.dt
TMAX_LOW = 0.001  # N m: a torque_max lowered to near the parameter table's lower end


def _controller(design, precision: str) -> CController:
    c = CController(library(design, precision), precision)  # type: ignore[arg-type]
    assert c.init(params_vector(design)) == OK
    return c


def _inputs(eta: np.ndarray, rate: np.ndarray, target: np.ndarray):
    return quaternion_from_euler(eta), body_from_euler_rates(eta, rate), \
        quaternion_from_euler(target)


def _real(precision: str, v: float) -> float:
    """``v`` as the core stores it."""
    return float(np.float32(v)) if precision == "f32" else float(v)


@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_lowered_torque_max_is_never_exceeded(precision: str) -> None:
    """A 30 deg step saturates the low-passed torque at 1.2 / 1.2 / 0.25 N m; set_params then
    lowers torque_max to 1 mN m on every axis: from that sample on |torque| <= the new limit on
    every axis and sample (the low-pass state still held 0.04-0.9 N m: before its state was
    clamped the applied torque took tens of samples to fall under the limit), and the oracle,
    continued from the same state with the lowered limit, applies the same torques."""
    J = np.array(D.vehicle.inertia)
    c = _controller(D, precision)
    eta, rate, target = np.zeros(3), np.zeros(3), np.radians([30.0, -30.0, 30.0])
    for _ in range(int(0.3 / H)):
        out = c.step(*_inputs(eta, rate, target), H)
        assert c.last_status == OK
        eta, rate = rk4_euler_model(J, eta, rate, out["torque"], 0.0, H)
    low = with_section(D, "vehicle", torque_max=(TMAX_LOW,) * 3)
    assert c.set_params(params_vector(low)) == OK
    held = np.abs(c.x[law.STATE.offset("torque_f"):][:3])
    assert np.all(held > 10 * TMAX_LOW), held  # what the low-pass still holds
    limit = _real(precision, TMAX_LOW)
    ref = Reference(low)
    st = State.from_vector(c.x)
    worst, diff = 0.0, 0.0
    for _ in range(400):
        q, omega, q_sp = _inputs(eta, rate, target)
        out = c.step(q, omega, q_sp, H)
        assert c.last_status == OK
        worst = max(worst, float(np.max(np.abs(out["torque"]))))
        assert np.all(np.abs(out["torque"]) <= limit), out["torque"]
        st, ro = ref.step(st, q, omega, q_sp, H)
        diff = max(diff, float(np.max(np.abs(ro["torque"] - out["torque"]))))
        eta, rate = rk4_euler_model(J, eta, rate, out["torque"], 0.0, H)
    print(f"\n{precision}: held {held} N m at the switch; largest |torque| after it {worst:.6g} "
          f"<= {limit:.6g}; oracle within {diff:.2g} N m")
    assert diff < (1e-12 if precision == "f64" else 1e-7)


def _first_detections(step, bias: float, seconds: float) -> list[int]:
    """Samples at which ``step(q, omega) -> inconsistent`` says so for a vehicle at rest, level,
    whose roll gyro reads ``bias`` rad/s."""
    q, omega, hits = quaternion_from_euler(np.zeros(3)), np.array([bias, 0.0, 0.0]), []
    for k in range(int(round(seconds / H))):
        if step(q, omega):
            hits.append(k)
    return hits


def _c_detector(precision: str):
    c = _controller(default_design(), precision)
    q_sp = quaternion_from_euler(np.zeros(3))

    def step(q, omega) -> bool:
        c.step(q, omega, q_sp, H)
        assert c.last_status in (OK, 7) and c.status_name(7).endswith("_EINCONSISTENT")
        return c.last_status == 7

    return step


def _oracle_detector():
    ref, st = Reference(default_design()), [None]
    q_sp = quaternion_from_euler(np.zeros(3))

    def step(q, omega) -> bool:
        st[0], out = ref.step(st[0], q, omega, q_sp, H)
        return bool(out["inconsistent"])

    return step


@pytest.mark.parametrize("who", ["f32", "f64", "oracle"])
def test_a_gyro_bias_is_detected_when_the_window_says(who: str) -> None:
    """A constant bias b on a gyro at rest adds b h per sample to a sum that keeps 1 - h / T of
    itself: b T (1 - (1 - h / T)^k) after k samples, beyond the 0.15 rad bound first at
    k = ceil(ln(1 - Z / (b T)) / ln(1 - h / T)) (the first sample after an initialisation adds
    nothing); each detection starts the sum afresh, so they repeat at that period.  A bias below
    Z / T = 0.6 rad/s is never detected (measured: 1 rad/s at 0.23 s, 2 rad/s and more at
    0.09 s, each share clamped to 2 rad/s x h)."""
    def detector():
        return _c_detector(who) if who != "oracle" else _oracle_detector()

    T, Z = law.ATT_GAP_WINDOW, law.ATT_GAP_BOUND
    for b in (1.0, 2.0, 30.0):
        share = min(b, law.ATT_GAP_RATE)  # each sample's share is clamped to R h
        k = math.ceil(math.log(1.0 - Z / (share * T)) / math.log(1.0 - H / T))
        hits = _first_detections(detector(), b, 2.0)
        # sample 0 primes the window, samples 1..k add their shares; a detection starts
        # afresh on its own sample, so the next one comes k samples later
        assert hits and abs(hits[0] - k) <= 1, (b, hits[:3], k)
        assert all(abs(d - k) <= 1 for d in np.diff(hits)), (b, np.diff(hits)[:5], k)
        print(f"{who}: bias {b:g} rad/s detected at sample {hits[0]} ({hits[0] * H:.3g} s), "
              f"then every {int(np.median(np.diff(hits)))} samples; predicted {k}")
    assert _first_detections(detector(), 0.5, 4.0) == []


def test_the_oracle_re_initialises_on_the_same_samples() -> None:
    """A closed loop flown by the f64 core and by the oracle from the same inputs, through one
    second of a sign-flipped yaw gyro: the same samples are EINCONSISTENT, the torques agree to
    rounding."""
    d = default_design()
    J = np.array(d.vehicle.inertia)
    c = _controller(d, "f64")
    ref, st = Reference(d), None
    eta, rate, target = np.radians([10.0, -10.0, 20.0]), np.zeros(3), np.zeros(3)
    n_c, n_ref, diff = 0, 0, 0.0
    for k in range(int(3.0 / H)):
        q, omega, q_sp = _inputs(eta, rate, target)
        if 0.5 <= k * H < 1.5:
            omega = omega * np.array([1.0, 1.0, -1.0])
        out = c.step(q, omega, q_sp, H)
        st, ro = ref.step(st, q, omega, q_sp, H)
        assert (c.last_status == 7) == bool(ro["inconsistent"]), k
        assert c.last_status in (OK, 7), c.status_name(c.last_status)
        n_c += c.last_status == 7
        n_ref += bool(ro["inconsistent"])
        diff = max(diff, float(np.max(np.abs(out["torque"] - ro["torque"]))))
        eta, rate = rk4_euler_model(J, eta, rate, out["torque"], 0.0, H)
    print(f"\n{n_c} EINCONSISTENT samples, oracle {n_ref}; torques within {diff:.2g} N m")
    assert n_c >= 3 and diff < 1e-9
