"""Fast float32 maths (``math="fast"``): helper error bounds, strict builds, equivalence."""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from designer.build import (
    EDT,
    EGYRO,
    ENONFINITE,
    EQUAT,
    ESTATE,
    OK,
    STRICT_CFLAGS,
    CController,
    compile_object,
    compile_shared,
    undefined_symbols,
)
from designer.cli import main as cli_main
from designer.codegen.c_core import (
    EXACT_POW_MAX_REL,
    FAST_ASIN_MAX_ABS,
    FAST_ATAN2_MAX_ABS,
    FAST_POW_MAX_REL,
    POW_TABLE_DEGREE,
    POW_TABLE_DENORMAL_EXPONENTS,
    POW_TABLE_EXPONENTS,
    POW_TABLE_INTERVALS,
    FastPow,
    nonnegative_derived,
    pow_tables,
    render_c,
    render_helpers,
)
from designer.codegen.config import CConfig
from designer.codegen.printer import CPrinter, UnsupportedOperation
from designer.design import Design, default_design
from designer.law import OBS_EXP, build_graphs
from designer.verify import compare_precision, random_cases

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")

P = "ctsm_f32"
CFG = CConfig("f32", "ctsm", "fast")


def _exponents(design: Design) -> dict[str, float]:
    c = design.controller
    return {FastPow.tag(a): a for a in (c.alpha1, c.alpha2, float(OBS_EXP[0]), 1.0 / 3.0)}


@pytest.fixture(scope="module")
def design() -> Design:
    return default_design()


@pytest.fixture(scope="module")
def helpers(design: Design, tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    """The generated helpers (exactly as rendered) behind array wrappers, strict flags."""
    return _helpers_lib(design, tmp_path_factory.mktemp("helpers"))


@pytest.fixture(scope="module")
def helpers_small(design: Design, tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    """The same with CTSM_F32_SMALL_POW_TABLES = 1 (the powers' positive exponent tables)."""
    return _helpers_lib(design, tmp_path_factory.mktemp("helpers_small"),
                        "#define CTSM_F32_SMALL_POW_TABLES 1\n")


def _helpers_lib(design: Design, d: Path, defines: str = "") -> ctypes.CDLL:
    exps = _exponents(design)
    used = {f"{P}_{k}_{t}" for t in exps for k in ("pow", "sig")} | {
        f"{P}_{n}" for n in ("atan2", "asin", "floor", "fmin", "fmax", "sign", "wrap", "clamp",
                                  "clamp_nonneg", "sig_sqrt")}
    src = (defines + "#include <math.h>\n#include <stdint.h>\n#include <string.h>\n"
           f"typedef float {P}_real;\n" + render_helpers(CFG, used, exps))
    loops = {f"{k}_{t}": ("x", f"{P}_{k}_{t}(x[i])") for t in exps for k in ("pow", "sig")}
    loops |= {"asin": ("x", f"{P}_asin(x[i])"), "floor": ("x", f"{P}_floor(x[i])"),
              "wrap": ("x", f"{P}_wrap(x[i])"),
              "sign": ("x", f"{P}_sign(x[i])"),
              "sig_sqrt": ("x", f"{P}_sig_sqrt(x[i])"),
              "copysign_sqrt": ("x", "copysignf(sqrtf(fabsf(x[i])), x[i])"),
              "atan2": ("x, const float *y", f"{P}_atan2(y[i], x[i])"),
              "fmin": ("x, const float *y", f"{P}_fmin(x[i], y[i])"),
              "fmax": ("x, const float *y", f"{P}_fmax(x[i], y[i])"),
              "clamp": ("x, const float *y", f"{P}_clamp(x[i], y[i])"),
              "clamp_nonneg": ("x, const float *y", f"{P}_clamp_nonneg(x[i], y[i])"),
              "minmax": ("x, const float *y", f"{P}_fmin({P}_fmax(x[i], -y[i]), y[i])")}
    for name, (args, expr) in loops.items():
        sig = f"void ev_{name}(const float *{args}, float *r, long n)"
        src += f"{sig};\n{sig}\n{{\n    long i;\n    for (i = 0; i < n; ++i) {{\n" \
               f"        r[i] = {expr};\n    }}\n}}\n"
    (d / "helpers.c").write_text(src)
    return ctypes.CDLL(str(compile_shared(d / "helpers.c", d / "libhelpers.so")))


def _call(lib: ctypes.CDLL, name: str, *args: np.ndarray) -> np.ndarray:
    arrs = [np.ascontiguousarray(a, dtype=np.float32) for a in args]
    out = np.empty_like(arrs[0])
    ptr = [a.ctypes.data_as(ctypes.c_void_p) for a in (*arrs, out)]
    getattr(lib, f"ev_{name}")(*ptr, ctypes.c_long(len(out)))
    return out


_CLEAN = """
import ctypes, sys
import numpy as np
lib = ctypes.CDLL(sys.argv[1])
x = np.load(sys.argv[3])
out = np.empty_like(x)
getattr(lib, "ev_" + sys.argv[2])(x.ctypes.data_as(ctypes.c_void_p),
                                  out.ctypes.data_as(ctypes.c_void_p), ctypes.c_long(len(x)))
np.save(sys.argv[3], out)
"""


def _call_clean(lib: ctypes.CDLL, name: str, x: np.ndarray, tmp: Path) -> np.ndarray:
    """``_call`` in a fresh interpreter: a library built with -ffast-math that an earlier test
    loaded sets flush-to-zero / denormals-are-zero for the whole process (crtfastmath)."""
    f = tmp / f"{name}.npy"
    np.save(f, np.ascontiguousarray(x, dtype=np.float32))
    subprocess.run([sys.executable, "-c", _CLEAN, lib._name, name, str(f)], check=True)
    return np.load(f)


EXACT_CFG = CConfig("f32", "ctsm", "exact")


@pytest.fixture(scope="module")
def exact_helpers(design: Design, tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    """The exact mode's power helper (as rendered, forced on: CTSM_F32_XPOW 1, it is the
    default on an ARM FPU only) behind array wrappers, strict flags."""
    exps = _exponents(design)
    src = ("#define CTSM_F32_XPOW 1\n#include <math.h>\n#include <stdint.h>\n"
           "#include <string.h>\n"
           f"typedef float {P}_real;\n"
           + render_helpers(EXACT_CFG, {f"{P}_xsig", f"{P}_wrapx"}, exps))
    sig = "void ev_wrapx(const float *x, float *r, long n)"
    src += f"{sig};\n{sig}\n{{\n    long i;\n    for (i = 0; i < n; ++i) {{\n" \
           f"        r[i] = {P}_wrapx(x[i]);\n    }}\n}}\n"
    for tag in exps:
        sig = f"void ev_xsig_{tag}(const float *x, float *r, long n)"
        src += f"{sig};\n{sig}\n{{\n    long i;\n    for (i = 0; i < n; ++i) {{\n" \
               f"        r[i] = {P}_xsig(x[i], {P}_xpow_{tag});\n    }}\n}}\n"
    d = tmp_path_factory.mktemp("exact_helpers")
    (d / "helpers.c").write_text(src)
    return ctypes.CDLL(str(compile_shared(d / "helpers.c", d / "libxhelpers.so")))


# ----------------------------------------------------------------------------- error bounds


def test_fast_pow_relative_error_bound(helpers: ctypes.CDLL, design: Design,
                                       tmp_path: Path) -> None:
    """Every 401st positive normal float, every 127th in the used range |x| in [1e-30, 1e6]
    and every 61st denormal, against pow in double with the design's (double) exponent."""
    every = np.arange(0x00800000, 0x7F800000, 401, dtype=np.uint32).view(np.float32)
    lo, hi = np.float32(1e-30).view(np.uint32), np.float32(1e6).view(np.uint32)
    used = np.arange(lo, hi, 127, dtype=np.uint32).view(np.float32)
    # denormals and specials from their bits, references in exact double arithmetic (this
    # process may flush float32 denormals, see _call_clean)
    dbits = np.arange(1, 0x00800000, 61, dtype=np.uint32)
    denormal = dbits.view(np.float32)
    special = np.array([0, 0x3F800000, 0x7F800000, 0x7FC00000, 1, 0x7F7FFFFF],
                       dtype=np.uint32).view(np.float32)  # 0, 1, inf, NaN, 2^-149, FLT_MAX
    exact = {"denormal": dbits.astype(np.float64) * 2.0**-149,
             "tail": np.array([2.0**-149, (2.0 - 2.0**-23) * 2.0**127])}
    for tag, a in _exponents(design).items():
        sub = _call_clean(helpers, f"pow_{tag}", np.concatenate([denormal, special]), tmp_path)
        for x, got in ((every, None), (used, None), (denormal, sub[:len(denormal)])):
            if got is None:
                got, ref = _call(helpers, f"pow_{tag}", x), np.power(x.astype(np.float64), a)
            else:
                ref = exact["denormal"] ** a
            rel = np.abs(got.astype(np.float64) - ref) / ref
            assert rel.max() <= FAST_POW_MAX_REL, (tag, rel.max(), x[np.argmax(rel)])
        s = sub[len(denormal):].astype(np.float64)
        assert s[0] == 0.0 and not np.signbit(s[0])  # sig(0) stays exactly 0
        assert s[1] == 1.0 and np.isposinf(s[2]) and np.isnan(s[3])
        ref = exact["tail"] ** a
        assert np.all(np.abs(s[4:] - ref) <= FAST_POW_MAX_REL * ref), (tag, s[4:], ref)


def _field_floats(field: int) -> np.ndarray:
    """Every positive float of one exponent field (0: every denormal)."""
    m = np.arange(1 if field == 0 else 0, 1 << 23, dtype=np.uint32)
    return (m | np.uint32(field << 23)).view(np.float32)


def _exact_rel(lib: ctypes.CDLL, tag: str, a: float, x: np.ndarray, tmp: Path) -> float:
    bits = x.view(np.uint32)
    ref = np.where(bits < 0x00800000, bits.astype(np.float64) * 2.0**-149,
                   x.astype(np.float64)) ** a  # denormals from their bits (see _call_clean)
    # only denormals need a clean process (a flushing one would not see them)
    call = _call_clean if bits.min() < 0x00800000 else lambda lib, n, x, _: _call(lib, n, x)
    got = call(lib, f"xsig_{tag}", x, tmp).astype(np.float64)
    return float((np.abs(got - ref) / ref).max())


def test_exact_pow_relative_error_bound(exact_helpers: ctypes.CDLL, design: Design,
                                        tmp_path: Path) -> None:
    """The exact mode's power (xsig: log2 by one table row and a polynomial, exp2 by a
    polynomial, a e exact), for the exponents of the step: every mantissa of the exponent
    field 127 (v in [1, 2)), every 7th of the denormals and of the fields 1 and 254, every
    401st positive normal float, within EXACT_POW_MAX_REL of pow in double; sig^a's sign, +-0,
    +-inf and NaN as they are.  (Every positive float for a = 0.7: 9.99e-8,
    test_exact_pow_every_float, -m slow.)"""
    every = np.arange(0x00800000, 0x7F800000, 401, dtype=np.uint32).view(np.float32)
    c = design.controller
    for a in (c.alpha1, c.alpha2, float(OBS_EXP[0])):
        tag = FastPow.tag(a)
        worst = max(_exact_rel(exact_helpers, tag, a, x, tmp_path)
                    for x in (every, _field_floats(127),
                              *(_field_floats(f)[::7] for f in (0, 1, 254))))
        print(f"xsig_{tag}: max relative error {worst:.3e}")
        assert worst <= EXACT_POW_MAX_REL, (tag, worst)
        x = np.array([0.5, -0.5, 3.0, -3.0, 1e-40, -1e-40], dtype=np.float32)
        got = _call_clean(exact_helpers, f"xsig_{tag}", x, tmp_path)
        assert np.array_equal(np.signbit(got), np.signbit(x)) and np.all(got[::2] == -got[1::2])
        special = np.array([0, 0x80000000, 0x7F800000, 0xFF800000, 0x7FC00000],
                           dtype=np.uint32).view(np.float32)
        s = _call_clean(exact_helpers, f"xsig_{tag}", special, tmp_path)
        assert np.array_equal(s[:4].view(np.uint32), special[:4].view(np.uint32))
        assert np.isnan(s[4])


def test_exact_wrap_has_the_floor_formula_s_bits(exact_helpers: ctypes.CDLL) -> None:
    """wrapx (the exact step's angle wrap): the bits of v - 2 pi floor((v + pi) / (2 pi)) in
    float for every v, near +-3 (its one-compare path's edge), +-pi, +-3 pi, large, signed
    zeros; NaN and infinities non-finite."""
    pi, two_pi = np.float32(np.pi), np.float32(2 * np.pi)
    rng = np.random.default_rng(7)
    edges = np.array([3.0, pi, 3 * pi, 0.0, 1e-30, 1e7], dtype=np.float32)
    near = np.concatenate([np.nextafter(edges, np.float32(-np.inf)), edges,
                           np.nextafter(edges, np.float32(np.inf))])
    v = np.concatenate([rng.uniform(-4 * pi, 4 * pi, 400_000), rng.uniform(-1e4, 1e4, 50_000),
                        near, -near]).astype(np.float32)
    want = v - two_pi * np.floor((v + pi) / two_pi)  # float32 at every operation
    got = _call(exact_helpers, "wrapx", v)
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
    bad = _call(exact_helpers, "wrapx", np.array([np.nan, np.inf, -np.inf], dtype=np.float32))
    assert not np.any(np.isfinite(bad))


@pytest.mark.slow
def test_exact_pow_every_float(exact_helpers: ctypes.CDLL, tmp_path: Path) -> None:
    """Every positive float (2^31 - 2^23 of them) for a = 0.7, the law's alpha2 (~2 min)."""
    tag = FastPow.tag(0.7)
    worst = max(_exact_rel(exact_helpers, tag, 0.7, _field_floats(f), tmp_path)
                for f in range(255))
    print(f"xsig_{tag}: max relative error over every positive float {worst:.3e}")
    assert worst <= EXACT_POW_MAX_REL


def _all_floats(lo: float, hi: float, chunk: int = 1 << 22):
    """Every float32 in [lo, hi), in chunks."""
    a, b = np.float32(lo).view(np.uint32), np.float32(hi).view(np.uint32)
    for s in range(int(a), int(b), chunk):
        yield np.arange(s, min(s + chunk, int(b)), dtype=np.uint32).view(np.float32)


def _max_rel(helpers: ctypes.CDLL, name: str, a: float, lo: float, hi: float) -> float:
    worst = 0.0
    for x in _all_floats(lo, hi):
        ref = x.astype(np.float64) ** a
        got = _call(helpers, name, x).astype(np.float64)
        worst = max(worst, float((np.abs(got - ref) / ref).max()))
    return worst


def test_table_power_bound_from_every_mantissa(helpers: ctypes.CDLL, design: Design) -> None:
    """The table helper's m^a part depends on the mantissa only: its error rho over every float
    of [1, 2) (where the exponent entry 2^0 = 1 is exact), plus the rounding of the +-2^(a e)
    entries of the normal and the denormal exponents (tau, checked <= 2^-24 here) and of the
    final product (2^-24), bounds the error over every float (a denormal is scaled by 2^23
    exactly and takes the same m^a part)."""
    for tag, a in _exponents(design).items():
        t = pow_tables(a)
        fields = np.arange(1, 255)
        exact = 2.0 ** (a * np.array(POW_TABLE_EXPONENTS, dtype=np.float64))
        assert len(t.e) == 512 and list(POW_TABLE_EXPONENTS) == list(fields - 127)
        assert t.e[0] == t.e[255] == t.e[256] == t.e[511] == 0.0  # fields 0, 255: rare path
        assert all(t.e[256 + f] == -t.e[f] for f in fields)
        den = 2.0 ** (a * np.array(POW_TABLE_DENORMAL_EXPONENTS, dtype=np.float64))
        assert len(t.s) == 2 and all(len(row) == 24 for row in t.s)
        assert all(t.s[1][f] == -t.s[0][f] for f in range(24))
        tau = max(float(np.max(np.abs(np.array(t.e)[fields] - exact) / exact)),
                  float(np.max(np.abs(np.array(t.s[0][1:]) - den) / den)))
        assert tau <= 2.0**-24 * (1 + 2.0**-20), (tag, tau)
        assert len(t.m) == POW_TABLE_INTERVALS
        assert all(len(row) == POW_TABLE_DEGREE + 2 for row in t.m)
        rho = _max_rel(helpers, f"pow_{tag}", a, 1.0, 2.0)
        bound = rho + tau + 2.0**-24
        print(f"pow_{tag}: mantissa error {rho:.3e}, table {tau:.3e}: bound {bound:.3e}")
        assert bound <= FAST_POW_MAX_REL, (tag, rho, tau)


def test_wrap_helper_is_exact_and_keeps_nonfinite(helpers: ctypes.CDLL) -> None:
    """wrap(v) in [-pi, pi) (float pi): where one 2 pi is enough (the exact k of
    floor((v + pi) / (2 pi)) is -1, 0 or 1: |v| up to 3 pi), v - 2 pi k exactly; beyond, the
    floor formula evaluated in float; NaN and infinities stay non-finite (they are caught after
    the step)."""
    pi, two_pi = np.float32(np.pi), np.float32(2 * np.pi)
    rng = np.random.default_rng(4)
    v = np.concatenate([rng.uniform(-4 * pi, 4 * pi, 400_000), rng.uniform(-1e4, 1e4, 100_000),
                        [pi, -pi, np.nextafter(pi, 0), np.nextafter(-pi, -4), 3 * pi, -3 * pi,
                         np.nextafter(3 * pi, 10), 0.0, -0.0, 1e-30, 1e7, -1e7]])
    v = v.astype(np.float32)
    k = np.floor((v.astype(np.float64) + np.float64(pi)) / np.float64(two_pi))
    near = np.abs(k) <= 1
    exact = (v.astype(np.float64) - k * np.float64(two_pi)).astype(np.float32)
    floor_formula = v - two_pi * np.floor((v + pi) / two_pi)  # in float32, as printed in C
    got = _call(helpers, "wrap", v)
    assert near.sum() > 290_000 and (~near).sum() > 190_000
    assert np.array_equal(got[near].view(np.uint32), exact[near].view(np.uint32))
    assert np.all((got[near] >= -pi) & (got[near] < pi))
    assert np.array_equal(got[~near].view(np.uint32), floor_formula[~near].view(np.uint32))
    bad = _call(helpers, "wrap", np.array([np.nan, np.inf, -np.inf], dtype=np.float32))
    assert not np.any(np.isfinite(bad))


def test_sig_helpers_are_the_signed_powers_bit_for_bit(helpers: ctypes.CDLL, design: Design,
                                                       tmp_path: Path) -> None:
    """sig_<a>(x) = copysign(pow_<a>(|x|), x) in every bit, for both signs, on every 257th
    float (normals, denormals, +-0, +-inf, NaN): so the bounds above hold for sig too."""
    bits = np.concatenate([np.arange(0, 0x7F800000, 257, dtype=np.uint32),
                           np.array([0, 1, 0x007FFFFF, 0x00800000, 0x7F7FFFFF, 0x7F800000,
                                     0x7FC00000], dtype=np.uint32)])
    pos = bits.view(np.float32)
    neg = (bits | np.uint32(0x80000000)).view(np.float32)
    for tag in _exponents(design):
        p = _call_clean(helpers, f"pow_{tag}", pos, tmp_path).view(np.uint32)
        for x, sign in ((pos, 0), (neg, 0x80000000)):
            got = _call_clean(helpers, f"sig_{tag}", x, tmp_path).view(np.uint32)
            nan = np.isnan(p.view(np.float32))
            assert np.array_equal(got[~nan], p[~nan] | np.uint32(sign)), tag
            assert np.all(np.isnan(got[nan].view(np.float32))), tag


def test_small_pow_tables_give_the_same_bits(helpers: ctypes.CDLL, helpers_small: ctypes.CDLL,
                                             design: Design, tmp_path: Path) -> None:
    """CTSM_F32_SMALL_POW_TABLES (the exponent tables' positive half, the sign ORed into the
    result's bits) changes no bit of sig_<a> or pow_<a>, for both signs, on every 257th float
    and the specials (the negative half it drops is the positive one negated)."""
    bits = np.concatenate([np.arange(0, 0x7F800000, 257, dtype=np.uint32),
                           np.array([0, 1, 0x007FFFFF, 0x00800000, 0x7F7FFFFF, 0x7F800000,
                                     0x7FC00000], dtype=np.uint32)])
    for x in (bits.view(np.float32), (bits | np.uint32(0x80000000)).view(np.float32)):
        for tag in _exponents(design):
            for kind in ("sig", "pow"):
                if kind == "pow" and np.signbit(x[0]):
                    continue  # pow_<a> is for v >= 0 (and -0)
                a = _call_clean(helpers, f"{kind}_{tag}", x, tmp_path).view(np.uint32)
                b = _call_clean(helpers_small, f"{kind}_{tag}", x, tmp_path).view(np.uint32)
                nan = np.isnan(a.view(np.float32))
                assert np.array_equal(a[~nan], b[~nan]), (kind, tag)
                assert np.all(np.isnan(b[nan].view(np.float32))), (kind, tag)
    neg0 = np.array([-0.0], dtype=np.float32)
    for tag in _exponents(design):
        assert _call_clean(helpers_small, f"pow_{tag}", neg0, tmp_path).view(np.uint32)[0] == \
            np.float32(-0.0).view(np.uint32)


def test_fast_atan2_and_asin_error_bounds(helpers: ctypes.CDLL) -> None:
    rng = np.random.default_rng(0)
    ang = np.linspace(-np.pi, np.pi, 1_000_001)
    r = 10.0 ** rng.uniform(-20, 20, ang.size)
    y, x = (r * np.sin(ang)).astype(np.float32), (r * np.cos(ang)).astype(np.float32)
    axes = np.array([1.0, -1.0, 0.0, 0.0, 3.0, -3.0], dtype=np.float32)
    y = np.concatenate([y, axes[[2, 2, 0, 1, 4, 5]]])
    x = np.concatenate([x, axes[[0, 1, 2, 2, 5, 4]]])  # (0, +-1), (+-1, 0), diagonals
    got = _call(helpers, "atan2", x, y).astype(np.float64)
    ref = np.arctan2(y.astype(np.float64), x.astype(np.float64))
    d = np.abs(got - ref)
    d = np.minimum(d, 2 * np.pi - d)  # +-pi are the same angle
    assert d.max() <= FAST_ATAN2_MAX_ABS, d.max()
    v = np.concatenate([np.linspace(-1, 1, 2_000_001), [-1.0, 1.0, 0.0]]).astype(np.float32)
    e = np.abs(_call(helpers, "asin", v).astype(np.float64) - np.arcsin(v.astype(np.float64)))
    print(f"atan2: max error {d.max():.3e} rad, asin: {e.max():.3e} rad")
    assert e.max() <= FAST_ASIN_MAX_ABS, e.max()


def test_floor_min_max_helpers_are_exact(helpers: ctypes.CDLL) -> None:
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(-2.0**24, 2.0**24, 200_000), rng.uniform(-4, 4, 200_000),
                        [-0.5, 0.5, -1.0, 1.0, 8388607.5, -8388607.5, 1e30, -1e30, -1e-30]])
    x = x.astype(np.float32)
    assert np.array_equal(_call(helpers, "floor", x), np.floor(x))
    y = rng.permutation(x)
    y[:1000] = x[:1000]  # ties
    assert np.array_equal(_call(helpers, "fmin", x, y), np.minimum(x, y))
    assert np.array_equal(_call(helpers, "fmax", x, y), np.maximum(x, y))
    s = np.concatenate([x, [0.0, -0.0, np.inf, -np.inf, np.nan]]).astype(np.float32)
    want = np.where(np.isnan(s), 0.0, np.sign(s)).astype(np.float32)  # sign(NaN) = 0
    assert np.array_equal(_call(helpers, "sign", s), want)


def test_sig_sqrt_helper_is_copysign_sqrt_bit_for_bit(helpers: ctypes.CDLL) -> None:
    """sig^(1/2) by the conditional negation has the bits of copysignf(sqrtf(fabsf(v)), v) on
    every 4099th float of both signs (zeros, denormals, infinities, NaNs among them)."""
    u = np.arange(0, 2**32, 4099, dtype=np.uint64).astype(np.uint32)
    v = np.concatenate([u, np.array([0, 0x80000000, 1, 0x80000001, 0x7f800000, 0xff800000,
                                     0x7fc00000, 0xffc00000], dtype=np.uint32)]).view(np.float32)
    got, want = _call(helpers, "sig_sqrt", v), _call(helpers, "copysign_sqrt", v)
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
    ok = ~np.isnan(v)
    assert np.array_equal(got[ok], np.copysign(np.sqrt(np.abs(v[ok])), v[ok]))


def test_clamp_helper_is_fmin_fmax_bit_for_bit(helpers: ctypes.CDLL) -> None:
    """clamp(x, m) has the bits of fmin(fmax(x, -m), m) for every x and m: inside, outside,
    at the bounds, signed zeros, infinities, NaN, a negative or NaN m."""
    rng = np.random.default_rng(2)
    special = np.array([0.0, -0.0, 1.0, -1.0, np.inf, -np.inf, np.nan, 1e-45, -1e-45, 3.0e38],
                       dtype=np.float32)
    x = np.concatenate([rng.uniform(-3, 3, 100_000), rng.standard_cauchy(100_000),
                        np.repeat(special, len(special))]).astype(np.float32)
    m = np.concatenate([rng.uniform(0, 2, 100_000), rng.uniform(-1, 2, 100_000),
                        np.tile(special, len(special))]).astype(np.float32)
    m[:1000] = np.abs(x[:1000])  # at the bounds
    got, want = _call(helpers, "clamp", x, m), _call(helpers, "minmax", x, m)
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
    # clamp_nonneg: the same for every m >= +0 or NaN (what the printer passes it)
    keep = ~(m < 0) & ~((m == 0) & np.signbit(m))
    got = _call(helpers, "clamp_nonneg", x[keep], m[keep])
    assert np.array_equal(got.view(np.uint32), want[keep].view(np.uint32))


# ----------------------------------------------------------------------------- generated code


@pytest.fixture(scope="module")
def fast_files(design: Design) -> dict[str, str]:
    return render_c(design, math="fast")


def _step_body(src: str) -> str:
    m = re.search(rf"void {P}_graph_step\(.*?\n\{{(.*?)\n\}}", src, re.S)
    assert m is not None
    return m.group(1)


def test_default_is_exact_and_fast_replaces_libm(design: Design,
                                                fast_files: dict[str, str]) -> None:
    exact = render_c(design)
    assert exact == render_c(design, math="exact")
    e_step, f_step = _step_body(exact["c/ctsm_f32.c"]), _step_body(fast_files["c/ctsm_f32.c"])
    # the exact step: libm's atan2f/asinf, its powers by the proved float helper (no powf)
    assert "powf(" not in e_step and "atan2f(" in e_step and f"{P}_xsig(" in e_step
    for fn in ("powf(", "atan2f(", "asinf(", "floorf(", "fminf(", "fmaxf("):
        assert fn not in f_step, fn
    # every power of the law is a sig^a: one signed helper, no fabsf/copysignf around it
    assert f"{P}_sig_0p5385(" in f_step and f"{P}_sig_0p7(" in f_step
    assert f"{P}_sig_0p666666667(" in f_step and f"{P}_pow_" not in f_step
    # sig^(1/2): one helper of copysignf(sqrtf(fabsf(x)), x)'s bits (the correctly rounded sqrt)
    assert f_step.count(f"{P}_sig_sqrt(") == 3 and "copysignf(" not in f_step
    assert "copysignf(" not in e_step and e_step.count(f"{P}_sig_sqrt(") == 3
    assert e_step.count(f"{P}_xsig(") == 9 and f"{P}_sig_0p" not in e_step
    assert fast_files["c/ctsm_f64.c"] == exact["c/ctsm_f64.c"]  # f64 stays on libm
    with pytest.raises(ValueError):
        render_c(design, math="quick")  # type: ignore[arg-type]


def test_wrap_pattern_is_one_helper_call_in_fast_mode(design: Design,
                                                      fast_files: dict[str, str]) -> None:
    """The law's 11 angle wraps x - 2 pi floor((x + pi) / (2 pi)) (9, and the sensor gap's roll
    and yaw changes) are recognised whole: one ctsm_f32_wrap call each in the fast step, the
    floor chain gone; the exact float32 step calls wrapx (the floor formula's bits after one
    compare), the f64 core keeps the chain."""
    f_step = _step_body(fast_files["c/ctsm_f32.c"])
    assert f_step.count(f"{P}_wrap(") == 11 and f"{P}_floor(" not in f_step
    assert "6.2831855f *" not in f_step
    exact = render_c(design)
    e_step = _step_body(exact["c/ctsm_f32.c"])
    assert f"{P}_wrap(" not in e_step and f"{P}_floor(" not in e_step
    assert e_step.count(f"{P}_wrapx(") == 11
    d_step = re.search(r"void ctsm_f64_graph_step\(.*?\n\{(.*?)\n\}", exact["c/ctsm_f64.c"], re.S)
    assert d_step is not None and d_step.group(1).count("floor(") == 11
    x = ca.SX.sym("x")
    y = ca.SX.sym("y")

    def hook(pr: CPrinter, v: str) -> str:
        return pr.helper_call("my_wrap", v)

    two_pi = 2 * np.pi
    f = ca.Function("f", [x, y], [ca.vertcat(x - two_pi * ca.floor((x + np.pi) / two_pi),
                                             y - two_pi * ca.floor((x + np.pi) / two_pi))],
                    ["x", "y"], ["r"])
    pr = CPrinter(CConfig("f32"), wrap_hooks=[hook])
    body = "\n".join(pr.body(f))
    # x's wrap is one call; y - 2 pi floor((x + pi) / 2 pi) is no wrap and keeps its floor
    assert body.count("my_wrap(w0)") == 1 and "floorf(" in body and pr.used == {"my_wrap"}


def test_symmetric_clamp_is_one_helper_call_in_fast_mode(design: Design,
                                                       fast_files: dict[str, str]) -> None:
    """fmin(fmax(x, -m), m) (m a value and its negation, or constants -c and c) is one clamp
    call in the fast step (the asin arguments, torque, applied torque, the reaching law's
    +-h K and +-un_max, s_hat and the sensor gap's +-R h: 17, all with m >= +0 known:
    constants 1, torque_max and un_max, which the parameter rules keep > 0, and h K, R h,
    products and sums of such values, the clamped dt and |u_n|); the dt clamp, whose bounds
    differ, keeps fmax and fmin, as do cos(pitch)'s floor (one fmax) and its reciprocal's caps
    (two fmin).  The exact float32 step calls the same clamps (they give fmin and fmax's
    bits); the f64 core keeps fmin/fmax."""
    f_step = _step_body(fast_files["c/ctsm_f32.c"])
    assert f_step.count(f"{P}_clamp_nonneg(") == 17 and f_step.count(f"{P}_clamp(") == 0
    assert f_step.count(f"{P}_fmin(") == 3 and f_step.count(f"{P}_fmax(") == 3
    files = render_c(design)
    e_step = _step_body(files["c/ctsm_f32.c"])
    for fn in ("clamp_nonneg", "clamp", "fmin", "fmax"):
        assert e_step.count(f"{P}_{fn}(") == f_step.count(f"{P}_{fn}("), fn
    assert "_clamp" not in files["c/ctsm_f64.c"]
    x, m, lo = ca.SX.sym("x"), ca.SX.sym("m"), ca.SX.sym("lo")

    def hook(pr: CPrinter, v: str, b: str, nonneg: bool) -> str:
        return pr.helper_call("my_clamp_pos" if nonneg else "my_clamp", v, b)

    f = ca.Function("f", [x, m, lo], [ca.vertcat(ca.fmin(ca.fmax(x, -m), m),
                                                 ca.fmin(ca.fmax(x, -2.0), 2.0),
                                                 ca.fmin(ca.fmax(x, lo), m),
                                                 ca.fmin(ca.fmax(x, -2.0), 3.0))],
                    ["x", "m", "lo"], ["r"])
    pr = CPrinter(CConfig("f32"), clamp_hooks=[hook])
    body = "\n".join(pr.body(f))
    assert "my_clamp(w0, w1)" in body and "my_clamp_pos(w0, 2.0f)" in body
    assert body.count("fminf(") == 2 and pr.used == {"my_clamp", "my_clamp_pos"}
    pr = CPrinter(CConfig("f32"), clamp_hooks=[hook], nonnegative={"m[0]"})
    body = "\n".join(pr.body(f))
    assert "my_clamp_pos(w0, w1)" in body and pr.used == {"my_clamp_pos"}
    # a bound computed from values known >= +0 (a listed input, |.|, sums, products, fmin of
    # two, fmax with one) is known >= +0 too; one with a factor of unknown sign is not
    pos = ca.fmin(m * (1.0 + 2.0 * ca.fabs(lo)), ca.fmax(lo, 0.5))
    any_sign = m * lo
    g = ca.Function("g", [x, m, lo], [ca.vertcat(ca.fmin(ca.fmax(x, -pos), pos),
                                                 ca.fmin(ca.fmax(x, -any_sign), any_sign))],
                    ["x", "m", "lo"], ["r"])
    pr = CPrinter(CConfig("f32"), clamp_hooks=[hook], nonnegative={"m[0]"})
    body = "\n".join(pr.body(g))
    assert body.count("my_clamp_pos(") == 1 and body.count("my_clamp(") == 1, body


def test_nonnegative_derived_are_the_copied_positive_parameters(design: Design) -> None:
    """The derived entries the clamp may assume >= +0: copies of parameters whose rule keeps
    them > 0 (torque_max, un_max, ...), not the gyroscopic coefficients or the state bounds."""
    from designer.law import DERIVED

    got = set(nonnegative_derived(build_graphs(design)))
    off = DERIVED.offset
    assert {f"derived[{off('torque_max') + i}]" for i in range(3)} <= got
    assert f"derived[{off('un_max')}]" in got
    assert not {f"derived[{off('a') + i}]" for i in range(3)} & got
    assert f"derived[{off('x_bound')}]" not in got and f"derived[{off('lam')}]" not in got


def test_scheduled_body_is_the_same_statements_in_a_valid_order(design: Design) -> None:
    """schedule=True prints the same statements (same text: the same operations, the same
    bits), each after the locals it reads, the output stores still after every statement."""
    step = build_graphs(design).step
    plain = CPrinter(CFG).body(step)
    sched = CPrinter(CFG, schedule=True).body(step)
    assert sorted(plain) == sorted(sched) and plain != sched
    seen: set[str] = set()
    stores = False
    for line in sched:
        m = re.match(r"const float (w\d+) = (.*);$", line)
        if m is None:
            stores = stores or "=" in line
            continue
        assert not stores, line  # no local after a store: outputs may alias inputs
        reads = set(re.findall(r"\bw\d+\b", m.group(2)))
        assert reads <= seen, (line, reads - seen)
        seen.add(m.group(1))


def test_early_stores_after_the_value_and_the_read_of_the_same_entry(design: Design) -> None:
    """body(inplace=...) with schedule=True: the same statements and stores, each store right
    after the statement of its value, a store into x_next[k] (x_next may be x itself) after the
    read of x[k]; without it every store stays after every statement."""
    step = build_graphs(design).step
    late = CPrinter(CFG, schedule=True).body(step)
    early = CPrinter(CFG, schedule=True).body(step, inplace={"x_next": "x"})
    assert sorted(late) == sorted(early) and late != early
    where: dict[str, int] = {}
    read: dict[int, int] = {}
    for i, line in enumerate(early):
        m = re.match(r"const float (w\d+) = (.*);$", line)
        if m is not None:
            where[m.group(1)] = i
            r = re.fullmatch(r"x\[(\d+)\]", m.group(2))
            if r is not None:
                read[int(r.group(1))] = i
            continue
        m = re.match(r"(x_next|outputs)\[(\d+)\] = (\w+);$", line)
        if m is None:
            continue
        pos = where.get(m.group(3), -1)
        if m.group(1) == "x_next":
            pos = max(pos, read.get(int(m.group(2)), -1))
        assert pos < i and all(ln.startswith(("x_next", "outputs")) for ln in early[pos + 1:i])
    assert CPrinter(CFG).body(step, inplace={"x_next": "x"}) == CPrinter(CFG).body(step)


@pytest.mark.parametrize("opt", ["-O2", "-Os"])
def test_fast_core_compiles_strict_and_float_only(fast_files: dict[str, str], opt: str,
                                                  tmp_path: Path) -> None:
    for rel, text in fast_files.items():
        (tmp_path / Path(rel).name).write_text(text)
    obj = compile_object(tmp_path / "ctsm_f32.c", tmp_path / "f.o", opt=opt)
    assert set(STRICT_CFLAGS) >= {"-Wconversion", "-Wfloat-equal", "-Wdouble-promotion"}
    und = set(undefined_symbols(obj))
    # powf is derive's L^(1/3) (once per parameter set); fmaf is inlined as vfma on FPv4/v5
    assert und <= {"powf", "sqrtf", "fmaf", "copysignf", "fabsf"}, und


def test_fast_one_step_equivalence(design: Design, fast_files: dict[str, str],
                                   tmp_path: Path) -> None:
    """10^4 random cases, same verify criterion as the exact core (tolerance not changed):
    the helpers' errors (<= 2e-7 relative, 4e-7 rad) are a few ulps, inside the 1e-4
    tolerance plus the 4-ulp input-noise spread the exact core is held to."""
    for rel, text in fast_files.items():
        (tmp_path / Path(rel).name).write_text(text)
    lib = compile_shared(tmp_path / "ctsm_f32.c", tmp_path / "libfast.so")
    graphs = build_graphs(design)
    cases = random_cases(design, 10_000, 0, graphs)
    for cmp_ in compare_precision(design, graphs, lib, "f32", cases):
        assert cmp_.ok, (cmp_.reference, cmp_.max_ratio, cmp_.bad_status)


def test_cli_math_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["generate", "--math", "fast", "-o", str(tmp_path)]) == 0
    capsys.readouterr()
    src = (tmp_path / "c" / "ctsm_f32.c").read_text()
    assert "/* maths: fast" in src and f"{P}_sig_0p7(" in src
    px4 = list(tmp_path.glob("px4/*/ctsm_f32.c"))
    assert px4 and px4[0].read_text() == src  # the PX4 module carries the fast core


@pytest.mark.parametrize("math", ["exact", "fast"])
def test_nonfinite_observer_state_is_enonfinite_not_estate(design: Design, math: str,
                                                           tmp_path: Path) -> None:
    """In flight the 9 observer states' finiteness is left to the ESTATE bound test: a NaN or
    +-inf there still gives ENONFINITE, a finite state beyond its bound ESTATE; both reject."""
    files = render_c(design, math=math)
    for rel, text in files.items():
        (tmp_path / Path(rel).name).write_text(text)
    c = CController(compile_shared(tmp_path / "ctsm_f32.c", tmp_path / "lib.so"), "f32")
    assert c.init() == OK
    q0 = np.array([np.cos(0.1), np.sin(0.1), 0.0, 0.0])
    om0, qsp0 = np.array([0.5, -0.2, 0.1]), np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(9):
        for bad, want in ((np.nan, ENONFINITE), (np.inf, ENONFINITE), (-np.inf, ENONFINITE),
                          (1e30, ESTATE), (-1e30, ESTATE)):
            for _ in range(3):
                c.step(q0, om0, qsp0, 0.0025)
                assert c.last_status == OK
            x = c.x
            x[k] = bad
            c.x = x
            out = c.step(q0, om0, qsp0, 0.0025)
            assert c.last_status == want, (k, bad)
            assert all((v == 0).all() for v in out.values()), (k, bad)
            assert not c.initialized and (c.x == 0).all(), (k, bad)


@pytest.mark.parametrize("math", ["exact", "fast"])
@pytest.mark.parametrize("extra", [(), ("-DCTSM_F32_CHECK_ALL",)])
def test_input_statuses_keep_their_order(design: Design, math: str, extra: tuple[str, ...],
                                         tmp_path: Path) -> None:
    """ENONFINITE before EQUAT before EGYRO, EDT only when nothing rejects: every pairing of
    a non-finite input real with a non-unit q or q_sp, an |omega| beyond gyro_max and a dt out
    of range (the input tests themselves see the non-finite reals unless every real is tested
    first, CTSM_F32_CHECK_ALL)."""
    files = render_c(design, math=math)
    for rel, text in files.items():
        (tmp_path / Path(rel).name).write_text(text)
    lib = compile_shared(tmp_path / "ctsm_f32.c", tmp_path / "lib.so", extra=extra)
    c = CController(lib, "f32")
    assert c.init() == OK
    q0 = np.array([np.cos(0.1), np.sin(0.1), 0.0, 0.0])
    om0, qsp0 = np.array([0.5, -0.2, 0.1]), np.array([1.0, 0.0, 0.0, 0.0])
    faults = {"q": ("q", 0, 1.2), "q_sp": ("q_sp", 3, 0.3), "omega": ("omega", 1, -40.0),
              "dt": ("dt", 0, 0.5)}
    rank = {"q": EQUAT, "q_sp": EQUAT, "omega": EGYRO, "dt": EDT}
    where = [("q", i) for i in range(4)] + [("omega", i) for i in range(3)] + \
        [("q_sp", i) for i in range(4)] + [("dt", 0)]
    cases = [((n, i, bad), f) for n, i in where for bad in (np.nan, np.inf, -np.inf)
             for f in [None, *faults]]
    cases += [(None, f) for f in faults] + [(None, (f, g)) for f in faults for g in faults]
    for nonfinite, fault in cases:
        for _ in range(2):
            c.step(q0, om0, qsp0, 0.0025)
            assert c.last_status == OK
        args = {"q": q0.copy(), "omega": om0.copy(), "q_sp": qsp0.copy(),
                "dt": np.array([0.0025])}
        fs = () if fault is None else (fault,) if isinstance(fault, str) else fault
        for f in fs:
            n, i, v = faults[f]
            args[n][i] = v
        if nonfinite is not None:
            args[nonfinite[0]][nonfinite[1]] = nonfinite[2]
        c.step(args["q"], args["omega"], args["q_sp"], float(args["dt"][0]))
        want = ENONFINITE if nonfinite is not None else \
            min((rank[f] for f in fs), key=[EQUAT, EGYRO, EDT].index, default=OK)
        assert c.last_status == want, (nonfinite, fault, c.last_status)


@pytest.mark.parametrize("math", ["exact", "fast"])
def test_every_nonfinite_input_fails_safe(design: Design, math: str, tmp_path: Path) -> None:
    """Each input real, NaN or +-inf, landed or in flight: ENONFINITE, zero outputs, reset.
    (q and omega are tested through the step's results when in flight, see
    CPrinter.nonfinite_inputs_covered; q_sp and dt before the step.)"""
    files = render_c(design, math=math)
    for rel, text in files.items():
        (tmp_path / Path(rel).name).write_text(text)
    c = CController(compile_shared(tmp_path / "ctsm_f32.c", tmp_path / "lib.so"), "f32")
    assert c.init() == OK
    q0 = np.array([np.cos(0.1), np.sin(0.1), 0.0, 0.0])
    om0, qsp0 = np.array([0.5, -0.2, 0.1]), np.array([1.0, 0.0, 0.0, 0.0])
    where = [("q", i) for i in range(4)] + [("omega", i) for i in range(3)] + \
        [("q_sp", i) for i in range(4)] + [("dt", 0)]
    for landed in (False, True):
        for name, i in where:
            for bad in (np.nan, np.inf, -np.inf):
                for _ in range(3):
                    c.step(q0, om0, qsp0, 0.0025)
                    assert c.last_status == OK
                args = {"q": q0.copy(), "omega": om0.copy(), "q_sp": qsp0.copy(),
                        "dt": np.array([0.0025])}
                args[name][i] = bad
                out = c.step(args["q"], args["omega"], args["q_sp"], float(args["dt"][0]),
                             landed=landed)
                assert c.last_status == ENONFINITE, (landed, name, i, bad)
                assert all((v == 0).all() for v in out.values()), (landed, name, i, bad)
                assert not c.initialized and (c.x == 0).all(), (landed, name, i, bad)


def test_function_through_pointer_expressions() -> None:
    """CPrinter.function(through=...) reads and writes the named arrays through the given
    expressions and declares the given parameters first instead of theirs: the body keeps its
    statements, other arrays (and names that merely end in a renamed one) keep theirs."""
    x, q, k = ca.SX.sym("x", 2), ca.SX.sym("q", 2), ca.SX.sym("k")
    f = ca.Function("f", [x, q, k], [ca.vertcat(x[0] * q[1] + k, x[1]), q[0] * k],
                    ["x", "q", "k"], ["x_next", "y"])
    pr = CPrinter(CConfig("f32"))
    plain = pr.function(f, "g")
    text = pr.function(f, "g", through=(["ctx *c", "const in_t *in"],
                                         {"x": "c->x", "x_next": "c->x", "q": "in->q"}))
    assert "void g(ctx *c, const in_t *in, const float k[1], float y[1])" in text
    assert "c->x[0]" in text and "in->q[1]" in text and "k[0]" in text and "y[0]" in text
    assert " x[" not in text and "x_next[" not in text and " q[" not in text
    assert len(text.splitlines()) == len(plain.splitlines())
    unused = ca.Function("u", [x, q], [x[0]], ["x", "q"], ["y"])
    with pytest.raises(UnsupportedOperation):
        pr.function(unused, "u", through=(["ctx *c"], {"x": "c->x", "q": "c->q"}))
