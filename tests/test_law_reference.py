"""The symbolic definition (casadi graph) and the independent numpy reference agree."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import with_section

from designer import law
from designer.attitude import quaternion_from_euler
from designer.geometry import torque_authority
from designer.reference import Reference, State

N = 4000
GYRO = ("gyro", "gyro", "gyro")


def random_cases(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    """Random states and inputs with edge cases: zero, tiny and large errors, yaw at +-180."""
    eta = rng.uniform([-1.2, -1.2, -np.pi], [1.2, 1.2, np.pi], size=(n, 3))
    err = rng.normal(size=(n, 3)) * rng.choice([0.0, 1e-9, 1e-4, 0.05, 0.5], size=(n, 1))
    eta_sp = eta + err
    k = n // 8  # yaw across +-180 deg, never exactly on the wrap point
    eta[:k, 2] = np.pi - rng.uniform(1e-6, 0.05, k)
    eta_sp[:k, 2] = -np.pi + rng.uniform(1e-6, 0.05, k)
    omega = rng.normal(size=(n, 3)) * rng.choice([0.0, 1e-6, 0.5, 5.0], size=(n, 1))
    q, q_sp = quaternion_from_euler(eta), quaternion_from_euler(eta_sp)
    x = np.zeros((n, law.STATE.size))
    scale = rng.choice([0.0, 1e-8, 0.1, 2.0], size=(n, 1))
    x[:, :12] = rng.normal(size=(n, 12)) * scale
    x[:, 12:15] = eta_sp - rng.normal(size=(n, 3)) * 0.2 * scale
    x[:, 15:18] = rng.normal(size=(n, 3)) * scale
    # output low-pass, motor model, D-term low-pass
    x[:, 18:27] = rng.uniform(-1.0, 1.0, size=(n, 9)) * scale
    x[: n // 10, 12:15] = eta_sp[: n // 10]  # zero reference error
    dt = rng.choice([1e-4, 0.0025, 0.004, 0.05], size=n)  # inside and outside the dt clamp
    return {"x": x, "q": q, "omega": omega, "q_sp": q_sp, "dt": dt, "eta": eta, "eta_sp": eta_sp}


def test_core_agrees_to_1e12(design):
    """Observer + law + reaching law on Euler-angle inputs: the same numbers in, so the two
    implementations must agree to rounding, at zero, tiny and large errors alike."""
    g = law.build_graphs(design)
    der = np.array(g.derive(law.params_vector(design))).ravel()
    rng = np.random.default_rng(11)
    worst = 0.0
    core_x = np.r_[0:12, 18:27]  # CORE_STATE + OUTPUT_STATE
    mixed = ("observer", "gyro", "observer")
    no_d, with_d = (0.0, 0.0, 0.0), (0.3, 0.0, 0.8)
    for update, cutoff, obs_in, rate, kdd in (
            ("implicit", (0.0, 0.0, 0.0), "applied", GYRO, no_d),
            ("explicit", (0.0, 0.0, 0.0), "applied", GYRO, no_d),
            ("implicit", (30.0, 8.0, 2.0), "motors", GYRO, no_d),
            ("implicit", (0.0, 0.0, 2.0), "motors", mixed, no_d),
            ("implicit", (0.0, 8.0, 0.0), "applied", mixed, with_d)):
        d = with_section(design, "controller", reaching_update=update, torque_cutoff=cutoff,
                         rate_source=rate, rate_d=kdd, rate_d_cutoff=25.0)
        d = with_section(d, "observer", torque_input=obs_in)
        g = law.build_graphs(d)
        ref = Reference(d)
        c = random_cases(rng, N)
        rates = c["omega"]
        acc_d = rng.normal(size=(N, 3)) * rng.choice([0.0, 1e-9, 1.0], size=(N, 1))
        rate_d = rng.normal(size=(N, 3)) * rng.choice([0.0, 1e-9, 1.0], size=(N, 1))
        h = np.clip(c["dt"], 5e-4, 0.02)
        core = g.core.map(N)
        res = core(
            c["x"][:, core_x].T,
            c["eta"].T,
            rates.T,
            c["eta_sp"].T,
            rate_d.T,
            acc_d.T,
            h[None, :],
            np.tile(der[:, None], (1, N)),
        )
        got = np.concatenate([np.array(r).T for r in res], axis=1)
        st = State.from_vector(c["x"])
        new, out = ref.core(st, c["eta"], rates, c["eta_sp"], rate_d, acc_d, h)
        want = np.concatenate(
            [new.as_vector()[:, core_x]]
            + [out[k] for k in ("torque", "torque_cmd", "s_hat", "d_hat", "e")],
            axis=1,
        )
        err = np.abs(got - want) / np.maximum(1.0, np.abs(want))
        worst = max(worst, float(np.max(err)))
    print(f"core: max relative difference {worst:.3g} over {4 * N} states")
    assert worst < 1e-12


def test_conversions_agree(design):
    """Quaternion -> ZYX Euler, body -> Euler rates, against the reference to 1e-13."""
    from designer.attitude import euler_from_quaternion, euler_rates_from_body
    from designer.backend import NumpyOps

    c = random_cases(np.random.default_rng(5), N)
    eta = np.stack(law.quat_to_euler(NumpyOps, list(c["q"].T)), axis=-1)
    assert np.max(np.abs(eta - euler_from_quaternion(c["q"]))) < 1e-13
    assert np.max(np.abs(eta - c["eta"])) < 1e-9  # the angles the quaternions were made from
    rates = np.stack(law.euler_rates(NumpyOps, list(eta.T), list(c["omega"].T)), axis=-1)
    assert np.max(np.abs(rates - euler_rates_from_body(eta, c["omega"]))) < 1e-12
    # the step's trigonometry-free sin/cos of roll and pitch, straight from the quaternion
    _, trig = law.quat_to_euler_trig(NumpyOps, list(c["q"].T))
    want = (np.sin(eta[:, 0]), np.cos(eta[:, 0]), np.sin(eta[:, 1]), np.cos(eta[:, 1]))
    for got, ref in zip(trig, want, strict=True):
        assert np.max(np.abs(got - ref)) < 1e-12


def sig_sensitivity(design, delta: float = 1e-15) -> float:
    """Largest torque change from an angle rounding of delta through k1 J sig^alpha1(e):
    sig^alpha is not Lipschitz at 0, so last-bit differences in eta (two implementations of
    atan2 on the same quaternion) show up as delta^alpha1 in the torque, and divided by
    the torque authority in the normalized torque."""
    c, v = design.controller, design.vehicle
    gains = [
        k * j * max(1.0, 1.0 / t)
        for k, j, t in zip(c.k1, v.inertia, torque_authority(v), strict=True)
    ]
    return max(gains) * delta**c.alpha1


def compare(design, rng, n=N) -> float:
    g = law.build_graphs(design)
    der = np.array(g.derive(law.params_vector(design))).ravel()
    c = random_cases(rng, n)
    step = g.step.map(n)
    # dt outside [dt_min, dt_max]: P_step (and Reference.step) start from the initial state
    outside = (c["dt"] < design.loop.dt_min) | (c["dt"] > design.loop.dt_max)
    x_init = np.array(g.init.map(n)(c["q"].T, c["omega"].T)).T
    c["x"] = np.where(outside[:, None], x_init, c["x"])
    xn, out = step(
        c["x"].T,
        c["q"].T,
        c["omega"].T,
        c["q_sp"].T,
        c["dt"][None, :],
        *[np.zeros((3, n))] * 4,
        np.zeros((1, n)),
        np.tile(der[:, None], (1, n)),
    )
    xn, out = np.array(xn).T, np.array(out).T
    ref = Reference(design)
    worst = 0.0
    for i in range(n):
        st, o = ref.step(
            State.from_vector(c["x"][i]), c["q"][i], c["omega"][i], c["q_sp"][i], float(c["dt"][i])
        )
        want = np.concatenate([st.as_vector()] + [o[b] for b, _, _ in law.OUTPUTS.blocks])
        got = np.concatenate([xn[i], out[i]])
        err = np.abs(got - want) - 1e-12 * np.maximum(1.0, np.abs(want))
        worst = max(worst, float(np.max(err)))
    return worst


@pytest.mark.parametrize("update, rate", [("implicit", GYRO), ("explicit", GYRO),
                                          ("implicit", ("observer",) * 3)])
def test_px4_step_agrees(design, update, rate):
    """Whole step from quaternions: 1e-12 relative plus the sig^alpha amplification of
    angle rounding (about 8e-9 N m, 3.4e-8 normalized, for the paper's gains)."""
    d = with_section(design, "controller", reaching_update=update, rate_source=rate)
    excess = compare(d, np.random.default_rng(7))
    bound = 2.0 * sig_sensitivity(d)
    print(f"step ({update}): max |diff| beyond 1e-12 relative: {excess:.3g} (bound {bound:.3g})")
    assert excess < bound


def test_init_and_landed_agree(design):
    g = law.build_graphs(design)
    ref = Reference(design)
    rng = np.random.default_rng(3)
    for _ in range(200):
        eta = rng.uniform(-1, 1, 3)
        q, om = quaternion_from_euler(eta), rng.normal(size=3)
        x0 = np.array(g.init(q, om)).ravel()
        assert np.allclose(x0, ref.init(q, om).as_vector(), rtol=1e-13, atol=1e-13)
    # landed: the state is held at its initial value
    st, _ = ref.step(ref.init(q, om), q, om, quaternion_from_euler(eta + 0.3), 0.0025, landed=True)
    assert np.array_equal(st.as_vector(), ref.init(q, om).as_vector())


def test_yaw_error_wraps(design):
    ref = Reference(design)
    q = quaternion_from_euler(np.array([0.0, 0.0, np.radians(179.0)]))
    q_sp = quaternion_from_euler(np.array([0.0, 0.0, np.radians(-179.0)]))
    st = ref.init(q, np.zeros(3))
    st.ref = np.array([0.0, 0.0, np.radians(-179.0)])
    _, out = ref.step(st, q, np.zeros(3), q_sp, 0.0025)
    assert out["e"][2] == pytest.approx(np.radians(-2.0), abs=1e-9)
    assert out["torque"][2] > 0.0  # turns the short way, through 180 deg
