"""Verify a generated tree: its manifest, then the C against the law on many random states.

Every file listed in ``.designer-manifest`` must still have its sha256 (a one-byte edit of any
generated file fails, naming it), and every copy of the C core of the design's ``c_prefix``
(``c/<prefix>_{f32,f64}.c`` and the PX4 module's ``px4/<module>/<prefix>_f32.c``: the copy
that flies) is compiled and compared.  Each distinct core is compiled once per content and
kept in the cache folder (:func:`designer.build.cached_shared`); a copy whose bytes (and its
headers') are those of one already compared is said to be so and shares its results.

Both precisions are compiled with the strict flags (:mod:`designer.build`) and driven through
ctypes on :func:`random_cases` (generic states, first call, landed, zero and tiny errors, yaw
near +-180 deg, pitch near the cos-clamp, large rates, dt outside its clamp).  Each case is
compared with

* the casadi graph ``graphs.step`` evaluated numerically in double (the printed definition), and
* the independent numpy reference :class:`designer.reference.Reference` when it is available.

Inputs are rounded to the C precision before the references see them, so the measured error
is the C arithmetic's own.  The error measure of a value is ``|c - ref| / max(1, |ref|)``
(absolute below 1, relative above) over every output and next-state entry.

Pass criterion, per entry: ``|c - ref| <= TOLERANCE * max(1, |ref|) + SPREAD_FACTOR * spread``
where ``spread`` (:func:`sensitivity`) is how far the double answer moves under a few ulps of
input noise: the law is not Lipschitz at some points (sig^a with a < 1 near 0, asin near pitch
+-90 deg), so a fixed bound would be either loose everywhere or violated there.  In f32 only,
observer sign steps lost to cancellation are counted and excused (:func:`sign_flips`).
"""

from __future__ import annotations

import ctypes
import hashlib
import re
import tempfile
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi as ca
import numpy as np

from designer import cache
from designer.attitude import euler_from_quaternion, quaternion_from_euler, wrap_angle
from designer.build import (
    EDT,
    OK,
    PAPER_LAYOUTS,
    BuildError,
    CController,
    CoreLayouts,
    cached_shared,
    shared_key,
    translation_unit,
)
from designer.codegen.c_core import PRECISIONS
from designer.codegen.config import CConfig, Precision
from designer.codegen.output import MANIFEST, read_manifest
from designer.design import Design
from designer.law import (
    DERIVED,
    OUTPUTS,
    PARAMS,
    STATE,
    TORQUE_OUTPUTS,
    Graphs,
    Layout,
    build_graphs,
    params_vector,
)
from designer.layer_build import CModule, layer_library
from designer.layer_verify import check_layer, layer_files, rules_of
from designer.reference import Reference, State

DERIVED_LAM = DERIVED.offset("lam")

# Base tolerance on |c - ref| / max(1, |ref|), on top of the case's own conditioning (spread).
TOLERANCE: dict[Precision, float] = {"f64": 1e-12, "f32": 1e-4}

CATEGORIES = ("generic", "first_call", "zero_error", "tiny_error", "landed", "yaw_wrap",
              "pitch_clamp", "large_rates", "dt_clamp")


@dataclass
class Cases:
    """A batch of one-step test cases (n along the first axis)."""

    x: np.ndarray  # (n, 18) state before the step (ignored when not initialized)
    initialized: np.ndarray  # (n,) bool
    q: np.ndarray  # (n, 4)
    omega: np.ndarray  # (n, 3)
    q_sp: np.ndarray  # (n, 4)
    dt: np.ndarray  # (n,)
    landed: np.ndarray  # (n,) bool
    category: np.ndarray  # (n,) str

    @property
    def n(self) -> int:
        return len(self.dt)

    def rounded(self, precision: Precision) -> Cases:
        """The cases with every real rounded to the precision (what the C sees)."""
        if precision == "f64":
            return self
        r = lambda a: a.astype(np.float32).astype(np.float64)  # noqa: E731
        return Cases(r(self.x), self.initialized, r(self.q), r(self.omega), r(self.q_sp),
                     r(self.dt), self.landed, self.category)


def random_cases(design: Design, n: int, seed: int = 0, graphs: Graphs | None = None) -> Cases:
    """``n`` cases cycling through :data:`CATEGORIES` (deterministic for a seed)."""
    g = graphs or build_graphs(design)
    rng = np.random.default_rng(seed)
    cat = np.array([CATEGORIES[i % len(CATEGORIES)] for i in range(n)])
    is_ = {c: cat == c for c in CATEGORIES}

    # attitude: half uniformly random rotations, half from Euler angles
    qg = rng.normal(size=(n, 4))
    qg /= np.linalg.norm(qg, axis=1, keepdims=True)
    eta = np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.45, 1.45, n),
                    rng.uniform(-np.pi, np.pi, n)], axis=1)
    m = is_["yaw_wrap"]
    side = rng.choice([-1.0, 1.0], n)
    eta[m, 2] = side[m] * (np.pi - 10.0 ** rng.uniform(-4, -1, m.sum()))
    m = is_["pitch_clamp"]
    eta[m, 1] = rng.choice([-1.0, 1.0], m.sum()) * rng.uniform(1.48, 1.5707, m.sum())
    q = quaternion_from_euler(eta)
    use_g = (rng.uniform(size=n) < 0.5) & (is_["generic"] | is_["first_call"] | is_["landed"])
    q[use_g] = qg[use_g]
    q *= rng.choice([-1.0, 1.0], (n, 1))  # both quaternion signs

    omega = rng.normal(scale=1.0, size=(n, 3))
    m = is_["large_rates"]
    omega[m] = rng.choice([-1.0, 1.0], (m.sum(), 3)) * rng.uniform(
        5.0, design.loop.gyro_max, (m.sum(), 3))

    # setpoint: near the attitude, sometimes anywhere, exactly it for zero errors
    eta_sp = wrap_angle(eta + rng.normal(scale=0.3, size=(n, 3)))
    eta_sp[:, 1] = np.clip(eta_sp[:, 1], -1.5, 1.5)
    m = is_["yaw_wrap"]  # the other side of +-180 deg
    eta_sp[m, 2] = -side[m] * (np.pi - 10.0 ** rng.uniform(-4, -1, m.sum()))
    q_sp = quaternion_from_euler(eta_sp)
    far = rng.uniform(size=n) < 0.2
    q_sp[far] = qg[rng.permutation(n)][far]
    zero = is_["zero_error"]
    q_sp[zero] = q[zero]

    # state around the one the measurement initialises to
    x0 = np.array(g.init.map(n)(q.T, omega.T)).T
    un_max = design.controller.un_max
    x = x0.copy()
    x[:, 0:3] += rng.normal(scale=0.5, size=(n, 3))
    x[:, 3:6] = rng.normal(scale=3.0, size=(n, 3))
    x[:, 6:9] = rng.normal(scale=10.0, size=(n, 3))
    x[:, 9:12] = rng.uniform(-un_max, un_max, (n, 3))
    x[:, 12:15] = wrap_angle(x0[:, 12:15] + rng.normal(scale=0.3, size=(n, 3)))
    x[:, 15:18] = rng.normal(scale=1.0, size=(n, 3))
    o_f = STATE.offset("torque_f")  # output low-pass and motor model: torques within saturation
    x[:, o_f:o_f + 6] = rng.uniform(-1.0, 1.0, (n, 6)) * np.tile(design.vehicle.torque_max, 2)
    m = is_["large_rates"]
    x[m, 6:9] *= 10.0
    # within half the observer-state bounds (beyond them P_step says ESTATE: tested apart)
    derived = np.array(g.derive(ca.DM(params_vector(design)))).ravel()
    bound = 0.5 * derived[DERIVED.offset("x_bound"):DERIVED.offset("x_bound") + 9]
    x[:, 0:9] = np.clip(x[:, 0:9], -bound, bound)
    m = is_["tiny_error"]  # attitude, rate and observer errors of 1e-9 .. 1e-3
    tiny = lambda k: rng.choice([-1.0, 1.0], (m.sum(), k)) * 10.0 ** rng.uniform(-9, -3, (m.sum(), k))  # noqa: E731,E501
    x[m, 12:15] = wrap_angle(x0[m, 12:15] + tiny(3))
    x[m, 15:18] = tiny(3)
    x[m, 0:3] = x0[m, 0:3] + tiny(3)
    x[m, 3:6] = tiny(3)
    x[m, 6:9] = tiny(3)
    x[m, 9:12] = tiny(3)

    initialized = ~(is_["first_call"] | is_["zero_error"])
    landed = is_["landed"] | (is_["first_call"] & (rng.uniform(size=n) < 0.3))
    dt = design.dt * rng.uniform(0.8, 1.25, n)
    m = is_["dt_clamp"]
    dt[m] = rng.choice([0.0, 1e-6, design.loop.dt_max * 3.0, 1.0], m.sum())
    return Cases(x, initialized, q, omega, q_sp, dt, landed, cat)


# ----------------------------------------------------------------------------- references


def dt_outside(cases: Cases, params: list[float]) -> np.ndarray:
    """(n,) cases whose dt is outside [dt_min, dt_max]: P_step resets, clamps and says EDT."""
    lo, hi = params[PARAMS.offset("dt_min")], params[PARAMS.offset("dt_max")]
    return (cases.dt < lo) | (cases.dt > hi)


def expected_status(cases: Cases, params: list[float]) -> np.ndarray:
    """(n,) the status P_step must return on the cases (inputs are finite and plausible)."""
    return np.where(dt_outside(cases, params), EDT, OK)


def _zero_torques(y: np.ndarray, landed: np.ndarray) -> np.ndarray:
    """Outputs with the torques of landed cases zeroed (what P_step does while landed)."""
    y = y.copy()
    for name in TORQUE_OUTPUTS:
        off = OUTPUTS.offset(name)
        y[landed, off:off + 3] = 0.0
    return y


_MAPPED: dict[tuple[int, int], tuple[ca.Function, ca.Function]] = {}


def evaluate(fn: ca.Function, args: list[np.ndarray]) -> list[np.ndarray]:
    """``fn`` on n cases at once: each argument (n, rows of that input), each result
    (n, rows of that output).  casadi's numerical evaluation of the graph, fed and read through
    its buffer interface (no conversion to DM and back)."""
    n = len(args[0])
    hit = _MAPPED.get((id(fn), n))
    if hit is None or hit[0] is not fn:
        hit = _MAPPED[(id(fn), n)] = (fn, fn.map(n))
    mapped = hit[1]
    if len(args) != fn.n_in():
        raise ValueError(f"{fn.name()}: {fn.n_in()} inputs, got {len(args)}")
    # an (n, rows) C-ordered array is the (rows, n) column-major matrix casadi reads
    ins = [np.ascontiguousarray(np.broadcast_to(a.reshape(n, -1), (n, fn.nnz_in(i))),
                                dtype=float) for i, a in enumerate(args)]
    outs = [np.zeros((n, fn.nnz_out(i))) for i in range(fn.n_out())]
    buf, trigger = mapped.buffer()
    for i, a in enumerate(ins):
        buf.set_arg(i, memoryview(a))
    for i, a in enumerate(outs):
        buf.set_res(i, memoryview(a))
    trigger()
    return outs


def graph_reference(
    graphs: Graphs, params: list[float], cases: Cases
) -> tuple[np.ndarray, np.ndarray]:
    """(x_next, outputs), (n, STATE.size) and (n, OUTPUTS.size), of P_step semantics on the
    casadi graphs."""
    n = cases.n
    derived = np.array(graphs.derive(ca.DM(params))).ravel()
    (x_init,) = evaluate(graphs.init, [cases.q, cases.omega])
    use_init = (~cases.initialized) | cases.landed | dt_outside(cases, params)
    x = np.where(use_init[:, None], x_init, cases.x)
    z3 = np.zeros((n, 3))
    xn, y = evaluate(graphs.step, [x, cases.q, cases.omega, cases.q_sp, cases.dt, z3, z3, z3,
                                   z3, np.zeros(n), np.broadcast_to(derived, (n, derived.size))])
    xn = np.where(cases.landed[:, None], x_init, xn)
    return xn, _zero_torques(y, cases.landed)


def numpy_reference(design: Design, cases: Cases) -> tuple[np.ndarray, np.ndarray]:
    """(x_next, outputs) of :class:`designer.reference.Reference`."""
    ref = Reference(design)
    eta, eta_dot = ref.measure(cases.q, cases.omega)
    init = ref.initial_state(eta, eta_dot).as_vector()
    params = params_vector(design)
    use_init = (~cases.initialized) | cases.landed | dt_outside(cases, params)
    st = State.from_vector(np.where(use_init[:, None], init, cases.x))
    h = np.clip(cases.dt, design.loop.dt_min, design.loop.dt_max)
    eta_d, eta_d_dot, eta_d_ddot, ref_next, rate_next = ref.filter(
        st, euler_from_quaternion(cases.q_sp), h)
    new, out = ref.core(st, eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, h)
    new.ref, new.ref_rate = ref_next, rate_next
    out["torque_norm"] = out["torque"] / ref.torque_authority
    out["eta"], out["eta_d"] = eta, eta_d
    xn = np.where(cases.landed[:, None], init, new.as_vector())
    y = np.concatenate([out[name] for name, _, _ in OUTPUTS.blocks], axis=1)
    return xn, _zero_torques(y, cases.landed)


def run_c(
    ctrl: CController, params: list[float], cases: Cases
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(status, x_next, outputs) of one ``P_step`` per case on a compiled controller.

    One context, initialised with ``params``; before each case its state and ``initialized``
    flag are set from the case (the rest of the context carries over).  The inputs and outputs
    are numpy arrays laid out as ``P_input`` and ``P_output``, passed by address."""
    n = cases.n
    code = ctrl.init(params)
    if code != OK:
        raise RuntimeError(f"P_init rejected the parameters: {ctrl.status_name(code)}")
    s = ctrl.structs
    inp = np.zeros(n, dtype=np.dtype(s.Input))  # every optional input absent (zero)
    inp["q"], inp["omega"], inp["q_sp"] = cases.q, cases.omega, cases.q_sp
    inp["dt"], inp["landed"] = cases.dt, cases.landed
    out = np.zeros(n, dtype=np.dtype(s.Output))
    x = np.ascontiguousarray(cases.x, dtype=np.dtype(s.real))
    if x.shape[1:] != (STATE.size,):
        raise ValueError(f"cases.x: {x.shape[1:]} state entries, expected {STATE.size}")
    xn = np.empty_like(x)
    status = np.zeros(n, dtype=int)
    step = ctrl.lib[f"{ctrl.config.symbol_prefix}_step"]  # a new handle: argtypes of its own
    step.restype, step.argtypes = ctypes.c_int, [ctypes.c_void_p] * 3
    ctx = ctrl.ctx
    at, size = ctypes.addressof(ctx), x.strides[0]
    at_x = at + type(ctx).x.offset
    x_at, xn_at, in_at, out_at = (a.ctypes.data for a in (x, xn, inp, out))
    move = ctypes.memmove
    for k, init in enumerate(cases.initialized.tolist()):
        move(at_x, x_at + k * size, size)
        ctx.initialized = int(init)
        status[k] = step(at, in_at + k * inp.strides[0], out_at + k * out.strides[0])
        move(xn_at + k * size, at_x, size)
    y = np.concatenate([out[name].reshape(n, -1) for name, _, _ in OUTPUTS.blocks], axis=1)
    return status, xn.astype(float), y.astype(float)


# ----------------------------------------------------------------------------- comparison

# Perturbation used to measure the conditioning of each case: every real input, state entry and
# parameter scaled by (1 + PERTURB_ULPS * eps * u), u ~ U(-1, 1), PERTURB_SAMPLES times.
PERTURB_ULPS = 4.0
PERTURB_SAMPLES = 8
SPREAD_FACTOR = 2.0
EPS: dict[Precision, float] = {"f32": 2.0**-24, "f64": 2.0**-53}


RefFn = Callable[[list[float], Cases], tuple[np.ndarray, np.ndarray]]


def sensitivities(
    refs: dict[str, RefFn], bases: dict[str, tuple[np.ndarray, np.ndarray]],
    params: list[float], cases: Cases, precision: Precision, seed: int = 1,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """:func:`sensitivity` of several references on the same perturbed inputs; ``bases`` are
    their answers on the unperturbed ones."""
    rng = np.random.default_rng(seed)
    out = {name: (np.zeros_like(bases[name][0]), np.zeros_like(bases[name][1]))
           for name in refs}
    rel = PERTURB_ULPS * EPS[precision]
    for _ in range(PERTURB_SAMPLES):
        p = lambda a: a * (1.0 + rel * rng.uniform(-1.0, 1.0, np.shape(a)))  # noqa: E731
        pc = Cases(p(cases.x), cases.initialized, p(cases.q), p(cases.omega), p(cases.q_sp),
                   p(cases.dt), cases.landed, cases.category)
        pp = list(p(np.array(params)))
        for name, ref in refs.items():
            a, b = ref(pp, pc)
            (sx, sy), (xr, yr) = out[name], bases[name]
            out[name] = np.maximum(sx, np.abs(a - xr)), np.maximum(sy, np.abs(b - yr))
    return out


def sensitivity(
    graphs: Graphs, params: list[float], cases: Cases, precision: Precision, seed: int = 1,
    reference: RefFn | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-entry spread (x_next, outputs) of the double law under input rounding noise.

    This is how much the exact answer moves when the inputs move by a few ulps of the C
    precision: large near ill-conditioned points (sig^a with a < 1 near 0, asin near pitch
    +-90 deg) and small elsewhere.
    """
    ref = reference or (lambda prm, c: graph_reference(graphs, prm, c))
    return sensitivities({"": ref}, {"": ref(params, cases)}, params, cases, precision,
                         seed)[""]


@dataclass(frozen=True)
class BlockError:
    """Largest error of one named block (of OUTPUTS or STATE)."""

    block: str
    max_abs: float
    max_err: float  # max |c - ref| / max(1, |ref|)
    max_ratio: float  # max |c - ref| / (tol max(1, |ref|) + SPREAD_FACTOR spread): ok <= 1
    worst_case: int  # index of the case with the largest ratio
    worst_category: str
    sign_flips: int = 0  # entries excused as f32 sign flips (see sign_flips())


def sign_flips(
    c_x: np.ndarray, ref_x: np.ndarray, cases: Cases, x_init: np.ndarray, derived: np.ndarray,
    dt_min: float, dt_max: float,
) -> np.ndarray:
    """(n, 3) mask of gamma2 entries that differ by exactly one or two observer sign steps.

    eq. 5 computes sign(gamma2 - Lambda1) with Lambda1 = gamma2 - l1 sig^1/2(...): when the
    correction is below an ulp of gamma2 (|gamma0 - eta'| tiny) float cancels it and the sign
    is 0 or flipped where double resolves it.  Excused only when |gamma0 - eta'| < 1e-3 and the
    error is h lam3 or 2 h lam3 to 1e-3.
    """
    o2, o0 = STATE.offset("gamma2"), STATE.offset("gamma0")
    lam3 = derived[[DERIVED_LAM + 3 * i + 2 for i in range(3)]]  # rho3 L per axis
    h = np.clip(cases.dt, dt_min, dt_max)[:, None]
    err = np.abs(c_x[:, o2:o2 + 3] - ref_x[:, o2:o2 + 3])
    step = h * lam3
    exact = (np.abs(err - step) <= 1e-3 * step) | (np.abs(err - 2 * step) <= 2e-3 * step)
    g0 = np.where(((~cases.initialized) | cases.landed)[:, None], x_init[:, o0:o0 + 3],
                  cases.x[:, o0:o0 + 3])
    y = x_init[:, o0:o0 + 3]  # gamma0 of the initial state is the measured eta'
    near = np.abs(g0 - y) < 1e-3 * np.maximum(1.0, np.abs(y))
    return exact & near & ~cases.landed[:, None]


def block_errors(
    c: np.ndarray, ref: np.ndarray, spread: np.ndarray, tol: float, layout: Layout,
    cases: Cases, tag: str, excused: dict[str, np.ndarray] | None = None,
) -> list[BlockError]:
    out = []
    for name, size, _ in layout.blocks:
        off = layout.offset(name)
        a, b, s = c[:, off:off + size], ref[:, off:off + size], spread[:, off:off + size]
        d = np.abs(a - b)
        d = np.where(np.isnan(d), np.inf, d)
        skip = (excused or {}).get(name)
        if skip is not None:
            d = np.where(skip, 0.0, d)
        err = d / np.maximum(1.0, np.abs(b))
        ratio = d / (tol * np.maximum(1.0, np.abs(b)) + SPREAD_FACTOR * s)
        k = int(np.unravel_index(np.argmax(ratio), ratio.shape)[0])
        out.append(BlockError(f"{tag}{name}", float(d.max()), float(err.max()),
                              float(ratio.max()), k, str(cases.category[k]),
                              int(skip.sum()) if skip is not None else 0))
    return out


@dataclass
class Comparison:
    """C of one precision against one reference."""

    precision: Precision
    reference: str
    tolerance: float
    blocks: list[BlockError]
    bad_status: int  # cases where P_step's status is not the expected one (OK, or EDT)
    source: str = ""  # the compiled file, relative to the output directory
    same_as: str = ""  # a copy byte-identical to this earlier one: its library, its results

    @property
    def max_err(self) -> float:
        return max(b.max_err for b in self.blocks)

    @property
    def max_ratio(self) -> float:
        return max(b.max_ratio for b in self.blocks)

    @property
    def ok(self) -> bool:
        return self.bad_status == 0 and self.max_ratio <= 1.0


@dataclass
class VerifyReport:
    """Result of :func:`verify`."""

    n: int
    comparisons: list[Comparison] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems and all(c.ok for c in self.comparisons)

    def table(self) -> str:
        """The measured errors, one verdict in words per block and per compiled file."""
        legend = (
            "err = max |c - ref| / max(1, |ref|).  An entry passes when |c - ref| <= tol "
            f"max(1, |ref|) + {SPREAD_FACTOR:g} spread, spread being how far the exact answer "
            f"moves under {PERTURB_ULPS:g}-ulp input noise; ratio = |c - ref| / that allowance "
            "(within: ratio <= 1).  flips: f32 observer sign steps lost to cancellation, "
            "excused (designer.verify.sign_flips).")
        lines = [f"one-step equivalence of the generated C on {self.n} random cases",
                 *textwrap.wrap(legend, 100), ""]
        head = (f"{'block':<16} {'max |c-ref|':>11} {'err':>9} {'ratio':>7} {'flips':>5}  "
                f"{'verdict':<8} worst case")
        for cmp_ in self.comparisons:
            what = f"{cmp_.source} ({cmp_.precision})" if cmp_.source else cmp_.precision
            lines.append(f"{what} against the {cmp_.reference} reference (tol "
                         f"{cmp_.tolerance:.0e})")
            if cmp_.same_as:
                lines.append(f"  byte-identical to {cmp_.same_as} (with the headers it "
                             "includes): the same compiled library, so the results above")
            else:
                lines += [head, "-" * len(head)]
            for b in ([] if cmp_.same_as else cmp_.blocks):
                words = "within" if b.max_ratio <= 1.0 else "EXCEEDS"
                lines.append(f"{b.block:<16} {b.max_abs:11.2e} {b.max_err:9.2e} "
                             f"{b.max_ratio:7.3f} {b.sign_flips:5d}  {words:<8} "
                             f"#{b.worst_case} ({b.worst_category})")
            over = sum(b.max_ratio > 1.0 for b in cmp_.blocks)
            if cmp_.ok:
                verdict = "PASS: every entry within its allowance"
            else:
                why = []
                if over:
                    why.append(f"{over} block(s) exceed their allowance")
                if cmp_.bad_status:
                    why.append(f"{cmp_.bad_status} case(s) returned an unexpected status")
                verdict = "FAIL: " + " and ".join(why)
            lines.append(f"{what} vs {cmp_.reference}: {verdict}")
            lines.append(f"  (largest ratio {cmp_.max_ratio:.3g}, largest err "
                         f"{cmp_.max_err:.3g})")
            lines.append("")
        lines += [f"note: {p}" for p in self.notes]
        lines += [f"problem: {p}" for p in self.problems]
        lines.append("verify: " + ("PASSED" if self.ok else "FAILED"))
        return "\n".join(lines)


def _design_hash_of(path: Path) -> str | None:
    for line in path.read_text(encoding="utf-8").splitlines()[:5]:
        if "design hash " in line:
            return line.split("design hash ", 1)[1].split(";")[0].strip()
    return None


@dataclass
class References:
    """What every compiled copy of one precision is compared with (computed once)."""

    precision: Precision
    params: list[float]  # the design's parameters rounded to the precision
    cases: Cases  # rounded to the precision
    derived: np.ndarray
    x_init: np.ndarray  # (n, STATE.size) the state the measurement initialises to
    answers: dict[str, tuple[np.ndarray, np.ndarray]]  # reference -> (x_next, outputs)
    spreads: dict[str, tuple[np.ndarray, np.ndarray]]  # reference -> allowance's spread


def references(design: Design, graphs: Graphs, precision: Precision,
               cases: Cases) -> References:
    """Both references' answers on ``cases`` rounded to ``precision``, and their spreads."""
    cfg = CConfig(precision, design.module.c_prefix)
    params = [cfg.rounded(v) for v in params_vector(design)]
    rc = cases.rounded(precision)
    fns: dict[str, RefFn] = {
        "casadi": lambda prm, c: graph_reference(graphs, prm, c),
        # the numpy reference reads the design's parameters: only its inputs are perturbed
        "numpy": lambda _prm, c: numpy_reference(design, c),
    }
    answers = {name: fn(params, rc) for name, fn in fns.items()}
    spread = sensitivities(fns, answers, params, rc, precision)
    # two double computations round differently where the law is ill-conditioned: the
    # allowance against the numpy reference is the larger of the two spreads
    spread["numpy"] = tuple(np.maximum(a, b) for a, b in  # type: ignore[assignment]
                            zip(spread["casadi"], spread["numpy"], strict=True))
    derived = np.array(graphs.derive(ca.DM(params))).ravel()
    (x_init,) = evaluate(graphs.init, [rc.q, rc.omega])
    return References(precision, params, rc, derived, x_init, answers, spread)


def compare_precision(
    design: Design, graphs: Graphs, lib: Path, precision: Precision, cases: Cases,
    tolerance: float | None = None, refs: References | None = None,
) -> list[Comparison]:
    """Compare one compiled library with every available reference (``refs``: those of
    :func:`references` for this precision and these cases, computed here if None)."""
    tol = TOLERANCE[precision] if tolerance is None else tolerance
    ctrl = CController(lib, precision, design.module.c_prefix)
    refs = refs if refs is not None else references(design, graphs, precision, cases)
    rc, params = refs.cases, refs.params
    status, xn, y = run_c(ctrl, params, rc)
    bad = int((status != expected_status(rc, params)).sum())
    out = []
    for name, (xr, yr) in refs.answers.items():
        excused = None
        if precision == "f32":
            excused = {"gamma2": sign_flips(xn, xr, rc, refs.x_init, refs.derived,
                                            design.loop.dt_min, design.loop.dt_max)}
        spread_x, spread_y = refs.spreads[name]
        blocks = block_errors(y, yr, spread_y, tol, OUTPUTS, rc, "") + \
            block_errors(xn, xr, spread_x, tol, STATE, rc, "x.", excused)
        out.append(Comparison(precision, name, tol, blocks, bad))
    return out


@dataclass(frozen=True)
class OutputInfo:
    """What a generated directory holds, read from its manifest (or its files without one)."""

    manifest: dict[str, str] | None
    cores: tuple[str, ...]  # relative paths of every copy of the C core (.c), sorted
    prefixes: tuple[str, ...]  # c_prefix of those copies
    design_hash: str | None  # from the first core's preamble

    def cores_of(self, prefix: str) -> list[tuple[str, Precision]]:
        """(relative path, precision) of the copies with this c_prefix."""
        out = []
        for rel in self.cores:
            m = _CORE.search(rel)
            if m and m.group(1) == prefix:
                out.append((rel, m.group(2)))  # type: ignore[arg-type]
        return out


_CORE = re.compile(r"(?:^|/)([a-z][a-z0-9_]*)_(f32|f64)(?:_exact)?\.c$")  # _exact: the fallback


def inspect_output(gen_dir: str | Path) -> OutputInfo:
    """Core copies, c_prefixes and design hash of a ``designer generate`` output."""
    gen = Path(gen_dir)
    manifest = read_manifest(gen)
    if manifest is not None:
        rels = sorted(r for r in manifest if _CORE.search(r))
    else:
        rels = sorted(p.relative_to(gen).as_posix() for pat in ("c/*.c", "px4/*/*.c")
                      for p in gen.glob(pat) if _CORE.search(p.name))
    prefixes = tuple(sorted({_CORE.search(r).group(1) for r in rels}))  # type: ignore[union-attr]
    digest = None
    for rel in rels:
        if (gen / rel).is_file():
            digest = _design_hash_of(gen / rel)
            break
    return OutputInfo(manifest, tuple(rels), prefixes, digest)


def design_mismatch(design: Design, gen_dir: str | Path, info: OutputInfo,
                    prefix: str | None = None) -> str | None:
    """Why ``gen_dir`` was not generated from ``design`` (and what to pass), or None;
    ``prefix``: the C prefix expected (default the design's ``module.c_prefix``; a law's
    core has its own, designer.codegen.law_core.law_prefix)."""
    if not info.cores:
        return None
    prefix = design.module.c_prefix if prefix is None else prefix
    here = f"{gen_dir} was generated from design hash {info.design_hash} with c_prefix " + \
        ", ".join(f'"{p}"' for p in info.prefixes)
    ours = f'{design.source} (hash {design.digest()}, c_prefix "{prefix}")'
    if prefix not in info.prefixes or info.design_hash != design.digest():
        return (f"{here}, not from {ours}: pass the design it was generated from "
                f"(designer verify {gen_dir} --design FILE), or regenerate it from this design "
                f"(designer generate -o {gen_dir} --force)")
    return None


def check_manifest(gen_dir: str | Path, manifest: dict[str, str] | None) -> tuple[list[str],
                                                                                    list[str]]:
    """(problems, notes): every listed file's sha256 against ``.designer-manifest``."""
    gen = Path(gen_dir)
    if manifest is None:
        return [f"{gen / MANIFEST}: missing or not a designer manifest, so the files cannot be "
                f"checked; regenerate (designer generate -o {gen_dir})"], []
    problems = []
    for rel, digest in sorted(manifest.items()):
        path = gen / rel
        if not path.is_file() or path.is_symlink():
            problems.append(f"{rel}: listed in {MANIFEST} but missing (or not a file)")
            continue
        with open(path, "rb") as fh:
            actual = hashlib.file_digest(fh, "sha256").hexdigest()
        if actual != digest:
            problems.append(f"{rel}: sha256 {actual[:12]}... differs from {digest[:12]}... in "
                            f"{MANIFEST}: edited since `designer generate` wrote it "
                            f"(regenerate: designer generate -o {gen_dir} --force)")
    extra = sorted(p.relative_to(gen).as_posix() for p in gen.rglob("*")
                   if p.is_file() and p.relative_to(gen).as_posix() not in manifest
                   and p.name != MANIFEST)
    notes = [f"{rel}: not generated (not in {MANIFEST}), ignored" for rel in extra[:20]]
    return problems, notes


def core_cache() -> Path:
    """Where verify keeps compiled cores (:func:`designer.build.cached_shared`): the cache
    folder's ``verify/``."""
    return cache.folder("verify")


def verify(
    design: Design, gen_dir: str | Path, n: int = 10000, seed: int = 0,
    build_dir: str | Path | None = None, on_step: Callable[[str], None] | None = None,
) -> VerifyReport:
    """Check ``gen_dir`` against its manifest, then compile every copy of the core of the
    design's c_prefix (``c/<prefix>_{f32,f64}.c`` and the PX4 module's ``<prefix>_f32.c``)
    and compare one step on ``n`` cases.  ``on_step(name)`` is called before the references
    are built and before each copy is compiled (1 + the number of copies: a progress bar).

    Each distinct core is compiled once per content (:func:`designer.build.cached_shared`, in
    :func:`core_cache`; ``build_dir``, else a temporary folder, when that cannot be written); a
    copy byte-identical to one already compared is said to be so and shares its results."""
    step = on_step or (lambda _name: None)
    gen = Path(gen_dir)
    report = VerifyReport(n)
    info = inspect_output(gen)
    report.problems, report.notes = check_manifest(gen, info.manifest)
    prefix = design.module.c_prefix
    cores = info.cores_of(prefix)
    for precision in PRECISIONS:
        rel = f"c/{CConfig(precision, prefix).basename}.c"
        if rel not in dict(cores):
            report.problems.append(f"{gen / rel}: missing; run `designer generate` first")
    step("references")
    graphs = build_graphs(design)
    cases = random_cases(design, n, seed, graphs)
    refs: dict[Precision, References] = {}
    checked: dict[str, tuple[str, list[Comparison]]] = {}  # build key -> first copy, results
    folder = core_cache()
    hits = built = unstored = 0
    with tempfile.TemporaryDirectory(prefix="designer-verify-") as tmp:
        fallback = Path(build_dir) if build_dir is not None else Path(tmp)
        for rel, precision in cores:
            step(rel)
            src = gen / rel
            if not src.is_file():
                continue  # named by the manifest check
            try:
                if not copy_key(design, rel, src, checked, report, "compared"):
                    continue
                lib = cached_shared(src, folder, fallback=fallback)
                hits, built = hits + lib.hit, built + (not lib.hit)
                unstored += not lib.stored
                if precision not in refs:
                    refs[precision] = references(design, graphs, precision, cases)
                comparisons = compare_precision(design, graphs, lib.path, precision, cases,
                                                refs=refs[precision])
            except (BuildError, RuntimeError, OSError) as exc:
                report.problems.append(f"{rel}: {exc}")
                continue
            for c in comparisons:
                c.source = rel
            checked[lib.key] = (rel, comparisons)
            report.comparisons += comparisons
    if hits or built:
        where = f"{folder} cannot be written: built in a temporary folder" if unstored else \
            str(folder)
        report.notes.append(f"compiled cores: {hits} from the cache, {built} built ({where})")
    verify_layers(design, gen, info, report, step, design.module.c_prefix)
    return report


def copy_key(design: Design, rel: str, src: Path,
             checked: dict[str, tuple[str, list[Comparison]]], report: VerifyReport,
             done: str) -> str:
    """A core copy's build key after its design-hash check (a problem in ``report`` if the
    copy is not this design's); "" when a byte-identical copy was checked already: its
    comparisons are then this copy's too (a note says so, ``done``: what was done once)."""
    h = _design_hash_of(src)
    if h != design.digest():
        report.problems.append(f"{rel}: generated from design hash {h}, not this design's "
                               f"{design.digest()}; regenerate")
    key = shared_key(translation_unit(src), src.name)
    if key in checked:  # the same bytes: the same library, the same results
        first, results = checked[key]
        report.comparisons += [replace(c, source=rel, same_as=first) for c in results]
        report.notes.append(f"{rel}: byte-identical to {first} (sha256 of it and its headers): "
                            f"compiled and {done} once")
        return ""
    return key


def verify_layers(design: Design, gen: Path, info: OutputInfo, report: VerifyReport,
                  step: Callable[[str], None], prefix: str,
                  layouts: CoreLayouts = PAPER_LAYOUTS) -> None:
    """Each module layer of the output (``<prefix>_<precision>_module.c``, beside its core)
    compiled with that core (at its default parameters) and held to its rules
    (:mod:`designer.layer_verify`); the verdicts go into ``report``."""
    rels = sorted(info.manifest) if info.manifest is not None else sorted(
        p.relative_to(gen).as_posix() for p in gen.rglob("*_module.c"))
    seen: dict[str, str] = {}  # sources' hash -> the first layer checked with them
    for rel, precision in layer_files(rels, prefix):
        step(rel)
        src = gen / rel
        core = f"{prefix}_{precision}"
        files = {p.name: p.read_text(encoding="utf-8") for p in src.parent.glob(f"{core}*")
                 if p.suffix in (".c", ".h") and not p.name.endswith("_exact.c")}
        key = hashlib.sha256("\0".join(f"{k}\0{v}" for k, v in sorted(files.items()))
                             .encode()).hexdigest()
        if key in seen:  # the same layer and core, byte for byte: the same verdict
            report.notes.append(f"{rel}: module layer byte-identical to {seen[key]} (with its "
                                "core and headers): checked once")
            continue
        seen[key] = rel
        try:
            with tempfile.TemporaryDirectory(prefix="designer-layer-") as tmp:
                lib = layer_library(files, core, tmp)
                m = CModule(lib, precision, core, design.dt, design.loop.stale_timeout,
                            layouts=layouts)
                rules = rules_of(files[f"{core}_module.h"], design.dt,
                                 design.loop.stale_timeout)
                found = check_layer(m, rules)
        except (BuildError, ValueError, OSError, KeyError) as exc:
            report.problems.append(f"{rel}: module layer: {exc}")
            continue
        if found.ok:
            cases = ", ".join(f"{k} {v}" for k, v in found.seen.items())
            report.notes.append(f"{rel}: module layer vs its rules (docs/px4.md): PASS, "
                                f"{found.steps} samples ({cases})")
        else:
            report.problems.append(f"{rel}: module layer breaks its rules at "
                                   f"{len(found.mismatches)} checks, first "
                                   f"{'; '.join(found.mismatches[:3])}")


def main_verify(design: Design, gen_dir: str | Path, n: int = 10000,
                on_step: Callable[[str], None] | None = None) -> tuple[bool, str]:
    """``designer verify [DIR]``: (passed, table of measured errors); prints nothing
    (``on_step``: see :func:`verify`)."""
    if n < 1:
        raise ValueError(f"n = {n}: must be a positive number of cases")
    report = verify(design, gen_dir, n, on_step=on_step)
    return report.ok, report.table()
