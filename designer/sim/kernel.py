"""Compiled (numba) closed loop: the generated C of any controller + the realistic rigid plant.

One kernel (:func:`_run_block`) advances a group of flights through a range of controller
samples, sample by sample: the sensors, the controller and the metrics flight by flight, then
each plant sub-step as two loops over all the group's flights on a (rows, flights) array, which
LLVM vectorises (AVX: 4 to 8 flights per instruction).  ``threads`` > 1 splits the flights into
groups run in parallel threads (the kernel releases the GIL).

The controller is no arithmetic of the kernel's: every controller of
:data:`COMPILED_CONTROLLERS` is a generated C core (:mod:`designer.sim.cstep`) called per
flight-step through :func:`designer.sim.cstep.call_step` with what the PX4 module gives it
(the measured attitude quaternion, the filtered body rates, the set-point quaternion, dt and,
on the axes of the core's ``ff_mask``, the scenario's reference rate and acceleration): the
paper's core for CTSMBAADC (``ff_mask`` 0, its set-point filter, or 7, the reference fed
forward), the law cores of :mod:`designer.laws` for BSSMC (boundary layer and sign), TC
(implicit and explicit), ANFTSMC (``ff_mask`` 7, the exact reference the numpy rivals get,
their gains from ``rival_omega``: the equal-effort rule's,
:func:`designer.sim.rival_tuning.tuned_omega`, or per flight, one context per flight) and
PX4's cascade (law ``px4_cascade``, ``ff_mask`` 7: its body-rate feed-forward from the
reference rates), and a user's law the design names (:func:`designer.sim.cstep.design_law`,
under its own name, ``ff_mask`` 7, its gains the design's or the law's own).  The kernel
keeps a line-by-line transcription of

* :class:`designer.sim.plants.RigidBodyPlant` -- X allocation with per-motor clipping, motor lag
  (exact first-order step per sub-step, up/down constants), RK4 of ``J w' = tau - w x J w`` per
  sub-step with the torque held, quaternion exponential map, renormalisation, load gravity
  torque, external torque, angular damping; gyro noise + low-pass (first order or PX4's
  biquad); attitude jitter + delay line;
* the on-line metrics of :func:`designer.sim.simulate.simulate` (ISE, IADU, applied IADU, peak
  torque, time saturated, max error, late max error, last time outside the band, max rate), its
  divergence check every 50 samples and, with ``record``, its Trajectory (the same signals,
  d_true and d_ext derived after the run by :func:`designer.sim.simulate.trajectory`; d_hat
  where the core has that output, the paper's).

Random numbers are drawn from the same ``default_rng(seed)`` in the same order as the numpy
plant (per sample: gyro (N, 3) then attitude (N, 3), each only if that noise is on), in blocks
of samples, (samples, kinds, N, 3), so both paths see identical noise (the blocks are filled
by numba's port of numpy's ``standard_normal``, which gives the same numbers, checked by the
tests).
Floating-point operations of the plant follow the numpy expressions' order; the remaining
differences are the math library (numpy dispatches ``pow``/``arctan2``/``arcsin``/... to its
own SIMD versions on AVX-512 machines, numba calls libm) and the summation order inside ``@``
(BLAS).

Only ``kind="rigid"`` plants are compiled (the Euler plant uses
:func:`designer.sim.simulate.simulate`, where :class:`designer.sim.cstep.CCoreController`
flies the same C through ctypes).
A flight's controller and metrics are frozen once the check flags it (its plant, a lane of the
vectorised loop, runs on; the numpy path keeps integrating everything until every flight
diverged); its metrics are then meaningless, and :class:`designer.sim.simulate.Unstable` is
raised when ``check``.  The kernel also flags a flight that turns more than 0.5 rad in one
sub-step (the range of its series quaternion exponential; > 800 rad/s at the slowest
sub-step of the examples, far beyond the divergence limit of 35 rad/s).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np
from numba import njit

from designer.attitude import (
    euler_from_quaternion,
    euler_rates_from_body,
    quaternion_from_euler,
)
from designer.codegen.config import Precision
from designer.design import Design
from designer.geometry import torque_authority
from designer.sim.cstep import CONTROLLERS, PAPER_FF, CStep, call_step, flies, flown_names
from designer.sim.feed import LAYOUT_KEYS as FEED_KEYS
from designer.sim.feed import LayerStep, gaps, px4_feed, report_times, timeline
from designer.sim.plants import (
    Allocation,
    G,
    PlantConfig,
    _col,
    _load_inertia,
    gyro_coefficients,
    gyro_filter,
    make_plant,
)
from designer.sim.scenarios import Scenario, stabilisation
from designer.sim.simulate import (
    ERROR_LIMIT,
    OMEGA_LIMIT,
    Accumulated,
    SimResult,
    Unstable,
    effective_config,
    trajectory,
)

# the generated C cores the kernel flies (designer.sim.cstep): the paper's core with its
# ff_mask, the laws' cores (designer.laws) for the rivals and PX4's cascade
CTSM_VARIANTS = PAPER_FF
COMPILED_CONTROLLERS = CONTROLLERS
# share of a flight-step's work the calling thread spends drawing one flight's noise, used to
# size its own group smaller (31 / 330 ns measured alone; 0.05 gave the best 2-thread rate)
DRAW_COST = 0.05
BLOCK_VALUES = 1 << 18  # random numbers per pre-generated block (2 MB, about the L2 size)
# recorded with ``record``, 3 columns each (eta, eta_dot: true attitude and Euler rates)
REC_FIELDS = ("eta", "torque", "torque_cmd", "applied", "d_hat", "eta_dot")
# then, for the C step, the quaternion and body rates it was given (``c_q``, ``c_omega``)
_REC_CIN = 3 * len(REC_FIELDS)

# rows of the plant array P (rows, flights): state (quaternion, body rates, motor thrusts),
# motor commands (or the held torque), applied torque, the largest sub-step rotation angle of
# the sample, then the per-flight parameters.  One array, so that LLVM vectorises the
# sub-step loop (a second array would need more run-time alias checks than it allows).
_Q, _W, _TH, _CMD, _TAU, _ANG = 0, 4, 7, 11, 15, 18
# (_SG: the gyro noise level per axis, 3 rows; _KD: angular damping / J per axis, 3 rows)
_JINV, _GP, _LP, _MG, _HOVER, _KUP, _KDOWN, _SG, _SA, _KD = (19 + r for r in (
    0, 3, 6, 9, 10, 11, 12, 13, 16, 17))
_NP = 39
_QEXP_SERIES = 0.5  # rad: rotation angle below which _qexp uses the series (half < 0.25)
_C2, _C12, _C30, _C56, _C90, _C132 = (1.0 / d for d in (2.0, 12.0, 30.0, 56.0, 90.0, 132.0))
_S6, _S20, _S42, _S72, _S110, _S156 = (1.0 / d for d in (6.0, 20.0, 42.0, 72.0, 110.0, 156.0))
# metric rows of the accumulator (n, 8, 3)
_ISE, _IADU, _IADU_APP, _PEAK, _TSAT, _MAXE, _MAXE_LATE, _LAST_OUT = range(8)


# ----------------------------------------------------------------------------- helpers


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _wrap(x: float) -> float:
    two_pi = 2.0 * math.pi
    return x - two_pi * np.floor((x + math.pi) / two_pi)


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _clip(x: float, lo: float, hi: float) -> float:
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x  # nan stays nan, as numpy.clip


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _qmul(aw, ax, ay, az, bw, bx, by, bz):
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _qexp_series(vx, vy, vz, ang):
    """exp of the pure quaternion (vx, vy, vz) / 2 whose norm ``ang`` is below
    :data:`_QEXP_SERIES`: cos(half) and sin(half) / half by their Taylor series to half^12,
    the first neglected terms half^14 / 14! and half^14 / 15! (< 5e-20 at half < 0.25), i.e.
    libm's values to rounding (tests/test_sim_kernel.py checks 2 ulp), without the sin/cos
    calls and vectorisable; the numpy plant's small-angle k is kept below 1e-4."""
    half = 0.5 * ang
    x2 = half * half
    c = 1.0 - x2 * _C2 * (1.0 - x2 * _C12 * (1.0 - x2 * _C30 * (1.0 - x2 * _C56 * (
        1.0 - x2 * _C90 * (1.0 - x2 * _C132)))))
    if ang < 1e-4:
        k = 0.5 - ang * ang / 48.0
    else:
        k = 0.5 * (1.0 - x2 * _S6 * (1.0 - x2 * _S20 * (1.0 - x2 * _S42 * (1.0 - x2 * _S72 * (
            1.0 - x2 * _S110 * (1.0 - x2 * _S156))))))
    return c, k * vx, k * vy, k * vz


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _qexp(vx, vy, vz):
    ang = math.sqrt(vx * vx + vy * vy + vz * vz)
    if ang < _QEXP_SERIES:
        return _qexp_series(vx, vy, vz, ang)
    half = 0.5 * ang
    k = math.sin(half) / ang
    return math.cos(half), k * vx, k * vy, k * vz


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _euler(w, x, y, z):
    """ZYX angles of (w, x, y, z), then (sin, cos) of roll and (sin, cos) of pitch from the
    atan2/asin arguments (sin(atan2(y, x)) = y / |(x, y)|, sin(asin(c)) = c,
    cos(asin(c)) = sqrt(1 - c^2)), i.e. math.sin/cos of the angles to rounding.  Scalars
    only: an array argument costs an atomic incref/decref pair per call."""
    ry, rx = 2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)
    c = _clip(2.0 * (w * y - z * x), -1.0, 1.0)
    e0 = math.atan2(ry, rx)
    e1 = math.asin(c)
    e2 = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    rr = math.sqrt(rx * rx + ry * ry)
    if rr > 0.0:
        sr, cr = ry / rr, rx / rr
    else:  # atan2(0, 0) = 0 (or nan)
        sr, cr = math.sin(e0), math.cos(e0)
    return e0, e1, e2, sr, cr, c, math.sqrt((1.0 - c) * (1.0 + c))


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _wdot(w0, w1, w2, j0, j1, j2, g0, g1, g2, d0, d1, d2):
    """J w' = tau - kdw w - w x J w for diagonal J: tau/J - kdw/J w + gyro * (w1 w2, w0 w2,
    w0 w1) (d = kdw/J: 0 leaves tau/J exact)."""
    return (j0 - d0 * w0 + g0 * (w1 * w2), j1 - d1 * w1 + g1 * (w0 * w2),
            j2 - d2 * w2 + g2 * (w0 * w1))


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _motor_cmd(hover, u0, u1, u2, b0, b1, b2, b3, tmax):
    """Thrust command of one motor: [hover, tau] @ (row b of B_inv), clipped to [0, tmax]."""
    c = hover * b0 + u0 * b1 + u1 * b2 + u2 * b3
    return _clip(c, 0.0, tmax)


# ----------------------------------------------------------------------------- one block


@njit(cache=True, fastmath=False, error_model="numpy", nogil=True)
def _run_block(k0, k1, off, B, Binv, pconst, iconst, tmax, ref, qref, ext, tk, flags, cfn,
               lay, lu, tsu, spk, lnd, ats, auth, band, P, GS, ATT, UP, AP, ACC, MR, BAD, SC,
               CTX, INR, INI, INU, UN, OUTR, STAT, noise, rec, record):
    """Advance the group's flights over samples k0 .. k1-1 (see the module docstring).

    Per sample: (A) sensors, controller, truth metrics and motor commands, flight by flight;
    (B) the plant's sub-steps, each a motor loop and a rigid-body loop over all flights on the
    (rows, flights) array P, which LLVM vectorises (what it needs: loops from 0 to
    P.shape[1], helpers inlined, no call, no branch on an option inside, one array, few rows
    written per loop); (C) the series-range check and the applied-torque metrics.  ``off`` is
    the group's first flight in ``noise`` and ``rec``.  With the PX4 feed (``iconst[9]``) the
    step is the core's module layer, given the sample's uORB fields (:mod:`designer.sim.feed`:
    offsets ``lu``, timestamps ``tsu``, the set-point's sample ``spk``, ``lnd`` (1 landed, -1
    a lost gyro sample: no step), the allocator report's time ``ats``,
    the allocator's unallocated torque ``UN`` of the previous sample in units of ``auth``);
    on a landed sample the vehicle rests on the ground: level, its heading kept, its body
    rates zero after the plant's sub-steps.
    """
    n = P.shape[1]
    h, hs, galpha, tmax_motor = pconst[0], pconst[1], pconst[2], pconst[3]
    fb0, fb1, fb2, fa1, fa2 = pconst[4], pconst[5], pconst[6], pconst[7], pconst[8]
    biquad = iconst[10] == 2  # the gyro's low-pass: PX4's biquad (GS columns 3-8 its state)
    substeps, delay, alloc, has_load = iconst[0], iconst[1], iconst[2], iconst[3]
    gyro_on, att_on, K, kw0 = iconst[4], iconst[5], iconst[6], iconst[7]
    ffmask, px4 = iconst[8], iconst[9] != 0
    oq, ow = (lu[4], lu[5]) if px4 else (lay[0], lay[1])  # where the step's q and omega are
    ia = 1 if gyro_on else 0
    nbuf = delay + 1
    # the torque rows of B as a tuple of scalars: no array (no alias check) in the sub-step
    bm = (B[1, 0], B[1, 1], B[1, 2], B[1, 3], B[2, 0], B[2, 1], B[2, 2], B[2, 3],
          B[3, 0], B[3, 1], B[3, 2], B[3, 3])
    for k in range(k0, k1):
        j = k - k0
        win, late = flags[k, 0] != 0, flags[k, 1] != 0
        # ---------------------------------------------------------------- (A) per flight
        for i in range(n):
            if BAD[i]:
                continue
            qw, qx, qy, qz = P[_Q, i], P[_Q + 1, i], P[_Q + 2, i], P[_Q + 3, i]
            # ---- sensors (RigidBodyPlant.measure)
            sa = P[_SA, i]
            for a in range(3):
                wa = P[_W + a, i]
                gy = wa + P[_SG + a, i] * noise[j, 0, off + i, a] if gyro_on else wa
                if biquad:  # Direct Form II, as RigidBodyPlant.measure
                    d1, d2 = GS[i, 3 + a], GS[i, 6 + a]
                    d0 = gy - d1 * fa1 - d2 * fa2
                    GS[i, a] = d0 * fb0 + d1 * fb1 + d2 * fb2
                    GS[i, 3 + a], GS[i, 6 + a] = d0, d1
                else:
                    GS[i, a] = GS[i, a] + galpha * (gy - GS[i, a])
            mw, mx, my, mz = qw, qx, qy, qz
            if att_on:
                ew, ex, ey, ez = _qexp(sa * noise[j, ia, off + i, 0],
                                       sa * noise[j, ia, off + i, 1],
                                       sa * noise[j, ia, off + i, 2])
                mw, mx, my, mz = _qmul(qw, qx, qy, qz, ew, ex, ey, ez)
            if delay > 0:
                s = k % nbuf
                ATT[i, s, 0], ATT[i, s, 1], ATT[i, s, 2], ATT[i, s, 3] = mw, mx, my, mz
                s = (k - delay) % nbuf if k >= delay else 0
                mw, mx, my, mz = ATT[i, s, 0], ATT[i, s, 1], ATT[i, s, 2], ATT[i, s, 3]
            # ---- the generated C step (designer.sim.cstep), inputs as the PX4 module's
            INR[i, oq], INR[i, oq + 1], INR[i, oq + 2], INR[i, oq + 3] = mw, mx, my, mz
            for a in range(3):
                INR[i, ow + a] = GS[i, a]
            if px4:  # the uORB fields, for the module layer (designer.sim.feed)
                ks = spk[k]
                INU[i, lu[0]] = tsu[k]
                INU[i, lu[1]] = tsu[ks]
                INU[i, lu[2]] = ats[k]
                INU[i, lu[3]] = tsu[k]
                for c4 in range(4):
                    INR[i, lu[6] + c4] = qref[ks, c4]
                INR[i, lu[7]] = ref[ks, 5]
                for a in range(3):
                    INR[i, lu[8] + a] = UN[i, a]
                INI[i, lu[9]] = 1 if lnd[k] > 0 else 0
            else:
                for c4 in range(4):
                    INR[i, lay[2] + c4] = qref[k, c4]
                INR[i, lay[3]] = h
                if ffmask != 0:
                    for a in range(3):
                        INR[i, lay[4] + a] = ref[k, 3 + a]
                        INR[i, lay[5] + a] = ref[k, 6 + a]
                INI[i, lay[8]] = ffmask
            if not (px4 and lnd[k] < 0):  # a lost gyro sample: no step, the torque held
                status = call_step(cfn, CTX.ctypes.data + i * CTX.strides[0],
                                   INR.ctypes.data + i * INR.strides[0],
                                   OUTR.ctypes.data + i * OUTR.strides[0])
                if status != 0:
                    STAT[i] += 1
            if record:  # the C step's own inputs, as rounded into its struct
                for c4 in range(4):
                    rec[j, off + i, _REC_CIN + c4] = INR[i, oq + c4]
                for a in range(3):
                    rec[j, off + i, _REC_CIN + 4 + a] = INR[i, ow + a]
            for a in range(3):
                SC[i, 1, a] = OUTR[i, lay[11] + a]
                SC[i, 2, a] = OUTR[i, lay[10] + a]
                if record and lay[12] >= 0:
                    rec[j, off + i, 12 + a] = OUTR[i, lay[12] + a]
            # ---- truth and metrics (simulate)
            t0_, t1_, t2_, tsr, tcr, tsp, tcp = _euler(qw, qx, qy, qz)
            SC[i, 0, 0], SC[i, 0, 1], SC[i, 0, 2] = t0_, t1_, t2_
            ae_max = 0.0
            for a in range(3):
                ua, usa = SC[i, 1, a], SC[i, 2, a]
                ea = _wrap(SC[i, 0, a] - ref[k, a])
                ae = abs(ea)
                ae_max = max(ae_max, ae)
                if win:
                    ACC[i, _ISE, a] += ea * ea * h
                    if k > kw0:
                        ACC[i, _IADU, a] += abs(usa - UP[i, a])
                    au = abs(usa)
                    if not au <= ACC[i, _PEAK, a]:
                        ACC[i, _PEAK, a] = au
                    if abs(ua) >= tmax[a] - 1e-12:
                        ACC[i, _TSAT, a] += h
                    if not ae <= ACC[i, _MAXE, a]:
                        ACC[i, _MAXE, a] = ae
                if late and not ae <= ACC[i, _MAXE_LATE, a]:
                    ACC[i, _MAXE_LATE, a] = ae
                if ae > band[i, a]:
                    ACC[i, _LAST_OUT, a] = tk[k] + h
                UP[i, a] = usa
            w0, w1, w2 = P[_W, i], P[_W + 1, i], P[_W + 2, i]
            rate_abs = max(abs(w0), max(abs(w1), abs(w2)))
            if not rate_abs <= MR[i]:
                MR[i] = rate_abs
            if record:
                for a in range(3):
                    rec[j, off + i, a] = SC[i, 0, a]
                    rec[j, off + i, 3 + a] = SC[i, 2, a]
                    rec[j, off + i, 6 + a] = SC[i, 1, a]
                # true Euler rates (euler_rates_from_body of the truth)
                tcp = max(tcp, 0.05)
                tt = tsr * w1 + tcr * w2
                rec[j, off + i, 15] = w0 + tt * tsp / tcp
                rec[j, off + i, 16] = tcr * w1 - tsr * w2
                rec[j, off + i, 17] = tt / tcp
            # ---- motor commands (or the held torque) for the plant
            u0_, u1_, u2_ = SC[i, 2, 0], SC[i, 2, 1], SC[i, 2, 2]
            if alloc:
                hover = P[_HOVER, i]
                for m in range(4):
                    P[_CMD + m, i] = _motor_cmd(hover, u0_, u1_, u2_, Binv[m, 0], Binv[m, 1],
                                                Binv[m, 2], Binv[m, 3], tmax_motor)
                if px4:  # the allocator's report: what the clipped commands cannot make
                    for a in range(3):
                        made = 0.0
                        for m in range(4):
                            made += bm[4 * a + m] * P[_CMD + m, i]
                        UN[i, a] = (SC[i, 2, a] - made) / auth[a]
            else:
                P[_CMD, i], P[_CMD + 1, i], P[_CMD + 2, i] = u0_, u1_, u2_
            # ---- divergence check, at the numpy path's cadence (on this sample's values)
            if k % 50 == 0 or k == K - 1:
                ok = rate_abs <= OMEGA_LIMIT and ae_max <= ERROR_LIMIT
                for a in range(3):
                    ok = ok and math.isfinite(SC[i, 2, a]) and math.isfinite(SC[i, 0, a])
                if not ok:
                    BAD[i] = True
        # ---------------------------------------------------------------- (B) plant
        x0, x1, x2 = ext[k, 0], ext[k, 1], ext[k, 2]
        for _ in range(substeps):  # the options as constants: no branch inside the loops
            if alloc:
                _motors(P, bm)
                if has_load:
                    _substep(P, _TAU, True, hs, x0, x1, x2)
                else:
                    _substep(P, _TAU, False, hs, x0, x1, x2)
            elif has_load:
                _substep(P, _CMD, True, hs, x0, x1, x2)
            else:
                _substep(P, _CMD, False, hs, x0, x1, x2)
        _end_sample(P, alloc)
        if px4 and lnd[k] > 0:  # on the ground: at rest and level, the heading kept
            for i in range(n):
                yaw = _euler(P[_Q, i], P[_Q + 1, i], P[_Q + 2, i], P[_Q + 3, i])[2]
                P[_Q, i], P[_Q + 1, i] = math.cos(0.5 * yaw), 0.0
                P[_Q + 2, i], P[_Q + 3, i] = 0.0, math.sin(0.5 * yaw)
                P[_W, i], P[_W + 1, i], P[_W + 2, i] = 0.0, 0.0, 0.0
        # ---------------------------------------------------------------- (C) per flight
        for i in range(n):
            if BAD[i]:
                continue
            if not P[_ANG, i] < _QEXP_SERIES:  # > 0.5 rad in one sub-step: far beyond
                BAD[i] = True  # OMEGA_LIMIT, a diverged flight (and NaN)
                continue
            P[_ANG, i] = 0.0
            if win or record:
                for a in range(3):
                    tau = P[_TAU + a, i]
                    if win:
                        if k > kw0:
                            ACC[i, _IADU_APP, a] += abs(tau - AP[i, a])
                        AP[i, a] = tau
                    if record:
                        rec[j, off + i, 9 + a] = tau


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _motors(P, bm):
    """Motor lag of one sub-step for every flight (exact first-order step, up/down gains),
    and the torque of the new thrusts into the _TAU rows."""
    for i in range(P.shape[1]):
        kup, kdown = P[_KUP, i], P[_KDOWN, i]
        c0, c1, c2, c3 = P[_CMD, i], P[_CMD + 1, i], P[_CMD + 2, i], P[_CMD + 3, i]
        t0, t1, t2, t3 = P[_TH, i], P[_TH + 1, i], P[_TH + 2, i], P[_TH + 3, i]
        t0 = t0 + (kup if c0 > t0 else kdown) * (c0 - t0)
        t1 = t1 + (kup if c1 > t1 else kdown) * (c1 - t1)
        t2 = t2 + (kup if c2 > t2 else kdown) * (c2 - t2)
        t3 = t3 + (kup if c3 > t3 else kdown) * (c3 - t3)
        P[_TH, i], P[_TH + 1, i], P[_TH + 2, i], P[_TH + 3, i] = t0, t1, t2, t3
        P[_TAU, i] = t0 * bm[0] + t1 * bm[1] + t2 * bm[2] + t3 * bm[3]
        P[_TAU + 1, i] = t0 * bm[4] + t1 * bm[5] + t2 * bm[6] + t3 * bm[7]
        P[_TAU + 2, i] = t0 * bm[8] + t1 * bm[9] + t2 * bm[10] + t3 * bm[11]


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _substep(P, src, has_load, hs, x0, x1, x2):
    """One rigid-body sub-step for every flight (RigidBodyPlant.advance) under the torque in
    rows src.. (held torque or _motors' output): load torque, RK4 of the body rates, the
    series quaternion exponential (the largest angle of the sample is kept: beyond the
    series' range the flight is diverged).  Kept to one loop that LLVM vectorises: the
    motors are a loop of their own, which an extra set of rows here would prevent."""
    for i in range(P.shape[1]):
        qw, qx, qy, qz = P[_Q, i], P[_Q + 1, i], P[_Q + 2, i], P[_Q + 3, i]
        w0, w1, w2 = P[_W, i], P[_W + 1, i], P[_W + 2, i]
        tm0, tm1, tm2 = P[src, i], P[src + 1, i], P[src + 2, i]
        ta0, ta1, ta2 = tm0 + x0, tm1 + x1, tm2 + x2
        if has_load:
            mg = P[_MG, i]
            lp0, lp1, lp2 = P[_LP, i], P[_LP + 1, i], P[_LP + 2, i]
            d0 = mg * (2 * (qx * qz - qw * qy))
            d1 = mg * (2 * (qy * qz + qw * qx))
            d2 = mg * (1 - 2 * (qx * qx + qy * qy))
            ta0 = ta0 + (lp1 * d2 - lp2 * d1)
            ta1 = ta1 + (lp2 * d0 - lp0 * d2)
            ta2 = ta2 + (lp0 * d1 - lp1 * d0)
        gp0, gp1, gp2 = P[_GP, i], P[_GP + 1, i], P[_GP + 2, i]
        kd0, kd1, kd2 = P[_KD, i], P[_KD + 1, i], P[_KD + 2, i]
        j0, j1, j2 = ta0 * P[_JINV, i], ta1 * P[_JINV + 1, i], ta2 * P[_JINV + 2, i]
        a0, a1_, a2_ = _wdot(w0, w1, w2, j0, j1, j2, gp0, gp1, gp2, kd0, kd1, kd2)
        b0, b1, b2 = _wdot(w0 + 0.5 * hs * a0, w1 + 0.5 * hs * a1_, w2 + 0.5 * hs * a2_,
                           j0, j1, j2, gp0, gp1, gp2, kd0, kd1, kd2)
        c0_, c1_, c2_ = _wdot(w0 + 0.5 * hs * b0, w1 + 0.5 * hs * b1, w2 + 0.5 * hs * b2,
                              j0, j1, j2, gp0, gp1, gp2, kd0, kd1, kd2)
        d0_, d1_, d2_ = _wdot(w0 + hs * c0_, w1 + hs * c1_, w2 + hs * c2_,
                              j0, j1, j2, gp0, gp1, gp2, kd0, kd1, kd2)
        n0 = w0 + hs / 6.0 * (a0 + 2 * b0 + 2 * c0_ + d0_)
        n1 = w1 + hs / 6.0 * (a1_ + 2 * b1 + 2 * c1_ + d1_)
        n2 = w2 + hs / 6.0 * (a2_ + 2 * b2 + 2 * c2_ + d2_)
        P[_W, i], P[_W + 1, i], P[_W + 2, i] = n0, n1, n2
        vx, vy, vz = 0.5 * hs * (w0 + n0), 0.5 * hs * (w1 + n1), 0.5 * hs * (w2 + n2)
        ang = math.sqrt(vx * vx + vy * vy + vz * vz)
        ew, ex, ey, ez = _qexp_series(vx, vy, vz, ang)
        big = P[_ANG, i]
        P[_ANG, i] = ang if ang > big else big
        qn = _qmul(qw, qx, qy, qz, ew, ex, ey, ez)
        P[_Q, i], P[_Q + 1, i], P[_Q + 2, i], P[_Q + 3, i] = qn


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _end_sample(P, alloc):
    """After the sub-steps: renormalise the quaternion; without motors, the applied torque
    is the held one."""
    for i in range(P.shape[1]):
        qw, qx, qy, qz = P[_Q, i], P[_Q + 1, i], P[_Q + 2, i], P[_Q + 3, i]
        nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        P[_Q, i], P[_Q + 1, i], P[_Q + 2, i], P[_Q + 3, i] = qw / nq, qx / nq, qy / nq, qz / nq
        if not alloc:
            P[_TAU, i], P[_TAU + 1, i], P[_TAU + 2, i] = P[_CMD, i], P[_CMD + 1, i], P[_CMD + 2, i]


@njit(cache=True, nogil=True)
def _draw(rng, out):
    """Fill out (samples, kinds, N, 3) with rng.standard_normal(out.shape)'s numbers."""
    flat = out.reshape(-1)
    for t in range(flat.size):
        flat[t] = rng.standard_normal()


# ----------------------------------------------------------------------------- driver


def warm_up(design: Design, notify: Callable[[str], None] | None = None,
            after: float = 1.0) -> float:
    """Compile the kernel (or load it from numba's cache) with a two-sample flight; return the
    seconds it took.  ``notify`` is called once with a message if that takes longer than
    ``after`` seconds, i.e. when it compiles (first use after an install or a change)."""
    timer = None
    if notify is not None:
        timer = threading.Timer(after, notify, args=(
            "compiling the simulation kernel (first use only, about 15 s)",))
        timer.daemon = True
        timer.start()
    t0 = time.perf_counter()
    try:
        sc = replace(stabilisation(), duration=2 * design.dt)
        simulate_compiled(design, sc, PlantConfig(), n=1, check=False)
    finally:
        if timer is not None:
            timer.cancel()
    return time.perf_counter() - t0


def supported(controller: str, config: PlantConfig) -> bool:
    """Whether the compiled path covers this controller (:data:`COMPILED_CONTROLLERS` or a
    user law registered with :func:`designer.laws.register`) and plant."""
    return flies(controller) and config.kind == "rigid"


def simulate_compiled(
    design: Design,
    scenario: Scenario,
    config: PlantConfig,
    n: int = 1,
    seed: int = 0,
    record: bool = False,
    check: bool = True,
    settle_band: np.ndarray | float | None = None,
    threads: int = 1,
    controller: str = "ctsmbaadc",
    precision: Precision = "f32",
    rival_omega: np.ndarray | None = None,
) -> SimResult:
    """:func:`designer.sim.simulate.simulate` for any controller of COMPILED_CONTROLLERS (or a
    registered user law) on the rigid plant, compiled.

    ``threads`` > 1 splits the flights into that many groups advanced in parallel threads,
    block by block, the calling thread running the first (smaller) group and then drawing the
    next noise block (same numbers as one thread: the tests check bit equality).  With
    ``record`` the (K, N, 3) signals of :data:`REC_FIELDS` are returned in
    ``result.extra["record"]`` and the numpy path's Trajectory in ``result.traj``.
    A rival flies the family's gains at the bandwidths ``rival_omega`` ((3,) or (n, 3): per
    flight); the equal-effort rule's are :func:`designer.sim.rival_tuning.tuned_omega`.
    """
    cfg = effective_config(scenario, config)
    if not supported(controller, cfg):
        raise ValueError(f"no compiled path for controller {controller!r} on a "
                         f"{cfg.kind!r} plant (compiled: {flown_names()}, rigid)")
    if cfg.substeps < 1:
        raise ValueError(f"substeps = {cfg.substeps}: must be >= 1")
    h = design.dt
    hs = h / cfg.substeps
    v = design.vehicle
    # ---- per-flight plant parameters, computed with the numpy plant's expressions
    load_mass, load_pos = _col(cfg.load_mass, n, 1), _col(cfg.load_position, n, 3)
    J = np.array(v.inertia) * _col(cfg.inertia_scale, n, 3) + _load_inertia(load_mass, load_pos)
    hover = (v.mass + load_mass) * G if cfg.hover_thrust is None else np.full((n, 1),
                                                                                cfg.hover_thrust)

    def gain(tau: np.ndarray) -> np.ndarray:
        return np.where(tau > 0.0, -np.expm1(-hs / np.where(tau > 0.0, tau, 1.0)), 1.0)

    pf = np.empty((n, _NP))
    pf[:, _JINV:_JINV + 3] = 1.0 / J
    pf[:, _GP:_GP + 3] = gyro_coefficients(J)
    pf[:, _LP:_LP + 3] = load_pos
    pf[:, _MG] = (load_mass * G)[:, 0]
    pf[:, _HOVER] = np.broadcast_to(hover, (n, 1))[:, 0]
    pf[:, _KUP] = gain(_col(cfg.motor_tau_up, n, 1))[:, 0]
    pf[:, _KDOWN] = gain(_col(cfg.motor_tau_down, n, 1))[:, 0]
    pf[:, _SG:_SG + 3] = _col(cfg.gyro_noise, n, 3)
    pf[:, _SA] = _col(cfg.att_noise, n, 1)[:, 0]
    pf[:, _KD:_KD + 3] = _col(cfg.angular_damping, n, 3) * pf[:, _JINV:_JINV + 3]
    alloc = Allocation.of(design)
    gyro_on, att_on = bool(np.any(cfg.gyro_noise)), bool(np.any(cfg.att_noise))
    delay = max(int(cfg.att_delay), 0)
    a = 2.0 * np.pi * cfg.gyro_cutoff_hz * h
    galpha = 1.0 - np.exp(-a) if cfg.gyro_cutoff_hz > 0 else 1.0
    fcoef = gyro_filter(cfg, h)  # PX4's biquad with gyro_filter_order 2 (checks the order)
    # ---- scenario
    t = scenario.times(design)
    K = t.size
    eta_d, eta_d_dot, eta_d_ddot = scenario.reference(design)
    ref = np.ascontiguousarray(np.concatenate([eta_d, eta_d_dot, eta_d_ddot], axis=1))
    ext = np.zeros((K, 3))
    for d in scenario.disturbances:
        ext[(d.start <= t) & (t < d.stop)] += np.asarray(d.torque, dtype=float)
    t0, t1 = scenario.window()
    in_win = (t >= t0 - 1e-12) & (t < t1 - 1e-12)
    late = t >= 0.8 * scenario.duration
    flags = np.stack([in_win, late], axis=1).astype(np.int8)
    kw0 = int(np.argmax(in_win)) if in_win.any() else K
    band = np.deg2rad(0.1) if settle_band is None else np.asarray(settle_band, dtype=float)
    band = np.broadcast_to(band, (n, 3)).astype(float, copy=True)
    # ---- the controller: its generated C core, one context per flight (its own gains
    # where rival_omega is per flight), the set-point quaternion and the reference fed
    # forward on the axes of the core's ff_mask
    omega = None if rival_omega is None else np.asarray(rival_omega, dtype=float)
    per_flight = omega is not None and omega.ndim == 2 and omega.shape[0] > 1
    if per_flight and omega.shape[0] != n:
        raise ValueError(f"rival_omega has {omega.shape[0]} rows for {n} flights")
    cstep = CStep.of(design, precision, controller,
                     None if omega is None else omega.reshape(-1, 3)[0])
    px4 = px4_feed(cfg.feed)
    landed = scenario.landed(design)
    if landed is not None and not px4:
        raise ValueError(f"{scenario.name}: its landed phases need the PX4 feed (the module "
                         "layer's landed input)")
    qref = np.ascontiguousarray(quaternion_from_euler(eta_d))
    tmax = np.array(v.torque_max, dtype=float)  # the time-saturated metric's threshold
    pconst = np.array([h, hs, galpha, v.max_motor_thrust, *fcoef], dtype=float)
    iconst = np.array([cfg.substeps, delay, bool(cfg.allocation), bool(np.any(load_mass)),
                       gyro_on, att_on, K, kw0, cstep.ff_mask, px4, cfg.gyro_filter_order],
                      dtype=np.int64)
    # ---- state, as the numpy plant's constructor
    q0 = quaternion_from_euler(np.broadcast_to(np.asarray(scenario.initial_attitude, float),
                                               (n, 3)))
    P = np.ascontiguousarray(pf.T)  # the parameter rows; the state rows:
    P[_Q:_ANG + 1] = 0.0
    P[_Q:_Q + 4] = q0.T
    P[_TH:_TH + 4] = np.clip(alloc.thrusts(pf[:, _HOVER], np.zeros((n, 3))), 0.0,
                             v.max_motor_thrust).T
    GS = np.zeros((n, 9))  # the filtered gyro, then (biquad) its two delay elements
    ATT = np.zeros((n, delay + 1, 4))
    UP, AP = np.zeros((n, 3)), np.zeros((n, 3))
    ACC = np.zeros((n, 8, 3))
    MR = np.zeros(n)
    BAD = np.zeros(n, dtype=np.bool_)
    SC = np.zeros((n, 3, 3))  # per flight: true eta, torque_cmd, torque
    STAT = np.zeros(n, dtype=np.int64)  # samples whose C step returned a status other than OK
    lay, UN = cstep.layout_vector(), np.zeros((n, 3))
    auth = np.asarray(torque_authority(v), dtype=float)
    if px4:  # the core's module layer steps, given the uORB fields (designer.sim.feed)
        layer = LayerStep.of(design, precision, controller,
                             None if omega is None else omega.reshape(-1, 3)[0])
        CTX, INR, INI, INU = layer.buffers(n, omega if per_flight else None)
        OUTR, cfn, lu = cstep.outputs(n), layer.address, layer.layout_vector()
        tsu, spk = timeline(design, K, cfg.dt_jitter_us, cfg.setpoint_rate_hz, seed)
        lnd = np.zeros(K, dtype=np.int32)  # 1 landed, -1 a lost sample (no step)
        if landed is not None:
            lnd[:] = landed[:K]
        lost = gaps(K, cfg.dt_gap_rate, seed) & (lnd == 0)  # airborne samples only
        lnd[lost] = -1
        ats = report_times(tsu, lost)
    else:
        CTX, INR, INI, OUTR = cstep.buffers(n, omega if per_flight else None)
        INU, cfn, lu = np.zeros((n, 1), dtype=np.uint64), cstep.address, \
            np.zeros(len(FEED_KEYS), dtype=np.int64)
        tsu, spk = np.zeros(1, dtype=np.uint64), np.zeros(1, dtype=np.int64)
        lnd, ats = np.zeros(1, dtype=np.int32), np.zeros(1, dtype=np.uint64)
    # ---- flight groups, one per thread: the (rows, flights) arrays are copied per group so
    # that each is contiguous; the per-flight arrays are views (results land in them)
    # the calling thread runs group 0 and then draws the next noise block for all flights:
    # group 0 is smaller by that work (DRAW_COST per flight), so that the groups end together
    ng = max(1, min(threads, n))
    share = np.ones(ng)
    if ng > 1 and (gyro_on or att_on):
        share[0] = max(0.0, 1.0 - DRAW_COST * ng)
    bounds = np.rint(np.concatenate([[0.0], np.cumsum(share)]) / share.sum() * n).astype(int)
    groups = []
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        sl = slice(lo, hi)
        groups.append((int(lo), np.ascontiguousarray(P[:, sl]),
                       GS[sl], ATT[sl], UP[sl], AP[sl], ACC[sl], MR[sl], BAD[sl],
                       SC[sl], CTX[sl], INR[sl], INI[sl], INU[sl], UN[sl], OUTR[sl], STAT[sl]))
    # ---- noise blocks, drawn in the numpy plant's order: (samples, kinds, flights, 3)
    rng = np.random.default_rng(seed)
    nd = int(gyro_on) + int(att_on)
    m = max(1, BLOCK_VALUES // max(1, nd * n * 3))
    blocks = [(k, min(k + m, K)) for k in range(0, K, m)]
    no_noise = np.zeros((1, 1, 1, 3))

    def draw(b: tuple[int, int]) -> np.ndarray:
        if nd == 0:
            return no_noise
        out = np.empty((b[1] - b[0], nd, n, 3))
        _draw(rng, out)
        return out

    rec_all = np.zeros((K if record else 0, n, _REC_CIN + 7))
    consts = (alloc.B, alloc.B_inv, pconst, iconst, tmax, ref, qref, ext, t, flags, cfn, lay,
              lu, tsu, spk, lnd, ats, auth)

    def run(g: tuple, k0: int, k1: int, noise: np.ndarray, rec: np.ndarray) -> None:
        off, p, *state = g
        _run_block(k0, k1, off, *consts, band[off:off + p.shape[1]], p,
                   *state, noise, rec, record)

    pool = ThreadPoolExecutor(len(groups) - 1) if len(groups) > 1 else None
    try:
        noise = draw(blocks[0]) if blocks else no_noise
        for bi, (k0, k1) in enumerate(blocks):
            rec = rec_all[k0:k1] if record else rec_all
            # groups 1.. in the pool (the kernel releases the GIL), group 0 here, then the
            # next noise block
            jobs = [pool.submit(run, g, k0, k1, noise, rec) for g in groups[1:]] if pool else []
            run(groups[0], k0, k1, noise, rec)
            nxt = draw(blocks[bi + 1]) if bi + 1 < len(blocks) else None
            for f in jobs:
                f.result()
            noise = nxt
            if BAD.all():
                break
    finally:
        if pool:
            pool.shutdown(wait=True, cancel_futures=True)
    acc = Accumulated(*(ACC[:, r].copy() for r in range(8)), MR.copy())
    res = SimResult(scenario, controller, cfg, n, seed, acc)
    res.extra["unstable"] = np.flatnonzero(BAD)
    res.extra["c_status_samples"] = STAT.copy()
    res.extra["c_library"] = str(layer.lib if px4 else cstep.lib)
    res.extra["feed"] = cfg.feed
    if check and BAD.any():
        idx = np.flatnonzero(BAD)
        raise Unstable(
            f"{scenario.name}/{controller} (compiled): {idx.size} of {n} flights diverged or "
            f"gave NaN (first: {idx[:10].tolist()}, seed {seed}); max |omega| = "
            f"{np.nanmax(MR):.3g} rad/s"
        )
    if record:
        recs = {f: rec_all[:, :, 3 * c:3 * c + 3] for c, f in enumerate(REC_FIELDS)}
        res.extra["record"] = recs
        res.extra["c_inputs"] = {"q": rec_all[:, :, _REC_CIN:_REC_CIN + 4],
                                 "omega": rec_all[:, :, _REC_CIN + 4:_REC_CIN + 7],
                                 "q_sp": qref, "dt": h, "ff_mask": cstep.ff_mask}
        res.extra["t"] = t
        # the Trajectory, as the numpy path's (its plant only gives the load torque)
        q_end = np.concatenate([g[1][_Q:_Q + 4].T for g in groups])
        w_end = np.concatenate([g[1][_W:_W + 3].T for g in groups])
        rate_end = euler_rates_from_body(euler_from_quaternion(q_end), w_end)
        plant = make_plant(design, cfg, n, np.random.default_rng(0),
                           np.array(scenario.initial_attitude))
        res.traj = trajectory(design, scenario, plant, recs,
                              recs["d_hat"] if lay[12] >= 0 else None,
                              rate_end)
    return res
