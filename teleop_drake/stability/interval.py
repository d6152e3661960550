"""Outward-rounded interval arithmetic on numpy arrays (vectorised over cells) and its evaluator of
Drake symbolic Expressions (docs/theory.md §5.5): +, *, /, integer powers, sin, cos, constants and
variables; anything else is refused."""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
from pydrake.symbolic import Expression, ExpressionKind

from teleop_drake.errors import ConfigError

EIG_SLACK = 8.0
_U = np.finfo(float).eps / 2
_TWO_PI = 2 * math.pi


# ---------------------------------------------------------------------------------------------
# interval arithmetic on numpy arrays (vectorised over cells), outward rounded
# ---------------------------------------------------------------------------------------------

def _down(x):
    return np.nextafter(x, -np.inf)


def _up(x):
    return np.nextafter(x, np.inf)


def _iadd(a, b):
    return _down(a[0] + b[0]), _up(a[1] + b[1])


def _imul(a, b):
    p = (a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1])
    lo = np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))
    hi = np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3]))
    return _down(lo), _up(hi)


def _idiv(a, b):
    if np.any((b[0] <= 0) & (b[1] >= 0)):
        raise ConfigError("arm.model_file", "interval enclosure: a divisor's interval contains 0")
    inv = (_down(1.0 / b[1]), _up(1.0 / b[0]))
    return _imul(a, inv)


def _ipow(a, p: int):
    if p == 0:
        return np.ones_like(a[0]), np.ones_like(a[1])
    if p < 0:
        return _idiv((np.ones_like(a[0]), np.ones_like(a[1])), _ipow(a, -p))
    if p % 2 == 0:
        # |x| interval, then repeated multiplication of nonnegative intervals
        lo_abs = np.where((a[0] <= 0) & (a[1] >= 0), 0.0, np.minimum(np.abs(a[0]), np.abs(a[1])))
        hi_abs = np.maximum(np.abs(a[0]), np.abs(a[1]))
        base = (lo_abs, hi_abs)
    else:
        base = a
    out = base
    for _ in range(p - 1):
        out = _imul(out, base)
    return out


def _widen_unit(lo, hi):
    """2 ulps outward (libm sin/cos accuracy), clipped to [-1, 1]."""
    return np.maximum(_down(_down(lo)), -1.0), np.minimum(_up(_up(hi)), 1.0)


def _has_point(lo, hi, phase):
    """True where some phase + 2 k pi lies in [lo, hi] (tested with a conservative margin)."""
    delta = 1e-12 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    k = np.ceil((lo - delta - phase) / _TWO_PI)
    return phase + _TWO_PI * k <= hi + delta


def _isin(a):
    lo, hi = a
    s0, s1 = np.sin(lo), np.sin(hi)
    out_lo, out_hi = _widen_unit(np.minimum(s0, s1), np.maximum(s0, s1))
    out_hi = np.where(_has_point(lo, hi, math.pi / 2), 1.0, out_hi)
    out_lo = np.where(_has_point(lo, hi, -math.pi / 2), -1.0, out_lo)
    full = hi - lo >= _TWO_PI
    return np.where(full, -1.0, out_lo), np.where(full, 1.0, out_hi)


def _icos(a):
    lo, hi = a
    c0, c1 = np.cos(lo), np.cos(hi)
    out_lo, out_hi = _widen_unit(np.minimum(c0, c1), np.maximum(c0, c1))
    out_hi = np.where(_has_point(lo, hi, 0.0), 1.0, out_hi)
    out_lo = np.where(_has_point(lo, hi, math.pi), -1.0, out_lo)
    full = hi - lo >= _TWO_PI
    return np.where(full, -1.0, out_lo), np.where(full, 1.0, out_hi)


# ---------------------------------------------------------------------------------------------
# compiling Expression trees into a tape of interval operations
# ---------------------------------------------------------------------------------------------

@dc.dataclass
class Tape:
    """A list of interval operations evaluating several Expressions in the given Variables
    (docs/theory.md §5.5).  ``ops``: (kind, argument slots, payload); ``outputs``: slot per Expression."""

    variables: list
    ops: list
    outputs: list

    def evaluate(self, lo, hi):
        """Interval values of the outputs for variable intervals ``lo``, ``hi`` (arrays of shape
        (cells, n_variables)); returns (out_lo, out_hi) of shape (cells, n_outputs)."""
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        ncell = lo.shape[0]
        vals = []
        for kind, args, payload in self.ops:
            if kind == "const":
                v = (np.full(ncell, payload[0]), np.full(ncell, payload[1]))
            elif kind == "var":
                v = (lo[:, payload], hi[:, payload])
            elif kind == "add":
                v = vals[args[0]]
                for j in args[1:]:
                    v = _iadd(v, vals[j])
            elif kind == "mul":
                v = vals[args[0]]
                for j in args[1:]:
                    v = _imul(v, vals[j])
            elif kind == "div":
                v = _idiv(vals[args[0]], vals[args[1]])
            elif kind == "pow":
                v = _ipow(vals[args[0]], payload)
            elif kind == "sin":
                v = _isin(vals[args[0]])
            elif kind == "cos":
                v = _icos(vals[args[0]])
            else:  # pragma: no cover - compile refuses other kinds
                raise AssertionError(kind)
            vals.append(v)
        out_lo = np.stack([vals[k][0] for k in self.outputs], axis=1) if self.outputs else np.zeros((ncell, 0))
        out_hi = np.stack([vals[k][1] for k in self.outputs], axis=1) if self.outputs else np.zeros((ncell, 0))
        return out_lo, out_hi


def compile_tape(exprs, variables) -> Tape:
    """Compile Drake Expressions into a :class:`Tape` over ``variables`` (docs/theory.md §5.5).

    Supported: constants, the given variables, +, *, /, pow with an integer exponent, sin, cos.
    Anything else raises :class:`ConfigError` naming the expression kind."""
    var_index = {v.get_id(): k for k, v in enumerate(variables)}
    names = [v.get_name() for v in variables]
    if len(set(names)) != len(names):
        # sub-expressions are shared by their printed form, which names variables by name only
        raise ConfigError("variables", f"interval enclosure: variable names must be distinct, got {names}")
    ops, memo = [], {}

    def const(x: float):
        key = ("c", float(x))
        if key not in memo:
            ops.append(("const", (), (float(x), float(x))))
            memo[key] = len(ops) - 1
        return memo[key]

    def visit(e) -> int:
        if not isinstance(e, Expression):
            return const(float(e))
        key = e.to_string()
        if key in memo:
            return memo[key]
        kind = e.get_kind()
        if kind == ExpressionKind.Constant:
            slot = const(e.Evaluate())
            memo[key] = slot
            return slot
        if kind == ExpressionKind.Var:
            (var,) = list(e.GetVariables())
            if var.get_id() not in var_index:
                raise ConfigError("arm.model_file", f"interval enclosure: unexpected variable {var}")
            ops.append(("var", (), var_index[var.get_id()]))
        else:
            _, args = e.Unapply()
            if kind == ExpressionKind.Add:
                ops.append(("add", tuple(visit(a) for a in args), None))
            elif kind == ExpressionKind.Mul:
                ops.append(("mul", tuple(visit(a) for a in args), None))
            elif kind == ExpressionKind.Div:
                ops.append(("div", tuple(visit(a) for a in args), None))
            elif kind == ExpressionKind.Pow:
                base, expo = args
                if isinstance(expo, Expression) and expo.get_kind() != ExpressionKind.Constant:
                    raise ConfigError("arm.model_file", f"interval enclosure: non-constant exponent in {e}")
                p = float(expo.Evaluate()) if isinstance(expo, Expression) else float(expo)
                if p != int(p):
                    raise ConfigError("arm.model_file", f"interval enclosure: non-integer power in {e}")
                ops.append(("pow", (visit(base),), int(p)))
            elif kind == ExpressionKind.Sin:
                ops.append(("sin", (visit(args[0]),), None))
            elif kind == ExpressionKind.Cos:
                ops.append(("cos", (visit(args[0]),), None))
            else:
                raise ConfigError("arm.model_file", f"interval enclosure: expression kind {kind.name} is not "
                                  f"supported (only +, *, /, integer powers, sin, cos): {str(e)[:80]}")
        memo[key] = len(ops) - 1
        return memo[key]

    outputs = [visit(e) for e in exprs]
    return Tape(list(variables), ops, outputs)


def _ex(x):
    return x if isinstance(x, Expression) else Expression(float(x))
