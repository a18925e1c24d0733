"""The module layer held to its documented rules (docs/px4.md, "The module layer").

:class:`Oracle` is written from those rules, not from the C: dt from the gyro timestamps
(nominal after a reset, 0 for a repeated or reversed one), the yaw feed-forward while
``|yaw_sp_move_rate| > 1e-4`` with its slope between changes as the acceleration (held for the
stale timeout, clamped to ``torque_max[2] / J[2]``), the achieved torque from a fresh allocator
report (younger than 2 nominal periods + 1 ms, after a published step), landed as given.
:func:`samples` makes gyro sequences as PX4 gives them, with every case the rules name
(jitter, a repeat, a reversal, a gap, a NaN rate, stale and non-finite reports, landed
spans); :func:`check_layer` steps a compiled layer (:class:`designer.layer_build.CModule`)
through them and compares the core input it builds with the oracle's, sample by sample.
``designer verify`` runs it on every layer of an output; tests/test_module_layer.py too.
"""

from __future__ import annotations

import ctypes
import math
import re
from dataclasses import dataclass, field

import numpy as np

from designer.layer_build import CModule

EDT, EINCONSISTENT = 5, 7  # the statuses whose outputs are valid (besides OK)
_FLAG = re.compile(r"#define [A-Z0-9_]+_MODULE_(YAW_FF|YAW_ACC_FF|APPLIED) ([01])")


@dataclass(frozen=True)
class Rules:
    """What a layer does, from its header's ``<M>_MODULE_*`` flags, and its settings."""

    yaw_ff: bool
    yaw_acc_ff: bool
    applied: bool
    dt: float  # s, nominal
    stale: float  # s


def rules_of(header: str, dt: float, stale: float) -> Rules:
    """The flags a layer header states (ValueError if one is missing)."""
    flags = {k: v == "1" for k, v in _FLAG.findall(header)}
    missing = {"YAW_FF", "YAW_ACC_FF", "APPLIED"} - set(flags)
    if missing:
        raise ValueError(f"module layer header without {', '.join(sorted(missing))}")
    return Rules(flags["YAW_FF"], flags["YAW_ACC_FF"], flags["APPLIED"], dt, stale)


@dataclass
class Oracle:
    """The layer's rules, state by state."""

    rules: Rules
    authority: np.ndarray  # N m per normalised torque
    acc_max: float
    last: int = 0
    seen: int = 0
    change: int = 0
    rate_prev: float = 0.0
    acc: float = 0.0
    torque_norm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    published: bool = False

    def reset(self) -> None:
        self.last = self.seen = self.change = 0
        self.rate_prev = self.acc = 0.0
        self.torque_norm, self.published = np.zeros(3), False

    def _setpoint(self, rate: float, t: int) -> None:
        stale_us = self.rules.stale * 1e6
        if not math.isfinite(rate):
            self.acc, self.change = 0.0, 0
            return
        if self.change == 0 or t <= self.change:
            self.acc, self.rate_prev, self.change = 0.0, rate, t
            return
        since = t - self.change
        if abs(rate - self.rate_prev) > 1e-6:
            self.acc = 0.0
            if since < stale_us:
                acc = (rate - self.rate_prev) / (since * 1e-6)
                self.acc = min(max(acc, -self.acc_max), self.acc_max)
            self.rate_prev, self.change = rate, t
        elif since >= stale_us:
            self.acc = 0.0

    def prepare(self, s: dict) -> dict:
        """The core input the rules give for sample ``s`` (advances the history)."""
        r = self.rules
        t = s["timestamp_sample"]
        dt = r.dt if self.last == 0 else ((t - self.last) * 1e-6 if t > self.last else 0.0)
        self.last = t
        rate = s["yaw_sp_move_rate"]
        if r.yaw_acc_ff and s["setpoint_timestamp"] != self.seen:
            self._setpoint(rate, s["setpoint_timestamp"])
        self.seen = s["setpoint_timestamp"]
        ff = r.yaw_ff and math.isfinite(rate) and abs(rate) > 1e-4
        a_ts, now = s["allocator_timestamp"], s["now"]
        fresh = r.applied and a_ts != 0 and self.published and now >= a_ts and \
            now - a_ts < 2 * int(r.dt * 1e6) + 1000
        achieved = self.torque_norm - np.asarray(s["unallocated_torque"])
        use = fresh and bool(np.all(np.isfinite(achieved)))
        return {"dt": dt, "ff_mask": 4 if ff else 0, "rate_ff": rate if ff else 0.0,
                "acc_ff": self.acc if ff and r.yaw_acc_ff else 0.0, "use_applied": int(use),
                "torque_applied": achieved * self.authority if fresh else np.zeros(3),
                "landed": int(bool(s["landed"]))}


def _q(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def samples(rng: np.random.Generator, n: int, dt: float) -> list[dict]:
    """Gyro samples as PX4 gives them: jittered timestamps with a repeat, a reversal and a gap;
    set-points at 1/8 of the loop rate with a piecewise-linear yaw rate (and one NaN);
    allocator reports one to 32 periods old (fresh and stale on either side of the window), one
    non-finite; landed at the start
    and for a while in the middle."""
    period = int(dt * 1e6)
    out, t, sp_t, rate = [], 1_000_000, 0, 0.0
    for k in range(n):
        t += period + int(rng.integers(-period // 16, period // 16 + 1))
        if k == 40:
            t -= period  # repeated timestamp
        if k == 80:
            t -= 3 * period  # reversed
        if k == 120:
            t += 60_000  # a gap
        if k % 8 == 0:
            sp_t = t - 300
            if k % 48 == 0:
                rate = float(rng.uniform(-1.0, 1.0)) if rng.random() < 0.8 else 0.0
            else:
                rate += float(rng.uniform(-0.05, 0.05))
            if k == 160:
                rate = float("nan")
            elif k == 168:
                rate = 0.3
        # a report 1 or 2 periods old is fresh (< 2 periods + 1 ms), 3, 4 or 32 are not
        age = int(rng.choice([1, 1, 1, 2, 3, 4, 32]))
        a_ts = 0 if k < 5 else t - age * period
        unalloc = rng.uniform(-0.05, 0.05, 3) * (rng.random() < 0.5)
        if k == 200:
            unalloc = np.array([np.nan, 0.0, 0.0])
        out.append({"timestamp_sample": t, "setpoint_timestamp": sp_t,
                    "allocator_timestamp": a_ts, "now": t + 200,
                    "q": _q(0.01 * math.sin(0.05 * k)),
                    "omega": list(rng.normal(0.0, 0.05, 3)), "q_sp": _q(0.2),
                    "yaw_sp_move_rate": rate, "unallocated_torque": list(unalloc),
                    "landed": int(k < 10 or 60 <= k < 70)})
    return out


@dataclass
class LayerCheck:
    """What :func:`check_layer` found: mismatches (empty: the rules hold) and counts of the
    cases exercised."""

    mismatches: list[str] = field(default_factory=list)
    seen: dict[str, int] = field(default_factory=dict)
    steps: int = 0

    @property
    def ok(self) -> bool:
        return not self.mismatches


def _close(a: float, b: float, rel: float, tol: float) -> bool:
    return abs(a - b) <= tol + rel * abs(b)


def check_layer(m: CModule, rules: Rules, seeds: tuple[int, ...] = (1, 2, 3),
                n: int = 260) -> LayerCheck:
    """Step ``m`` (a freshly initialised layer of the paper's core or a law's) through
    :func:`samples` of each seed and compare the core input it builds with the oracle's."""
    p = m.params
    names = {f[0] for f in type(p)._fields_}
    authority = np.array(p.torque_authority[:], float) if "torque_authority" in names \
        else np.ones(3)
    acc_max = p.torque_max[2] / p.J[2] if {"torque_max", "J"} <= names else 0.0
    out = LayerCheck(seen={"feed-forward": 0, "acceleration": 0, "applied": 0, "EDT": 0,
                           "stale report": 0})
    for seed in seeds:
        m.reset()
        ref = Oracle(rules, authority, acc_max)
        for k, s in enumerate(samples(np.random.default_rng(seed), n, rules.dt)):
            x = m.sample(**s)
            snapshot = m.Module.from_buffer_copy(m.m)
            got = m.prepare(x)
            ctypes.memmove(ctypes.byref(m.m), ctypes.byref(snapshot), ctypes.sizeof(m.m))
            want = ref.prepare(s)
            res = m.step(x)
            out.steps += 1
            where = f"seed {seed}, sample {k}"
            checks = (
                ("dt", _close(got.dt, want["dt"], 1e-6, 1e-9)),
                ("ff_mask", got.ff_mask == want["ff_mask"]),
                ("landed", got.landed == want["landed"]),
                ("rate_ff[2]", _close(got.rate_ff[2], want["rate_ff"], 1e-6, 0.0)),
                ("acc_ff[2]", _close(got.acc_ff[2], want["acc_ff"], 2e-5, 1e-6)),
                ("use_applied", got.use_applied == want["use_applied"]),
                ("roll/pitch feed-forward", got.rate_ff[0] == got.rate_ff[1] == 0.0
                 and got.acc_ff[0] == got.acc_ff[1] == 0.0),
            )
            if want["use_applied"]:
                checks += (("torque_applied", bool(np.allclose(
                    got.torque_applied[:], want["torque_applied"], rtol=1e-5, atol=1e-7))),)
            out.mismatches += [f"{where}: {name}" for name, ok in checks if not ok]
            rejected = m.last_status not in (0, EDT, EINCONSISTENT)
            if rejected:
                ref.reset()
            else:
                ref.torque_norm, ref.published = res["torque_norm"].copy(), True
            if m.m.published != int(not rejected):
                out.mismatches.append(f"{where}: published")
            out.seen["feed-forward"] += want["ff_mask"] != 0
            out.seen["acceleration"] += want["acc_ff"] != 0.0
            out.seen["applied"] += want["use_applied"]
            out.seen["EDT"] += m.last_status == EDT
            out.seen["stale report"] += rules.applied and s["allocator_timestamp"] != 0 \
                and not want["use_applied"]
    return out


def layer_files(rels: list[str], prefix: str) -> list[tuple[str, str]]:
    """(layer path, precision) of every ``<prefix>_<precision>_module.c`` among ``rels``."""
    pat = re.compile(rf"(?:^|/){re.escape(prefix)}_(f32|f64)_module\.c$")
    return [(r, pat.search(r).group(1)) for r in sorted(rels) if pat.search(r)]  # type: ignore[union-attr]
