"""Plants for closed-loop simulation, vectorised over a batch of N flights.

Two models, both advanced one controller period ``h`` at a time with the torque held
constant (zero-order hold) and integrated with ``substeps`` fixed sub-steps:

* :class:`EulerPlant` -- the paper's model (eq. 2): eta'' = f(eta') + (u + tau_ext)/J, with
  f the gyroscopic term of eq. 4.  Ideal actuator, exact measurements by default.
* :class:`RigidBodyPlant` -- quaternion rigid body J w' = tau - w x J w, X-frame motor
  allocation with per-motor thrust limits, first-order motor lag (separate up/down time
  constants), gyro noise + first-order low-pass, attitude-estimate noise and delay, plant
  inertia different from the controller's, and a point-mass load (gravity torque + inertia).

Frames: body FRD (x forward, y right, z down), world NED; quaternions w, x, y, z rotate body
to world.  Every random draw comes from one ``numpy.random.Generator`` passed in, in a fixed
order, so the same seed gives identical numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from designer.attitude import (
    body_from_euler_rates,
    cross,
    down_in_body,
    euler_from_quaternion,
    euler_rates_from_body,
    quat_exp,
    quat_mul,
    quaternion_from_euler,
    rotate_to_world,
)
from designer.design import Design

G = 9.81  # m/s^2


# ----------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class PlantConfig:
    """Options of the simulated plant.  Array-valued fields may be per flight: shape (N, k).

    ``inertia_scale`` multiplies the design's inertia to give the plant's (the controller keeps
    the design value), so 1.3 means the real vehicle is 30 % heavier in rotation than modelled.
    """

    kind: str = "rigid"  # "rigid" (quaternion, motors, sensors) or "euler" (paper eq. 2)
    substeps: int = 4  # integration sub-steps per controller period
    inertia_scale: tuple[float, float, float] | np.ndarray = (1.0, 1.0, 1.0)
    allocation: bool = True  # X-frame allocation and per-motor clipping (rigid only)
    motor_tau_up: float | np.ndarray = 0.0125  # s, first-order lag when thrust rises
    motor_tau_down: float | np.ndarray = 0.025  # s, ... when it falls (0: no lag)
    hover_thrust: float | None = None  # N total; None: (mass + load_mass) * g
    # rad/s, white gyro noise per sample (PX4 SITL density 3.4e-4 rad/s/sqrt(Hz) at 400 Hz);
    # a scalar, per axis (3,), per flight (N, 1) or both (N, 3)
    gyro_noise: float | tuple[float, float, float] | np.ndarray = 0.007
    gyro_cutoff_hz: float = 40.0  # low-pass on the gyro (PX4 IMU_GYRO_CUTOFF)
    # its order: 1, first order (y += (1 - exp(-2 pi fc h)) (x - y)); 2, PX4's LowPassFilter2p
    # (a Butterworth biquad by the prewarped bilinear transform, Direct Form II)
    gyro_filter_order: int = 1
    # N m s/rad, per axis or scalar: body torque -angular_damping * omega (PX4 SIH's SIH_KDW,
    # its "first order angular damper"; rigid only)
    angular_damping: float | tuple[float, float, float] | np.ndarray = 0.0
    att_noise: float | np.ndarray = 0.0002  # rad, white jitter of the (gyro-propagated) estimate
    att_delay: int = 1  # samples of delay of the attitude estimate
    load_mass: float | np.ndarray = 0.0  # kg, point mass fixed to the body
    load_position: tuple[float, float, float] | np.ndarray = (0.0, 0.225, 0.0)  # m, body FRD
    # the controller's inputs: "paper" (the core's input: the exact reference on the axes of
    # its ff_mask, the nominal dt) or "px4" (the uORB fields through the core's generated
    # module layer, as the PX4 module passes them; compiled rigid plant only: designer.sim.feed)
    feed: str = "paper"
    setpoint_rate_hz: float = 50.0  # "px4" feed: attitude set-points published (and held)
    dt_jitter_us: float = 0.0  # "px4" feed: Gaussian jitter of the gyro timestamps (us)
    dt_gap_rate: float = 0.0  # "px4" feed: fraction of gyro samples lost (no step, next dt 2h)

    def with_(self, **kw: object) -> PlantConfig:
        return replace(self, **kw)


def ideal_config(kind: str = "euler") -> PlantConfig:
    """No noise, no delay, no motor lag, no inertia error: the nominal checks."""
    return PlantConfig(
        kind=kind, gyro_noise=0.0, att_noise=0.0, att_delay=0, motor_tau_up=0.0,
        motor_tau_down=0.0, allocation=False,
    )


def gyro_filter(cfg: PlantConfig, h: float) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of the gyro low-pass at the sample period ``h``, Direct Form II:
    w0 = x - a1 w1 - a2 w2, y = b0 w0 + b1 w1 + b2 w2.  Order 1: (alpha, 0, 0, alpha - 1, 0),
    alpha = 1 - exp(-2 pi fc h).  Order 2: PX4's LowPassFilter2p, the Butterworth biquad of
    the bilinear transform prewarped at fc (w = tan(pi fc h), c = 1 + sqrt(2) w + w^2; b0 = w^2
    / c, b1 = 2 b0, b2 = b0, a1 = 2 (w^2 - 1) / c, a2 = (1 - sqrt(2) w + w^2) / c), disabled
    (a pass-through) as PX4 disables it when fc <= 0 or fc >= half the sample rate."""
    fc = float(cfg.gyro_cutoff_hz)
    if cfg.gyro_filter_order not in (1, 2):
        raise ValueError(f"gyro_filter_order = {cfg.gyro_filter_order}: must be 1 or 2")
    if cfg.gyro_filter_order == 1:
        alpha = 1.0 - np.exp(-2.0 * np.pi * fc * h) if fc > 0 else 1.0
        return float(alpha), 0.0, 0.0, float(alpha) - 1.0, 0.0
    if fc <= 0.0 or fc >= 0.5 / h:
        return 1.0, 0.0, 0.0, 0.0, 0.0
    w = np.tan(np.pi * fc * h)
    r2 = np.sqrt(2.0)  # 2 cos(pi / 4)
    c = 1.0 + r2 * w + w * w
    b0 = w * w / c
    return float(b0), float(2.0 * b0), float(b0), float(2.0 * (w * w - 1.0) / c), \
        float((1.0 - r2 * w + w * w) / c)


def filter_noise_gain(coef: tuple[float, float, float, float, float]) -> float:
    """The standard deviation of unit white noise through the (stable) filter of
    :func:`gyro_filter`'s coefficients: the root of the sum of its impulse response's
    squares."""
    b0, b1, b2, a1, a2 = coef
    w1 = w2 = total = 0.0
    x = 1.0
    for _ in range(100000):
        w0 = x - a1 * w1 - a2 * w2
        y = b0 * w0 + b1 * w1 + b2 * w2
        total += y * y
        w1, w2, x = w0, w1, 0.0
        if abs(w1) + abs(w2) < 1e-18:
            break
    return math.sqrt(total)


def _col(x: float | np.ndarray, n: int, k: int) -> np.ndarray:
    """Broadcast a scalar, (k,), (N,) or (N, k) value to (N, k) (a 1-D array of length
    k = N is taken as (k,))."""
    a = np.asarray(x, dtype=float)
    if a.ndim == 1 and a.shape[0] == n and (k == 1 or n != k):
        a = a[:, None]
    return np.broadcast_to(a, (n, k)).astype(float, copy=True)


# ----------------------------------------------------------------------------- measurements


@dataclass
class Measurement:
    """What a controller sees at one sample, each (N, ...)."""

    eta: np.ndarray  # ZYX Euler angles (rad)
    eta_dot: np.ndarray  # Euler-angle rates (rad/s)
    q: np.ndarray  # attitude quaternion w, x, y, z
    omega: np.ndarray  # body rates (rad/s)


_I0, _I1 = [1, 0, 0], [2, 2, 1]


def rate_products(r: np.ndarray) -> np.ndarray:
    """(r_y r_z, r_x r_z, r_x r_y)."""
    return r[..., _I0] * r[..., _I1]


def gyro_coefficients(J: np.ndarray) -> np.ndarray:
    """((Jy - Jz) / Jx, (Jz - Jx) / Jy, (Jx - Jy) / Jz) of diagonal inertias J (..., 3): the
    gyroscopic coefficients of J w' = tau - w x J w, and of f in eq. 4."""
    J = np.asarray(J, dtype=float)
    jx, jy, jz = J[..., 0], J[..., 1], J[..., 2]
    return np.stack([(jy - jz) / jx, (jz - jx) / jy, (jx - jy) / jz], axis=-1)


# ----------------------------------------------------------------------------- allocation


@dataclass(frozen=True)
class Allocation:
    """X-frame quadrotor (PX4 quad_x numbering): thrusts <-> [T, tau_x, tau_y, tau_z].

    Motors at 45, 225, 315, 135 deg from the nose (1 front-right, 2 rear-left, 3 front-left,
    4 rear-right), spinning CCW, CCW, CW, CW.  A thrust T_i along -z at (x_i, y_i) gives
    tau = (-y_i T_i, x_i T_i, s_i k T_i) with s_i = +1 for CCW rotors and k the yaw moment
    coefficient (m).
    """

    arm_length: float
    yaw_coefficient: float
    max_thrust: float
    B: np.ndarray = field(init=False, repr=False, compare=False)
    B_inv: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        ang = np.deg2rad([45.0, 225.0, 315.0, 135.0])
        x, y = self.arm_length * np.cos(ang), self.arm_length * np.sin(ang)
        spin = np.array([1.0, 1.0, -1.0, -1.0])
        B = np.stack([np.ones(4), -y, x, spin * self.yaw_coefficient])
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "B_inv", np.linalg.inv(B))

    @classmethod
    def of(cls, design: Design) -> Allocation:
        v = design.vehicle
        return cls(v.arm_length, v.yaw_moment_coefficient, v.max_motor_thrust)

    def thrusts(self, collective: float | np.ndarray, torque: np.ndarray) -> np.ndarray:
        """Unclipped motor thrusts (N, 4) for a collective thrust and torques (N, 3)."""
        col = np.broadcast_to(np.asarray(collective, dtype=float), torque.shape[:-1])[..., None]
        wrench = np.concatenate([col, torque], axis=-1)
        return wrench @ self.B_inv.T

    def wrench(self, thrusts: np.ndarray) -> np.ndarray:
        """[T, tau_x, tau_y, tau_z] (N, 4) of motor thrusts (N, 4)."""
        return thrusts @ self.B.T


# ----------------------------------------------------------------------------- plants


def _load_inertia(mass: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Diagonal of m (|r|^2 I - r r^T) for a point mass (products of inertia neglected)."""
    r2 = np.sum(pos * pos, axis=-1, keepdims=True)
    return mass * (r2 - pos * pos)


class _PlantBase:
    def __init__(self, design: Design, config: PlantConfig, n: int, rng: np.random.Generator):
        self.design, self.cfg, self.n, self.rng = design, config, n, rng
        self.J_ctrl = np.array(design.vehicle.inertia)
        self.load_mass = _col(config.load_mass, n, 1)
        self.load_pos = _col(config.load_position, n, 3)
        self.J = self.J_ctrl * _col(config.inertia_scale, n, 3) + _load_inertia(
            self.load_mass, self.load_pos
        )
        self.J_inv = 1.0 / self.J
        self.gyro = gyro_coefficients(self.J)
        self.h = design.dt
        self.t = 0.0

    def load_torque(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque of the point load about the body origin: r x (m g R^T e_z)."""
        return cross(self.load_pos, self.load_mass * G * down_in_body(q))


class EulerPlant(_PlantBase):
    """Paper eq. 2 with state (eta, eta'), RK4 sub-steps, torque ZOH over the period."""

    def __init__(
        self, design: Design, config: PlantConfig, n: int, rng: np.random.Generator,
        eta0: np.ndarray, eta_dot0: np.ndarray | None = None,
    ) -> None:
        super().__init__(design, config, n, rng)
        self.eta = np.broadcast_to(np.asarray(eta0, dtype=float), (n, 3)).copy()
        z = np.zeros((n, 3)) if eta_dot0 is None else eta_dot0
        self.eta_dot = np.broadcast_to(np.asarray(z, dtype=float), (n, 3)).copy()
        self.applied = np.zeros((n, 3))
        self._delayed: list[tuple[np.ndarray, np.ndarray]] = []

    def f(self, r: np.ndarray) -> np.ndarray:
        return self.gyro * rate_products(r)

    def acc(self, eta: np.ndarray, r: np.ndarray, tau: np.ndarray) -> np.ndarray:
        ext = self.load_torque(quaternion_from_euler(eta)) if self._has_load else 0.0
        return self.f(r) + (tau + ext + self._ext) / self.J

    @property
    def _has_load(self) -> bool:
        return bool(np.any(self.load_mass))

    def measure(self) -> Measurement:
        eta, eta_dot = self.eta.copy(), self.eta_dot.copy()
        cfg = self.cfg
        if np.any(cfg.att_noise):
            eta = eta + _col(cfg.att_noise, self.n, 1) * self.rng.standard_normal((self.n, 3))
        if np.any(cfg.gyro_noise):
            eta_dot = eta_dot + _col(cfg.gyro_noise, self.n, 3) * self.rng.standard_normal(
                (self.n, 3)
            )
        if cfg.att_delay > 0:
            self._delayed.append((eta, eta_dot))
            if len(self._delayed) > cfg.att_delay:
                eta, eta_dot = self._delayed.pop(0)
            else:
                eta, eta_dot = self._delayed[0]
        q = quaternion_from_euler(eta)
        return Measurement(eta, eta_dot, q, body_from_euler_rates(eta, eta_dot))

    def advance(self, torque: np.ndarray, ext_torque: np.ndarray | float = 0.0) -> None:
        """Hold ``torque`` (N, 3) (+ external torque, N m) for one period."""
        self._ext = ext_torque
        self.applied = torque
        hs = self.h / self.cfg.substeps
        e, r = self.eta, self.eta_dot
        for _ in range(self.cfg.substeps):
            a1 = self.acc(e, r, torque)
            r2 = r + 0.5 * hs * a1
            a2 = self.acc(e + 0.5 * hs * r, r2, torque)
            r3 = r + 0.5 * hs * a2
            a3 = self.acc(e + 0.5 * hs * r2, r3, torque)
            r4 = r + hs * a3
            a4 = self.acc(e + hs * r3, r4, torque)
            e = e + hs / 6.0 * (r + 2 * r2 + 2 * r3 + r4)
            r = r + hs / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        self.eta, self.eta_dot = e, r
        self.t += self.h

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        """True (eta, eta')."""
        return self.eta, self.eta_dot

    _ext: np.ndarray | float = 0.0


class RigidBodyPlant(_PlantBase):
    """Quaternion rigid body with motors and sensors (see module docstring).

    Per sub-step: motor thrusts relax exactly toward their clipped commands (first-order, time
    constant up or down), the resulting torque plus the load's gravity torque is held, omega
    advances with RK4 of J w' = tau - kdw w - w x J w (kdw: ``angular_damping``), and q with
    the exponential map of the mean body rate over the sub-step (second order, exactly unit
    norm).
    """

    def __init__(
        self, design: Design, config: PlantConfig, n: int, rng: np.random.Generator,
        eta0: np.ndarray, omega0: np.ndarray | None = None,
    ) -> None:
        super().__init__(design, config, n, rng)
        self.q = quaternion_from_euler(np.broadcast_to(np.asarray(eta0, dtype=float), (n, 3)))
        w0 = np.zeros((n, 3)) if omega0 is None else omega0
        self.omega = np.broadcast_to(np.asarray(w0, dtype=float), (n, 3)).copy()
        self.alloc = Allocation.of(design)
        v = design.vehicle
        total = v.mass + self.load_mass
        hover = total * G if config.hover_thrust is None else np.full((n, 1), config.hover_thrust)
        self.hover = np.broadcast_to(hover, (n, 1))[:, 0]
        self.tau_up = _col(config.motor_tau_up, n, 1)
        self.tau_down = _col(config.motor_tau_down, n, 1)
        self._lag_k: tuple[np.ndarray, np.ndarray] | None = None
        self.thrust = self.alloc.thrusts(self.hover, np.zeros((n, 3)))
        self.thrust = np.clip(self.thrust, 0.0, v.max_motor_thrust)
        self.damping = bool(np.any(config.angular_damping))
        self.damp_j = _col(config.angular_damping, n, 3) * self.J_inv
        # gyro low-pass and attitude delay line
        a = 2.0 * np.pi * config.gyro_cutoff_hz * self.h
        self.gyro_alpha = 1.0 - np.exp(-a) if config.gyro_cutoff_hz > 0 else 1.0
        self.gyro_state = self.omega.copy()
        coef = gyro_filter(config, self.h)  # (checks the order)
        self.biquad = coef if config.gyro_filter_order == 2 else None
        if self.biquad is not None:  # its delay elements at the steady state of omega
            _, _, _, a1, a2 = self.biquad
            self.gyro_w = [self.omega / (1.0 + a1 + a2), self.omega / (1.0 + a1 + a2)]
        self._att: list[np.ndarray] = []
        self.applied = np.zeros((n, 3))  # actual motor torque at the end of the last period

    # ---- actuators

    def motor_commands(self, torque: np.ndarray) -> np.ndarray:
        cmd = self.alloc.thrusts(self.hover, torque)
        return np.clip(cmd, 0.0, self.design.vehicle.max_motor_thrust)

    def _lag(self, thrust: np.ndarray, cmd: np.ndarray, hs: float) -> np.ndarray:
        """Exact first-order step over hs toward cmd, time constant up or down."""
        if self._lag_k is None:

            def gain(tau: np.ndarray) -> np.ndarray:
                return np.where(tau > 0.0, -np.expm1(-hs / np.where(tau > 0.0, tau, 1.0)), 1.0)

            self._lag_k = (gain(self.tau_up), gain(self.tau_down))
        k_up, k_down = self._lag_k
        return thrust + np.where(cmd > thrust, k_up, k_down) * (cmd - thrust)

    def _wdot(self, w: np.ndarray, tau_over_j: np.ndarray) -> np.ndarray:
        # J w' = tau - kdw w - w x J w for diagonal J: w'_x = tau_x/Jx - kdw_x/Jx w_x
        # + (Jy - Jz)/Jx w_y w_z, ...
        if self.damping:
            return tau_over_j - self.damp_j * w + self.gyro * rate_products(w)
        return tau_over_j + self.gyro * rate_products(w)

    # ---- sensors

    def measure(self) -> Measurement:
        cfg, n = self.cfg, self.n
        gyro = self.omega
        if np.any(cfg.gyro_noise):
            gyro = gyro + _col(cfg.gyro_noise, n, 3) * self.rng.standard_normal((n, 3))
        if self.biquad is None:
            self.gyro_state = self.gyro_state + self.gyro_alpha * (gyro - self.gyro_state)
        else:
            b0, b1, b2, a1, a2 = self.biquad
            w1, w2 = self.gyro_w
            w0 = gyro - w1 * a1 - w2 * a2
            self.gyro_state = w0 * b0 + w1 * b1 + w2 * b2
            self.gyro_w = [w0, w1]
        q = self.q
        if np.any(cfg.att_noise):
            dv = _col(cfg.att_noise, n, 1) * self.rng.standard_normal((n, 3))
            q = quat_mul(q, quat_exp(dv))
        if cfg.att_delay > 0:
            self._att.append(q)
            q = self._att.pop(0) if len(self._att) > cfg.att_delay else self._att[0]
        eta = euler_from_quaternion(q)
        omega = self.gyro_state.copy()
        return Measurement(eta, euler_rates_from_body(eta, omega), q, omega)

    def advance(self, torque: np.ndarray, ext_torque: np.ndarray | float = 0.0) -> None:
        """Hold the torque demand (N, 3) for one period (+ external body torque, N m)."""
        hs = self.h / self.cfg.substeps
        cmd = self.motor_commands(torque) if self.cfg.allocation else None
        w, q = self.omega, self.q
        has_load = bool(np.any(self.load_mass))
        for _ in range(self.cfg.substeps):
            if self.cfg.allocation:
                self.thrust = self._lag(self.thrust, cmd, hs)
                tau_m = self.alloc.wrench(self.thrust)[:, 1:]
            else:
                tau_m = torque
            tau = tau_m + ext_torque
            if has_load:
                tau = tau + self.load_torque(q)
            tj = tau * self.J_inv
            k1 = self._wdot(w, tj)
            k2 = self._wdot(w + 0.5 * hs * k1, tj)
            k3 = self._wdot(w + 0.5 * hs * k2, tj)
            k4 = self._wdot(w + hs * k3, tj)
            w_new = w + hs / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            q = quat_mul(q, quat_exp(0.5 * hs * (w + w_new)))
            w = w_new
        self.q = q / np.linalg.norm(q, axis=-1, keepdims=True)
        self.omega = w
        self.applied = tau_m
        self.t += self.h

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        """True (eta, eta')."""
        eta = euler_from_quaternion(self.q)
        return eta, euler_rates_from_body(eta, self.omega)

    def angular_momentum_world(self) -> np.ndarray:
        return rotate_to_world(self.q, self.J * self.omega)

    def kinetic_energy(self) -> np.ndarray:
        return 0.5 * np.sum(self.J * self.omega**2, axis=-1)


def make_plant(
    design: Design, config: PlantConfig, n: int, rng: np.random.Generator, eta0: np.ndarray
) -> EulerPlant | RigidBodyPlant:
    """The plant of ``config.kind`` with N flights starting at rest at ``eta0`` (rad)."""
    if config.substeps < 1:
        raise ValueError(f"substeps = {config.substeps}: must be >= 1")
    if config.kind == "euler":
        return EulerPlant(design, config, n, rng, eta0)
    if config.kind == "rigid":
        return RigidBodyPlant(design, config, n, rng, eta0)
    raise ValueError(f"plant kind = {config.kind!r}: must be 'euler' or 'rigid'")
