"""The module layer (<core>_module.{h,c}): every decision the PX4 module makes about the core's
inputs is generated C, checked here against the rules docs/px4.md states (an oracle written
from those rules, not from the C), and the module's .cpp only passes uORB fields to it."""

from __future__ import annotations

import ctypes
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from designer.design import default_design
from designer.layer_build import CModule, layer_library

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "generated"
D = default_design()
DT = D.dt
STALE = 0.1  # s
CORE = "ctsm_f32"

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> Path:
    files = {p.name: p.read_text() for p in (GEN / "c").glob(f"{CORE}*")}
    return layer_library(files, CORE, tmp_path_factory.mktemp("layer"))


def _q(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


class Oracle:
    """The layer's rules (docs/px4.md, the module layer) for the paper's core: dt from the
    timestamps, the yaw feed-forward and its slope, the achieved torque's freshness."""

    def __init__(self, authority: np.ndarray, acc_max: float) -> None:
        self.authority, self.acc_max = authority, acc_max
        self.reset()

    def reset(self) -> None:
        self.last = 0
        self.seen = 0
        self.change = 0
        self.rate_prev = 0.0
        self.acc = 0.0
        self.torque_norm = np.zeros(3)
        self.published = False

    def _setpoint(self, rate: float, t: int) -> None:
        if not math.isfinite(rate):
            self.acc, self.change = 0.0, 0
            return
        if self.change == 0 or t <= self.change:
            self.acc, self.rate_prev, self.change = 0.0, rate, t
            return
        since = t - self.change
        if abs(rate - self.rate_prev) > 1e-6:
            self.acc = 0.0
            if since < STALE * 1e6:
                acc = (rate - self.rate_prev) / (since * 1e-6)
                self.acc = min(max(acc, -self.acc_max), self.acc_max)
            self.rate_prev, self.change = rate, t
        elif since >= STALE * 1e6:
            self.acc = 0.0

    def prepare(self, s: dict) -> dict:
        t = s["timestamp_sample"]
        dt = DT if self.last == 0 else ((t - self.last) * 1e-6 if t > self.last else 0.0)
        self.last = s["timestamp_sample"]
        if s["setpoint_timestamp"] != self.seen:
            self._setpoint(s["yaw_sp_move_rate"], s["setpoint_timestamp"])
        self.seen = s["setpoint_timestamp"]
        rate = s["yaw_sp_move_rate"]
        ff = math.isfinite(rate) and abs(rate) > 1e-4
        a_ts, now = s["allocator_timestamp"], s["now"]
        fresh = a_ts != 0 and self.published and now >= a_ts and \
            now - a_ts < 2 * int(DT * 1e6) + 1000
        achieved = self.torque_norm - np.asarray(s["unallocated_torque"])
        use = fresh and bool(np.all(np.isfinite(achieved)))
        return {"dt": dt, "ff_mask": 4 if ff else 0, "rate_ff": rate if ff else 0.0,
                "acc_ff": self.acc if ff else 0.0, "use_applied": int(use),
                "torque_applied": achieved * self.authority if fresh else np.zeros(3),
                "landed": int(bool(s["landed"]))}


def _samples(rng: np.random.Generator, n: int) -> list[dict]:
    """Gyro samples as PX4 gives them: jittered timestamps with a repeat, a reversal and a gap;
    set-points at 50 Hz with a piecewise-linear yaw rate (and one NaN); allocator reports
    mostly one sample old, some stale; landed at the start and for a while in the middle."""
    out, t, sp_t, rate = [], 1_000_000, 0, 0.0
    for k in range(n):
        t += int(DT * 1e6) + int(rng.integers(-150, 150))
        if k == 40:
            t -= int(DT * 1e6)  # repeated timestamp
        if k == 80:
            t -= 3 * int(DT * 1e6)  # reversed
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
        stale = rng.random() < 0.15
        a_ts = 0 if k < 5 else (t - (80_000 if stale else int(DT * 1e6)))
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


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_inputs_follow_the_documented_rules(lib: Path, seed: int) -> None:
    m = CModule(lib, "f32", CORE, DT, STALE)
    assert m.last_status == 0
    authority = np.array(m.params.torque_authority[:], dtype=float)
    acc_max = m.params.torque_max[2] / m.params.J[2]
    ref = Oracle(authority, acc_max)
    seen = {"ff": 0, "acc": 0, "applied": 0, "edt": 0, "stale_alloc": 0}
    for k, s in enumerate(_samples(np.random.default_rng(seed), 260)):
        x = m.sample(**s)
        snapshot = m.Module.from_buffer_copy(m.m)
        got = m.prepare(x)
        ctypes.memmove(ctypes.byref(m.m), ctypes.byref(snapshot), ctypes.sizeof(m.m))
        want = ref.prepare(s)
        out = m.step(x)
        assert got.dt == pytest.approx(want["dt"], rel=1e-6, abs=1e-9), k
        assert got.ff_mask == want["ff_mask"] and got.landed == want["landed"], k
        assert got.rate_ff[2] == pytest.approx(want["rate_ff"], rel=1e-6), k
        assert got.acc_ff[2] == pytest.approx(want["acc_ff"], rel=2e-5, abs=1e-6), k
        assert got.use_applied == want["use_applied"], k
        if want["use_applied"]:
            np.testing.assert_allclose(got.torque_applied[:], want["torque_applied"],
                                       rtol=1e-5, atol=1e-7)
        for axis in (0, 1):
            assert got.rate_ff[axis] == 0.0 and got.acc_ff[axis] == 0.0
        status = m.last_status
        rejected = status not in (0, 5, 7)
        if rejected:
            ref.reset()
        else:
            ref.torque_norm, ref.published = out["torque_norm"].copy(), True
        assert m.m.published == int(not rejected)
        seen["ff"] += want["ff_mask"] != 0
        seen["acc"] += want["acc_ff"] != 0.0
        seen["applied"] += want["use_applied"]
        seen["edt"] += status == 5
        seen["stale_alloc"] += s["allocator_timestamp"] != 0 and not want["use_applied"]
    # the sequence exercised every rule
    assert all(v > 0 for v in seen.values()), seen


def test_settings_are_checked(lib: Path) -> None:
    for dt, stale in ((0.0, STALE), (float("nan"), STALE), (DT, 0.0), (DT, float("inf"))):
        m = CModule(lib, "f32", CORE, dt, stale)
        assert m.last_status == 2 and m.m.core.configured == 0, (dt, stale)
    m = CModule(lib, "f32", CORE, DT, STALE)
    assert m.set_params(list(_params(m)), float("nan")) == 2
    assert m.m.stale_timeout == int(STALE * 1e6)
    assert m.set_params(list(_params(m)), 0.25) == 0 and m.m.stale_timeout == 250_000


def _params(m: CModule) -> list[float]:
    from designer.build import _get_struct
    return _get_struct(m.params, m.layouts.params)


def test_reset_forgets_the_history(lib: Path) -> None:
    m = CModule(lib, "f32", CORE, DT, STALE)
    s = _samples(np.random.default_rng(0), 20)
    for x in s[:15]:
        m.step(m.sample(**x))
    assert m.m.last_sample != 0 and m.m.published == 1
    m.reset()
    assert (m.m.last_sample, m.m.published, m.m.yaw_change_time, m.m.core.initialized) == \
        (0, 0, 0, 0)
    assert list(m.m.last_torque_norm) == [0.0, 0.0, 0.0]
    assert m.prepare(m.sample(**s[15])).dt == pytest.approx(DT)


# ----------------------------------------------------------------------------- the .cpp


def _function(cpp: str, name: str) -> str:
    start = cpp.index(f"::{name}(")
    return cpp[start:cpp.index("\n}\n", start)]


def test_the_module_does_no_control_arithmetic() -> None:
    """control_step() of the committed module passes fields to the layer: no arithmetic
    operator (beyond a loop counter) and none of the old decisions' names."""
    cpp = (GEN / "px4" / D.module.name / "CtsmAttControl.cpp").read_text()
    body = re.sub(r"//[^\n]*", "", _function(cpp, "control_step"))
    body = body.replace("i++", "")
    ops = re.findall(r"\s[-+*/]\s|\w\s*[*/]\s*\w|\s[-+*/]=", body)
    assert ops == [], ops
    code = re.sub(r"//[^\n]*", "", cpp)
    for word in ("yaw_acc", "1e-6f", "_last_timestamp_sample", "achieved =", "fminf", "fmaxf"):
        assert word not in code, word
    for word in ("torque_authority", "fabsf", "NOMINAL_DT", "ff_mask", "dt"):
        assert not re.search(rf"\b{word}\b", body), word
    assert f"{CORE}_module_step(&_module, &input, &_output)" in body
    assert f'#include "{CORE}_module.h"' in (GEN / "px4" / D.module.name /
                                               "CtsmAttControl.hpp").read_text()
