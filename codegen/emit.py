"""CasADi's C for one SX Function, rewritten into a self-contained kernel.

CasADi's code generator (``casadi.CodeGenerator``) writes the body of an SX
Function as straight-line C on local scalars ``a0, a1, ...``, reading
``arg[i][j]`` and writing ``res[i][j]``. Around that body it emits a runtime
API (``*_checkout``, ``*_sparsity_in``, ...) and calls ``fabs``, ``fmax``,
``sin`` etc. on ``casadi_real`` whatever ``casadi_real`` is. This module
keeps CasADi's body (the arithmetic is CasADi's, operation for operation)
and changes only its frame:

- the signature becomes ``static void NAME(const REAL *in, REAL *out)``, the
  inputs and outputs flattened in the Function's order (no ``iw``, ``w``,
  ``mem`` parameters that would be unused);
- a real used as a condition (``(a1?x:0)``, ``(!a1)``) is compared with 0
  explicitly (the same meaning in C, NaN included);
- ``arg[i] ? arg[i][j] : 0`` and ``if (res[i] != 0) res[i][j] = ...`` lose
  their null checks (the caller's arrays are never null: they live on the
  caller's stack);
- in single precision every literal gets an ``f`` suffix and every libm call
  its ``float`` variant (``fabsf``, ``fmaxf``, ``sinf``, ...), so that the
  float build performs no double arithmetic at all.

The rewritten body is then checked token by token against a whitelist
(local names, ``in``, ``out``, the whitelisted math functions, numbers and C
operators): anything else, which a future CasADi could emit, is an error
rather than silently compiled.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import casadi as ca

from dracon.errors import DraconError

__all__ = ["CodegenError", "Kernel", "kernel", "PRECISIONS", "MATH_FUNCTIONS"]

PRECISIONS = ("double", "float")

# CasADi name -> (double C, float C). casadi_sq and casadi_sign are CasADi
# helpers, emitted here as static inline functions of the kernel's file.
MATH_FUNCTIONS = {
    "casadi_fabs": ("fabs", "fabsf"), "casadi_fmax": ("fmax", "fmaxf"), "casadi_fmin": ("fmin", "fminf"),
    "fabs": ("fabs", "fabsf"), "fmax": ("fmax", "fmaxf"), "fmin": ("fmin", "fminf"),
    "sin": ("sin", "sinf"), "cos": ("cos", "cosf"), "tan": ("tan", "tanf"), "sqrt": ("sqrt", "sqrtf"),
    "exp": ("exp", "expf"), "log": ("log", "logf"), "pow": ("pow", "powf"), "atan2": ("atan2", "atan2f"),
    "floor": ("floor", "floorf"), "ceil": ("ceil", "ceilf"), "tanh": ("tanh", "tanhf"),
    "asin": ("asin", "asinf"), "acos": ("acos", "acosf"), "atan": ("atan", "atanf"),
    "casadi_sq": ("SQ", "SQ"), "casadi_sign": ("SIGN", "SIGN"),
}

_BODY_RE = re.compile(
    r"static int casadi_f0\(const casadi_real\*\* arg, casadi_real\*\* res, casadi_int\* iw, "
    r"casadi_real\* w, int mem\) \{\n(.*?)\n  return 0;\n\}\n", re.S)
_ARG_RE = re.compile(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0")
_RES_RE = re.compile(r"if \(res\[(\d+)\]!=0\) res\[\1\]\[(\d+)\]=")
_FLOAT_RE = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")
_TOKEN_RE = re.compile(r"\s*(?:([A-Za-z_]\w*)|(\d+\.\d*(?:[eE][+-]?\d+)?f?|\d+(?:[eE][+-]?\d+)?f?)|"
                       r"(<=|>=|==|!=|[-+*/=<>?:;,()\[\]]))")


class CodegenError(DraconError):
    """Code generation or its checks could not be carried out."""


@dataclass(frozen=True)
class Kernel:
    """One Function as a C kernel ``static void NAME(const REAL *in, REAL *out)``.

    Attributes
    ----------
    name : str
        C name of the kernel.
    function : casadi.Function
        The Function it was generated from.
    code : str
        The C definition (uses ``REAL`` for the scalar type name given).
    in_offsets, out_offsets : tuple of int
        Offset of each input / output in ``in`` / ``out``.
    n_in, n_out : int
        Total sizes of ``in`` and ``out``.
    helpers : frozenset of str
        ``"SQ"`` / ``"SIGN"`` when the code calls them.
    """

    name: str
    function: ca.Function
    code: str
    in_offsets: tuple
    out_offsets: tuple
    n_in: int
    n_out: int
    helpers: frozenset


def _offsets(sizes):
    out, k = [], 0
    for s in sizes:
        out.append(k)
        k += s
    return out


def kernel(function, name, real, precision):
    """Generate ``function`` with CasADi and rewrite it as a kernel.

    Parameters
    ----------
    function : casadi.Function
        An SX Function with dense inputs and outputs.
    name : str
        C identifier of the kernel (checked by the caller).
    real : str
        C name of the scalar type (a typedef of the caller's header).
    precision : {"double", "float"}

    Returns
    -------
    Kernel

    Raises
    ------
    CodegenError
        If CasADi's output has a shape this rewriter does not know, or the
        rewritten body contains anything outside the whitelist.
    """
    if precision not in PRECISIONS:
        raise CodegenError(f"precision: must be one of {PRECISIONS}, got {precision!r}")
    for i in range(function.n_in()):
        if not function.sparsity_in(i).is_dense():
            raise CodegenError(f"{function.name()}: input {function.name_in(i)} is not dense")
    cg = ca.CodeGenerator("k", {"with_header": False, "with_export": False, "casadi_real": "casadi_real"})
    cg.add(function)
    src = cg.dump()
    m = _BODY_RE.search(src)
    if m is None:
        raise CodegenError(f"{function.name()}: CasADi {ca.__version__} emitted a body of unknown shape")
    ins = _offsets(function.nnz_in(i) for i in range(function.n_in()))
    outs = _offsets(function.nnz_out(i) for i in range(function.n_out()))
    body = m.group(1)
    body = _ARG_RE.sub(lambda g: f"in[{ins[int(g.group(1))] + int(g.group(2))}]", body)
    body = _RES_RE.sub(lambda g: f"out[{outs[int(g.group(1))] + int(g.group(2))}]=", body)
    body = body.replace("casadi_real", real)
    # CasADi stores a comparison's 0/1 in a real and tests it as a condition;
    # spell the test out (clang's -Wfloat-conversion flags a real used as bool).
    body = re.sub(r"\((a\d+)\?", r"(\1!=0?", body)
    body = re.sub(r"\(!(a\d+)\)", r"(\1==0)", body)
    col = 0 if precision == "double" else 1
    used = set()

    def call(g):
        c = MATH_FUNCTIONS[g.group(1)][col]
        if c in ("SQ", "SIGN"):
            used.add(c)
            c = f"{name}_{c.lower()}"
        return c + "("

    body = re.sub(r"\b(" + "|".join(MATH_FUNCTIONS) + r")\(", call, body)
    if precision == "float":
        body = _FLOAT_RE.sub(lambda g: g.group(1) + "f", body)
    _whitelist(body, name, real, used)
    helpers = "".join(_helper(name, h, real, precision) for h in sorted(used))
    code = (f"{helpers}/* {function.name()}: ({', '.join(function.name_in())}) -> "
            f"({', '.join(function.name_out())}), generated by CasADi {ca.__version__} */\n"
            f"static void {name}(const {real} *in, {real} *out) {{\n{body}\n}}\n")
    return Kernel(name, function, code, tuple(ins), tuple(outs), sum(function.nnz_in(i) for i in range(function.n_in())),
                  sum(function.nnz_out(i) for i in range(function.n_out())), frozenset(used))


def _helper(name, h, real, precision):
    zero, one = ("0.0", "1.0") if precision == "double" else ("0.0f", "1.0f")
    if h == "SQ":
        return f"static {real} {name}_sq({real} x) {{ return x * x; }}\n"
    return (f"static {real} {name}_sign({real} x) {{ return x < {zero} ? -{one} : "
            f"(x > {zero} ? {one} : x); }}\n")


def _whitelist(body, name, real, used):
    allowed = {real, "in", "out"} | {f"{name}_{h.lower()}" for h in used}
    allowed |= {c for pair in MATH_FUNCTIONS.values() for c in pair if c not in ("SQ", "SIGN")}
    pos = 0
    while pos < len(body):
        m = _TOKEN_RE.match(body, pos)
        if m is None or m.end() == pos:
            if body[pos:].strip() == "":
                break
            raise CodegenError(f"{name}: unexpected text in CasADi's output: {body[pos:pos + 40]!r}")
        ident = m.group(1)
        if ident is not None and ident not in allowed and not re.fullmatch(r"a\d+", ident):
            raise CodegenError(f"{name}: unexpected identifier {ident!r} in CasADi's output")
        pos = m.end()
