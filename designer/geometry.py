"""Rotor geometry of the vehicle and what PX4's control allocator makes of it.

PX4 publishes ``vehicle_torque_setpoint`` *normalised*: the allocator
(``ControlAllocationPseudoInverse``) inverts the effectiveness matrix of the rotors and scales
its roll/pitch columns by ``sqrt(|col|^2 / (n/2))`` (the larger of the two, for both) and its
yaw column by its largest entry, so that a normalised torque of 1 means a fixed fraction of the
motors' range whatever the frame size.  The torque in N m that a normalised 1 produces is then
a property of the frame, not of the controller's saturation: :func:`torque_authority`.

The design describes a symmetric X quadrotor (PX4's numbering, ``CA_ROTOR0..3``): rotors at
``arm_length`` from the centre on the diagonals, each giving ``max_motor_thrust`` at full
command and a reaction torque ``yaw_moment_coefficient`` per newton.  PX4's ``CA_ROTOR*``
positions need only have the same *shape* (the normalisation is scale-free): the SIH quad's
``CA_ROTORn_PX/PY = +-1`` with its physical 0.2 m arms gives the same commands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from designer.design import Vehicle

G = 9.80665  # m/s^2


@dataclass(frozen=True)
class Rotor:
    """One rotor: position (FRD body frame, m), thrust at full command (N), moment coefficient
    (m: reaction torque per newton, signed by the spin direction as PX4's ``CA_ROTORn_KM``)."""

    px: float
    py: float
    ct: float
    km: float


def quad_x(v: Vehicle) -> tuple[Rotor, ...]:
    """The design's X quadrotor in PX4's rotor order (front right, rear left, front left,
    rear right; the last two spin the other way)."""
    d = v.arm_length / math.sqrt(2.0)
    t, k = v.max_motor_thrust, v.yaw_moment_coefficient
    return (
        Rotor(d, d, t, k),
        Rotor(-d, -d, t, k),
        Rotor(d, -d, t, -k),
        Rotor(-d, d, t, -k),
    )


def effectiveness(rotors: tuple[Rotor, ...]) -> np.ndarray:
    """(4, n): roll, pitch, yaw torque (N m) and thrust along -z (N) per unit motor command."""
    return np.array(
        [
            [-r.py * r.ct for r in rotors],
            [r.px * r.ct for r in rotors],
            [r.km * r.ct for r in rotors],
            [r.ct for r in rotors],
        ]
    )


def px4_mix(rotors: tuple[Rotor, ...]) -> np.ndarray:
    """(n, 4): PX4's normalised mixer, motor command per unit normalised (roll, pitch, yaw,
    thrust), as ``ControlAllocationPseudoInverse::updateControlAllocationMatrixScale`` and
    ``normalizeControlAllocationMatrix`` compute it (``_normalize_rpy`` set, as for
    multicopters)."""
    mix = np.linalg.pinv(effectiveness(rotors))
    n_roll = int(np.count_nonzero(np.abs(mix[:, 0]) > 1e-3))
    n_pitch = int(np.count_nonzero(np.abs(mix[:, 1]) > 1e-3))
    s_roll = math.sqrt(float(mix[:, 0] @ mix[:, 0]) / (n_roll / 2.0)) if n_roll else 1.0
    s_pitch = math.sqrt(float(mix[:, 1] @ mix[:, 1]) / (n_pitch / 2.0)) if n_pitch else 1.0
    s_rp = max(s_roll, s_pitch)
    s_yaw = float(mix[:, 2].max())
    nz = np.abs(mix[:, 3]) > np.finfo(np.float32).eps
    s_thrust = float(np.abs(mix[:, 3]).sum() / max(int(nz.sum()), 1))
    out = mix / np.array([s_rp, s_rp, s_yaw, s_thrust])
    out[np.abs(out) < 1e-3] = 0.0
    return out


def torque_authority(v: Vehicle) -> np.ndarray:
    """N m per axis produced by a normalised torque of 1 through PX4's allocator (no motor
    saturation): what the generated code divides by.  The SIH quad: 2.828, 2.828, 0.400."""
    rotors = quad_x(v)
    auth = np.diag(effectiveness(rotors)[:3] @ px4_mix(rotors)[:, :3])
    # to 12 significant digits: the pseudo-inverse's last bits differ between LAPACK builds
    # (3.6 on one machine, 3.599999999999999 on another), and the value is printed into the
    # generated code, which must not depend on the machine that generated it
    return np.array([float(f"{a:.12g}") for a in auth])


def hover_torque(v: Vehicle, g: float = G) -> np.ndarray:
    """Largest torque per axis (N m, either sign) the motors make at hover thrust without one
    of them leaving [0, full command], through PX4's mixer; 0 where hover needs more than
    full thrust.  The SIH quad (1 kg): 1.962, 1.962, 0.196."""
    rotors = quad_x(v)
    mix = px4_mix(rotors)
    u_h = v.mass * g / (len(rotors) * v.max_motor_thrust)
    if not 0.0 <= u_h <= 1.0:
        return np.zeros(3)
    headroom = min(u_h, 1.0 - u_h)
    out = np.zeros(3)
    auth = torque_authority(v)
    for a in range(3):
        col = np.abs(mix[:, a])
        out[a] = headroom / col.max() * auth[a] if col.max() > 0 else 0.0
    return out


def thrust_to_weight(v: Vehicle, g: float = G) -> float:
    """Total full-command thrust over weight."""
    return len(quad_x(v)) * v.max_motor_thrust / (v.mass * g)
