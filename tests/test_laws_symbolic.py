"""The laws written once (designer/laws/) against their numpy oracles
(designer/sim/controllers.py): each law's casadi graph flown side by side with its numpy class
on the same measurement and reference sequences, states and torques equal to 1e-12 (relative
to max(1, |value|)); TC's implicit root against tc_implicit and an exact (mpmath) solution to
the bound its docstring states; the laws built with sympy where its Piecewise allows; every
law's parameter table against the table rules."""

from __future__ import annotations

import math

import casadi as ca
import mpmath
import numpy as np
import pytest
import sympy as sp

from designer.attitude import (
    body_from_euler_rates,
    euler_from_quaternion,
    euler_rates_from_body,
    quat_mul,
    quaternion_from_euler,
)
from designer.backend import CasadiOps, SympyOps
from designer.design import default_design
from designer.geometry import torque_authority
from designer.laws import LAWS, get
from designer.laws.base import SIGNALS, disturbance_bound
from designer.laws.px4_cascade import (
    DEFAULTS,
    attitude_rates,
    dcm_z,
    quat_between,
)
from designer.laws.tc import ITERATIONS, ITERATIONS_F32, implicit_step
from designer.sim import controllers as ctl
from designer.sim.controllers import tc_implicit
from designer.sim.plants import Measurement

D = default_design()
TOL = 1e-12
EPS = float(np.finfo(float).eps)
NAMES = ("bssmc", "bssmc_sign", "tc", "tc_explicit", "anftsmc", "px4_cascade")
N_FLIGHTS, N_STEPS = 48, 300


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(np.asarray(a) - np.asarray(b)) / np.maximum(1.0, np.abs(b))


# ----------------------------------------------------------------------------- tables


def test_registry_names_the_built_in_laws() -> None:
    assert tuple(LAWS) == NAMES
    for name in NAMES:
        assert get(name).name == name
    with pytest.raises(KeyError, match="unknown law"):
        get("ctsmbaadc")  # designer.law until it is written through the protocol


@pytest.mark.parametrize("name", NAMES)
def test_parameter_table_obeys_the_rules(name: str) -> None:
    law = get(name)
    names = [p.name for p in law.params]
    keys = [p.design_key for p in law.params]
    stems = [p.px4 + s for p in law.params for s in p.suffixes]
    assert len(set(names)) == len(names) and len(set(keys)) == len(keys)
    assert len(set(stems)) == len(stems)
    for p in law.params:
        # > 0, or 0 where the row is PX4's own parameter and PX4's min is 0 (px4_cascade's
        # I, D and integrator limit: the term off)
        assert (0.0 < p.lo or (p.lo == 0.0 and p.stock)) and p.lo <= p.hi, p.name
        assert math.isfinite(p.hi), p.name
        assert len(p.suffixes) == p.size, p.name
        for s in p.suffixes:  # <PREFIX>_<stem><suffix>, a prefix of up to 5: 16 at most
            assert len("ABCDE_" + p.px4 + s) <= 16, p.px4 + s
        # a rival's own rows are its section's, named after the law
        assert p.design_key.startswith((f"{name}.", "vehicle.", "the ")), p.design_key
    # the first outputs: the saturated torque, then the demand
    assert law.outputs.blocks[0][:2] == ("torque", 3)
    assert law.outputs.blocks[1][:2] == ("torque_cmd", 3)
    # the design's values (the rule's at mid-range bandwidths) lie in their ranges
    v = law.param_vector(D, {"omega": (3.0, 3.0, 2.0)})
    off = 0
    for p in law.params:
        assert all(p.lo <= x <= p.hi for x in v[off:off + p.size]), (p.name, v[off:off + p.size])
        off += p.size


def test_rule_values_are_the_numpy_families() -> None:
    """The rows a law computes are what build_rival and PX4Cascade use."""
    w = np.array([1.5, 2.5, 0.7])
    dbar = disturbance_bound(D)
    b = ctl.build_rival("bssmc", D, 1, w)
    vals = get("bssmc").values(D, {"omega": w})
    assert np.array_equal(vals["omega"], b.c1) and np.array_equal(vals["k"], b.k)
    assert np.array_equal(vals["phi"], b.phi)
    a = ctl.build_rival("anftsmc", D, 1, w)
    vals = get("anftsmc").values(D, {"omega": w})
    for key in ("k_max", "eps", "beta"):
        assert np.array_equal(vals[key], getattr(a, key)), key
    assert np.array_equal(get("tc").values(D, {"omega": w})["coef"], ctl.TC_COEF)
    assert np.array_equal(dbar, 0.25 * np.array(D.vehicle.torque_max) / D.vehicle.inertia)
    pp = ctl.PX4Params()
    for key, field in (("att_p", "att_p"), ("rate_max", "rate_max"), ("rate_p", "rate_p"),
                       ("rate_i", "rate_i"), ("rate_k", "rate_k"), ("int_lim", "int_lim")):
        assert DEFAULTS[key] == getattr(pp, field), key
    assert DEFAULTS["rate_d"] == pp.rate_d[:2] and pp.rate_d[2] == 0.0
    assert DEFAULTS["yaw_weight"] == (pp.yaw_weight,)
    assert DEFAULTS["dgyro_cutoff"] == (pp.dgyro_cutoff_hz,)
    assert DEFAULTS["yaw_tq_cutoff"] == (pp.yaw_tq_cutoff_hz,)
    # a normalised unit makes what it makes through PX4's allocator, as in the module
    assert get("px4_cascade").values(D, {})["torque_scale"] == tuple(torque_authority(D.vehicle))
    with pytest.raises(KeyError, match="equal-effort rule"):
        get("tc").param_vector(D)


# ----------------------------------------------------------------------------- sequences


def _sequences(rng: np.random.Generator, n: int, steps: int) -> list[tuple]:
    """(Measurement, RefSample, h) per step for n flights of four kinds: random samples at a
    flight's own scale (1e-6 to 1: sign changes near 0, saturation at large scales); a held
    moderate error with small noise (integrators to their limits); exact zero errors every
    third step; large yaw errors and roll errors near 180 deg (PX4's yaw weighting and its
    reduced attitude's flip to the set-point; the antiparallel case is
    test_px4_antiparallel_thrust_axes')."""
    kind = np.arange(n) % 4
    scale = 10.0 ** rng.uniform(-6, 0, (n, 1))
    held_e = rng.uniform(-0.15, 0.15, (n, 3))
    held_eta = rng.uniform(-0.5, 0.5, (n, 3))
    out = []
    for k in range(steps):
        h = float(rng.choice([0.0025, 0.004, 0.01, 0.02]))
        eta_d = rng.uniform(-1.0, 1.0, (n, 3)) * np.array([0.6, 0.6, math.pi])
        eta = eta_d + rng.normal(size=(n, 3)) * scale
        omega = rng.normal(size=(n, 3)) * 3.0 * scale
        edd = rng.normal(size=(n, 3)) * 5.0 * scale
        ed_dot = rng.normal(size=(n, 3)) * scale
        held = kind == 1
        eta_d[held] = held_eta[held]
        eta[held] = held_eta[held] + held_e[held] + 1e-4 * rng.normal(size=(held.sum(), 3))
        omega[held] = 0.02 * rng.normal(size=(held.sum(), 3))
        ed_dot[held], edd[held] = 0.0, 0.0
        big = kind == 3
        yaw_err = rng.uniform(2.0, math.pi, big.sum()) * rng.choice([-1, 1], big.sum())
        eta[big, 2] = eta_d[big, 2] + yaw_err
        tilt = big & (rng.uniform(size=n) < 0.4)
        # a tilt error of 180 deg less 2e-3 or 5e-3 about world x (AttitudeControl's flip to
        # qd) or 0.05, composed with a yaw turn (so that the flip changes the result)
        eta_d[tilt] = 0.0
        tilt_angle = math.pi - rng.choice([2e-3, 5e-3, 0.05], tilt.sum())
        yaw_turn = rng.uniform(-math.pi, math.pi, tilt.sum())
        zero = np.zeros(tilt.sum())
        q_tilt = quat_mul(np.stack([np.cos(tilt_angle / 2), np.sin(tilt_angle / 2), zero, zero],
                                   -1),
                          np.stack([np.cos(yaw_turn / 2), zero, zero, np.sin(yaw_turn / 2)], -1))
        eta[tilt] = euler_from_quaternion(q_tilt)
        eta_dot = euler_rates_from_body(eta, omega)
        if k % 3 == 0:
            zero = kind == 2
            eta[zero], eta_dot[zero] = eta_d[zero], ed_dot[zero]
        meas = Measurement(eta, eta_dot, quaternion_from_euler(eta), omega)
        out.append((meas, ctl.RefSample(eta_d, ed_dot, edd), h))
    return out


def _signals(meas: Measurement, ref: ctl.RefSample) -> np.ndarray:
    """SIGNALS (26, n) of one sample."""
    parts = {"eta": meas.eta, "eta_dot": meas.eta_dot, "q": meas.q, "omega": meas.omega,
             "eta_d": ref.eta_d, "eta_d_dot": ref.eta_d_dot, "eta_d_ddot": ref.eta_d_ddot,
             "q_d": quaternion_from_euler(ref.eta_d)}
    return np.concatenate([parts[name].T for name, _, _ in SIGNALS.blocks], axis=0)


def _numpy_controller(name: str, omega: np.ndarray) -> ctl.Controller:
    if name == "px4_cascade":
        return ctl.PX4Cascade(D, omega.shape[0])
    return ctl.build_rival(name, D, omega.shape[0], omega)


def _numpy_state(name: str, c: ctl.Controller) -> np.ndarray | None:
    """The numpy controller's state in the law's layout, (size, n)."""
    if name in ("tc", "tc_explicit"):
        return c.v.T.copy()
    if name == "anftsmc":
        return c.K.T.copy()
    if name == "px4_cascade":
        return np.concatenate([c.integ.T, c.prev_omega.T, c.acc_f.T, c.sat_pos.T.astype(float),
                               c.sat_neg.T.astype(float), c.yaw_f[None, :]])
    return None


def _tc_allowance(c: ctl.ContinuousTwisting, e: np.ndarray, r: np.ndarray, h: float,
                  count: dict[str, int]) -> np.ndarray:
    """Per sample (n, 3): what TC's torque may differ by, from the implicit step of
    :func:`_root_allowance` (J times the bound on a), and the regimes counted."""
    n = e.shape[0]
    out = np.zeros((n, 3))
    k = [np.broadcast_to(x, (n, 3)) for x in (c.k1, c.k2, c.k3, c.k4)]
    for i in range(n):
        for a in range(3):
            kk = [float(x[i, a]) for x in k]
            res = tc_implicit(float(e[i, a]), float(r[i, a]), float(c.v[i, a]), h, *kk)
            count[_regime(res)] += 1
            out[i, a] = c.J[a] * _root_allowance(res, float(e[i, a]), h, kk[0], kk[1])
    return out


# ----------------------------------------------------------------------------- side by side


@pytest.mark.parametrize("name", NAMES)
def test_law_flies_as_its_numpy_class(name: str) -> None:
    law = get(name)
    rng = np.random.default_rng(21)
    n = N_FLIGHTS
    omega = 10.0 ** rng.uniform(np.log10(0.5), np.log10(40.0), (n, 3))
    ref_ctrl = _numpy_controller(name, omega)
    g = law.graphs(D)
    params = np.stack([law.param_vector(D, {"omega": omega[j]}) for j in range(n)], axis=1)
    derived = np.array(g.derive.map(n)(params))
    step = g.step.map(n)
    seq = _sequences(rng, n, N_STEPS)
    x = np.array(g.init.map(n)(_signals(seq[0][0], seq[0][1])))
    ref_ctrl.reset(seq[0][0])
    worst, raw, seen = 0.0, 0.0, {"sat": 0, "unsat": 0}
    regimes = {"A": 0, "B": 0, "C": 0, "D": 0}
    cover: dict[str, int] = {}
    for meas, ref, h in seq:
        sig = _signals(meas, ref)
        allow = np.zeros((n, 3))
        if name == "tc":
            e = meas.eta - ref.eta_d
            e = e - 2 * np.pi * np.floor((e + np.pi) / (2 * np.pi))
            allow = _tc_allowance(ref_ctrl, e, meas.eta_dot - ref.eta_d_dot, h, regimes)
        if name == "px4_cascade":
            _px4_cover(meas, ref, cover)
        before = _numpy_state(name, ref_ctrl)
        u_np = ref_ctrl.step(meas, ref, h)
        xn, out = (np.array(v) for v in step(x, sig, np.full((1, n), h), derived))
        torque, cmd = out[0:3].T, out[3:6].T
        d_t = (np.abs(torque - u_np) - allow) / np.maximum(1.0, np.abs(u_np))
        d_c = (np.abs(cmd - ref_ctrl.last["torque_cmd"]) - allow) / np.maximum(
            1.0, np.abs(ref_ctrl.last["torque_cmd"]))
        diffs = [d_t.max(), d_c.max()]
        st = _numpy_state(name, ref_ctrl)
        if st is not None:
            diffs.append(_rel(xn, st).max())
        if name == "anftsmc":
            diffs.append(_rel(out[6:9].T, ref_ctrl.last["s"]).max())
        if name == "px4_cascade":
            diffs.append(_rel(out[6:9].T, ref_ctrl.last["rate_sp"]).max())
        worst = max(worst, *diffs)
        raw = max(raw, _rel(torque, u_np).max(), _rel(cmd, ref_ctrl.last["torque_cmd"]).max())
        assert max(diffs) <= TOL, (name, diffs)
        tm = np.array(D.vehicle.torque_max)
        seen["sat"] += int(np.sum(np.abs(u_np) >= tm))
        seen["unsat"] += int(np.sum(np.abs(u_np) < tm))
        _cover(name, ref_ctrl, cover, meas, ref, before)
        x = xn
    print(f"{name}: largest difference {worst:.3g} beyond the allowance, torques {raw:.3g} "
          "(relative to max(1, |value|))")
    assert seen["sat"] > 100 and seen["unsat"] > 100, seen
    for key in _COVER[name]:
        assert cover.get(key, 0) > 0, (name, key, cover)
    if name == "tc":
        assert min(regimes.values()) > 20, regimes


_COVER = {
    "bssmc": ("s_pos", "s_neg", "layer_inside", "layer_outside"),
    "bssmc_sign": ("s_pos", "s_neg", "s_zero"),
    "tc": ("held", "moved"),
    "tc_explicit": ("held", "moved"),
    "anftsmc": ("K_max", "K_inside"),
    # the integrator limit: test_px4_integrator_reaches_its_limit (the random sequences
    # saturate the output first since a normalised unit makes PX4's torque, 3.6 N m roll)
    "px4_cascade": ("sat_flag", "yaw_large", "flip"),
}


def _cover(name: str, c: ctl.Controller, cover: dict[str, int], meas: Measurement,
           ref: ctl.RefSample, before: np.ndarray | None) -> None:
    """Count the regimes of the latest numpy step that the test must have crossed."""
    def add(key: str, mask: np.ndarray) -> None:
        cover[key] = cover.get(key, 0) + int(np.sum(mask))

    if name in ("bssmc", "bssmc_sign"):
        e = meas.eta - ref.eta_d
        e = e - 2 * np.pi * np.floor((e + np.pi) / (2 * np.pi))
        z2 = meas.eta_dot - ref.eta_d_dot + c.c1 * e
        add("s_pos", z2 > 0)
        add("s_neg", z2 < 0)
        add("s_zero", z2 == 0)
        if c.phi is not None:
            add("layer_inside", np.abs(z2) < c.phi)
            add("layer_outside", np.abs(z2) > c.phi)
    if name in ("tc", "tc_explicit"):
        saturated = np.abs(c.last["torque_cmd"]) > c.torque_max
        add("held", saturated & (c.v == before.T))  # conditional integration held v
        add("moved", c.v != before.T)
    if name == "anftsmc":
        add("K_max", c.K >= c.k_max)
        add("K_inside", (c.K > 0) & (c.K < c.k_max))
    if name == "px4_cascade":
        add("int_lim", np.abs(c.integ) >= c.int_lim)
        add("sat_flag", c.sat_pos | c.sat_neg)


def _px4_cover(meas: Measurement, ref: ctl.RefSample, cover: dict[str, int]) -> None:
    """PX4's attitude regimes of this sample: large yaw error, the reduced attitude's flip
    to qd."""
    qd = quaternion_from_euler(ref.eta_d)
    ez, ezd = ctl._dcm_z(meas.q), ctl._dcm_z(qd)
    qb = ctl._quat_between(ez, ezd)
    flip = (np.abs(qb[:, 1]) > 1 - 1e-5) | (np.abs(qb[:, 2]) > 1 - 1e-5)
    yaw = np.abs(meas.eta[:, 2] - ref.eta_d[:, 2])
    cover["yaw_large"] = cover.get("yaw_large", 0) + int(np.sum(yaw > 2.5))
    cover["flip"] = cover.get("flip", 0) + int(np.sum(flip))


def test_px4_integrator_reaches_its_limit() -> None:
    """A small held attitude error (the output below saturation) for 25 s: the rate
    integrators run into MC_*RATE_I's limit in the law as in the numpy class, step by step."""
    law, n = get("px4_cascade"), 4
    c = ctl.PX4Cascade(D, n)
    g = law.graphs(D)
    derived = np.array(g.derive.map(n)(np.stack([law.param_vector(D)] * n, axis=1)))
    step = g.step.map(n)
    sign = np.array([[1.0], [-1.0], [1.0], [-1.0]])
    eta_d = np.zeros((n, 3))
    eta = sign * np.array([0.02, -0.02, 0.06]) * np.array([[1.0], [1.0], [0.9], [0.8]])
    meas = Measurement(eta, np.zeros((n, 3)), quaternion_from_euler(eta), np.zeros((n, 3)))
    ref = ctl.RefSample(eta_d, np.zeros((n, 3)), np.zeros((n, 3)))
    h = 0.01
    x = np.array(g.init.map(n)(_signals(meas, ref)))
    c.reset(meas)
    reached = np.zeros((n, 3), dtype=bool)
    for _ in range(2500):
        u_np = c.step(meas, ref, h)
        x, out = (np.array(v) for v in step(x, _signals(meas, ref), np.full((1, n), h),
                                             derived))
        assert _rel(out[0:3].T, u_np).max() <= TOL
        assert _rel(x, _numpy_state("px4_cascade", c)).max() <= TOL
        assert not (c.sat_pos | c.sat_neg).any()  # below saturation throughout
        reached |= np.abs(c.integ) >= c.int_lim
    assert reached.all(), np.abs(c.integ)


@pytest.mark.parametrize("rate_hz, alpha", [(400.0, 0.2391), (250.0, 0.3346)])
def test_px4_d_term_low_pass_is_px4s_alpha_filter(rate_hz: float, alpha: float) -> None:
    """A body-rate step from rest: the low-passed angular acceleration after one sample is
    h / (h + 1 / (2 pi IMU_DGYRO_CUTOFF)) of the raw derivative (AlphaFilter::setCutoffFreq,
    as vehicle_angular_velocity makes xyz_derivative), in the law and in the numpy class."""
    law, n, h = get("px4_cascade"), 1, 1.0 / rate_hz
    assert h / (h + 1.0 / (2.0 * math.pi * 20.0)) == pytest.approx(alpha, abs=1e-4)
    g = law.graphs(D)
    derived = np.array(g.derive(law.param_vector(D)))
    zero, w = np.zeros((n, 3)), np.array([[0.1, -0.2, 0.3]])
    ref = ctl.RefSample(zero, zero, zero)
    rest = Measurement(zero, zero, quaternion_from_euler(zero), zero)
    moved = Measurement(zero, w, quaternion_from_euler(zero), w)
    x = np.array(g.init(_signals(rest, ref)))
    x = np.array(g.step(x, _signals(moved, ref), h, derived)[0])
    acc = law.state.offset("acc_f")
    want = alpha * w[0] / h
    assert x[acc:acc + 3, 0] == pytest.approx(want, rel=5e-4)
    c = ctl.PX4Cascade(D, n)
    c.reset(rest)
    c.step(moved, ref, h)
    assert c.acc_f[0] == pytest.approx(x[acc:acc + 3, 0], rel=TOL)


def test_px4_yaw_speed_feed_forward_is_px4s() -> None:
    """A yaw rate fed forward alone (the module's ff_mask 4, yaw_sp_move_rate): the rate
    set-point is AttitudeControl::update's, attitude_rates(q, qd) + q^-1's dcm_z times the yaw
    speed (the world z axis in the body frame at the *measured* attitude), then the limits;
    tilted attitudes with the set-point 10-30 deg away, where the set-point's angles would give
    another feed-forward (the law's before 2026-12-25: 15 % of the roll rate set-point RMS off
    PX4's own on its stock SIH log)."""
    rng = np.random.default_rng(25)
    n = 200
    eta = rng.uniform(-1.0, 1.0, (n, 3)) * np.array([0.6, 0.6, math.pi])
    eta_d = eta + rng.choice([-1.0, 1.0], (n, 3)) * rng.uniform(0.17, 0.52, (n, 3))
    yaw_rate = rng.uniform(-1.5, 1.5, n)
    law = get("px4_cascade")
    g = law.graphs(D)
    derived = np.array(g.derive.map(n)(np.stack([law.param_vector(D)] * n, axis=1)))
    zero = np.zeros((n, 3))
    ed_dot = np.stack([0 * yaw_rate, 0 * yaw_rate, yaw_rate], -1)
    q = quaternion_from_euler(eta)
    meas = Measurement(eta, zero, q, zero)
    ref = ctl.RefSample(eta_d, ed_dot, zero)
    x = np.array(g.init.map(n)(_signals(meas, ref)))
    out = np.array(g.step.map(n)(x, _signals(meas, ref), np.full((1, n), 0.004), derived)[1])
    c = ctl.PX4Cascade(D, n)
    w, qx, qy, qz = q.T
    z_body = np.stack([2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx),
                       w * w - qx * qx - qy * qy + qz * qz], -1)  # PX4: q.inversed().dcm_z()
    want = np.clip(c.attitude(q, quaternion_from_euler(eta_d)) + z_body * yaw_rate[:, None],
                   -c.rate_max, c.rate_max)
    assert np.max(np.abs(out[6:9].T - want)) <= 1e-12
    at_sp = body_from_euler_rates(eta_d, ed_dot)  # the feed-forward at the set-point's angles
    assert np.median(np.abs(at_sp - z_body * yaw_rate[:, None])[:, 0]) > 0.05


def test_px4_antiparallel_thrust_axes() -> None:
    """Thrust axes within 1e-6 of antiparallel: the reduced attitude is pi about an axis
    orthogonal to e_z (x, or y), as the numpy class takes it.  There the error rotation
    q^-1 qd_red yaw(...) is a half turn about a horizontal body axis, its w exactly 0 in
    exact arithmetic: its canonical sign, hence the rate set-point's, is the rounding's (in
    PX4 too), so the two agree to that sign."""
    rng = np.random.default_rng(11)
    n = 400
    eta_d = rng.uniform(-1.0, 1.0, (n, 3)) * np.array([1.5, 1.5, math.pi])
    eta = eta_d.copy()
    eta[:, 0] += math.pi - rng.choice([0.0, 1e-9, 1e-4, 9e-4], n)
    eta[n // 2:, 1:] = 0.0  # axis x: the flip to qd as well
    eta_d[n // 2:, 1:] = 0.0
    q, qd = quaternion_from_euler(eta), quaternion_from_euler(eta_d)
    ez, ezd = ctl._dcm_z(q), ctl._dcm_z(qd)
    assert np.all(np.sum(ez * ezd, axis=-1) < -1 + 1e-6)
    ax = np.abs(ez[: n // 2, 0])  # the orthogonal axis is about x below 0.9, y from it
    assert np.sum(ax < 0.8) > 20 and np.sum((ax > 0.8) & (ax < 0.9)) > 5 and np.sum(ax > 0.9) > 5
    qs, qds = ca.SX.sym("q", 4), ca.SX.sym("qd", 4)
    ql, qdl = [qs[i] for i in range(4)], [qds[i] for i in range(4)]
    c = ctl.PX4Cascade(D, n)
    f = ca.Function("att", [qs, qds], [
        ca.vertcat(*quat_between(CasadiOps, dcm_z(ql), dcm_z(qdl))),
        ca.vertcat(*attitude_rates(CasadiOps, ql, qdl, list(c.kp), c.yaw_w))])
    qb, rate = (np.array(v).T for v in f.map(n)(q.T, qd.T))
    assert np.max(np.abs(qb - ctl._quat_between(ez, ezd))) == 0.0
    want = c.attitude(q, qd)
    same = np.max(np.abs(rate - want), axis=1)
    flipped = np.max(np.abs(rate + want), axis=1)
    assert np.all(np.minimum(same, flipped) <= TOL * np.maximum(1.0, np.abs(want).max(axis=1)))


# ----------------------------------------------------------------------------- TC's root


def _regime(res: tuple) -> str:
    """The case of tc_implicit's solution: on a breakpoint (D), left of both (A), right of
    both (B), between them (C)."""
    _, _, y1, y2, s1, s2 = res
    if y1 == 0.0 or y2 == 0.0:
        return "D"
    return {(-1.0, -1.0): "A", (1.0, 1.0): "B"}.get((s1, s2), "C")


def _root_allowance(res: tuple, x1: float, h: float, k1: float, k2: float) -> float:
    """What tc_implicit's a may be off the exact solution by, beyond its terms' rounding.

    tc_implicit forms y1 = x1 + h y2 after the root: near y1 = 0 that cancels, so its y1 is
    off by up to delta = 4 eps (|x1| + h |y2|), and its root search sees the same rounding in
    Phi, which moves its y2 (hence y1) by as much again through the cube root's slope: its
    sig^(1/3)(y1) may be off by 3 times the cube root's change over delta there (2^(2/3)
    delta^(1/3) when |y1| <= delta, delta / (3 (|y1| - delta)^(2/3)) beyond).  The symbolic
    step computes y1 from the root's distance to its breakpoint and has no such term.
    """
    _, w, y1, y2, _, _ = res
    delta = 4.0 * EPS * (abs(x1) + h * abs(y2))
    near = 2.0 ** (2.0 / 3.0) * delta ** (1.0 / 3.0)
    dev = near if abs(y1) <= delta else min(near, delta / (3.0 * (abs(y1) - delta) ** (2 / 3)))
    scale = 1.0 + k1 * abs(y1) ** (1 / 3) + k2 * math.sqrt(abs(y2)) + abs(w)
    return 3.0 * k1 * dev + TOL * scale


def _root_inputs(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) x1, x2, v over twelve decades, a tenth of x1 and a tenth of x2 exactly 0."""
    def rs(lo: float, hi: float) -> np.ndarray:
        return rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(lo, hi, n)

    x = np.stack([rs(-12, 0.5), rs(-12, 1.5), rs(-6, 3)], axis=1)
    x[: n // 10, 0] = 0.0
    x[n // 10: n // 5, 1] = 0.0
    return x


def _exact_a(x1: float, x2: float, v: float, h: float, k: list[float], s1: float, s2: float,
             y_guess: float) -> float:
    """a of the implicit step at 60 digits, the Sign values given (cases A, B, C)."""
    mpmath.mp.dps = 60
    x1m, x2m, vm, hm = (mpmath.mpf(t) for t in (x1, x2, v, h))
    k1, k2, k3, k4 = (mpmath.mpf(t) for t in k)
    c = x2m + hm * vm
    jump = hm * hm * (k3 * s1 + k4 * s2)

    def sg(z: mpmath.mpf, p: mpmath.mpf) -> mpmath.mpf:
        return mpmath.sign(z) * abs(z) ** p

    def g(y: mpmath.mpf) -> mpmath.mpf:
        return y + hm * k1 * sg(x1m + hm * y, mpmath.mpf(1) / 3) + hm * k2 * sg(
            y, mpmath.mpf(1) / 2) + jump - c

    width = mpmath.mpf(abs(y_guess)) * mpmath.mpf("1e-9") + mpmath.mpf("1e-300")
    lo, hi = mpmath.mpf(y_guess) - width, mpmath.mpf(y_guess) + width
    while g(lo) > 0:
        lo -= 4 * (hi - lo)
    while g(hi) < 0:
        hi += 4 * (hi - lo)
    for _ in range(130):  # 1e-9 to below 1e-47 of |y|
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if g(mid) > 0 else (mid, hi)
    y = (lo + hi) / 2
    w = vm - hm * (k3 * s1 + k4 * s2)
    return float(-k1 * sg(x1m + hm * y, mpmath.mpf(1) / 3) - k2 * sg(y, mpmath.mpf(1) / 2) + w)


def test_tc_implicit_root_against_tc_implicit_and_the_exact_solution() -> None:
    """The symbolic implicit step takes tc_implicit's case and Sign values, hence w, exactly;
    its a is within _root_allowance of tc_implicit's and within 1e-13 of its terms' size of
    the exact solution (the docstring's bound: each term to a few rounding errors)."""
    syms = [ca.SX.sym(s) for s in ("x1", "x2", "v", "h", "k1", "k2", "k3", "k4")]
    f = ca.Function("tc", syms, [ca.vertcat(*implicit_step(CasadiOps, *syms))])
    rng = np.random.default_rng(7)
    n = 1500
    regimes = {"A": 0, "B": 0, "C": 0, "D": 0, "D_inside": 0}
    exact_checked, worst_exact, worst_np = 0, 0.0, 0.0
    for h in (0.0005, 0.0025, 0.02):
        for om in (0.2, 5.0, 20.0, 60.0):
            L = om**3
            k = [25.0 * L ** (2 / 3), 15.0 * L**0.5, 2.3 * L, 1.1 * L]
            x = _root_inputs(rng, n)
            got = np.array(f.map(n)(x[:, 0], x[:, 1], x[:, 2], h, *k)).T
            for j in range(n):
                res = tc_implicit(x[j, 0], x[j, 1], x[j, 2], h, *k)
                kind = _regime(res)
                regimes[kind] += 1
                if kind == "D" and (abs(res[4]) < 1.0 or abs(res[5]) < 1.0):
                    regimes["D_inside"] += 1
                # the case, the Sign values and w: tc_implicit's, exactly
                assert (got[j, 4], got[j, 5]) == (res[4], res[5]), (x[j], res, got[j])
                assert got[j, 1] == res[1]
                if kind == "D":  # closed form, operation for operation
                    assert tuple(got[j, [0, 2, 3]]) == (res[0], res[2], res[3])
                allow = _root_allowance(res, x[j, 0], h, k[0], k[1])
                d_np = abs(got[j, 0] - res[0])
                worst_np = max(worst_np, d_np / allow)
                assert d_np <= allow, (x[j], h, om, got[j, 0], res[0], allow)
                if kind != "D" and j % 10 == 0:
                    scale = (1.0 + k[0] * abs(got[j, 2]) ** (1 / 3)
                             + k[1] * math.sqrt(abs(got[j, 3])) + abs(got[j, 1]))
                    a_x = _exact_a(x[j, 0], x[j, 1], x[j, 2], h, k, res[4], res[5], got[j, 3])
                    worst_exact = max(worst_exact, abs(got[j, 0] - a_x) / scale)
                    exact_checked += 1
    print(f"tc root: {exact_checked} exact solutions, largest |a - a*| / scale "
          f"{worst_exact:.3g}; largest |a - a_numpy| / allowance {worst_np:.3g}")
    assert worst_exact <= 1e-13
    assert exact_checked > 500 and min(regimes.values()) > 100, regimes


def _newton_bound(p: tuple[float, ...], C: float, steps: int) -> float:
    """implicit_step's docstring bound on t / t* - 1 after ``steps`` Newton steps: the start
    within 1 / lam of t* (sum lam^p_i = 1, p_i the terms' least elasticities), then
    eps' <= phi_C(eps) = eps - ((1 + eps)^(C+1) - 1) / ((C + 1) (1 + eps)^C)."""
    mpmath.mp.dps = 80
    lam = mpmath.findroot(lambda x: sum(x ** mpmath.mpf(q) for q in p) - 1, 0.5)
    eps, c = 1 / lam - 1, mpmath.mpf(C)
    for _ in range(steps):
        eps = eps - ((1 + eps) ** (c + 1) - 1) / ((c + 1) * (1 + eps) ** c)
    return float(eps)


def test_tc_implicit_root_needs_its_iterations() -> None:
    """ITERATIONS Newton steps bring the docstring's worst cases (A and B: elasticities 1,
    3/2, 3 and C = 2; C: 1, 3, 3 and C = 3.5, or 3/2, 3, 3 and C = 4) below 1e-22 of t*, one
    fewer does not (the count is what the bound needs, not a margin); and fewer steps leave a
    visibly off the exact root."""
    cases = (((1.0, 1.5, 3.0), 2.0), ((1.0, 3.0, 3.0), 3.5), ((1.5, 3.0, 3.0), 4.0))
    assert max(_newton_bound(p, C, ITERATIONS) for p, C in cases) < 1e-22
    assert max(_newton_bound(p, C, ITERATIONS - 1) for p, C in cases) > 1e-12
    syms = [ca.SX.sym(s) for s in ("x1", "x2", "v", "h", "k1", "k2", "k3", "k4")]
    f = ca.Function("tc", syms, [ca.vertcat(*implicit_step(CasadiOps, *syms, iterations=3))])
    L = 20.0**3
    k = [25.0 * L ** (2 / 3), 15.0 * L**0.5, 2.3 * L, 1.1 * L]
    res = tc_implicit(0.3, 2.0, 5.0, 0.0025, *k)
    assert _regime(res) != "D"
    a3 = float(np.array(f(0.3, 2.0, 5.0, 0.0025, *k))[0, 0])
    assert abs(a3 - res[0]) > 1e-3


def test_tc_float_core_takes_the_steps_floats_rounding_needs() -> None:
    """The f32 core's ITERATIONS_F32 steps bring every case below 1e-11 of t* (float's unit
    roundoff is 6e-8; the finish's tangent adds 2 eps_5^2 < 1e-11) where one fewer leaves case
    C above 1e-6; the f32 core is built with them, the f64 core and the analysis without."""
    cases = (((1.0, 1.5, 3.0), 2.0), ((1.0, 3.0, 3.0), 3.5), ((1.5, 3.0, 3.0), 4.0))
    assert max(_newton_bound(p, C, ITERATIONS_F32) for p, C in cases) < 1e-11
    eps_before = max(_newton_bound(p, C, ITERATIONS_F32 - 1) for p, C in cases)
    assert eps_before > 1e-6 and 2 * eps_before**2 < 1e-11
    law = get("tc")
    assert law.options_for(D, "f32")["iterations"] == ITERATIONS_F32 < ITERATIONS
    assert law.options_for(D, "f64")["iterations"] == law.options(D)["iterations"] == ITERATIONS
    assert get("tc_explicit").options_for(D, "f32") == get("tc_explicit").options(D)
    from designer.codegen.law_core import render_law_c

    files = render_law_c(law, D, {"omega": (1.0, 1.0, 1.0)})
    f32, f64 = files["c/tc_f32.c"], files["c/tc_f64.c"]
    assert f32.count("powf(") == f64.count("pow(") - 3  # one cube root per axis and step
    assert f"iterations = {ITERATIONS_F32}" in files["c/tc_f32.h"]
    assert f"iterations = {ITERATIONS}" in files["c/tc_f64.h"]


# ----------------------------------------------------------------------------- sympy


# TC's implicit step and PX4's attitude loop nest selects of selects, which SympyOps' gt (a
# Piecewise) folds into one another without end: they are not built with sympy here.
SYMPY_NAMES = ("bssmc", "bssmc_sign", "tc_explicit", "anftsmc")


@pytest.mark.parametrize("name", SYMPY_NAMES)
def test_law_builds_with_sympy_and_agrees_with_casadi(name: str) -> None:
    law = get(name)
    sig = {b: list(sp.symbols(f"{b}_0:{k}", real=True)) for b, k, _ in SIGNALS.blocks}
    p = {b: list(sp.symbols(f"p_{b}_0:{k}", positive=True)) for b, k, _ in
         law.param_layout.blocks}
    x = {b: list(sp.symbols(f"x_{b}_0:{k}", real=True)) for b, k, _ in law.state.blocks}
    h = sp.Symbol("h", positive=True)
    opts = law.options(D)
    nxt, out = law.step(SympyOps, opts, x, sig, h, law.derive(SympyOps, p))
    flat_out = [e for b, _, _ in law.outputs.blocks for e in out[b]]
    flat_x = [e for b, _, _ in law.state.blocks for e in nxt[b]]
    assert all(isinstance(e, sp.Expr) for e in flat_out + flat_x)
    assert sig["eta"][0] in flat_out[0].free_symbols
    # evaluated at one point, the sympy expressions are the casadi graph's numbers
    rng = np.random.default_rng(3)
    sv = rng.normal(size=SIGNALS.size) * 0.3
    pv = np.array(law.param_vector(D, {"omega": (3.0, 4.0, 2.0)}))
    xv = rng.normal(size=law.state.size)
    hv = 0.004
    syms = ([s for b, _, _ in SIGNALS.blocks for s in sig[b]]
            + [s for b, _, _ in law.param_layout.blocks for s in p[b]]
            + [s for b, _, _ in law.state.blocks for s in x[b]] + [h])
    fn = sp.lambdify(syms, flat_out + flat_x, "numpy")
    got = np.array(fn(*sv, *pv, *xv, hv), dtype=float)
    g = law.graphs(D)
    xn, o = g.step(xv, sv, hv, g.derive(pv))
    want = np.concatenate([np.array(o).ravel(), np.array(xn).ravel()])
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12), (got, want)
