"""Independent numpy reference of the discrete-time CTSMBAADC law.

Written directly from the paper's equations (see ``docs/derivation.md``), *not* evaluated from
the symbolic graph of :mod:`designer.law`, so that agreement between the two, and with the
generated C, means something.  It shares only the order of the state vector with the law;
its attitude maths (Euler angles, quaternions) is :mod:`designer.attitude`'s.

Everything is vectorised: every array has a trailing axis of 3 (roll, pitch, yaw) and any
leading batch shape, so one call advances many independent flights (Monte-Carlo).

Two safeguards of the deployed law are written here from docs/derivation.md as well: the output
low-pass reads its state within +-torque_max ("Output low-pass"), and the sensor-consistency
gap ("Sensor consistency") re-initialises a flight whose attitude contradicts its gyro.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from designer.attitude import (
    body_from_euler_rates,
    euler_from_quaternion,
    euler_rates_from_body,
    wrap_angle,
)
from designer.design import Design
from designer.geometry import torque_authority

# Sensor consistency (docs/derivation.md): memory of the gap (s), the largest gap rate one sample
# may add (rad/s), the gap beyond which attitude and gyro disagree (rad).
GAP_WINDOW = 0.25
GAP_RATE = 2.0
GAP_BOUND = 0.15

# the State blocks in the order of designer.law.STATE, with their sizes
_BLOCKS = (("gamma0", 3), ("gamma1", 3), ("gamma2", 3), ("un", 3), ("ref", 3), ("ref_rate", 3),
           ("torque_f", 3), ("torque_m", 3), ("rate_f", 3), ("att_prev", 3), ("att_gap", 3),
           ("att_primed", 1))


def sig(x: np.ndarray, a: float) -> np.ndarray:
    """|x|^a sign(x)."""
    return np.sign(x) * np.abs(x) ** a


def sig_linear(x: np.ndarray, a: float, eps: float) -> np.ndarray:
    """sig^a with a linear zone: eps^(a-1) x for |x| < eps, sig^a(x) beyond (eps 0: sig^a)."""
    if not eps > 0.0:
        return sig(x, a)
    ax = np.abs(x)
    return np.where(ax < eps, eps ** (a - 1.0) * x, sig(x, a))


@dataclass
class State:
    """Observer, reaching-law and reference-filter state, each (..., 3)."""

    gamma0: np.ndarray
    gamma1: np.ndarray
    gamma2: np.ndarray
    un: np.ndarray
    ref: np.ndarray
    ref_rate: np.ndarray
    torque_f: np.ndarray
    torque_m: np.ndarray
    rate_f: np.ndarray
    att_prev: np.ndarray  # the previous sample's Euler angles
    att_gap: np.ndarray  # attitude change less integrated gyro, body axes
    att_primed: np.ndarray  # (..., 1): 1 once att_prev holds a previous sample

    def as_vector(self) -> np.ndarray:
        """(..., 34) in the order of designer.law.STATE."""
        return np.concatenate([getattr(self, name) for name, _ in _BLOCKS], axis=-1)

    @classmethod
    def from_vector(cls, v: np.ndarray) -> State:
        v = np.asarray(v, dtype=float)
        parts, off = [], 0
        for _, n in _BLOCKS:
            parts.append(v[..., off:off + n].copy())
            off += n
        return cls(*parts)

    def copy(self) -> State:
        return State(*(np.array(a, copy=True) for a in vars(self).values()))


class Reference:
    """The discrete-time law of one design, in numpy."""

    def __init__(self, design: Design) -> None:
        c, o, v = design.controller, design.observer, design.vehicle
        self.alpha1, self.alpha2 = c.alpha1, c.alpha2
        self.eps_e, self.eps_r = c.linear_zone
        self.k1, self.k2 = np.array(c.k1), np.array(c.k2)
        self.nu, self.mu = c.nu, c.mu
        rho = np.array(o.rho)
        # eq. 5 gains: rho1 L^(1/3), rho2 L^(1/2), rho3 L
        L = np.array(o.L_axes)
        self.l0, self.l1, self.l2 = rho[0] * np.cbrt(L), rho[1] * np.sqrt(L), rho[2] * L
        jx, jy, jz = (np.float64(j) for j in v.inertia)  # a zero gives inf, not an exception
        self.J = np.array(v.inertia)
        with np.errstate(divide="ignore", invalid="ignore"):
            self.gyro = np.array([(jy - jz) / jx, (jz - jx) / jy, (jx - jy) / jz])  # eq. 4
        self.torque_max = np.array(v.torque_max)
        self.torque_authority = torque_authority(v)
        self.un_max = c.un_max
        self.implicit = c.reaching_update == "implicit"
        self.dt_min, self.dt_max = design.loop.dt_min, design.loop.dt_max
        self.w, self.z = design.setpoint.omega, design.setpoint.zeta
        # output low-pass time constants 1/(2 pi f_c), 0: none
        self.tau_f = np.array([1.0 / (2.0 * np.pi * f) if f > 0.0 else 0.0
                               for f in c.torque_cutoff])
        # the observer's motor model (observer.torque_input "motors"), 0: none
        self.tau_m = v.motor_time_constant if o.torque_input == "motors" else 0.0
        # per axis: the law's rate is the observer's gamma0 (controller.rate_source)
        self.rate_obs = np.array([r == "observer" for r in c.rate_source])
        # D term (controller.rate_d): gain per axis, its low-pass time constant
        self.kdd = np.array(c.rate_d, dtype=float)
        self.tau_d = 1.0 / (2.0 * np.pi * c.rate_d_cutoff)

    # ---- pieces

    def f(self, eta_dot: np.ndarray) -> np.ndarray:
        """Gyroscopic term of eq. 4."""
        r = eta_dot
        prod = np.stack([r[..., 1] * r[..., 2], r[..., 0] * r[..., 2], r[..., 0] * r[..., 1]], -1)
        return self.gyro * prod

    def initial_state(self, eta: np.ndarray, eta_dot: np.ndarray) -> State:
        z = np.zeros_like(np.asarray(eta_dot, dtype=float))
        return State(
            np.array(eta_dot, dtype=float),
            z.copy(),
            z.copy(),
            z.copy(),
            np.array(eta, dtype=float),
            z.copy(),
            z.copy(),
            z.copy(),
            np.array(eta_dot, dtype=float),
            np.array(eta, dtype=float),
            z.copy(),
            np.zeros(z.shape[:-1] + (1,)),
        )

    def sensor_gap(self, st: State, eta: np.ndarray, eta_dot: np.ndarray,
                   h: float | np.ndarray) -> np.ndarray:
        """Next gap: the body-axes rotation of the attitude's change since the previous sample
        less the gyro's over h, each sample's share within +-GAP_RATE h, in a sum that forgets
        at the rate 1 / GAP_WINDOW; nothing from the first sample after an initialisation."""
        change = body_from_euler_rates(eta, wrap_angle(eta - st.att_prev) - h * eta_dot)
        share = np.clip(change, -GAP_RATE * h, GAP_RATE * h)
        return np.maximum(1.0 - h / GAP_WINDOW, 0.0) * st.att_gap + st.att_primed * share

    def core(
        self,
        st: State,
        eta: np.ndarray,
        eta_dot: np.ndarray,
        eta_d: np.ndarray,
        eta_d_dot: np.ndarray,
        eta_d_ddot: np.ndarray,
        h: float | np.ndarray,
        torque_applied: np.ndarray | None = None,
    ) -> tuple[State, dict[str, np.ndarray]]:
        """Observer + HCNTSMC + reaching law for one sample; returns new state and outputs.

        The reference-filter part of the state is passed through unchanged.  The observer is
        fed ``torque_applied`` (clamped to the saturation) when given, else the saturated
        command.
        """
        h = np.asarray(h, dtype=float)[..., None] if np.ndim(h) else float(h)
        e = wrap_angle(eta - eta_d)
        r = np.where(self.rate_obs, st.gamma0, eta_dot) - eta_d_dot
        f = self.f(eta_dot)
        # observer (eq. 5) correction terms
        lam0 = -self.l0 * sig(st.gamma0 - eta_dot, 2.0 / 3.0) + st.gamma1
        lam1 = -self.l1 * sig(st.gamma1 - lam0, 0.5) + st.gamma2
        lam2 = -self.l2 * np.sign(st.gamma2 - lam1)
        # s = e'' + ... with e'' from the observer: s_hat = u_n + Lambda0 - gamma1
        s_hat = st.un + lam0 - st.gamma1
        # eqs. 9 + 11: u = J (-f - k1 sig(e) - k2 sig(r) - d_hat + eta_d'' + u_n)
        u = self.J * (
            -f
            - self.k1 * sig_linear(e, self.alpha1, self.eps_e)
            - self.k2 * sig_linear(r, self.alpha2, self.eps_r)
            - st.gamma1
            + eta_d_ddot
            + st.un
        )
        # D term: -J k_d (r - r_f) / (h + tau_d), r_f the rate error's first-order low-pass
        u = u - self.J * self.kdd * (r - st.rate_f) / (h + self.tau_d)
        rate_f = np.where(self.kdd > 0.0,
                          st.rate_f + h / (h + self.tau_d) * (r - st.rate_f), r)
        u_sat = np.clip(u, -self.torque_max, self.torque_max)
        # eq. 12
        gain = self.nu + self.mu * np.abs(st.un)
        if self.implicit:
            c = lam0 - st.gamma1
            hk = h * gain
            sigma = np.clip((st.un + (1.0 + h * self.mu) * c) / hk, -1.0, 1.0)
            un_new = (st.un - hk * sigma) / (1.0 + h * self.mu)
        else:
            un_new = st.un + h * (-self.mu * st.un - gain * np.sign(s_hat))
        step = un_new - st.un
        step = np.where((u - u_sat) * step > 0.0, 0.0, step)  # do not wind up into saturation
        un_next = np.clip(st.un + step, -self.un_max, self.un_max)
        # output low-pass (PX4 AlphaFilter: a = h / (h + tau)); tau 0: u_sat itself
        # its state read within the current limit: a torque_max lowered since is never exceeded
        a = h / (h + self.tau_f)
        held = np.clip(st.torque_f, -self.torque_max, self.torque_max)
        u_app = np.where(self.tau_f > 0.0, held + a * (u_sat - held), u_sat)
        u_obs = u_app if torque_applied is None else np.clip(
            torque_applied, -self.torque_max, self.torque_max)
        if self.tau_m > 0.0:
            u_obs = st.torque_m + h / (h + self.tau_m) * (u_obs - st.torque_m)
        new = State(
            st.gamma0 + h * (lam0 + f + u_obs / self.J),
            st.gamma1 + h * lam1,
            st.gamma2 + h * lam2,
            un_next,
            st.ref,
            st.ref_rate,
            u_app,
            u_obs,
            rate_f,
            np.array(eta, dtype=float),
            self.sensor_gap(st, eta, eta_dot, h),
            np.ones_like(st.att_primed),
        )
        out = {"torque": u_app, "torque_cmd": u, "s_hat": s_hat, "d_hat": st.gamma1, "e": e}
        return new, out

    def filter(
        self, st: State, target: np.ndarray, h: float | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Reference filter: (eta_d, eta_d', eta_d'', next ref, next ref_rate)."""
        h = np.asarray(h, dtype=float)[..., None] if np.ndim(h) else float(h)
        acc = self.w**2 * wrap_angle(target - st.ref) - 2.0 * self.z * self.w * st.ref_rate
        rate_next = st.ref_rate + h * acc
        ref_next = wrap_angle(st.ref + h * rate_next)
        return st.ref, st.ref_rate, acc, ref_next, rate_next

    # ---- the PX4-native step (what the generated C computes)

    def measure(self, q: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        eta = euler_from_quaternion(q)
        return eta, euler_rates_from_body(eta, np.asarray(omega, dtype=float))

    def init(self, q: np.ndarray, omega: np.ndarray) -> State:
        return self.initial_state(*self.measure(q, omega))

    def step(
        self,
        st: State | None,
        q: np.ndarray,
        omega: np.ndarray,
        q_sp: np.ndarray,
        dt: float,
        landed: bool = False,
        ff_mask: int = 0,
        rate_ff: np.ndarray | None = None,
        acc_ff: np.ndarray | None = None,
        torque_applied: np.ndarray | None = None,
    ) -> tuple[State, dict[str, np.ndarray]]:
        """One controller sample from PX4-native inputs (st None: first call), with the
        semantics of ``P_step`` for valid inputs: dt outside [dt_min, dt_max] re-initialises
        the state (EDT) and is clamped; axes of ``ff_mask`` take the set-point unfiltered with
        the given rate and acceleration; while landed the torques are zero and the state held;
        a flight whose sensor gap leaves +-GAP_BOUND is re-initialised and stepped again
        (EINCONSISTENT: ``out["inconsistent"]``, per flight).
        """
        eta, eta_dot = self.measure(q, omega)
        if st is None or landed or not self.dt_min <= dt <= self.dt_max:
            st = self.initial_state(eta, eta_dot)
        new, out = self._step(st, eta, eta_dot, q_sp, dt, ff_mask, rate_ff, acc_ff,
                              torque_applied)
        bad = np.any(np.abs(new.att_gap) > GAP_BOUND, axis=-1) & (not landed)
        if bad.any():
            new2, out2 = self._step(self.initial_state(eta, eta_dot), eta, eta_dot, q_sp, dt,
                                    ff_mask, rate_ff, acc_ff, torque_applied)
            new = State(*(np.where(bad[..., None], a, b)
                          for a, b in zip(vars(new2).values(), vars(new).values(), strict=True)))
            out = {k: np.where(bad[..., None], out2[k], v) for k, v in out.items()}
        if landed:
            new = self.initial_state(eta, eta_dot)
            for k in ("torque", "torque_cmd"):
                out[k] = np.zeros_like(out[k])
        out["torque_norm"] = out["torque"] / self.torque_authority
        out["eta"] = eta
        out["inconsistent"] = bad
        return new, out

    def _step(self, st: State, eta: np.ndarray, eta_dot: np.ndarray, q_sp: np.ndarray,
              dt: float, ff_mask: int, rate_ff: np.ndarray | None, acc_ff: np.ndarray | None,
              torque_applied: np.ndarray | None) -> tuple[State, dict[str, np.ndarray]]:
        """Reference filter, feed-forward and core from a given state (no landed handling)."""
        h = min(max(dt, self.dt_min), self.dt_max)
        target = euler_from_quaternion(q_sp)
        eta_d, eta_d_dot, eta_d_ddot, ref_next, rate_next = self.filter(st, target, h)
        ff = np.array([(ff_mask >> i) & 1 for i in range(3)], dtype=bool)
        if ff.any():
            zero = np.zeros(3)
            rff = zero if rate_ff is None else np.asarray(rate_ff, dtype=float)
            aff = zero if acc_ff is None else np.asarray(acc_ff, dtype=float)
            eta_d = np.where(ff, target, eta_d)
            eta_d_dot = np.where(ff, rff, eta_d_dot)
            eta_d_ddot = np.where(ff, aff, eta_d_ddot)
            ref_next = np.where(ff, target, ref_next)
            rate_next = np.where(ff, rff, rate_next)
        if self.kdd.any() and not np.all(st.att_primed):
            # first sample after an initialisation: the D term's low-pass holds the rate error
            # about the reference filter's rate (at rest); an axis fed forward replaces that
            # rate, and the low-pass moves with it (no derivative kick)
            st = st.copy()
            st.rate_f = st.rate_f - (1.0 - st.att_primed) * (eta_d_dot - st.ref_rate)
        new, out = self.core(st, eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, h, torque_applied)
        new.ref, new.ref_rate = ref_next, rate_next
        out["eta_d"] = eta_d
        return new, out
