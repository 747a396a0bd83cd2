"""One compiler from a CasADi SX graph to a tape, shared by both arithmetics.

:func:`compile_sx` reads the algorithm of an SX ``casadi.Function`` (one
dense column input) into a :class:`Tape`: a tuple of :class:`Instruction`
in the order CasADi evaluates them, with what both back ends need to lower
it to their own arithmetic:

- the constants, as the doubles CasADi stores (``value``);
- for each operation, the constant values of its operands when they are
  known when compiling (``const_a``, ``const_b``), so a back end can use a
  tighter rule (multiplication by a constant, integer powers);
- per work slot, the inputs it depends on, and the inputs of the operands of
  domain-restricted operations (denominators, ``pow``/``sqrt``/``log``
  arguments) upstream of each output (``out_pdep``): the dimensions to split
  when an enclosure is not finite;
- whether the graph has jumps (comparisons, ``if_else``, ``sign``,
  ``atan2``) or kinks (``fabs``, ``fmin``, ``fmax``).

The tape is pure data: it says nothing about any arithmetic and evaluates
nothing. :mod:`dracon.verify.certify.float_tape` interprets it on
outward-rounded float64 vectors, :mod:`dracon.verify.certify.arb_tape`
generates arb and Taylor-form evaluators from it. Which operations each
arithmetic supports is decided there (:class:`UnsupportedOperationError`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

__all__ = ["Instruction", "Tape", "compile_sx", "JUMP_OPS", "KINK_OPS", "IN", "OUT", "CONST", "OP"]

IN, OUT, CONST, OP = "in", "out", "const", "op"

#: operations with discontinuities: a graph containing one is not Lipschitz,
#: so the mean-value forms and the monotonicity test are switched off
JUMP_OPS = frozenset({
    ca.OP_SIGN, ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_NOT, ca.OP_AND, ca.OP_OR,
    ca.OP_IF_ELSE_ZERO, ca.OP_ATAN2,
})
#: Lipschitz but not C^1 operations
KINK_OPS = frozenset({ca.OP_FABS, ca.OP_FMIN, ca.OP_FMAX})
# operations whose first (or second, for division) operand has a restricted domain
_DOMAIN_A = frozenset({ca.OP_POW, ca.OP_CONSTPOW, ca.OP_INV, ca.OP_SQRT, ca.OP_LOG})


@dataclass(frozen=True)
class Instruction:
    """One step of a tape.

    Attributes
    ----------
    kind : str
        ``IN`` (``w[out] = z[a]``), ``OUT`` (``y[out] = w[a]``), ``CONST``
        (``w[out] = value``) or ``OP`` (``w[out] = op(w[a], w[b])``).
    out : int
        Work slot written (``OUT``: flat output position).
    a, b : int
        Operand work slots (``IN``: the input index); -1 when absent.
    op : int
        CasADi op code (``OP``), else -1.
    value : float
        The constant (``CONST``), else 0.0.
    const_a, const_b : float or None
        Value of the operand when it is a constant known at compile time.
    """

    kind: str
    out: int
    a: int = -1
    b: int = -1
    op: int = -1
    value: float = 0.0
    const_a: float | None = None
    const_b: float | None = None


@dataclass(frozen=True)
class Tape:
    """A compiled SX algorithm (pure data; see the module docstring).

    Attributes
    ----------
    name : str
    n_in, n_out, n_work : int
        Input length, flat output length, work slots.
    code : tuple of Instruction
    out_pdep : tuple of int
        (n_out,) bit masks over the inputs (see the module docstring).
    jumps, kinks : bool
    """

    name: str
    n_in: int
    n_out: int
    n_work: int
    code: tuple
    out_pdep: tuple
    jumps: bool
    kinks: bool


def compile_sx(fun, out_pos, n_out):
    """Compile an SX ``casadi.Function`` with one dense column input.

    Parameters
    ----------
    fun : casadi.Function
        SX function, input 0 dense (n_in, 1).
    out_pos : callable
        ``out_pos(i_out, nz) -> int``: flat position of nonzero ``nz`` of
        output ``i_out``.
    n_out : int
        Length of the flat output vector (structural zeros stay 0).

    Returns
    -------
    Tape
    """
    if not fun.is_a("SXFunction"):
        raise TypeError("expected an SX casadi.Function (call .expand() on MX functions)")
    if fun.n_in() != 1 or not fun.sparsity_in(0).is_dense() or fun.size2_in(0) != 1:
        raise ValueError("the function must have exactly one dense column-vector input")
    reader = _Reader(n_out)
    for k in range(fun.n_instructions()):
        reader.read(fun, k, out_pos)
    ops = {i.op for i in reader.code if i.kind == OP}
    return Tape(fun.name(), fun.nnz_in(0), n_out, int(fun.sz_w()), tuple(reader.code),
                tuple(reader.out_pdep), bool(ops & JUMP_OPS), bool(ops & KINK_OPS))


class _Reader:
    """State of one compilation: the code so far, constants and dependency masks."""

    def __init__(self, n_out):
        self.code = []
        self.const_of = {}  # work slot -> constant value currently stored there
        self.dep, self.pdep = {}, {}  # work slot -> bit masks over the inputs
        self.n_out = n_out
        self.out_pdep = [0] * n_out

    def read(self, fun, k, out_pos):
        op = fun.instruction_id(k)
        ins = list(fun.instruction_input(k))
        outs = list(fun.instruction_output(k))
        if op == ca.OP_INPUT:
            if ins[0] != 0:
                raise ValueError("only one input is supported")
            self.code.append(Instruction(IN, outs[0], ins[1]))
            self.const_of.pop(outs[0], None)
            self.dep[outs[0]], self.pdep[outs[0]] = 1 << ins[1], 0
        elif op == ca.OP_OUTPUT:
            pos = out_pos(outs[0], outs[1])
            if not 0 <= pos < self.n_out:
                raise ValueError("output position out of range")
            self.code.append(Instruction(OUT, pos, ins[0]))
            self.out_pdep[pos] = self.pdep.get(ins[0], 0)
        elif op == ca.OP_CONST:
            v = float(fun.instruction_constant(k))
            self.code.append(Instruction(CONST, outs[0], value=v))
            self.const_of[outs[0]] = v
            self.dep[outs[0]], self.pdep[outs[0]] = 0, 0
        else:
            self._operation(op, ins, outs[0])

    def _operation(self, op, ins, o):
        a = ins[0]
        b = ins[1] if len(ins) > 1 else -1
        ca_, cb = self.const_of.get(a), self.const_of.get(b) if b >= 0 else None
        self.code.append(Instruction(OP, o, a, b, op, const_a=ca_, const_b=cb))
        da, db = self.dep.get(a, 0), self.dep.get(b, 0)
        pd = self.pdep.get(a, 0) | self.pdep.get(b, 0)
        if op == ca.OP_DIV:
            pd |= db
        elif op in _DOMAIN_A:
            pd |= da
        self.dep[o], self.pdep[o] = da | db, pd
        if op == ca.OP_ASSIGN and ca_ is not None:
            self.const_of[o] = ca_
        else:
            self.const_of.pop(o, None)
