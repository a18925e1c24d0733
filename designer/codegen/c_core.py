"""The C99 core: ``<prefix>_f32.h/.c`` and ``<prefix>_f64.h/.c`` per docs/c_api.md.

Structs, sizes and offsets come from the layouts of :mod:`designer.law`; the maths of
``derive``, ``init`` and ``step`` is printed from the casadi graphs by
:class:`~designer.codegen.printer.CPrinter`.  Output is deterministic (byte-identical runs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import PurePath
from typing import Any

import casadi as ca
import mpmath
import numpy as np

from designer.codegen.config import MATH_MODES, CConfig, MathMode, Precision
from designer.codegen.printer import CPrinter, PowHook
from designer.codegen.render import GENERATOR_VERSION, environment, preamble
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
from designer.parameters import BY_NAME, Param

PRECISIONS: tuple[Precision, ...] = ("f32", "f64")

# First P_EPARAM_* code; field i of PARAMS gets EPARAM_BASE + i.
EPARAM_BASE = 16


# The validity rule of each PARAMS field (P_init: status EPARAM otherwise) is its range in the
# one parameter table, designer.parameters: every element finite and within [lo, hi], plus
# the table's cross-field condition.
PARAM_RULES = BY_NAME


# The observer states gamma0, gamma1, gamma2 (3 axes each, contiguous from STATE gamma0) that
# the ESTATE test bounds by DERIVED x_bound.
ESTATE_REALS = 9

# |q.q - 1| above which a quaternion input is refused (EQUAT): 1 % in the squared norm, 0.5 %
# in the norm, far above float32 rounding of a normalised quaternion (~1e-7).
QUAT_TOL = 0.01


def source_name(design: Design) -> str:
    """Design source as printed in preambles: the file name only, so outputs do not depend on
    the directory the generator ran from."""
    src = design.source
    return src if src.startswith("<") else PurePath(src).name


def file_preamble(design: Design) -> str:
    return preamble(source_name(design), design.digest(), comment="/*")


def _blocks(layout: Layout) -> list[dict[str, Any]]:
    return [
        {"name": n, "upper": n.upper(), "size": s, "doc": d, "offset": layout.offset(n)}
        for n, s, d in layout.blocks
    ]


def _fields(layout: Layout, ref: str) -> list[dict[str, Any]]:
    """Struct members of a layout: arrays for blocks of size > 1, scalars otherwise."""
    out = []
    decls = [f"{n}[{s}]" if s > 1 else n for n, s, _ in layout.blocks]
    width = max(len(d) for d in decls)
    for (n, s, d), decl in zip(layout.blocks, decls, strict=True):
        out.append({
            "name": n, "size": s, "doc": d, "decl": decl, "pad": " " * (width - len(decl)),
            "offset": layout.offset(n), "ref": f"{ref}->{n}" if s > 1 else f"&{ref}->{n}",
        })
    return out


# ----------------------------------------------------------------------------- fast maths

# The fast atan on [0, 1]: per interval j of ATAN_TABLE_INTERVALS (c = j/N, t = a - c in [0, 1/N),
# exact) atan(c) in two floats plus t times a polynomial of degree ATAN_TABLE_DEGREE - 1, that
# polynomial evaluated at N t = N a - j (exact; its coefficients scaled by N^-(k+1), exactly, so
# the same bits as at t) so that no row stores c; N + 1 rows (a = 1 falls in the last).
ATAN_TABLE_INTERVALS = 64
ATAN_TABLE_DEGREE = 2
ATAN_TABLE_ROW = 4  # floats per row (hi, lo, g_0, g_1: the row address is one shifted add)

# Stated maximum errors of the float32 helpers (tests/test_fast_math.py checks them by dense
# sampling against double references, the powers also on every mantissa): relative for powers
# over every positive float (denormals included), absolute (rad) for atan2 over every direction
# and asin over [-1, 1].
FAST_POW_MAX_REL = 2.0e-7
FAST_ATAN2_MAX_ABS = 4.0e-7
FAST_ASIN_MAX_ABS = 3.0e-7
# Exponents the fast power helper accepts: 2^(a e) must be a normal float for every float
# v = 2^e m (a * 149 < 126); 1/2 keeps sqrt (correctly rounded).
FAST_POW_RANGE = (0.0, 0.8)
# The table helper: +-2^(a e) indexed by the sign and exponent bits (e = -126..127; the
# denormals' e = -149..-127 in a second table), and per interval [c, c + 1/N) of [1, 2)
# (N = POW_TABLE_INTERVALS) c^a in two floats and a polynomial of degree POW_TABLE_DEGREE - 1
# for ((c + d)^a - c^a)/d, d = m - c in [0, 1/N) (the low mantissa bits).
POW_TABLE_EXPONENTS = range(-126, 128)
POW_TABLE_DENORMAL_EXPONENTS = range(-149, -126)
POW_TABLE_INTERVALS = 64
POW_TABLE_DEGREE = 2


def _f32(x: Any) -> float:
    return float(np.float32(float(x)))


# The exact mode's float32 power on an ARM FPU (templates/c/helpers.c.j2, ``xsig``; elsewhere
# it is libm's powf, the same bits as before, as newlib's powf costs ~240 M4F instructions and
# glibc's is faster than the helper on x86-64): |v|^a = 2^(a (e + log2 m))
# for v = 2^e m, m in [1, 2): log2 m = -log2(rc_j) + log2(1 + r), r = m rc_j - 1 by one fma
# (|r| <= 0.031, rc_j the float nearest 1/c_j, c_j the midpoint of interval j of
# 2^EXACT_POW_TABLE_BITS of [1, 2); -log2(rc_j) in two floats), log2(1 + r) / r by a degree-
# EXACT_POW_LOG_DEGREE polynomial; a e exact as a_hi e (a_hi = a rounded to 12 fraction bits),
# n = round(a (e + log2 m)) by adding 1.5 2^23, 2^t for |t| <= 1/2 by 1 + t P(t), P of degree
# EXACT_POW_EXP_DEGREE, and n added to the result's exponent bits.  Chebyshev interpolation
# (mpmath, 100 bits).  Measured max relative error over every positive float for a = 0.7:
# 9.99e-8 (1.68 units of 2^-24; newlib's powf: < 1; test_exact_pow_every_float, -m slow), on
# the default test's sample 9.24e-8 (0.5385), 9.09e-8 (0.7), 9.08e-8 (2/3); stated bound
# EXACT_POW_MAX_REL.
EXACT_POW_TABLE_BITS = 3
EXACT_POW_LOG_DEGREE = 3
EXACT_POW_EXP_DEGREE = 5
EXACT_POW_MAX_REL = 1.2e-7
EXACT_POW_A_BITS = 12  # fraction bits of a_hi: a_hi e is exact in float for |e| <= 149


def _cheb_fit(f: Any, lo: Any, hi: Any, degree: int) -> list[Any]:
    """Monomial coefficients of the polynomial interpolating f at the degree + 1 Chebyshev
    nodes of [lo, hi] (mpmath numbers)."""
    n = degree + 1
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    nodes = [mid + half * mpmath.cos((2 * k + 1) * mpmath.pi / (2 * n)) for k in range(n)]
    vander = mpmath.matrix([[x ** j for j in range(n)] for x in nodes])
    coef = mpmath.lu_solve(vander, mpmath.matrix([f(x) for x in nodes]))
    return [coef[j] for j in range(n)]


@dataclass(frozen=True)
class ExactPowTables:
    """The exact mode's power: ``rows[j]`` = [rc_j, hi, lo, 0] (hi + lo = -log2(rc_j)),
    ``log`` the coefficients of log2(1 + r) / r, ``exp`` those of (2^t - 1) / t (float32,
    lowest degree first)."""

    rows: list[list[float]]
    log: list[float]
    exp: list[float]


def exact_pow_tables() -> ExactPowTables:
    """The tables and polynomials of the exact mode's power (mpmath at 100 bits)."""
    n = 1 << EXACT_POW_TABLE_BITS
    with mpmath.workprec(100):
        rows, rmax = [], mpmath.mpf(0)
        for j in range(n):
            rc = _f32(1 / (1 + (mpmath.mpf(j) + 0.5) / n))
            nl = -mpmath.log(mpmath.mpf(rc), 2)
            hi = _f32(nl)
            rows.append([rc, hi, _f32(nl - hi), 0.0])
            for m in (1 + mpmath.mpf(j) / n, 1 + mpmath.mpf(j + 1) / n):
                rmax = max(rmax, abs(m * rc - 1))
        ln2 = mpmath.log(2)
        lg = _cheb_fit(lambda r: mpmath.log1p(r) / ln2 / r, -rmax * 1.01, rmax * 1.01,
                       EXACT_POW_LOG_DEGREE)
        t = mpmath.mpf("0.5001")  # |t| <= 1/2 + the rounding of a (e + log2 m)
        ex = _cheb_fit(lambda x: mpmath.expm1(x * ln2) / x, -t, t, EXACT_POW_EXP_DEGREE)
    return ExactPowTables(rows, [_f32(c) for c in lg], [_f32(c) for c in ex])


def exact_pow_split(a: float) -> tuple[float, float, float]:
    """(a_hi, a_lo, a) as floats: a_hi = a rounded to EXACT_POW_A_BITS fraction bits, a_lo the
    float nearest a - a_hi (a_hi + a_lo = a within 2^-37 a), and a rounded to float."""
    scale = float(1 << EXACT_POW_A_BITS)
    hi = round(a * scale) / scale
    return hi, _f32(a - hi), _f32(a)


@dataclass(frozen=True)
class PowTables:
    """The tables of the fast power helper for one exponent (float32 values).

    ``e[s * 256 + f]`` = (-1)^s 2^(a (f - 127)) for the exponent fields f = 1..254 (0 for the
    unused fields 0 and 255); ``s[s][f]`` = (-1)^s 2^(a (f - 150)) for f = 1..23 (the
    denormals, scaled by 2^23); ``m[j]`` = [hi, lo, g_0, ..] for the interval j of [1, 2) that
    starts at c = 1 + j/POW_TABLE_INTERVALS: c^a = hi + lo and ((c + d)^a - c^a)/d ~
    sum g_k d^k (:func:`interval_rows`)."""

    e: list[float]
    s: list[list[float]]
    m: list[list[float]]


def ripple_nodes(n: int, width: Any) -> list[Any]:
    """The n nodes x_k in (0, width] that, with 0, make the largest |t prod(t - x_k)| over
    [0, width] least: the roots of the Chebyshev polynomial T_(n+1) mapped so that its smallest
    root falls on 0 and 1 on ``width`` (mpmath numbers).  Interpolating f(c + t) - f(c) through
    t = 0 and these nodes gives an error of about that product times f^(n+1)/(n+1)!."""
    s = [mpmath.cos((2 * k + 1) * mpmath.pi / (2 * (n + 1))) for k in range(n + 1)]
    lo = min(s)
    return sorted(width * (x - lo) / (1 - lo) for x in s if x != lo)


def interval_rows(f: Any, starts: Sequence[Any], width: Any, degree: int) -> list[list[float]]:
    """Per interval [c, c + width) of ``starts``: [hi, lo, g_0, .., g_(degree-1)] (float32),
    f(c) = hi + lo and (f(c + t) - f(c))/t ~ sum g_k t^k interpolated at :func:`ripple_nodes`
    (mpmath at the caller's precision)."""
    nodes = ripple_nodes(degree, width)
    vander = mpmath.matrix([[t ** k for k in range(degree)] for t in nodes])
    rows = []
    for c in starts:
        fc = f(c)
        hi = _f32(fc)
        coef = mpmath.lu_solve(vander, mpmath.matrix([(f(c + t) - fc) / t for t in nodes]))
        rows.append([hi, _f32(fc - hi)] + [_f32(coef[k]) for k in range(degree)])
    return rows


def pow_tables(a: float) -> PowTables:
    """The tables of the fast power helper for the exponent a, computed with mpmath at 80 bits
    (the same on every machine)."""
    n = POW_TABLE_INTERVALS
    with mpmath.workprec(80):
        am = mpmath.mpf(a)
        pos = [0.0] + [_f32(mpmath.power(2, am * k)) for k in POW_TABLE_EXPONENTS] + [0.0]
        den = [0.0] + [_f32(mpmath.power(2, am * k)) for k in POW_TABLE_DENORMAL_EXPONENTS]
        m = interval_rows(lambda x: mpmath.power(x, am), [1 + mpmath.mpf(j) / n for j in range(n)],
                          mpmath.mpf(1) / n, POW_TABLE_DEGREE)
    return PowTables(pos + [-v for v in pos], [den, [-v for v in den]], m)


def atan_table() -> list[list[float]]:
    """The rows of the fast atan on [0, 1] (mpmath at 80 bits): [hi, lo, g_0 / n, g_1 / n^2, ..]
    for the interval that starts at c = j/n, j = 0..n (n = ATAN_TABLE_INTERVALS; the g_k of
    :func:`interval_rows` scaled for the argument n t)."""
    n = ATAN_TABLE_INTERVALS
    with mpmath.workprec(80):
        starts = [mpmath.mpf(j) / n for j in range(n + 1)]
        rows = interval_rows(mpmath.atan, starts, mpmath.mpf(1) / n, ATAN_TABLE_DEGREE)
    pad = [0.0] * (ATAN_TABLE_ROW - ATAN_TABLE_DEGREE - 2)
    # the polynomial is evaluated at t' = n t (exact): g_k n^-(k+1), powers of two, exact too
    return [row[:2] + [g * float(n) ** -(k + 1) for k, g in enumerate(row[2:])] + pad
            for row in rows]


@dataclass
class FastPow:
    """``pow_hook`` printing ``v^a`` (0 < a <= 0.8, a != 1/2) as a call of a generated helper,
    and (:meth:`sig`) ``sig_hook`` printing ``sig^a(x) = copysign(|x|^a, x)`` as one call of
    the signed helper (the sign is carried by the exponent table: no ``fabsf`` and
    ``copysignf`` around the call).

    The exponents seen are collected (in order of first use) for :func:`helpers_context`.
    """

    prefix: str
    exponents: dict[str, float]

    @staticmethod
    def tag(exponent: float) -> str:
        return format(exponent, ".9g").replace(".", "p").replace("-", "m")

    def _helper(self, kind: str, exponent: float) -> str | None:
        lo, hi = FAST_POW_RANGE
        if not (lo < exponent <= hi) or exponent == 0.5:
            return None
        tag = self.tag(exponent)
        if self.exponents.setdefault(tag, exponent) != exponent:  # pragma: no cover
            raise ValueError(f"exponents {exponent!r} and {self.exponents[tag]!r} share {tag}")
        return f"{self.prefix}_{kind}_{tag}"

    def __call__(self, printer: CPrinter, base: str, exponent: float) -> str | None:
        fn = self._helper("pow", exponent)
        return None if fn is None else printer.helper_call(fn, base)

    def sig(self, printer: CPrinter, x: str, exponent: float) -> str | None:
        fn = self._helper("sig", exponent)
        return None if fn is None else printer.helper_call(fn, x)


@dataclass
class ExactPow:
    """``pow_hook`` and ``sig_hook`` of the exact float32 step: ``v^a`` and ``sig^a(x)``
    (0 < a <= 0.8, a != 1/2) as calls of the one power helper ``xsig`` with the exponent's
    constants ``<P>_xpow_<tag>`` (see EXACT_POW_TABLE_BITS); the base of ``v^a`` is >= 0 in
    the law (a negative one gives -|v|^a, not powf's NaN).  Exponents seen are collected."""

    prefix: str
    exponents: dict[str, float]

    def _call(self, printer: CPrinter, x: str, exponent: float) -> str | None:
        lo, hi = FAST_POW_RANGE
        if not (lo < exponent <= hi) or exponent == 0.5:
            return None
        tag = FastPow.tag(exponent)
        if self.exponents.setdefault(tag, exponent) != exponent:  # pragma: no cover
            raise ValueError(f"exponents {exponent!r} and {self.exponents[tag]!r} share {tag}")
        return printer.helper_call(f"{self.prefix}_xsig", x, f"{self.prefix}_xpow_{tag}")

    def __call__(self, printer: CPrinter, base: str, exponent: float) -> str | None:
        return self._call(printer, base, exponent)

    def sig(self, printer: CPrinter, x: str, exponent: float) -> str | None:
        return self._call(printer, x, exponent)


def fast_wrap(printer: CPrinter, x: str) -> str:
    """``wrap_hook`` printing the angle wrap as a call of the conditional +-2 pi helper."""
    return printer.helper_call(f"{printer.config.symbol_prefix}_wrap", x)


def exact_wrap(printer: CPrinter, x: str) -> str:
    """``wrap_hook`` of the exact float32 step: the floor formula's bits, after one compare
    (``wrapx``: |x| < 3 gives x, as the formula does there)."""
    return printer.helper_call(f"{printer.config.symbol_prefix}_wrapx", x)


def fast_sig_sqrt(printer: CPrinter, x: str, exponent: float) -> str | None:
    """``sig_hook`` printing ``sig^(1/2)(x) = copysign(sqrt(|x|), x)`` as one call of the
    helper that takes the sign from the bits of ``x`` (the same bits)."""
    if exponent != 0.5:
        return None
    return printer.helper_call(f"{printer.config.symbol_prefix}_sig_sqrt", x)


def fast_clamp(printer: CPrinter, x: str, m: str, nonneg: bool) -> str:
    """``clamp_hook`` printing ``fmin(fmax(x, -m), m)`` as a call of the one-compare helper
    (``clamp_nonneg`` where m >= +0 is known: the saturated value is then +-m by x's sign)."""
    kind = "clamp_nonneg" if nonneg else "clamp"
    return printer.helper_call(f"{printer.config.symbol_prefix}_{kind}", x, m)


def nonnegative_derived(graphs: Graphs) -> list[str]:
    """The entries ``derived[k]`` that derive copies from a PARAMS entry whose rule keeps it
    > 0 (its range's lo > 0; the step runs only with validated parameters): torque_max, un_max,
    ... (found on the derive graph itself)."""
    pv = ca.SX.sym("p", PARAMS.size)
    dv = graphs.derive(pv)
    out = []
    for name, size, _ in DERIVED.blocks:
        rule = PARAM_RULES.get(name)
        if rule is None or not rule.lo > 0.0 or name not in {n for n, _, _ in PARAMS.blocks}:
            continue
        for i in range(size):
            k, j = DERIVED.offset(name) + i, PARAMS.offset(name) + i
            if ca.is_equal(dv[k], pv[j]):
                out.append(f"derived[{k}]")
    return out


def helper_names(config: CConfig) -> dict[str, str]:
    """math.h names printed as calls of the generated helpers in this configuration."""
    P = config.symbol_prefix
    names = {"fmin": f"{P}_fmin", "fmax": f"{P}_fmax"}
    if config.precision == "f32":
        names["floor"] = f"{P}_floor"
    if config.fast:  # sign by selects: no int subtraction and conversion
        names |= {"atan2": f"{P}_atan2", "asin": f"{P}_asin", "sign": f"{P}_sign"}
    return names


def helpers_context(config: CConfig, used: set[str], exponents: dict[str, float]) -> dict:
    """Variables of templates/c/helpers.c.j2: which helpers to emit, constants as literals."""
    P, lit = config.symbol_prefix, config.literal
    flags = {k: f"{P}_{k}" in used
             for k in ("fmin", "fmax", "sign", "floor", "atan2", "asin", "wrap", "wrapx", "clamp",
                       "clamp_nonneg", "sig_sqrt")}
    flags["fmin"] = flags["fmin"] or flags["clamp"]  # clamp's saturated case uses both
    flags["fmax"] = flags["fmax"] or flags["clamp"]
    flags["atan2_q"] = flags["atan2"] or flags["asin"]  # asin is written with atan2_q
    flags["floor"] = flags["floor"] or flags["wrap"] or flags["wrapx"]  # their general case
    pows, tables = [], []
    bits = POW_TABLE_INTERVALS.bit_length() - 1  # mantissa bits of the interval index
    for tag, a in exponents.items():
        kinds = [k for k in ("pow", "sig") if f"{P}_{k}_{tag}" in used]
        if not kinds:
            continue
        t = pow_tables(a)
        per_line = 6
        tables.append({
            "tag": tag, "exponent": format(a, ".9g"), "intervals": POW_TABLE_INTERVALS,
            "degree": POW_TABLE_DEGREE, "shift": 23 - bits,
            "low_mask": hex((1 << (23 - bits)) - 1),
            # the two signs' halves apart: CTSM_F32_SMALL_POW_TABLES keeps the first only
            "e_rows": [", ".join(lit(v) for v in t.e[i:min(i + per_line, 256)]) + ","
                       for i in range(0, 256, per_line)],
            "e_rows_neg": [", ".join(lit(v) for v in t.e[i:min(i + per_line, 512)]) + ","
                           for i in range(256, 512, per_line)],
            "s_rows": ["{" + ", ".join(lit(v) for v in row) + "}," for row in t.s],
            "m_rows": ["{" + ", ".join(lit(v) for v in row) + "}," for row in t.m],
        })
        pows += [{"tag": tag, "exponent": format(a, ".9g"), "signed": k == "sig"} for k in kinds]
    xsig = f"{P}_xsig" in used
    xt = exact_pow_tables() if xsig else None
    return {
        "P": P, "M": config.macro_prefix, **flags, "pows": pows, "pow_tables": tables,
        "xsig": xsig,
        "xpows": [{"tag": tag, "exponent": format(a, ".9g"),
                   "k": ", ".join(lit(v) for v in exact_pow_split(a))}
                  for tag, a in exponents.items()] if xsig else [],
        "xlog_rows": ["{" + ", ".join(lit(v) for v in row) + "}," for row in xt.rows]
        if xt else [],
        "xlog_n": 1 << EXACT_POW_TABLE_BITS, "xlog_shift": 23 - EXACT_POW_TABLE_BITS,
        "xlog_coefs": [lit(v) for v in xt.log] if xt else [],
        "xexp_coefs": [lit(v) for v in xt.exp] if xt else [],
        "xpow_bound": f"{EXACT_POW_MAX_REL:.1e}",
        "lit_1p5_2p23": lit(1.5 * 2.0 ** 23), "lit_2p23": lit(2.0 ** 23),
        "zero": lit(0.0), "one": lit(1.0), "two_m23": lit(2.0 ** -23),
        "fmin_fn": config.math("fmin"), "fmax_fn": config.math("fmax"),
        "atan_rows": (["{" + ", ".join(lit(v) for v in row) + "}," for row in atan_table()]
                      if flags["atan2_q"] else []),
        "atan_n": ATAN_TABLE_INTERVALS, "atan_degree": ATAN_TABLE_DEGREE,
        "atan_row": ATAN_TABLE_ROW,
        "lit_atan_n": lit(float(ATAN_TABLE_INTERVALS)),
        "lit_atan_inv_n": lit(1.0 / ATAN_TABLE_INTERVALS),
        "pi": lit(math.pi), "pi_2": lit(math.pi / 2), "two_pi": lit(2 * math.pi),
        "pow_bound": f"{FAST_POW_MAX_REL:.1e}", "atan2_bound": f"{FAST_ATAN2_MAX_ABS:.1e}",
        "asin_bound": f"{FAST_ASIN_MAX_ABS:.1e}",
    }


def render_helpers(config: CConfig, used: set[str], exponents: dict[str, float]) -> str:
    """C definitions of the helpers in ``used`` (static functions, prefixed names)."""
    tmpl = environment().get_template("c/helpers.c.j2")
    return tmpl.render(helpers_context(config, used, exponents)).rstrip("\n") + "\n"


# ----------------------------------------------------------------------------- context


@dataclass
class Printers:
    """The printers of one core: ``step`` for ``init`` and ``step`` (the fast helpers when
    ``config.fast``), ``exact`` for ``derive`` (always libm), and the fast powers' exponents."""

    step: CPrinter
    exact: CPrinter
    exponents: dict[str, float]

    def helpers(self) -> str:
        """C definitions of every helper either printer called."""
        return render_helpers(self.step.config, self.step.used | self.exact.used, self.exponents)


def printers(config: CConfig, pow_hooks: Sequence[PowHook] = (),
             nonnegative: Sequence[str] = (), exact_pow: bool = False) -> Printers:
    """:class:`Printers` of one precision (``pow_hooks``: see :class:`CPrinter`, tried before
    the fast helpers; ``nonnegative``: entries known >= +0, for the fast clamp; ``exact_pow``:
    the exact float32 step's powers by the ``xsig`` helper, :class:`ExactPow`, not powf)."""
    P = config.symbol_prefix
    helpers = helper_names(config)
    exponents: dict[str, float] = {}
    fast_pow = FastPow(P, exponents)
    hooks = [*pow_hooks, fast_pow] if config.fast else list(pow_hooks)
    # the signed helpers only when no caller hook may want the powers inside sig^a
    sig_hooks = [fast_pow.sig, fast_sig_sqrt] if config.fast and not pow_hooks else []
    # the paper's exact float32 step takes the helpers that give libm's bits (sign, clamp,
    # sig^(1/2)) and the Sethi-Ullman schedule (the same operations), and xsig for its powers
    tuned = config.fast or (exact_pow and config.precision == "f32")
    if tuned and not config.fast:
        xpow = ExactPow(P, exponents)
        hooks = [*pow_hooks, xpow]
        sig_hooks = [xpow.sig, fast_sig_sqrt] if not pow_hooks else []
        helpers["sign"] = f"{P}_sign"
    wrap_hooks = [fast_wrap] if config.fast else [exact_wrap] if tuned else []
    clamp_hooks = [fast_clamp] if tuned else []
    step = CPrinter(config, real=f"{P}_real", pow_hooks=hooks, helpers=helpers,
                    sig_hooks=sig_hooks, wrap_hooks=wrap_hooks, schedule=tuned,
                    clamp_hooks=clamp_hooks, nonnegative=nonnegative if tuned else ())
    exact = CPrinter(config, real=f"{P}_real", pow_hooks=pow_hooks,
                     helpers={k: v for k, v in helpers.items()
                              if k in ("fmin", "fmax", "sign", "floor")})
    return Printers(step, exact, exponents)


def param_fields(layout: Layout, values: Sequence[float], config: CConfig) -> list[dict]:
    """The ``P_params`` members of a parameter layout, each with its ``assign`` rows (the
    struct member, its flat index, the design's value as a literal of this precision)."""
    params = _fields(layout, "p")
    for f in params:
        off, n = f["offset"], f["size"]
        f["assign"] = [
            {
                "lhs": f"{f['name']}[{i}]" if n > 1 else f["name"],
                "flat": off + i,
                "value": config.literal(values[off + i]),
            }
            for i in range(n)
        ]
    return params


def param_rules(rows: Sequence[Param], config: CConfig) -> list[dict[str, Any]]:
    """``P_params_validate``'s rule of each parameter row, in struct order: its range (and
    cross-field condition) from the one parameter table, code EPARAM_BASE + i."""
    P = config.symbol_prefix
    rules = []
    for i, row in enumerate(rows):
        ref = f"p->{row.name}" if row.size > 1 else f"&p->{row.name}"
        check = (f"{P}_all_within({ref}, {row.size}, {config.literal(row.lo)}, "
                 f"{config.literal(row.hi)})")
        if row.extra:
            check += f" && {row.extra}"
        rules.append({"name": row.name, "upper": row.name.upper(), "code": EPARAM_BASE + i,
                      "text": row.rule, "check": check, "index": i, "size": row.size,
                      "lo": config.literal(row.lo), "hi": config.literal(row.hi),
                      "extra": row.extra})
    return rules


INPUT_REALS = [*(f"q[{i}]" for i in range(4)), *(f"omega[{i}]" for i in range(3)),
               *(f"q_sp[{i}]" for i in range(4)), "dt"]


def guard_context(config: CConfig) -> dict[str, Any]:
    """The variables of the pieces every core shares (templates/c/finite.c.j2, guards.c.j2):
    the real's bit patterns, literals, the input reals tested for finiteness, the maths mode."""
    f32 = config.precision == "f32"
    return {
        "P": config.symbol_prefix, "M": config.macro_prefix, "real": config.ctype,
        "zero": config.literal(0.0), "one": config.literal(1.0),
        "bits_type": "uint32_t" if f32 else "uint64_t",
        "exp_mask": "0x7f800000u" if f32 else "0x7ff0000000000000u",
        "abs_mask": "0x7fffffffu" if f32 else "0x7fffffffffffffffu",
        "sign_shift": 31 if f32 else 63,
        "fabs_fn": config.math("fabs"),
        "quat_tol": f"{QUAT_TOL:g}", "quat_tol_lit": config.literal(QUAT_TOL),
        "input_reals": INPUT_REALS,
        "fma_fn": "fmaf" if f32 else "fma",
        "fast_fma_macro": "__FP_FAST_FMAF" if f32 else "__FP_FAST_FMA",
        "math_mode": config.math_mode if f32 else "exact",
        "generator_version": GENERATOR_VERSION,
    }


def render_context(
    design: Design, config: CConfig, graphs: Graphs, pow_hooks: Sequence[PowHook] = ()
) -> dict[str, Any]:
    """Template variables of one precision (``pow_hooks``: see :class:`CPrinter`).

    ``derive`` (once per parameter set) is always printed with libm; ``init`` and ``step`` use
    the fast helpers when ``config.fast``.
    """
    P = config.symbol_prefix
    pr = printers(config, pow_hooks,
                  nonnegative_derived(graphs) if config.precision == "f32" else (),
                  exact_pow=True)
    graph_derive = pr.exact.function(graphs.derive, f"{P}_graph_derive")
    # fast mode stores each output as soon as it is computed: P_step passes c->x as both x and
    # x_next of the step, a disjoint x to init, and local or disjoint arrays for the rest
    graph_init = pr.step.function(graphs.init, f"{P}_graph_init", inplace={})
    # the state, the parameters and the measurements through the context and the input
    # pointers: 7 arguments fewer to pass (P_step passes c->x as both x and x_next)
    through = ([f"{P}_ctx *c", f"const {P}_input *in"],
               {"x": "c->x", "x_next": "c->x", "derived": "c->derived", "q": "in->q",
                "omega": "in->omega", "q_sp": "in->q_sp", "dt": "(&in->dt)"})
    graph_step = pr.step.function(graphs.step, f"{P}_graph_step",
                                  storage=f"{config.macro_prefix}_GRAPH_STEP_STORAGE ",
                                  inplace={"x_next": "x"}, through=through)
    # the reals step_finite tests (the others flow into one of them, see nonfinite_cover)
    arrays = {"x_next": "x", "outputs": "y"}
    step_checks = [f"{arrays[graphs.step.name_out(oi)]}[{row}]"
                   for oi, row in CPrinter.nonfinite_cover(graphs.step)]
    # in flight the observer states that ESTATE bounds are left to that test: above() flags an
    # infinity or a NaN too, and its failing branch tells ENONFINITE from ESTATE
    bounded = {f"x[{STATE.offset('gamma0') + i}]" for i in range(ESTATE_REALS)}
    step_checks = [c for c in step_checks if c.startswith("y")] + \
        [c for c in step_checks if c.startswith("x") and c not in bounded]
    c = design.controller
    return {
        **guard_context(config),
        "preamble": file_preamble(design).rstrip("\n"),
        "design_hash": design.digest(),
        "alpha1": repr(c.alpha1),
        "alpha2": repr(c.alpha2),
        "reaching_update": c.reaching_update,
        "rules": param_rules([PARAM_RULES[n] for n, _, _ in PARAMS.blocks], config),
        "params": param_fields(PARAMS, params_vector(design), config),
        "outputs": _fields(OUTPUTS, "out"),
        "state": _blocks(STATE),
        "derived": _blocks(DERIVED),
        "state_doc": " ".join(f"{n}[{s}]" for n, s, _ in STATE.blocks),
        "params_size": PARAMS.size,
        "state_size": STATE.size,
        "derived_size": DERIVED.size,
        "output_size": OUTPUTS.size,
        "step_checks": step_checks,
        "step_finite_loops": True,
        "estate_reals": ESTATE_REALS,
        "torque_offsets": [OUTPUTS.offset(n) for n in TORQUE_OUTPUTS],
        "helpers": pr.helpers(),
        "graph_derive": graph_derive,
        "graph_init": graph_init,
        "graph_step": graph_step,
        "early_stores": pr.step.schedule,
    }


def render_c(
    design: Design, graphs: Graphs | None = None, pow_hooks: Sequence[PowHook] = (),
    math: MathMode = "exact",
) -> dict[str, str]:
    """Generated C files of a design: ``{"c/<prefix>_f32.h": text, ...}`` (sorted keys).

    ``pow_hooks`` customise how ``pow(x, constant)`` is printed (tried before the fast
    helpers); ``math="fast"`` uses the polynomial helpers in the float32 core (see
    :class:`~designer.codegen.config.CConfig`).
    """
    if math not in MATH_MODES:
        raise ValueError(f"math = {math!r}: must be 'exact' or 'fast'")
    graphs = graphs or build_graphs(design)
    env = environment()
    header, source = env.get_template("c/controller.h.j2"), env.get_template("c/controller.c.j2")
    files: dict[str, str] = {}
    for precision in PRECISIONS:
        config = CConfig(precision, design.module.c_prefix, math)
        ctx = render_context(design, config, graphs, pow_hooks)
        files[f"c/{config.basename}.h"] = header.render(ctx)
        files[f"c/{config.basename}.c"] = source.render(ctx)
    return dict(sorted(files.items()))
