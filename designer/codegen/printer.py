"""C printer for casadi SX Functions: one ``const`` local per instruction, no branches on floats.

The printer walks a Function's instruction list (``n_instructions``, ``instruction_id``, ...)
and emits straight-line C99 in the precision of a :class:`~designer.codegen.config.CConfig`:

* every result is a typed, single-assignment local ``const float w12 = w3 * w7;`` (casadi
  reuses work slots; the printer renames them, so values are never overwritten);
* constants are inlined as exact literals of the precision (``0.5385f`` in f32);
* f32 calls only the float functions (``powf``, ``fabsf``, ...) and uses only ``f`` literals;
* ``sign(x)`` is ``(real)((x > 0) - (x < 0))`` (sign(0) = 0) or, when ``helpers`` names a
  ``sign`` helper, a call of it; comparisons are 0/1 reals: no ``==`` on floats, no ternaries;
* math functions named in ``helpers`` (e.g. ``fmin`` -> ``ctsm_f32_fmin``) call those C
  helpers instead of libm; the names actually printed are collected in :attr:`CPrinter.used`
  so the caller emits only the helpers it needs;
* ``pow(x, c)`` with a constant exponent goes through :meth:`CPrinter.pow_const`, which tries
  the registered ``pow_hooks`` first (e.g. a fast power approximation) and otherwise prints
  ``sqrt`` for 0.5, ``x * x`` for 2 (both correctly rounded, hence exact rewrites) or ``pow``;
* the signed power ``sig^c(x) = copysign(pow(fabs(x), c), x)`` (the law's ``sig``, see
  :meth:`designer.backend.CasadiOps.sig`) is recognised as a whole and offered to the
  ``sig_hooks`` (e.g. one helper that handles the sign in the bits); without a hook that takes
  it, the three operations are printed as they are;
* likewise the angle wrap ``x - 2 pi floor((x + pi) / (2 pi))`` (:func:`designer.backend.wrap`)
  is offered to the ``wrap_hooks`` (e.g. a conditional +-2 pi helper);
* and the symmetric clamp ``fmin(fmax(x, -m), m)`` (``-m`` the negation of the same value, or
  constants ``-c`` and ``c``) to the ``clamp_hooks`` (e.g. one compare of ``|x|`` with ``m``);
* outputs are stored after every input has been read, so outputs may alias inputs (unless
  ``body(inplace=...)`` asks for early stores, see there);
* with ``schedule=True`` the locals are printed depth-first from the outputs, the larger operand
  tree first (Sethi-Ullman order), the output with the fewest statements left first, instead of
  in casadi's order: the same operations (the same bits), fewer values live at once, hence
  fewer register spills (fast mode).

Any opcode not listed in :data:`SUPPORTED_OPS` raises :class:`UnsupportedOperation`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass

import casadi as ca

from designer.codegen.config import CConfig

# (printer, base expression, exponent) -> C expression, or None to decline.
PowHook = Callable[["CPrinter", str, float], "str | None"]
# (printer, x, exponent) -> C expression of copysign(pow(fabs(x), exponent), x), or None.
SigHook = Callable[["CPrinter", str, float], "str | None"]
# (printer, x) -> C expression of x - 2 pi floor((x + pi) / (2 pi)), or None.
WrapHook = Callable[["CPrinter", str], "str | None"]
# (printer, x, m, m_nonneg) -> C expression of fmin(fmax(x, -m), m), or None; m_nonneg: m is a
# constant > 0 or an input entry listed in the printer's ``nonnegative``.
ClampHook = Callable[["CPrinter", str, str, bool], "str | None"]

_BINARY_INFIX = {ca.OP_ADD: "+", ca.OP_SUB: "-", ca.OP_MUL: "*", ca.OP_DIV: "/"}
_UNARY_CALL = {
    ca.OP_SQRT: "sqrt",
    ca.OP_SIN: "sin",
    ca.OP_COS: "cos",
    ca.OP_TAN: "tan",
    ca.OP_ASIN: "asin",
    ca.OP_ACOS: "acos",
    ca.OP_ATAN: "atan",
    ca.OP_EXP: "exp",
    ca.OP_LOG: "log",
    ca.OP_FLOOR: "floor",
    ca.OP_CEIL: "ceil",
    ca.OP_FABS: "fabs",
}
_BINARY_CALL = {
    ca.OP_ATAN2: "atan2",
    ca.OP_FMIN: "fmin",
    ca.OP_FMAX: "fmax",
    ca.OP_COPYSIGN: "copysign",
}
_COMPARE = {ca.OP_LT: "<", ca.OP_LE: "<="}
_OTHER = {
    ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_ASSIGN, ca.OP_NEG, ca.OP_SQ, ca.OP_TWICE,
    ca.OP_INV, ca.OP_SIGN, ca.OP_POW, ca.OP_CONSTPOW,
}
SUPPORTED_OPS = frozenset(_BINARY_INFIX) | frozenset(_UNARY_CALL) | frozenset(_BINARY_CALL) | \
    frozenset(_COMPARE) | frozenset(_OTHER)

_OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}

# Operand positions through which a non-finite value always gives a non-finite result in IEEE
# arithmetic (+-inf or NaN in, +-inf or NaN out, whatever the other operand): inf - inf, inf * 0
# and inf / inf are NaN.  Not listed, because they can turn inf or NaN into a finite number: the
# divisor (x / inf = 0), fmin / fmax, comparisons, sign, copysign's sign operand, atan2, inv.
# pow passes its base through when the exponent is a constant > 0 (also the fast helpers).
_NONFINITE_THROUGH: dict[int, tuple[int, ...]] = {
    ca.OP_ADD: (0, 1), ca.OP_SUB: (0, 1), ca.OP_MUL: (0, 1), ca.OP_DIV: (0,),
    ca.OP_NEG: (0,), ca.OP_SQ: (0,), ca.OP_TWICE: (0,), ca.OP_FABS: (0,), ca.OP_SQRT: (0,),
    ca.OP_FLOOR: (0,), ca.OP_CEIL: (0,), ca.OP_COPYSIGN: (0,),
}


class UnsupportedOperation(ValueError):
    """A casadi opcode the C printer has no safe translation for."""


@dataclass(frozen=True)
class Argument:
    """A C array parameter of a printed function (one casadi input or output)."""

    name: str
    size: int
    is_output: bool


def _nonneg(op: int, ins: list[int], operand: Callable[[int], str], const: Mapping[int, float],
            known: Collection[str], is_nonneg_input: bool) -> bool:
    """Whether an instruction's value is known >= +0 or NaN (what a clamp bound needs for
    ``clamp_nonneg``, which gives the same bits as the two-sided clamp then): an input entry
    listed as non-negative, |x|, sqrt(x), x^2, twice, a sum or product of such values or
    constants >= 0, fmax with one of them, fmin of two."""
    if op == ca.OP_INPUT:
        return is_nonneg_input
    if op in (ca.OP_FABS, ca.OP_SQRT, ca.OP_SQ):
        return True

    def ok(slot: int) -> bool:
        return const[slot] >= 0.0 if slot in const else operand(slot) in known

    if op == ca.OP_TWICE:
        return ok(ins[0])

    if op in (ca.OP_ADD, ca.OP_MUL, ca.OP_FMIN):
        return ok(ins[0]) and ok(ins[1])
    if op == ca.OP_FMAX:
        return ok(ins[0]) or ok(ins[1])
    return False


class CPrinter:
    """Prints casadi SX Functions as C functions for one :class:`CConfig`."""

    def __init__(
        self, config: CConfig, real: str | None = None, pow_hooks: Sequence[PowHook] = (),
        helpers: Mapping[str, str] | None = None, sig_hooks: Sequence[SigHook] = (),
        wrap_hooks: Sequence[WrapHook] = (), schedule: bool = False,
        clamp_hooks: Sequence[ClampHook] = (), nonnegative: Collection[str] = (),
    ) -> None:
        """``real`` is the C type name used for locals (default ``config.ctype``);
        ``helpers`` maps math.h names (double spelling) to C helper functions to call;
        ``sig_hooks`` print ``copysign(pow(fabs(x), c), x)`` as one expression, ``wrap_hooks``
        the angle wrap ``x - 2 pi floor((x + pi) / (2 pi))``, ``clamp_hooks`` the symmetric
        clamp ``fmin(fmax(x, -m), m)`` (told whether ``m`` is known >= +0: a constant > 0 or an
        input entry such as ``"derived[20]"`` listed in ``nonnegative``); ``schedule`` prints
        the locals in Sethi-Ullman order (see the module docstring)."""
        self.config = config
        self.real = real or config.ctype
        self.pow_hooks = tuple(pow_hooks)
        self.sig_hooks = tuple(sig_hooks)
        self.wrap_hooks = tuple(wrap_hooks)
        self.clamp_hooks = tuple(clamp_hooks)
        self.nonnegative = frozenset(nonnegative)
        self.schedule = schedule
        self.helpers = dict(helpers or {})
        self.used: set[str] = set()  # helper functions (C names) printed so far

    # ------------------------------------------------------------------ leaf printers

    def literal(self, value: float) -> str:
        """A constant, parenthesised when negative so it can stand as an operand."""
        text = self.config.literal(value)
        return f"({text})" if text.startswith("-") else text

    def call(self, name: str, *args: str) -> str:
        """A call of math.h function ``name`` (or of its helper, see ``helpers``)."""
        fn = self.helpers.get(name)
        if fn is None:
            fn = self.config.math(name)
        else:
            self.used.add(fn)
        return f"{fn}({', '.join(args)})"

    def helper_call(self, fn: str, *args: str) -> str:
        """A call of a C helper function, recorded in :attr:`used`."""
        self.used.add(fn)
        return f"{fn}({', '.join(args)})"

    def pow_const(self, base: str, exponent: float) -> str:
        """``base ** exponent`` for a constant exponent (override point: ``pow_hooks``)."""
        for hook in self.pow_hooks:
            text = hook(self, base, exponent)
            if text is not None:
                return text
        if exponent == 1.0:
            return base
        if exponent == 2.0:
            return f"{base} * {base}"
        if exponent == 0.5:
            return self.call("sqrt", base)
        if exponent == -1.0:
            return f"{self.literal(1.0)} / {base}"
        return self.call("pow", base, self.literal(exponent))

    def sig_const(self, x: str, exponent: float) -> str | None:
        """``copysign(pow(fabs(x), exponent), x)`` as one expression, or None (print the
        three operations) when no ``sig_hooks`` entry takes it."""
        for hook in self.sig_hooks:
            text = hook(self, x, exponent)
            if text is not None:
                return text
        return None

    def sign(self, x: str) -> str:
        fn = self.helpers.get("sign")
        if fn is not None:
            self.used.add(fn)
            return f"{fn}({x})"
        zero = self.literal(0.0)
        return f"({self.real})(({x} > {zero}) - ({x} < {zero}))"

    # ------------------------------------------------------------------ functions

    @staticmethod
    def arguments(f: ca.Function) -> list[Argument]:
        """Array parameters of the printed function: inputs then outputs (dense vectors)."""
        args = []
        for i in range(f.n_in()):
            sp = f.sparsity_in(i)
            _require_vector(f, f.name_in(i), sp)
            args.append(Argument(f.name_in(i), sp.size1(), False))
        for i in range(f.n_out()):
            sp = f.sparsity_out(i)
            _require_vector(f, f.name_out(i), sp)
            args.append(Argument(f.name_out(i), sp.size1(), True))
        return args

    def signature(self, f: ca.Function, name: str, storage: str = "static ") -> str:
        params = []
        for a in self.arguments(f):
            const = "" if a.is_output else "const "
            params.append(f"{const}{self.real} {a.name}[{a.size}]")
        return f"{storage}void {name}({', '.join(params)})"

    def function(self, f: ca.Function, name: str, storage: str = "static ",
                 inplace: Mapping[str, str] | None = None,
                 through: tuple[Sequence[str], Mapping[str, str]] | None = None) -> str:
        """A complete C function definition ``void name(inputs..., outputs...)``
        (``inplace``: see :meth:`body`).  ``through`` = (parameters, arrays): the arrays named
        (an input or output name -> a C pointer expression, e.g. ``"q": "in->q"``) are read
        and written through those expressions, and the parameters declared first replace their
        own parameters (fewer arguments to pass)."""
        sig = self.signature(f, name, storage)
        body = self.body(f, inplace)
        if through is not None:
            params, arrays = through
            head = sig[:sig.index("(") + 1]
            kept = [f"{'' if a.is_output else 'const '}{self.real} {a.name}[{a.size}]"
                    for a in self.arguments(f) if a.name not in arrays]
            sig = head + ", ".join([*params, *kept]) + ")"
            pattern = re.compile(r"(?<![\w>.])(" + "|".join(map(re.escape, arrays)) + r")\[")
            body = [pattern.sub(lambda m: arrays[m.group(1)] + "[", line) for line in body]
            if any(line == f"(void){n};" for n in arrays for line in body):
                raise UnsupportedOperation(f"{name}: an unused input cannot be passed through")
        lines = [sig, "{"]
        lines += ["    " + line for line in body]
        lines.append("}")
        return "\n".join(lines) + "\n"

    def body(self, f: ca.Function, inplace: Mapping[str, str] | None = None) -> list[str]:
        """Statements of the function body (without braces or indentation).

        By default every output is stored after the last statement, so outputs may alias
        inputs.  With ``inplace`` (output name -> input name, possibly empty) and ``schedule``,
        each output entry is stored right after its value is computed (fewer values live):
        an output listed may then be that input array itself (entry k is stored after entry k
        is read), every other output must not overlap any input."""
        if not f.is_a("SXFunction"):
            raise UnsupportedOperation(f"{f.name()}: only SX Functions can be printed")
        n = f.n_instructions()
        ops = [f.instruction_id(k) for k in range(n)]
        for k, op in enumerate(ops):
            if op not in SUPPORTED_OPS:
                raise UnsupportedOperation(
                    f"{f.name()}: instruction {k}: casadi opcode "
                    f"{_OP_NAMES.get(op, op)} has no C translation in designer.codegen.printer "
                    f"(supported: {', '.join(sorted(_OP_NAMES[o] for o in SUPPORTED_OPS))})"
                )
        rows_in = [f.sparsity_in(i).row() for i in range(f.n_in())]
        rows_out = [f.sparsity_out(i).row() for i in range(f.n_out())]

        used_before = set(self.used)
        expr: dict[int, str] = {}  # work slot -> current C expression (a name or a literal)
        const: dict[int, float] = {}  # work slot -> constant value, while it holds one
        used_in: set[int] = set()
        stmts: list[tuple[str, str]] = []  # (local name, expression)
        stores: dict[tuple[int, int], str] = {}
        # local name -> ("fabs", x) or ("pow", base, exponent): to find sig^c(x); or one of
        # ("wrap+", x), ("wrap/", x), ("wrapfloor", x), ("wrap*", x): to find wrap(x); or
        # ("neg", x), ("fmax-", x, m) (fmax(x, -m)): to find fmin(fmax(x, -m), m)
        origin: dict[str, tuple] = {}
        read: dict[str, str] = {}  # local name -> the input entry it reads ("derived[20]")
        # locals known >= +0 (or NaN): for the clamps' bound (see _nonneg)
        nonneg: set[str] = set()

        def operand(slot: int) -> str:
            return expr[slot]

        for k, op in enumerate(ops):
            ins = list(f.instruction_input(k))
            outs = list(f.instruction_output(k))
            if op == ca.OP_OUTPUT:
                oi, nz = outs
                stores[(oi, rows_out[oi][nz])] = operand(ins[0])
                continue
            (dst,) = outs[:1]
            if op == ca.OP_CONST:
                value = float(f.instruction_constant(k))
                expr[dst], const[dst] = self.literal(value), value
                continue
            if op == ca.OP_ASSIGN:
                expr[dst] = operand(ins[0])
                if ins[0] in const:
                    const[dst] = const[ins[0]]
                else:
                    const.pop(dst, None)
                continue
            name = f"w{k}"
            if op == ca.OP_INPUT:
                ii, nz = ins
                used_in.add(ii)
                text = f"{f.name_in(ii)}[{rows_in[ii][nz]}]"
                read[name] = text
            else:
                text = self._signed_power(op, ins, operand, origin)
                if text is None:
                    text = self._wrapped(op, ins, operand, origin)
                if text is None:
                    text = self._clamped(op, ins, operand, const, origin, read, nonneg)
                if text is None:
                    text = self._expression(f, k, op, ins, operand, const)
                if op == ca.OP_FABS:
                    origin[name] = ("fabs", operand(ins[0]))
                elif op in (ca.OP_POW, ca.OP_CONSTPOW) and ins[1] in const:
                    origin[name] = ("pow", operand(ins[0]), const[ins[1]])
                elif op == ca.OP_SQRT:  # pow(x, 0.5) as casadi simplifies it
                    origin[name] = ("pow", operand(ins[0]), 0.5)
                elif self.clamp_hooks and op in (ca.OP_NEG, ca.OP_FMAX):
                    step = _clamp_step(op, ins, operand, const, origin)
                    if step is not None:
                        origin[name] = step
                elif self.wrap_hooks:
                    step = _wrap_step(op, ins, operand, const, origin)
                    if step is not None:
                        origin[name] = step
            if _nonneg(op, ins, operand, const, nonneg, read.get(name) in self.nonnegative):
                nonneg.add(name)
            const.pop(dst, None)
            stmts.append((name, text))
            expr[dst] = name

        lines = [f"(void){f.name_in(i)};" for i in range(f.n_in()) if i not in used_in]
        live = set(stores.values())
        kept = []
        for nm, text in reversed(stmts):  # drop dead locals (e.g. fabs and pow inside a sig)
            if nm in live:
                live.update(_names(text))
                kept.append((nm, text))
        # helpers printed only in dropped locals are not used
        new = self.used - used_before
        self.used = used_before | {h for h in new if any(f"{h}(" in t for _, t in kept)}
        kept.reverse()
        store_lines = []
        for oi in range(f.n_out()):
            for row in range(f.sparsity_out(oi).size1()):
                value = stores.get((oi, row), self.literal(0.0))
                store_lines.append((f"{f.name_out(oi)}[{row}]", value))
        if self.schedule:
            kept = _sethi_ullman(kept, [v for _, v in store_lines])
        if not (self.schedule and inplace is not None):
            lines += [f"const {self.real} {nm} = {text};" for nm, text in kept]
            return lines + [f"{lhs} = {value};" for lhs, value in store_lines]
        at = {nm: i for i, (nm, _) in enumerate(kept)}  # statement index of each local
        reads = {text: i for i, (_, text) in enumerate(kept)}  # "x[3]" -> where it is read
        after: dict[int, list[str]] = {}
        for oi in range(f.n_out()):
            src = inplace.get(f.name_out(oi))
            for row in range(f.sparsity_out(oi).size1()):
                value = stores.get((oi, row), self.literal(0.0))
                pos = at.get(value, -1)
                if src is not None:  # after the read of the same entry of the input
                    pos = max(pos, reads.get(f"{src}[{row}]", -1))
                after.setdefault(pos, []).append(f"{f.name_out(oi)}[{row}] = {value};")
        lines += after.get(-1, [])
        for i, (nm, text) in enumerate(kept):
            lines.append(f"const {self.real} {nm} = {text};")
            lines += after.get(i, [])
        return lines

    @staticmethod
    def nonfinite_cover(f: ca.Function) -> list[tuple[int, int]]:
        """Output entries ``(output index, row)`` whose finiteness implies that of every output.

        An output value that flows, through operations that keep a non-finite operand
        non-finite (:data:`_NONFINITE_THROUGH`: +, -, *, the dividend, ...), into another
        output cannot be non-finite while that one is finite, so only the values that flow into
        no other output need testing (one entry per value; constants never).  Valid for IEEE
        evaluation of the printed operations, with or without contraction into fma; not under
        reassociation (-fassociative-math) or -ffinite-math-only.
        """
        out_nodes, reaches, _ = _nonfinite_flow(f)
        return sorted(entries[0] for k, entries in out_nodes.items() if not reaches[k])

    @staticmethod
    def nonfinite_inputs_covered(f: ca.Function) -> list[tuple[int, int]]:
        """Input entries ``(input index, row)`` that flow, through the same operations, into an
        output: a non-finite value there makes a :meth:`nonfinite_cover` entry non-finite."""
        out_nodes, reaches, in_nodes = _nonfinite_flow(f)
        return sorted({e for k, e in in_nodes.items() if k in out_nodes or reaches[k]})

    def _signed_power(self, op: int, ins: list[int], operand: Callable[[int], str],
                      origin: Mapping[str, tuple]) -> str | None:
        """``copysign(p, x)`` with ``p = pow(a, c)``, ``a = fabs(x)`` printed by a sig hook (the
        locals of ``a`` and ``p`` are then dropped as dead unless something else reads them)."""
        if op != ca.OP_COPYSIGN or not self.sig_hooks:
            return None
        mag, x = operand(ins[0]), operand(ins[1])
        p = origin.get(mag)
        if p is None or p[0] != "pow":
            return None
        a = origin.get(p[1])
        if a is None or a != ("fabs", x):
            return None
        return self.sig_const(x, p[2])

    def _wrapped(self, op: int, ins: list[int], operand: Callable[[int], str],
                 origin: Mapping[str, tuple]) -> str | None:
        """``x - t`` with ``t = 2 pi floor((x + pi) / (2 pi))`` printed by a wrap hook (the
        locals of the chain are then dropped as dead unless something else reads them)."""
        if op != ca.OP_SUB or not self.wrap_hooks:
            return None
        x = operand(ins[0])
        if origin.get(operand(ins[1])) != ("wrap*", x):
            return None
        for hook in self.wrap_hooks:
            text = hook(self, x)
            if text is not None:
                return text
        return None

    def _clamped(self, op: int, ins: list[int], operand: Callable[[int], str],
                 const: Mapping[int, float], origin: Mapping[str, tuple],
                 read: Mapping[str, str], nonneg: Collection[str] = ()) -> str | None:
        """``fmin(a, m)`` with ``a = fmax(x, -m)`` (either operand order) printed by a clamp
        hook (the locals of ``a`` and ``-m`` are then dropped as dead unless something else
        reads them)."""
        if op != ca.OP_FMIN or not self.clamp_hooks:
            return None
        known = nonneg
        for a, b in ((0, 1), (1, 0)):
            o = origin.get(operand(ins[a]))
            if o is None or o[0] != "fmax-":
                continue
            _, x, m = o
            if ins[b] in const:
                if not (isinstance(m, float) and const[ins[b]] == m):
                    continue
                m, nonneg = operand(ins[b]), True  # c > 0 (see _clamp_step)
            elif operand(ins[b]) != m:
                continue
            else:
                nonneg = read.get(m) in self.nonnegative or m in known
            for hook in self.clamp_hooks:
                text = hook(self, x, m, nonneg)
                if text is not None:
                    return text
        return None

    def _expression(self, f: ca.Function, k: int, op: int, ins: list[int],
                    operand: Callable[[int], str], const: dict[int, float]) -> str:
        a = operand(ins[0])
        if op in _BINARY_INFIX:
            return f"{a} {_BINARY_INFIX[op]} {operand(ins[1])}"
        if op in _UNARY_CALL:
            return self.call(_UNARY_CALL[op], a)
        if op in _BINARY_CALL:
            return self.call(_BINARY_CALL[op], a, operand(ins[1]))
        if op in _COMPARE:
            return f"({self.real})({a} {_COMPARE[op]} {operand(ins[1])})"
        if op == ca.OP_NEG:
            return f"-{a}"
        if op == ca.OP_SQ:
            return f"{a} * {a}"
        if op == ca.OP_TWICE:
            return f"{self.literal(2.0)} * {a}"
        if op == ca.OP_INV:
            return f"{self.literal(1.0)} / {a}"
        if op == ca.OP_SIGN:
            return self.sign(a)
        if op in (ca.OP_POW, ca.OP_CONSTPOW):
            if ins[1] in const:
                return self.pow_const(a, const[ins[1]])
            if op == ca.OP_CONSTPOW:
                raise UnsupportedOperation(
                    f"{f.name()}: instruction {k}: OP_CONSTPOW without a constant exponent"
                )
            return self.call("pow", a, operand(ins[1]))
        raise AssertionError(_OP_NAMES.get(op, op))  # pragma: no cover - filtered above


def _nonfinite_flow(f: ca.Function) -> tuple[dict[int, list[tuple[int, int]]], dict[int, bool],
                                             dict[int, tuple[int, int]]]:
    """(instruction -> output entries it is stored to, instruction -> its value flows into an
    output through _NONFINITE_THROUGH operations, instruction -> input entry it reads)."""
    n = f.n_instructions()
    node: dict[int, int] = {}  # work slot -> instruction that computed its value
    consumers: dict[int, list[int]] = {}  # instruction -> instructions the value reaches
    out_nodes: dict[int, list[tuple[int, int]]] = {}
    in_nodes: dict[int, tuple[int, int]] = {}
    const: dict[int, float] = {}
    rows_in = [f.sparsity_in(i).row() for i in range(f.n_in())]
    rows_out = [f.sparsity_out(i).row() for i in range(f.n_out())]
    for k in range(n):
        op = f.instruction_id(k)
        ins = list(f.instruction_input(k))
        outs = list(f.instruction_output(k))
        if op == ca.OP_OUTPUT:
            oi, nz = outs
            if ins[0] in node:
                out_nodes.setdefault(node[ins[0]], []).append((oi, rows_out[oi][nz]))
            continue
        (dst,) = outs[:1]
        if op == ca.OP_CONST:
            node.pop(dst, None)
            const[dst] = float(f.instruction_constant(k))
            continue
        if op == ca.OP_ASSIGN:
            if ins[0] in node:
                node[dst] = node[ins[0]]
            else:
                node.pop(dst, None)
            if ins[0] in const:
                const[dst] = const[ins[0]]
            else:
                const.pop(dst, None)
            continue
        if op == ca.OP_INPUT:
            ii, nz = ins
            in_nodes[k] = (ii, rows_in[ii][nz])
        else:
            through = _NONFINITE_THROUGH.get(op, ())
            if op in (ca.OP_POW, ca.OP_CONSTPOW) and const.get(ins[1], 0.0) > 0.0:
                through = (0,)
            for pos in through:
                if ins[pos] in node:
                    consumers.setdefault(node[ins[pos]], []).append(k)
        node[dst] = k
        const.pop(dst, None)
    reaches: dict[int, bool] = {}
    for k in range(n - 1, -1, -1):
        reaches[k] = any(c in out_nodes or reaches.get(c, False) for c in consumers.get(k, ()))
    return out_nodes, reaches, in_nodes


def _sethi_ullman(stmts: list[tuple[str, str]], roots: Sequence[str]) -> list[tuple[str, str]]:
    """The statements in depth-first post-order from the roots (the stored values), each
    statement's operands visited larger tree first (tree size counting shared subtrees again),
    the roots taken smallest first: the root with the fewest statements not yet printed comes
    next (ties in store order), so that cheap outputs are finished and stored early.  A
    topological order that keeps fewer values live than casadi's."""
    text = dict(stmts)
    deps = {nm: list(dict.fromkeys(d for d in _names(t) if d in text)) for nm, t in stmts}
    size: dict[str, int] = {}
    for nm, _ in stmts:  # operands come before their users in stmts
        size[nm] = 1 + sum(size[d] for d in deps[nm])
    done: set[str] = set()
    out: list[tuple[str, str]] = []

    def tree(root: str) -> set[str]:
        """The statements of root's tree not printed yet."""
        seen: set[str] = set()
        todo = [root]
        while todo:
            nm = todo.pop()
            if nm not in seen and nm not in done:
                seen.add(nm)
                todo.extend(deps[nm])
        return seen

    pending = [r for r in dict.fromkeys(roots) if r in text]
    while pending:
        root = min(pending, key=lambda r: len(tree(r)))  # first of the smallest
        pending.remove(root)
        if root in done:
            continue
        stack = [(root, iter(sorted(deps[root], key=lambda d: -size[d])))]
        done.add(root)
        while stack:
            nm, it = stack[-1]
            d = next((d for d in it if d not in done), None)
            if d is None:
                stack.pop()
                out.append((nm, text[nm]))
            else:
                done.add(d)
                stack.append((d, iter(sorted(deps[d], key=lambda x: -size[x]))))
    assert len(out) == len(stmts)  # every kept statement reaches a store
    return out


_TWO_PI = 2.0 * math.pi


def _wrap_step(op: int, ins: list[int], operand: Callable[[int], str], const: Mapping[int, float],
               origin: Mapping[str, tuple]) -> tuple | None:
    """The origin of one link of ``x - 2 pi floor((x + pi) / (2 pi))``, or None."""
    if op == ca.OP_ADD:
        for a, b in ((0, 1), (1, 0)):
            if const.get(ins[b]) == math.pi and ins[a] not in const:
                return ("wrap+", operand(ins[a]))
        return None
    if op == ca.OP_DIV and const.get(ins[1]) == _TWO_PI:
        o = origin.get(operand(ins[0]))
        return ("wrap/", o[1]) if o is not None and o[0] == "wrap+" else None
    if op == ca.OP_FLOOR:
        o = origin.get(operand(ins[0]))
        return ("wrapfloor", o[1]) if o is not None and o[0] == "wrap/" else None
    if op == ca.OP_MUL:
        for a, b in ((0, 1), (1, 0)):
            o = origin.get(operand(ins[a]))
            if const.get(ins[b]) == _TWO_PI and o is not None and o[0] == "wrapfloor":
                return ("wrap*", o[1])
    return None


def _clamp_step(op: int, ins: list[int], operand: Callable[[int], str],
                const: Mapping[int, float], origin: Mapping[str, tuple]) -> tuple | None:
    """The origin of one link of ``fmin(fmax(x, -m), m)``: ``("neg", m)`` for ``-m``,
    ``("fmax-", x, m)`` for ``fmax(x, -m)`` (m a name, or the float c of a constant ``-c``)."""
    if op == ca.OP_NEG:
        return ("neg", operand(ins[0])) if ins[0] not in const else None
    for a, b in ((0, 1), (1, 0)):  # op == ca.OP_FMAX
        if ins[a] in const:
            continue
        if ins[b] in const:
            c = -const[ins[b]]
            if c > 0.0:
                return ("fmax-", operand(ins[a]), c)
            continue
        o = origin.get(operand(ins[b]))
        if o is not None and o[0] == "neg":
            return ("fmax-", operand(ins[a]), o[1])
    return None


def _names(text: str) -> list[str]:
    """Local names ``w<k>`` referenced by an expression."""
    out, i = [], 0
    while i < len(text):
        if text[i] == "w" and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            j = i + 1
            while j < len(text) and text[j].isdigit():
                j += 1
            if j > i + 1 and (j == len(text) or not (text[j].isalnum() or text[j] == "_")):
                out.append(text[i:j])
            i = j
        else:
            i += 1
    return out


def _require_vector(f: ca.Function, name: str, sp: ca.Sparsity) -> None:
    if sp.size2() != 1:
        raise UnsupportedOperation(
            f"{f.name()}: argument {name} is {sp.size1()}x{sp.size2()}: only column vectors "
            "can be printed"
        )
