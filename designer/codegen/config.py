"""Per-back-end code generation settings (SymForce-style: one frozen config per back-end)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from fractions import Fraction
from typing import Literal

import numpy as np

Precision = Literal["f32", "f64"]
# "exact": libm for every transcendental function, except the float32 step's powers on an ARM
# FPU (one float helper within 1.2e-7 relative, c_core.EXACT_POW_MAX_REL; newlib's powf costs
# ~240 M4F instructions); "fast": float32 powers, atan2 and asin by the table helpers of
# templates/c/helpers.c.j2 (error bounds: docs/target.md).
MathMode = Literal["exact", "fast"]
MATH_MODES: tuple[MathMode, ...] = ("exact", "fast")

# C99 <math.h> functions the printer may call, by their double-precision name.
MATH_FUNCTIONS = (
    "pow", "fabs", "copysign", "sqrt", "sin", "cos", "tan", "atan2", "asin", "acos", "atan",
    "floor", "ceil", "fmin", "fmax", "exp", "log",
)

_PREFIX_RE = re.compile(r"[a-z][a-z0-9_]{0,15}")


@dataclass(frozen=True)
class CConfig:
    """Settings of the C back-end: floating-point precision, symbol prefix and maths mode.

    ``prefix`` is the design's ``module.c_prefix`` (e.g. ``ctsm``); exported symbols are
    ``<prefix>_<precision>_...`` (see :attr:`symbol_prefix`).  ``math_mode`` ``"fast"``
    replaces ``powf`` (constant exponents in (0, 0.8]), ``atan2f`` and ``asinf`` of the f32
    step by polynomial helpers; the f64 core and ``derive`` always use libm.
    """

    precision: Precision = "f32"
    prefix: str = "ctsm"
    math_mode: MathMode = "exact"

    def __post_init__(self) -> None:
        if self.precision not in ("f32", "f64"):
            raise ValueError(f"CConfig.precision = {self.precision!r}: must be 'f32' or 'f64'")
        if self.math_mode not in MATH_MODES:
            raise ValueError(
                f"CConfig.math_mode = {self.math_mode!r}: must be 'exact' or 'fast'")
        if not _PREFIX_RE.fullmatch(self.prefix):
            raise ValueError(
                f"CConfig.prefix = {self.prefix!r}: must be a lower-case C identifier of at "
                "most 16 characters"
            )

    @property
    def ctype(self) -> str:
        """C type of a real number."""
        return "float" if self.precision == "f32" else "double"

    @property
    def fast(self) -> bool:
        """True when the fast float32 helpers apply (f32 and ``math_mode == "fast"``)."""
        return self.precision == "f32" and self.math_mode == "fast"

    @property
    def literal_suffix(self) -> str:
        return "f" if self.precision == "f32" else ""

    @property
    def symbol_prefix(self) -> str:
        """Lower-case prefix of functions and types, e.g. ``ctsm_f32``."""
        return f"{self.prefix}_{self.precision}"

    @property
    def macro_prefix(self) -> str:
        """Upper-case prefix of macros, e.g. ``CTSM_F32``."""
        return self.symbol_prefix.upper()

    @property
    def basename(self) -> str:
        """File stem of the generated translation unit, e.g. ``ctsm_f32``."""
        return self.symbol_prefix

    def math(self, name: str) -> str:
        """C name of a math.h function in this precision (``sin`` -> ``sinf`` in f32)."""
        if name not in MATH_FUNCTIONS:
            raise KeyError(f"no C99 math function {name!r} known to the C back-end")
        return name + "f" if self.precision == "f32" else name

    def rounded(self, value: float) -> float:
        """``value`` rounded to this precision."""
        return float(np.float32(value)) if self.precision == "f32" else float(value)

    def literal(self, value: float) -> str:
        """Exact C literal of ``value`` rounded to this precision (``1.0f``, ``0.1``).

        f64 uses ``repr`` (shortest round-trip), f32 ``%.9g`` of the float32 value (9
        significant digits round-trip every float).  Non-finite constants are refused.
        """
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"non-finite constant {v!r} cannot be printed as a C literal")
        if self.precision == "f32":
            if abs(v) > float(np.finfo(np.float32).max):
                raise ValueError(f"constant {v!r} overflows float")
            f = np.float32(v)
            text = _shortest_float32(f)
        else:
            text = repr(v)
        if not any(c in text for c in ".eEn"):
            text += ".0"
        if text.startswith(("e", "E")):  # pragma: no cover - never produced by %g/repr
            raise AssertionError(text)
        return text + self.literal_suffix


def _shortest_float32(f: np.float32) -> str:
    """Shortest ``%.Ng`` (N <= 9) decimal that a C compiler reads back as exactly ``f``.

    Checked in exact rational arithmetic against the half-gaps to the neighbouring floats, so
    no decimal -> double -> float double rounding can fool it; ``%.9g`` always qualifies.
    """
    exact = Fraction(float(f))
    lo = Fraction(float(np.nextafter(f, np.float32(-np.inf))))
    hi = Fraction(float(np.nextafter(f, np.float32(np.inf))))
    even = (int(f.view(np.uint32)) & 1) == 0
    for digits in range(6, 10):
        cand = f"{float(f):.{digits}g}"
        d = Fraction(cand)
        below, above = (exact + lo) / 2, (exact + hi) / 2
        if below < d < above or (even and d in (below, above)):
            return cand
    return f"{float(f):.9g}"  # pragma: no cover - 9 digits always round-trip
