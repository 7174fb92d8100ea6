"""The walker's step as compiled C: the CPU step kernel.

XLA:CPU compiles the vmapped step into some six hundred loops over strided
(batch, value) arrays, scalar code with a quarter of the time in its runtime
(benchmarks/RESULTS.md, "Where the CPU time goes"). This module takes the same
scalar program that the GPU kernel runs (:class:`reflex_mjx.kernels.scalar.Scalarizer`
on the jaxpr of :func:`reflex_mjx.sim.step_core`) and writes it out as one C
function in which every quantity is a vector of ``W`` walkers (GCC/Clang vector
extensions: 8 float32 lanes on AVX2). The system C compiler turns it into a
shared library, cached on disk by the hash of its source, and the evaluation
calls it once per rollout from inside the jitted function
(:func:`jax.pure_callback`), its threads each advancing blocks of walkers.

Everything stays float32 and IEEE (no fast-math: NaNs and infinities behave as
in XLA, so a diverging walker is still caught). sin, cos, exp and log are
vector polynomials accurate to a few float32 ulps (Cody-Waite range
reduction, Cephes-style minimax coefficients); ``math="libm"`` calls the C
library lane by lane instead, as a check. atan2 (two per step) always goes
through the C library.

The kernel is forward-only (no gradients) and, like the GPU kernel, carries
only the state that the step reads: derived ``mjx.Data`` arrays keep their
initial values in the returned state.
"""

from __future__ import annotations

import concurrent.futures
import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

import jax
from reflex_mjx import cache
from reflex_mjx.kernels import scalar

# vector width (float32 lanes); 8 fills an AVX2 register
LANES = 8
MATH_MODES = ("poly", "libm")
DEFAULT_FLAGS = ("-O2", "-march=native", "-fno-math-errno", "-fno-trapping-math")
# GCC's register allocator in one region with priority colouring: the 14,000-
# statement loop body compiles in 19 s instead of 27 s at the same speed
# (benchmarks/RESULTS.md); other compilers do not know these flags
GCC_FLAGS = ("-fira-region=one", "-fira-algorithm=priority")


class CompilerError(RuntimeError):
    """No working C compiler, or the generated source failed to compile."""


# ---------------------------------------------------------------------------
# C emission of the scalar program
# ---------------------------------------------------------------------------
class Stmt:
    """One statement of the step, ``const <ctype> <name> = <expr>;``: what the C
    source prints (:attr:`line`) and what the split scheduler
    (:mod:`reflex_mjx.kernels.split`) places: the values it reads (``deps``: other
    statements' names, state ``s<k>`` / ``si<k>``, parameters ``p<k>``; not the
    constants) and its issue cost in instructions (``cost``)."""

    __slots__ = ("name", "ctype", "expr", "deps", "cost")

    def __init__(self, name: str, ctype: str, expr: str, deps: tuple[str, ...], cost: int):
        self.name, self.ctype, self.expr, self.deps, self.cost = name, ctype, expr, deps, cost

    @property
    def line(self) -> str:
        return f"const {self.ctype} {self.name} = {self.expr};"


# issue cost of an operation in instructions (the float math functions and IEEE
# division are short routines): it only balances the split kernel's phases
_OP_COST = {"sin": 25, "cos": 25, "exp": 12, "log": 15, "sqrt": 8, "atan2": 40, "pow": 40,
            "tanh": 20, "logistic": 14, "log1p": 15, "expm1": 14, "div": 8}


class CVal:
    """A non-constant scalar of the program: the name of a C vector variable."""

    __slots__ = ("name", "dtype")

    def __init__(self, name: str, dtype):
        self.name = name
        self.dtype = np.dtype(dtype)


_CMP = {"eq": "==", "ne": "!=", "lt": "<", "le": "<=", "gt": ">", "ge": ">="}
_BIN = {"add": "+", "sub": "-", "mul": "*", "div": "/"}
_UNARY_F = {"sin": "vsin", "cos": "vcos", "exp": "vexp", "log": "vlog", "sqrt": "vsqrt",
            "abs": "vabs", "tanh": "vtanh", "log1p": "vlog1p", "expm1": "vexpm1",
            "floor": "vfloor", "ceil": "vceil", "round": "vround", "rsqrt": "vrsqrt",
            "logistic": "vlogistic"}


def _ctype(dtype) -> str:
    dt = np.dtype(dtype)
    if dt == np.float32:
        return "vf"
    if dt in (np.int32, np.bool_):
        return "vi"
    raise NotImplementedError(f"dtype {dt} in the C step kernel (it is float32 code; "
                              "step_kernel='off' runs float64 on the XLA step)")


def _lit(c) -> str:
    """C literal of a numpy scalar (exact: hexadecimal floats)."""
    dt = np.asarray(c).dtype
    if dt == np.bool_:
        return "-1" if bool(c) else "0"
    if dt.kind in "iu":
        return str(int(c))
    v = float(np.float32(c))
    if np.isnan(v):
        return "__builtin_nanf(\"\")"
    if np.isinf(v):
        return "__builtin_inff()" if v > 0 else "(-__builtin_inff())"
    return f"{v.hex()}f"


class CEmitter(scalar.Scalarizer):
    """A :class:`~reflex_mjx.kernels.scalar.Scalarizer` whose non-constant scalars are C
    variables: every operation appends one :class:`Stmt` to :attr:`stmts`, every
    constant that reaches an operation becomes a splat in :attr:`consts`."""

    # the forms that differ between vector C and scalar (CUDA) C
    CMP = "({a} {op} {b})"
    IS_FINITE = "((((vi){a}) & 0x7f800000) != 0x7f800000)"
    TO_FLOAT = "__builtin_convertvector({a}, vf)"
    MASK_COST = 1  # a comparison's issue cost (CUDA: a compare and a select)

    def __init__(self):
        super().__init__(())
        self.stmts: list[Stmt] = []
        self.consts: dict = {}
        self._k = 0

    @property
    def lines(self) -> list[str]:
        """The statements as C source lines."""
        return [st.line for st in self.stmts]

    def _new(self, dtype, expr: str, deps: tuple[str, ...] = (), cost: int = 1) -> CVal:
        name = f"v{self._k}"
        self._k += 1
        self.stmts.append(Stmt(name, _ctype(dtype), expr, deps, cost))
        return CVal(name, dtype)

    def _cost(self, name: str, xs: list[CVal]) -> int:
        isf = xs[-1].dtype == np.float32
        if name in _CMP or name == "is_finite":
            return self.MASK_COST
        if name in ("max", "min"):
            return 3 if xs[0].dtype == np.float32 else 1
        if name == "select_n":
            return 2 if isf else 1
        return _OP_COST.get(name, 1) if isf or name == "div" else 1

    def splat(self, c) -> CVal:
        dt = np.asarray(c).dtype
        key = (dt.str, _lit(c))
        if key not in self.consts:
            self.consts[key] = CVal(f"k{len(self.consts)}", dt)
        return self.consts[key]

    def const_decls(self) -> list[str]:
        out = []
        for (_, lit), v in self.consts.items():
            fn = "SPLATF" if v.dtype == np.float32 else "SPLATI"
            out.append(f"const {_ctype(v.dtype)} {v.name} = {fn}({lit});")
        return out

    def load(self, dtype, addr: str) -> CVal:
        fn = "ldf" if np.dtype(dtype) == np.float32 else "ldi"
        return self._new(dtype, f"{fn}({addr})")

    def op(self, prim, params: dict, xs: list):
        vals = [self.as_value(x) for x in xs]
        dtype, expr = self._expr(prim.name, params, vals)
        deps = tuple(sorted({v.name for v in vals if v.name[0] != "k"}))
        return self._new(dtype, expr, deps, self._cost(prim.name, vals))

    def _expr(self, name: str, params: dict, xs: list[CVal]) -> tuple[np.dtype, str]:
        a = xs[0].name
        dt = xs[-1].dtype
        isf = xs[0].dtype == np.float32
        if name in _BIN:
            return dt, f"{a} {_BIN[name]} {xs[1].name}"
        if name in _CMP:
            return np.dtype(np.bool_), self.CMP.format(a=a, op=_CMP[name], b=xs[1].name)
        if name == "neg":
            return dt, f"-{a}"
        if name in ("max", "min"):
            fn = ("vmaxf" if name == "max" else "vminf") if isf else \
                 ("vmaxi" if name == "max" else "vmini")
            return dt, f"{fn}({a}, {xs[1].name})"
        if name in ("and", "or", "xor"):
            op = {"and": "&", "or": "|", "xor": "^"}[name]
            return dt, f"{a} {op} {xs[1].name}"
        if name == "not":
            return dt, f"~{a}"
        if name == "select_n":
            pred, cases = xs[0], xs[1:]
            fn = "self" if cases[0].dtype == np.float32 else "seli"
            if pred.dtype == np.bool_:
                return cases[0].dtype, f"{fn}({pred.name}, {cases[1].name}, {cases[0].name})"
            expr = cases[0].name
            for k, c in enumerate(cases[1:], start=1):
                expr = f"{fn}(({pred.name} == {k}), {c.name}, {expr})"
            return cases[0].dtype, expr
        if name == "integer_pow":
            y = int(params["y"])
            if y == 0:
                return dt, "SPLATF(1.0f)"
            terms = " * ".join([a] * abs(y))
            return dt, f"({terms})" if y > 0 else f"SPLATF(1.0f) / ({terms})"
        if name == "square":
            return dt, f"{a} * {a}"
        if name == "is_finite":
            return np.dtype(np.bool_), self.IS_FINITE.format(a=a)
        if name == "sign" and isf:
            return dt, f"vsignf({a})"
        if name == "atan2":
            return dt, f"vatan2({a}, {xs[1].name})"
        if name == "pow":
            return dt, f"vpow({a}, {xs[1].name})"
        if name in _UNARY_F and isf:
            return dt, f"{_UNARY_F[name]}({a})"
        if name == "convert_element_type":
            new = np.dtype(params["new_dtype"])
            old = xs[0].dtype
            if new == old:
                return new, a
            if new == np.bool_:
                return new, f"({a} != 0)"
            if old == np.bool_:
                src = f"({a} & 1)"
            else:
                src = a
            if new == np.float32:
                return new, self.TO_FLOAT.format(a=src)
            if new == np.int32:
                if old == np.float32:
                    return new, f"vf2i({a})"
                return new, src
        if name == "rem" and not isf:
            return dt, f"{a} % {xs[1].name}"
        raise NotImplementedError(
            f"primitive {name} ({', '.join(str(x.dtype) for x in xs)}) has no C form")


_PRELUDE = r"""
#include <math.h>
#include <stdint.h>
#include <string.h>
#include <pthread.h>

#define W __LANES__
typedef float vf __attribute__((vector_size(W * 4)));
typedef int32_t vi __attribute__((vector_size(W * 4)));
#define SPLATF(x) ((vf){} + (float)(x))
#define SPLATI(x) ((vi){} + (int32_t)(x))
#define LANEWISE(expr) { vf r_; for (int l = 0; l < W; l++) { float x = a[l]; (void)x; r_[l] = (expr); } return r_; }

static inline vf ldf(const float *p) { vf v; memcpy(&v, p, sizeof v); return v; }
static inline vi ldi(const int32_t *p) { vi v; memcpy(&v, p, sizeof v); return v; }
static inline void stf(float *p, vf v) { memcpy(p, &v, sizeof v); }
static inline void sti(int32_t *p, vi v) { memcpy(p, &v, sizeof v); }
static inline vf self(vi m, vf t, vf f) { return (vf)((m & (vi)t) | (~m & (vi)f)); }
static inline vi seli(vi m, vi t, vi f) { return (m & t) | (~m & f); }
/* XLA's max and min propagate NaN */
static inline vf vmaxf(vf a, vf b) { return self((a > b) | (a != a), a, b); }
static inline vf vminf(vf a, vf b) { return self((a < b) | (a != a), a, b); }
static inline vi vmaxi(vi a, vi b) { return seli(a > b, a, b); }
static inline vi vmini(vi a, vi b) { return seli(a < b, a, b); }
static inline vf vabs(vf a) { return (vf)((vi)a & 0x7fffffff); }
static inline vf vsignf(vf a) {
  return self(a > 0, SPLATF(1.0f), self(a < 0, SPLATF(-1.0f), a));
}
static inline vi vf2i(vf a) {  /* truncation; NaN -> 0, saturating, as XLA */
  vf lo = SPLATF(-2147483648.0f), hi = SPLATF(2147483520.0f);
  vf c = self(a != a, SPLATF(0.0f), vmaxf(vminf(a, hi), lo));
  return __builtin_convertvector(c, vi);
}
static inline vf vsqrt(vf a) LANEWISE(__builtin_sqrtf(x))
static inline vf vrsqrt(vf a) { return SPLATF(1.0f) / vsqrt(a); }
static inline vf vfloor(vf a) LANEWISE(__builtin_floorf(x))
static inline vf vceil(vf a) LANEWISE(__builtin_ceilf(x))
static inline vf vround(vf a) LANEWISE(__builtin_roundf(x))
static inline vf vatan2(vf a, vf b) { vf r; for (int l = 0; l < W; l++) r[l] = atan2f(a[l], b[l]); return r; }
static inline vf vpow(vf a, vf b) { vf r; for (int l = 0; l < W; l++) r[l] = powf(a[l], b[l]); return r; }
static inline vf vlog1p(vf a) LANEWISE(log1pf(x))
static inline vf vexpm1(vf a) LANEWISE(expm1f(x))

#if __MATH_LIBM__
static inline vf vsin(vf a) LANEWISE(sinf(x))
static inline vf vcos(vf a) LANEWISE(cosf(x))
static inline vf vexp(vf a) LANEWISE(expf(x))
static inline vf vlog(vf a) LANEWISE(logf(x))
#else
/* sin and cos: x = n pi/2 + r, |r| <= pi/4, in three parts (Cody-Waite);
   minimax polynomials on [-pi/4, pi/4]; accurate for |x| < 2^15 or so, and
   NaN for NaN or infinite x */
static inline vf sincos_q(vf x, int cos_) {
  const vf magic = SPLATF(0x1.8p23f);
  vf t = x * SPLATF(0x1.45f306p-1f) + magic;   /* round(x * 2/pi) in the low bits */
  vi n = (vi)t;
  vf fn = t - magic;
  vf r = x - fn * SPLATF(1.5703125f);
  r = r - fn * SPLATF(4.837512969970703125e-4f);
  r = r - fn * SPLATF(7.54978995489188216e-8f);
  vf z = r * r;
  vf s = ((SPLATF(-1.9515295891e-4f) * z + SPLATF(8.3321608736e-3f)) * z
          + SPLATF(-1.6666654611e-1f)) * z * r + r;
  vf c = ((SPLATF(2.443315711809948e-5f) * z + SPLATF(-1.388731625493765e-3f)) * z
          + SPLATF(4.166664568298827e-2f)) * z * z - SPLATF(0.5f) * z + SPLATF(1.0f);
  vi q = n + cos_;
  vf v = self((q & 1) != 0, c, s);
  return (vf)((vi)v ^ ((q & 2) << 30));
}
static inline vf vsin(vf x) { return sincos_q(x, 0); }
static inline vf vcos(vf x) { return sincos_q(x, 1); }
/* exp: x = n ln2 + r; degree-6 polynomial; the scale 2^n in two factors so
   that results down to the subnormals and up to the overflow are right */
static inline vf vexp(vf x) {
  vf xc = self(x > SPLATF(88.8f), SPLATF(88.8f), x);
  xc = self(xc < SPLATF(-104.0f), SPLATF(-104.0f), xc);
  const vf magic = SPLATF(0x1.8p23f);
  vf t = xc * SPLATF(0x1.715476p+0f) + magic;
  vi n = ((vi)t << 10) >> 10;   /* the rounded value, sign-extended from 22 bits */
  vf fn = t - magic;
  vf r = xc - fn * SPLATF(0.693359375f);
  r = r - fn * SPLATF(-2.12194440e-4f);
  vf z = r * r;
  vf p = ((((SPLATF(1.9875691500e-4f) * r + SPLATF(1.3981999507e-3f)) * r
            + SPLATF(8.3334519073e-3f)) * r + SPLATF(4.1665795894e-2f)) * r
          + SPLATF(1.6666665459e-1f)) * r + SPLATF(5.0000001201e-1f);
  p = p * z + r + SPLATF(1.0f);
  vi n1 = n >> 1, n2 = n - n1;
  return p * (vf)((n1 + 127) << 23) * (vf)((n2 + 127) << 23);
}
/* log: x = m 2^e, sqrt(1/2) <= m < sqrt(2); Cephes' degree-9 polynomial */
static inline vf vlog(vf x) {
  vi sub = x < SPLATF(0x1p-126f);
  vf xs = self(sub, x * SPLATF(0x1p23f), x);
  vi ix = (vi)xs;
  vi e = ((ix >> 23) & 0xff) - 126 - (sub & 23);
  vf m = (vf)((ix & 0x007fffff) | 0x3f000000);   /* [0.5, 1) */
  vi small = m < SPLATF(0.707106781186547524f);
  e = e + small;            /* small is -1 where true */
  m = m + self(small, m, SPLATF(0.0f)) - SPLATF(1.0f);
  vf z = m * m;
  vf y = ((((((((SPLATF(7.0376836292e-2f) * m + SPLATF(-1.1514610310e-1f)) * m
               + SPLATF(1.1676998740e-1f)) * m + SPLATF(-1.2420140846e-1f)) * m
             + SPLATF(1.4249322787e-1f)) * m + SPLATF(-1.6668057665e-1f)) * m
           + SPLATF(2.0000714765e-1f)) * m + SPLATF(-2.4999993993e-1f)) * m
         + SPLATF(3.3333331174e-1f)) * m * z;
  vf fe = __builtin_convertvector(e, vf);
  y = y + fe * SPLATF(-2.12194440e-4f) - SPLATF(0.5f) * z;
  vf r = m + y + fe * SPLATF(0.693359375f);
  r = self(x == SPLATF(0.0f), SPLATF(-__builtin_inff()), r);
  r = self(x == SPLATF(__builtin_inff()), x, r);
  return self((x < SPLATF(0.0f)) | (x != x), SPLATF(__builtin_nanf("")), r);
}
#endif
static inline vf vtanh(vf a) {
  vf e = vexp(SPLATF(-2.0f) * vabs(a));
  vf t = (SPLATF(1.0f) - e) / (SPLATF(1.0f) + e);
  return self(a < 0, -t, t);
}
static inline vf vlogistic(vf a) { return SPLATF(1.0f) / (SPLATF(1.0f) + vexp(-a)); }
"""


def prelude(math: str = "poly", lanes: int = LANES) -> str:
    """The C definitions that generated code uses: the vector types ``vf``
    (float32) and ``vi`` (int32, also booleans as 0 / -1 masks), loads, stores,
    selects and the vector math."""
    if math not in MATH_MODES:
        raise ValueError(f"math must be one of {MATH_MODES}, got {math!r}")
    return (_PRELUDE.replace("__LANES__", str(lanes))
            .replace("__MATH_LIBM__", "1" if math == "libm" else "0"))


class StepSource:
    """One step of a :class:`reflex_mjx.kernels.scalar.StepPlan` as C statements, for
    the kernels that write it out (this module's and :mod:`reflex_mjx.kernels.cuda`).

    The step reads the state from the variables ``s<k>`` (float) and
    ``si<k>`` (int), the parameters from ``p<k>``, the delayed samples from
    the delay lines ``bl``, ``bm``, ``bs`` (length, size, Bp) at the slots
    ``sl0``-``sl2`` of walker ``b``; :attr:`lines` compute it,
    :meth:`tail` writes the delay lines and the new state back.
    """

    def __init__(self, plan: scalar.StepPlan, em: CEmitter):
        self.nf, self.ni = plan.s_size["f"], plan.s_size["i"]
        self.npar = plan.p_size["f"]
        self.dsz = [int(np.prod(sh)) for sh in plan.delay_shapes]
        self.dlen = list(plan.delay_len)
        f_in = [CVal(f"s{k}", np.float32) for k in range(self.nf)]
        i_in = [CVal(f"si{k}", np.int32) for k in range(self.ni)]
        p_in = [CVal(f"p{k}", np.float32) for k in range(self.npar)]
        delayed = [[em.load(np.float32, self.delay_addr(j, k)) for k in range(self.dsz[j])]
                   for j in range(3)]
        f_new, i_new, writes = plan.step_objects(em, f_in, i_in, delayed, p_in)
        self.f_new = [em.as_value(v) for v in f_new]
        self.i_new = [em.as_value(v) for v in i_new]
        self.writes = [[em.as_value(v) for v in w] for w in writes]
        self.consts = em.const_decls()
        self.stmts = em.stmts
        self.lines = em.lines
        self.n_ops = em.n_ops

    DELAY = ("bl", "bm", "bs")

    def delay_addr(self, j: int, k: int) -> str:
        return f"{self.DELAY[j]} + ((size_t)sl{j} * {self.dsz[j]} + {k}) * Bp + b"

    def copy_delays(self) -> list[str]:
        """Statements that copy walker ``b``'s delay lines from ``bl_in``,
        ``bm_in``, ``bs_in`` to outputs that do not alias them (the CUDA
        kernels' outputs may or may not)."""
        out = []
        for j, name in enumerate(self.DELAY):
            out += [f"if ({name} != {name}_in)",
                    f"  for (int64_t k = 0; k < {self.dlen[j] * self.dsz[j]}; k++) "
                    f"{name}[k * Bp + b] = {name}_in[k * Bp + b];"]
        return out

    def head(self) -> list[str]:
        """The step index and the delay-line slots of loop iteration ``t``."""
        return (["const int32_t step = i0 + t;"]
                + [f"const int32_t sl{j} = step % {self.dlen[j]};" for j in range(3)])

    def tail(self) -> list[str]:
        out = [f"stf({self.delay_addr(j, k)}, {v.name});"
               for j in range(3) for k, v in enumerate(self.writes[j])]
        out += [f"s{k} = {v.name};" for k, v in enumerate(self.f_new)]
        out += [f"si{k} = {v.name};" for k, v in enumerate(self.i_new)]
        return out

    def body(self, f_in: str = "f", i_in: str = "iv", f_out: str = "f",
             i_out: str = "iv") -> list[str]:
        """The statements of a function that advances walker (block) ``b`` by
        ``n`` steps from step index ``i0``: state from the arrays ``f_in`` and
        ``i_in`` (value, walker), to ``f_out`` and ``i_out``; parameters from
        ``P``."""
        out = list(self.consts)
        out += [f"vf s{k} = ldf({f_in} + (size_t){k} * Bp + b);" for k in range(self.nf)]
        out += [f"vi si{k} = ldi({i_in} + (size_t){k} * Bp + b);" for k in range(self.ni)]
        out += [f"const vf p{k} = ldf(P + (size_t){k} * Bp + b);" for k in range(self.npar)]
        out.append("for (int32_t t = 0; t < n; t++) {")
        out += ["  " + ln for ln in self.head() + self.lines + self.tail()]
        out.append("}")
        out += [f"stf({f_out} + (size_t){k} * Bp + b, s{k});" for k in range(self.nf)]
        out += [f"sti({i_out} + (size_t){k} * Bp + b, si{k});" for k in range(self.ni)]
        return out


def emit_source(plan: scalar.StepPlan, math: str = "poly", lanes: int = LANES) -> tuple[str, int]:
    """C source of ``walker_steps_mt`` for a :class:`reflex_mjx.kernels.scalar.StepPlan`,
    and the number of vector operations per step.

    The generated function advances all ``Bp`` walkers (a multiple of the
    vector width) of arrays laid out (value, walker) by ``n`` steps from step
    index ``i0``: state ``f`` (nf, Bp) float32 and ``iv`` (ni, Bp) int32 in
    place, parameters ``P`` (npar, Bp), delay lines ``bl``, ``bm``, ``bs``
    (length, size, Bp) in place, its blocks of walkers split over threads.
    """
    st = StepSource(plan, CEmitter())
    out = [prelude(math, lanes)]
    out.append("static void block_steps(int32_t n, int32_t i0, int64_t Bp, int64_t b,\n"
               "    float *restrict f, int32_t *restrict iv, const float *restrict P,\n"
               "    float *restrict bl, float *restrict bm, float *restrict bs) {")
    out += ["  " + ln for ln in st.body()]
    out.append("}")
    out.append(_DRIVER)
    return "\n".join(out) + "\n", st.n_ops


_DRIVER = r"""
typedef struct {
  int32_t n, i0; int64_t Bp, lo, hi;
  float *f; int32_t *iv; const float *P; float *bl, *bm, *bs;
} job_t;

static void *run_job(void *arg) {
  job_t *j = (job_t *)arg;
  for (int64_t b = j->lo; b < j->hi; b += W)
    block_steps(j->n, j->i0, j->Bp, b, j->f, j->iv, j->P, j->bl, j->bm, j->bs);
  return 0;
}

int walker_lanes(void) { return W; }

/* Advance all Bp walkers (Bp a multiple of W) by n steps on up to `threads`
   threads, each taking a contiguous range of blocks. Returns 0. */
int walker_steps_mt(int32_t n, int32_t i0, int64_t Bp, int32_t threads,
                    float *f, int32_t *iv, const float *P,
                    float *bl, float *bm, float *bs) {
  int64_t nb = Bp / W;
  if (threads < 1) threads = 1;
  if (threads > nb) threads = (int32_t)nb;
  if (threads > 64) threads = 64;
  pthread_t th[64];
  job_t jobs[64];
  for (int k = 0; k < threads; k++) {
    int64_t lo = nb * k / threads * W, hi = nb * (k + 1) / threads * W;
    jobs[k] = (job_t){n, i0, Bp, lo, hi, f, iv, P, bl, bm, bs};
  }
  for (int k = 1; k < threads; k++)
    if (pthread_create(&th[k], 0, run_job, &jobs[k])) { run_job(&jobs[k]); th[k] = 0; }
  run_job(&jobs[0]);
  for (int k = 1; k < threads; k++)
    if (th[k]) pthread_join(th[k], 0);
  return 0;
}
"""


# ---------------------------------------------------------------------------
# building and loading
# ---------------------------------------------------------------------------
def find_compiler() -> str | None:
    """The C compiler to use: $CC if set (None if it names no program), else
    cc, gcc or clang on the PATH."""
    if os.environ.get("CC"):
        return shutil.which(os.environ["CC"])
    for c in ("cc", "gcc", "clang"):
        path = shutil.which(c)
        if path:
            return path
    return None


def cache_dir() -> Path:
    """Where compiled kernels are kept: the ``ckernel`` folder of the project's
    cache (:func:`reflex_mjx.cache.cache_dir`)."""
    return cache.cache_dir("ckernel")


def _cpuinfo(keys: tuple[str, ...]) -> list[str]:
    """The first value of each of ``keys`` in /proc/cpuinfo that it has (none
    where the file cannot be read)."""
    try:
        with open("/proc/cpuinfo") as f:
            info = f.read()
    except OSError:
        return []
    found = []
    for key in keys:
        for line in info.splitlines():
            if line.startswith(key):
                found.append(line.split(":", 1)[1].strip())
                break
    return found


def host_id() -> str:
    """The CPU that ``-march=native`` compiles for (machine, model and feature
    flags): part of the cache key, so that a home directory shared by machines
    with different CPUs never hands one a library built for another."""
    return "\0".join([platform.machine(), platform.processor(),
                      *_cpuinfo(("model name", "flags"))])


def cpu_name() -> str:
    """The CPU model this process runs on (/proc/cpuinfo's model name, else the
    machine type). Float results of a step depend on it (vector widths, fused
    multiply-adds), so records of walks name it."""
    return (_cpuinfo(("model name",)) or [platform.machine()])[0]


_LIBS: dict = {}
_LOCK = threading.Lock()
_POOL = concurrent.futures.ThreadPoolExecutor(max_workers=2, thread_name_prefix="ckernel-cc")


def _compile(source: str, flags: tuple[str, ...], cc: str, so: Path) -> float:
    t = time.perf_counter()
    d = so.parent
    d.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=d) as tmp:
        src = Path(tmp) / "walker.c"
        src.write_text(source)
        out = Path(tmp) / "walker.so"
        cmd = [cc, *flags, "-std=gnu11", "-fPIC", "-shared", "-pthread", str(src), "-o",
               str(out), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise CompilerError(f"{' '.join(cmd)} failed:\n{res.stderr[-4000:]}")
        os.replace(out, so)  # atomic: a parallel build never sees half a file
    return time.perf_counter() - t


def _load(so: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(so))
    f32p = ctypes.POINTER(ctypes.c_float)
    i32p = ctypes.POINTER(ctypes.c_int32)
    lib.walker_steps_mt.argtypes = [ctypes.c_int32, ctypes.c_int32, ctypes.c_int64,
                                    ctypes.c_int32, f32p, i32p, f32p, f32p, f32p, f32p]
    lib.walker_steps_mt.restype = ctypes.c_int
    lib.walker_lanes.restype = ctypes.c_int
    return lib


_IS_GCC: dict = {}


def default_flags(cc: str) -> tuple[str, ...]:
    """:data:`DEFAULT_FLAGS`, with :data:`GCC_FLAGS` where ``cc`` is GCC."""
    if cc not in _IS_GCC:
        try:
            out = subprocess.run([cc, "--version"], capture_output=True, text=True,
                                 timeout=30).stdout
        except (OSError, subprocess.SubprocessError):
            out = ""
        _IS_GCC[cc] = "Free Software Foundation" in out and "clang" not in out.lower()
    return DEFAULT_FLAGS + (GCC_FLAGS if _IS_GCC[cc] else ())


def _cache_key(source: str, cc: str, flags) -> str:
    return hashlib.sha256("\0".join([source, cc, *flags, host_id()]).encode()).hexdigest()[:24]


def build_async(source: str, flags: tuple[str, ...] | None = None, cc: str | None = None,
                cache: bool = True) -> concurrent.futures.Future:
    """Compile ``source`` to a shared library in the background (or take it from
    the on-disk cache) and load it. The future's result is ``(library, info)``,
    info holding ``compile_s`` (0 when cached), ``cached`` and ``path``; it
    raises :class:`CompilerError` if the compiler fails."""
    cc = cc or find_compiler()
    if cc is None:
        raise CompilerError("the C step kernel needs a C compiler ($CC, or gcc or clang "
                            f"on the PATH; $CC={os.environ.get('CC', '')!r}); "
                            "step_kernel='off' uses the XLA step")
    flags = default_flags(cc) if flags is None else tuple(flags)
    key = _cache_key(source, cc, flags)
    so = cache_dir() / f"walker_{key}.so"

    def job():
        cached = cache and so.exists()
        compile_s = 0.0 if cached else _compile(source, flags, cc, so)
        return _load(so), {"compile_s": compile_s, "cached": cached, "path": str(so)}

    with _LOCK:
        if key not in _LIBS or (_LIBS[key].done() and _LIBS[key].exception() is not None):
            _LIBS[key] = _POOL.submit(job)
        return _LIBS[key]


def build(source: str, flags: tuple[str, ...] | None = None, cc: str | None = None,
          cache: bool = True) -> tuple[ctypes.CDLL, dict]:
    """:func:`build_async`, waited for."""
    return build_async(source, flags, cc, cache).result()


def wait_builds() -> float:
    """Wait for the compilations in flight; returns the seconds waited (what a
    benchmark adds to its compile time)."""
    t = time.perf_counter()
    with _LOCK:
        futs = list(_LIBS.values())
    concurrent.futures.wait(futs)
    return time.perf_counter() - t


def available() -> bool:
    """Whether this machine can build the C step kernel (a C compiler exists)."""
    return find_compiler() is not None


# ---------------------------------------------------------------------------
# the rollout
# ---------------------------------------------------------------------------
def default_threads() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def make_advance(env, n_steps: int, threads: int | None = None, math: str = "poly",
                 flags: tuple[str, ...] | None = None, cache: bool = True,
                 info: dict | None = None):
    """Function (pvecs (B, 48), phys, s) -> the batched state ``s`` advanced by
    ``n_steps`` steps through the C step kernel (all walkers at the same step
    index ``s.i``). Only the state that the step reads is advanced: derived
    ``mjx.Data`` arrays (xpos, cdof, ...) keep their values.

    Args:
      env: a :class:`reflex_mjx.sim.Env` with ``pipeline="fused"``.
      n_steps: number of steps (static).
      threads: threads of the C kernel (default: the CPUs this process may use).
      math: "poly" (vector polynomials, the default) or "libm" (the C library
        lane by lane, a check; about twice as slow).
      flags: C compiler flags (None: :func:`default_flags` of the compiler).
      cache: reuse a shared library compiled earlier from the same source.
      info: if given, filled with ``n_ops`` and ``lower_s`` when the function is
        traced, and with ``compile_s`` and ``cached`` once the library is built.

    The C source is generated when the function is traced and compiled in the
    background while XLA compiles the rest; the first call waits for it
    (:func:`wait_builds`). Not jitted; the C call is a :func:`jax.pure_callback`.
    """
    scalar.check_rollout_args(env, n_steps)
    if math not in MATH_MODES:
        raise ValueError(f"math must be one of {MATH_MODES}, got {math!r}")
    n_threads = threads or default_threads()
    if n_threads < 1:
        raise ValueError(f"threads must be positive, got {threads}")
    built: dict = {}

    def plan_for(pv, phys, s):
        """The step plan; its C source is emitted and its compile started once."""
        plan, src = scalar.emit_once(built, env, lambda p: emit_source(p, math), pv, phys, s,
                                     info)
        if "future" not in built:
            built["future"] = build_async(src, flags, cache=cache)
        return plan

    def library():
        lib, binfo = built["future"].result()
        if info is not None and "compile_s" not in info:
            info.update(binfo)
        return lib

    def advance(pvecs, phys, s):
        B = pvecs.shape[0]
        plan = plan_for(pvecs, phys, s)
        Bp = -(-B // LANES) * LANES
        f, i, P, bufs = plan.columns(s, pvecs, phys, Bp)
        shapes = tuple(jax.ShapeDtypeStruct(x.shape, x.dtype) for x in (f, i, *bufs))

        def host(i0, f, i, P, bl, bm, bs):
            lib = library()
            f = np.array(f, np.float32, order="C")
            i = np.array(i, np.int32, order="C")
            P = np.ascontiguousarray(P, np.float32)
            bl, bm, bs = (np.array(b, np.float32, order="C") for b in (bl, bm, bs))
            fp = ctypes.POINTER(ctypes.c_float)
            lib.walker_steps_mt(
                n_steps, int(i0), Bp, n_threads, f.ctypes.data_as(fp),
                i.ctypes.data_as(ctypes.POINTER(ctypes.c_int32)), P.ctypes.data_as(fp),
                bl.ctypes.data_as(fp), bm.ctypes.data_as(fp), bs.ctypes.data_as(fp))
            return f, i, bl, bm, bs

        f, i, *bufs = jax.pure_callback(host, shapes, s.i[0], f, i, P, *bufs,
                                        vmap_method="sequential")
        return plan.from_columns(s, f, i, bufs, n_steps)

    return advance


__all__ = ["CEmitter", "CompilerError", "LANES", "StepSource", "available", "build", "build_async",
           "emit_source", "make_advance",
           "wait_builds"]
