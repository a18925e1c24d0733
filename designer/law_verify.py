"""``designer verify`` of a generated core of any law (:mod:`designer.codegen.law_core`).

Both precisions of ``c/<prefix>_{f32,f64}.c`` (and the PX4 module's copy, when there is one)
are compiled with the strict flags and flown, context by context, through random sample
sequences (:func:`sequences`): every state the comparison sees is one the compiled law reached
itself, so a law needs no hand-written state generator.  Each step is compared with

* the law's casadi graph behind the front end (:func:`designer.laws.frontend.core_graphs`),
  evaluated in double from the C's own state and inputs, and
* the law's independent numpy oracle where it has one, set to the same state: a built-in
  law's class of :mod:`designer.sim.controllers` (:data:`ORACLES`), a user law's own
  ``Law.oracle``; a law with neither is compared with its graph only, and the report says so.

The parameters are the core's own ``P_params_default`` (what flies), read back through ctypes.
Pass criterion as :mod:`designer.verify`: ``|c - ref| <= tol max(1, |ref|) + 2 spread`` per
entry, the spread being how far the double graph moves under 4-ulp input noise: relative for
rates, dt, parameters and state; absolute (4 ulps of 1) for the quaternion components, which
is how float rounds the unit-scale products the front end forms from them (so an error of
1e-6 rad next to a yaw of 3 rad, below float's resolution there, is judged as float sees it).
A sign or a clamp at its switching point moves the graph by the whole jump under that noise,
so rounding there is excused, and nowhere else; a step whose C answer the first draws do not
explain gets up to EXTRA_SAMPLES more.  The status must be OK, or EDT where dt was outside
[dt_min, dt_max].
"""

from __future__ import annotations

import re
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from designer.attitude import (
    euler_from_quaternion,
    euler_rates_from_body,
    quaternion_from_euler,
)
from designer.build import (
    EDT,
    OK,
    BuildError,
    CController,
    CoreLayouts,
    cached_shared,
)
from designer.codegen.config import CConfig, Precision
from designer.codegen.law_core import TORQUE_BLOCKS, law_prefix
from designer.design import Design
from designer.law import Layout
from designer.laws.base import Law
from designer.laws.frontend import CoreGraphs, core_graphs
from designer.sim import controllers as ctl
from designer.sim.plants import Measurement
from designer.verify import (
    EPS,
    PERTURB_SAMPLES,
    PERTURB_ULPS,
    SPREAD_FACTOR,
    TOLERANCE,
    Comparison,
    VerifyReport,
    block_errors,
    check_manifest,
    copy_key,
    core_cache,
    evaluate,
    inspect_output,
    verify_layers,
)

FLIGHTS = 100  # contexts flown side by side; n cases = FLIGHTS x steps
KINDS = ("generic", "held", "zero_error", "big_yaw", "tiny_error")
LAW_MACRO = re.compile(r'#define [A-Z0-9_]+_LAW "([a-z][a-z0-9_]*)"')


def law_of_core(header: Path) -> str | None:
    """The law a generated header names (``#define P_LAW "bssmc"``); None for the paper's law,
    whose header has no such line."""
    m = LAW_MACRO.search(header.read_text(encoding="utf-8"))
    return m.group(1) if m else None


# ----------------------------------------------------------------------------- cases


@dataclass
class Step:
    """One sample of every flight: the C API's inputs, (FLIGHTS, ...) each."""

    q: np.ndarray
    omega: np.ndarray
    q_sp: np.ndarray
    dt: np.ndarray
    ff_mask: np.ndarray  # int, bits roll 1, pitch 2, yaw 4
    rate_ff: np.ndarray
    acc_ff: np.ndarray
    landed: np.ndarray  # bool
    kind: np.ndarray  # str

    @property
    def mask3(self) -> np.ndarray:
        """ff_mask as (FLIGHTS, 3) reals 0/1."""
        return ((self.ff_mask[:, None] >> np.arange(3)) & 1).astype(float)


def sequences(design: Design, steps: int, seed: int = 0) -> list[Step]:
    """Random sample sequences of FLIGHTS flights cycling through :data:`KINDS`: random
    errors at each flight's own scale (1e-6 .. 1 rad), a held moderate error (integrators and
    adaptive gains to their limits), exact zero errors every third step, yaw errors beyond
    +-120 deg, and errors of 1e-9 .. 1e-4; one random dt per sample around the design's
    period (1 sample in 40 outside the clamp: EDT), partial and full feed-forward masks, 1 in 50
    samples landed."""
    rng = np.random.default_rng(seed)
    n = FLIGHTS
    kind = np.array([KINDS[i % len(KINDS)] for i in range(n)])
    tiny = kind == "tiny_error"
    scale = np.where(tiny, 10.0 ** rng.uniform(-9, -4, n), 10.0 ** rng.uniform(-6, 0, n))
    scale = scale[:, None]
    held_eta = rng.uniform(-0.5, 0.5, (n, 3))
    held_e = rng.uniform(-0.15, 0.15, (n, 3))
    lo, hi = design.loop.dt_min, design.loop.dt_max
    out = []
    for k in range(steps):
        eta_d = rng.uniform(-1.0, 1.0, (n, 3)) * np.array([0.6, 0.6, np.pi])
        eta = eta_d + rng.normal(size=(n, 3)) * scale
        omega = rng.normal(size=(n, 3)) * 3.0 * scale
        held = kind == "held"
        eta_d[held] = held_eta[held]
        eta[held] = held_eta[held] + held_e[held] + 1e-4 * rng.normal(size=(held.sum(), 3))
        omega[held] = 0.02 * rng.normal(size=(held.sum(), 3))
        big = kind == "big_yaw"
        eta[big, 2] = eta_d[big, 2] + rng.uniform(2.1, np.pi, big.sum()) * rng.choice(
            [-1, 1], big.sum())
        eta[:, 1] = np.clip(eta[:, 1], -1.3, 1.3)  # away from the front end's cos clamp
        if k % 3 == 0:
            z = kind == "zero_error"
            eta[z], omega[z] = eta_d[z], 0.0 * omega[z]
        # one interval per sample, as the oracles take it; 1 sample in 40 outside the clamp
        h = design.dt * rng.uniform(0.8, 1.25)
        if rng.uniform() < 0.025:
            h = float(rng.choice([0.5 * lo, 3.0 * hi]))
        dt = np.full(n, h)
        mask = rng.choice([0, 7, 7, 1, 2, 4, 5, 6], n)
        out.append(Step(quaternion_from_euler(eta), omega, quaternion_from_euler(eta_d), dt,
                        mask, rng.normal(size=(n, 3)) * scale, rng.normal(size=(n, 3)) * scale,
                        rng.uniform(size=n) < 0.02, kind))
    return out


# ----------------------------------------------------------------------------- references


def graph_step(g: CoreGraphs, params: np.ndarray, x: np.ndarray, initialized: np.ndarray,
               s: Step) -> tuple[np.ndarray, np.ndarray]:
    """(x_next, outputs) of P_step's semantics on the casadi graphs, from state ``x`` (the
    state is initialised where not ``initialized``, landed or dt outside its clamp)."""
    n = len(s.dt)
    derived = np.array(g.derive(ca.DM(params))).ravel()
    m = s.mask3
    ff = [m, s.rate_ff * m, s.acc_ff * m]
    (x0,) = evaluate(g.init, [s.q, s.omega, s.q_sp, *ff])
    lo, hi = derived[g.derived.offset("dt_min")], derived[g.derived.offset("dt_max")]
    fresh = (~initialized) | s.landed | (s.dt < lo) | (s.dt > hi)
    xu = np.where(fresh[:, None], x0, x)
    xn, y = evaluate(g.step, [xu, s.q, s.omega, s.q_sp, s.dt, *ff,
                              np.broadcast_to(derived, (n, derived.size))])
    xn = np.where(s.landed[:, None], x0, xn)
    for name, size, _ in g.outputs.blocks:
        if name in TORQUE_BLOCKS:
            off = g.outputs.offset(name)
            y[s.landed, off:off + size] = 0.0
    return xn, y


def _blocks(layout: Any, v: np.ndarray) -> dict[str, np.ndarray]:
    return {name: v[..., layout.offset(name):layout.offset(name) + size]
            for name, size, _ in layout.blocks}


Oracle = Callable[[Design, CoreGraphs, np.ndarray, np.ndarray, Step, np.ndarray],
                  tuple[np.ndarray | None, np.ndarray]]


def _meas_ref(s: Step, dt_lo: float, dt_hi: float) -> tuple[Measurement, ctl.RefSample, Any]:
    eta = euler_from_quaternion(s.q)
    m = s.mask3
    meas = Measurement(eta, euler_rates_from_body(eta, s.omega), s.q, s.omega)
    return meas, ctl.RefSample(euler_from_quaternion(s.q_sp), s.rate_ff * m,
                               s.acc_ff * m), float(np.clip(s.dt[0], dt_lo, dt_hi))


def _rival(name: str) -> Oracle:
    """One step of the numpy rival ``name`` (built_rival's classes) from the parameters'
    values and state ``x``; (x_next or None, outputs torque, torque_cmd)."""

    def run(design: Design, g: CoreGraphs, params: np.ndarray, x: np.ndarray, s: Step,
            fresh: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        p = _blocks(g.params, params)
        n, w = len(s.dt), p["omega"]
        if name in ("bssmc", "bssmc_sign"):
            c: Any = ctl.BSSMC(design, n, w, p["k"], p.get("phi"))
        elif name in ("tc", "tc_explicit"):
            c = ctl.ContinuousTwisting(design, n, w, implicit=name == "tc",
                                       coef=tuple(p["coef"]))
        else:
            c = ctl.ANFTSMC(design, n, w, p["k_max"], p["eps"], p["beta"])
        meas, ref, h = _meas_ref(s, p["dt_min"][0], p["dt_max"][0])
        xs: np.ndarray | None = None
        if name.startswith("tc"):
            c.v = np.where(fresh[:, None], 0.0, x).copy()
        elif name == "anftsmc":
            c.K = np.where(fresh[:, None], 0.0, x).copy()
        torque = c.step(meas, ref, h)
        cmd = c.last["torque_cmd"]
        if name.startswith("tc"):
            xs = c.v
        elif name == "anftsmc":
            xs = c.K
        return xs, np.concatenate([torque, cmd], axis=1)

    return run


def _px4(design: Design, g: CoreGraphs, params: np.ndarray, x: np.ndarray, s: Step,
         fresh: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """One step of ctl.PX4Cascade from the parameters' values and state ``x``."""
    p = _blocks(g.params, params)
    t = lambda k: tuple(float(v) for v in p[k])  # noqa: E731
    pp = ctl.PX4Params(att_p=t("att_p"), yaw_weight=float(p["yaw_weight"][0]),
                       rate_max=t("rate_max"), rate_p=t("rate_p"), rate_i=t("rate_i"),
                       rate_d=(*t("rate_d"), 0.0), rate_k=t("rate_k"), int_lim=t("int_lim"),
                       dgyro_cutoff_hz=float(p["dgyro_cutoff"][0]),
                       yaw_tq_cutoff_hz=float(p["yaw_tq_cutoff"][0]))
    n = len(s.dt)
    c = ctl.PX4Cascade(design, n, pp)
    c.scale = np.array(p["torque_scale"])
    meas, ref, h = _meas_ref(s, p["dt_min"][0], p["dt_max"][0])
    (x0,) = evaluate(g.init, [s.q, s.omega, s.q_sp, s.mask3, s.rate_ff * s.mask3,
                              s.acc_ff * s.mask3])
    xb = _blocks(g.state, np.where(fresh[:, None], x0, x))
    c.integ, c.prev_omega, c.acc_f = (xb[k].copy() for k in ("integ", "omega_prev", "acc_f"))
    c.sat_pos, c.sat_neg = xb["sat_pos"] != 0.0, xb["sat_neg"] != 0.0
    c.yaw_f = xb["yaw_f"][:, 0].copy()
    torque = c.step(meas, ref, h)
    xn = np.concatenate([c.integ, c.prev_omega, c.acc_f, c.sat_pos.astype(float),
                         c.sat_neg.astype(float), c.yaw_f[:, None]], axis=1)
    return xn, np.concatenate([torque, c.last["torque_cmd"]], axis=1)


def _law_oracle(law: Law) -> Oracle:
    """A law's own ``oracle`` (a user law's) as an :data:`Oracle`: the signals computed in
    numpy from the inputs (designer.attitude), the state initialised by the graph where the
    C initialises it."""

    def run(design: Design, g: CoreGraphs, params: np.ndarray, x: np.ndarray, s: Step,
            fresh: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        p = _blocks(g.params, params[None, :].repeat(len(s.dt), axis=0))
        meas, ref, h = _meas_ref(s, p["dt_min"][0, 0], p["dt_max"][0, 0])
        sig = {"eta": meas.eta, "eta_dot": meas.eta_dot, "q": s.q, "omega": s.omega,
               "eta_d": ref.eta_d, "eta_d_dot": ref.eta_d_dot, "eta_d_ddot": ref.eta_d_ddot,
               "q_d": s.q_sp}
        m = s.mask3
        (x0,) = evaluate(g.init, [s.q, s.omega, s.q_sp, m, s.rate_ff * m, s.acc_ff * m])
        xs = _blocks(g.state, np.where(fresh[:, None], x0, x))
        nxt, out = law.oracle(p, xs if law.state.size else {}, sig, h)  # type: ignore[misc]
        xn = (np.concatenate([np.asarray(nxt[b]) for b, _, _ in law.state.blocks], axis=1)
              if law.state.size else None)
        return xn, np.concatenate([np.asarray(out["torque"]), np.asarray(out["torque_cmd"])],
                                  axis=1)

    return run


def oracle_of(law: Law) -> Oracle | None:
    """The numpy oracle verify compares a law with: its own, or a built-in one."""
    if law.oracle is not None:
        return _law_oracle(law)
    return ORACLES.get(law.name)


ORACLES: dict[str, Oracle] = {name: _rival(name) for name in
                              ("bssmc", "bssmc_sign", "tc", "tc_explicit", "anftsmc")}
ORACLES["px4_cascade"] = _px4
# Perturbed evaluations added, for a step whose C answer the first PERTURB_SAMPLES do not
# explain, until they do: a sign or a clamp at its switching point flips under input noise only
# on some draws (half of them for an argument at 0), so 8 draws miss a flip 1 time in 256.
EXTRA_SAMPLES = 56
# The tolerance of the oracle comparison where the oracle itself is less accurate than the
# law: TC's numpy bisection stops at 1e-12 in y1 but its y1 = x1 + h y2 cancels near 0
# (test_laws_symbolic measures 4.2e-8 in the torque against the law's proven root).
ORACLE_TOLERANCE = {"tc": 1e-6}


# ----------------------------------------------------------------------------- compare


@dataclass
class Flown:
    """A compiled core flown through the sequences: per step the state before, whether it
    was initialised, the statuses, the state after and the outputs (float64 copies)."""

    x: list[np.ndarray]
    initialized: list[np.ndarray]
    status: list[np.ndarray]
    x_next: list[np.ndarray]
    y: list[np.ndarray]
    params: np.ndarray


def fly(lib: Path, precision: Precision, prefix: str, g: CoreGraphs,
        seq: list[Step]) -> Flown:
    """Each flight in a context of its own through ``seq`` (ctypes, one P_step per call)."""
    layouts = CoreLayouts.of(g)
    ctrls = [CController(lib, precision, prefix, layouts) for _ in range(FLIGHTS)]
    params = np.array(ctrls[0].params_default())
    for c in ctrls:
        code = c.init(None)
        if code != OK:
            raise RuntimeError(f"P_init refused the core's own defaults: {c.status_name(code)}")
    f = Flown([], [], [], [], [], params)
    for s in seq:
        f.x.append(np.array([c.x for c in ctrls]))
        f.initialized.append(np.array([c.initialized for c in ctrls]))
        ys, st = [], []
        for i, c in enumerate(ctrls):
            c.step(s.q[i], s.omega[i], s.q_sp[i], float(s.dt[i]), landed=bool(s.landed[i]),
                   rate_ff=s.rate_ff[i], acc_ff=s.acc_ff[i], ff_mask=int(s.ff_mask[i]))
            st.append(c.last_status)
            ys.append(c.output_vector())
        f.status.append(np.array(st))
        f.x_next.append(np.array([c.x for c in ctrls]))
        f.y.append(np.array(ys))
    return f


def _rounded(s: Step, precision: Precision) -> Step:
    """The inputs as the C sees them (rounded to its precision), in double."""
    if precision == "f64":
        return s
    r = lambda a: a.astype(np.float32).astype(float)  # noqa: E731
    return Step(r(s.q), r(s.omega), r(s.q_sp), r(s.dt), s.ff_mask, r(s.rate_ff), r(s.acc_ff),
                s.landed, s.kind)


def compare(design: Design, g: CoreGraphs, flown: Flown, seq: list[Step],
            precision: Precision, seed: int = 1) -> list[Comparison]:
    """The flown core against the graph and, where there is one, the oracle."""
    rng = np.random.default_rng(seed)
    rel = PERTURB_ULPS * EPS[precision]
    tol = TOLERANCE[precision]
    oracle = oracle_of(g.law)
    xs, ys, xr, yr, spx, spy, xo, yo, cats, bad, badn = ([] for _ in range(11))
    for k, s0 in enumerate(seq):
        s = _rounded(s0, precision)
        x, init = flown.x[k], flown.initialized[k]
        xn, y = graph_step(g, flown.params, x, init, s)
        sx, sy = np.zeros_like(xn), np.zeros_like(y)
        cx, cy = flown.x_next[k], flown.y[k]
        for j in range(PERTURB_SAMPLES + EXTRA_SAMPLES):
            if j >= PERTURB_SAMPLES and not _exceeds(cx, xn, sx, tol) and not _exceeds(
                    cy, y, sy, tol):
                break  # more samples only for a step whose C answer is not yet explained
            p = lambda a: a * (1.0 + rel * rng.uniform(-1.0, 1.0, np.shape(a)))  # noqa: E731
            u = lambda a: a + rel * rng.uniform(-1.0, 1.0, np.shape(a))  # noqa: E731
            ps = Step(u(s.q), p(s.omega), u(s.q_sp), p(s.dt), s.ff_mask, p(s.rate_ff),
                      p(s.acc_ff), s.landed, s.kind)
            a, b = graph_step(g, p(flown.params), p(x), init, ps)
            sx, sy = np.maximum(sx, np.abs(a - xn)), np.maximum(sy, np.abs(b - y))
        xs.append(flown.x_next[k])
        ys.append(flown.y[k])
        xr.append(xn)
        yr.append(y)
        spx.append(sx)
        spy.append(sy)
        cats.append(s.kind)
        lo = flown.params[g.params.offset("dt_min")]
        hi = flown.params[g.params.offset("dt_max")]
        want = np.where((s.dt < lo) | (s.dt > hi), EDT, OK)
        bad.append(int(np.sum(flown.status[k] != want)))
        if oracle is not None:
            fresh = (~init) | s.landed | (s.dt < lo) | (s.dt > hi)
            ox, oy = oracle(design, g, flown.params, x, s, fresh)
            yo.append(oy)
            xo.append(ox if ox is not None else xn)
            badn.append(s.landed)
    cases = _Cases(np.concatenate(cats))
    X, Y = np.concatenate(xs), np.concatenate(ys)
    SX, SY = np.concatenate(spx), np.concatenate(spy)
    out = [Comparison(precision, "casadi graph", tol,
                      block_errors(Y, np.concatenate(yr), SY, tol, g.outputs, cases, "")
                      + block_errors(X, np.concatenate(xr), SX, tol, g.state, cases, "x."),
                      sum(bad))]
    if oracle is not None:
        otol = max(tol, ORACLE_TOLERANCE.get(g.law.name, 0.0))
        keep = ~np.concatenate(badn)  # landed: zero torque by P_step, not the oracle's
        kc = _Cases(cases.category[keep])
        n = _TORQUES.size
        blocks = block_errors(Y[keep, :n], np.concatenate(yo)[keep], SY[keep, :n], otol,
                              _TORQUES, kc, "")
        if g.state.blocks[0][0] != "unused":
            blocks += block_errors(X[keep], np.concatenate(xo)[keep], SX[keep], otol, g.state,
                                   kc, "x.")
        out.append(Comparison(precision, "numpy oracle", otol, blocks, sum(bad)))
    return out


def _exceeds(c: np.ndarray, ref: np.ndarray, spread: np.ndarray, tol: float) -> bool:
    d = np.abs(c - ref)
    return bool(np.any(~(d <= tol * np.maximum(1.0, np.abs(ref)) + SPREAD_FACTOR * spread)))


@dataclass
class _Cases:
    """What :func:`designer.verify.block_errors` reads of the cases: their categories."""

    category: np.ndarray


# what every oracle returns, the first two output blocks of every law core
_TORQUES = Layout((("torque", 3, ""), ("torque_cmd", 3, "")))


def verify_law(design: Design, law: Law, gen_dir: str | Path, n: int = 10000, seed: int = 0,
               on_step: Callable[[str], None] | None = None) -> VerifyReport:
    """Manifest, then every copy of the law's core compiled and flown (see the module
    docstring) on about ``n`` cases (a whole number of steps of FLIGHTS flights)."""
    step = on_step or (lambda _name: None)
    gen = Path(gen_dir)
    steps = max(1, -(-n // FLIGHTS))
    report = VerifyReport(steps * FLIGHTS)
    info = inspect_output(gen)
    report.problems, report.notes = check_manifest(gen, info.manifest)
    prefix = law_prefix(law, design)
    cores = info.cores_of(prefix)
    for precision in ("f32", "f64"):
        rel = f"c/{CConfig(precision, prefix).basename}.c"
        if rel not in dict(cores):
            report.problems.append(f"{gen / rel}: missing; run `designer generate --law "
                                   f"{law.name}` first")
    step("references")
    opts = {p: law.options_for(design, p) for p in ("f32", "f64")}
    g = core_graphs(law, opts["f64"])
    graphs = {"f64": g, "f32": g if opts["f32"] == opts["f64"] else core_graphs(law, opts["f32"])}
    seq = sequences(design, steps, seed)
    if oracle_of(law) is None:
        report.notes.append(f"{law.name}: no independent numpy oracle; compared with its "
                            "casadi graph only")
    checked: dict[str, tuple[str, list[Comparison]]] = {}  # build key -> first copy, results
    with tempfile.TemporaryDirectory(prefix="designer-verify-") as tmp:
        for rel, precision in cores:
            step(rel)
            src = gen / rel
            if not src.is_file():
                continue  # named by the manifest check
            try:  # each copy's own design hash, as designer.verify checks it
                if not copy_key(design, rel, src, checked, report, "flown"):
                    continue
                lib = cached_shared(src, core_cache(), fallback=Path(tmp))
                own = graphs[precision]  # the graph this copy was built from
                flown = fly(lib.path, precision, CConfig(precision, prefix).prefix, own, seq)
                comparisons = compare(design, own, flown, seq, precision)
            except (BuildError, RuntimeError, OSError) as exc:
                report.problems.append(f"{rel}: {exc}")
                continue
            for c in comparisons:
                c.source = rel
            checked[lib.key] = (rel, comparisons)
            report.comparisons += comparisons
    verify_layers(design, gen, info, report, step, prefix, CoreLayouts.of(g))
    return report
