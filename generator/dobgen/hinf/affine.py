"""Affine cvxpy expressions as numbers: F(x) = F0 + sum_k x_k F_k, every F_k at once.

The analytic center (:mod:`dobgen.hinf.determinism`) needs, for each constraint block, the
constant term and the coefficient matrix of every coordinate of the variables.  Evaluating
the cvxpy expression once per basis element costs one walk of the expression tree per
coordinate (a few hundred walks of a tree of a few hundred nodes); here the tree is walked
once with every node carried as its values at all the points at once, stacked
along a leading axis: the point 0 and every basis element E_k.  Every node applies the
operation of cvxpy's own ``numeric`` to the whole stack, so that F_k = F(E_k) - F(0) is the
same number, to the last bit, as evaluating the expression at each point in turn.

Only the atoms that the synthesis LMIs use are handled (sums, negation, products with a
constant, division by a constant, transposes, horizontal and vertical stacks, scalar
promotion, indexing); :class:`Unsupported` is raised for anything else, and the caller then
falls back to evaluating the expression at each basis element.
"""

from __future__ import annotations

import operator as op
from functools import reduce

import cvxpy as cp
import numpy as np
import scipy.sparse as sps

__all__ = ["Unsupported", "affine_coefficients"]


class Unsupported(ValueError):
    """The expression uses an atom (or a shape) that the batched walk does not handle."""


def _const(value) -> np.ndarray:
    if sps.issparse(value):
        return np.asarray(value.toarray(), float)
    return np.asarray(value, float)


class _Batch:
    """A node's values at the q points (leading axis); ``shape`` is the node's own shape."""

    __slots__ = ("v", "shape")

    def __init__(self, v: np.ndarray, shape: tuple):
        self.v, self.shape = v, tuple(shape)

    def aligned(self, ndim: int) -> np.ndarray:
        """The values with singleton axes inserted so that numpy broadcasts the node's own
        axes as cvxpy does (trailing alignment against an operand of ``ndim`` axes)."""
        extra = ndim - len(self.shape)
        if extra <= 0:
            return self.v
        return self.v.reshape((self.v.shape[0],) + (1,) * extra + self.shape)


def _operands(args):
    r = max(len(a.shape) if isinstance(a, _Batch) else np.ndim(a) for a in args)
    return [a.aligned(r) if isinstance(a, _Batch) else a for a in args], r


def _result(v: np.ndarray, shape) -> _Batch:
    return _Batch(v, shape)


def _binary(e, args, fn):
    """``fn`` applied to the operands, batched where any operand is."""
    if not any(isinstance(a, _Batch) for a in args):
        return fn(*args)
    ops, _ = _operands(args)
    return _result(fn(*ops), e.shape)


def _matmul(e, a, b):
    if isinstance(a, _Batch) and isinstance(b, _Batch):
        raise Unsupported("a product of two variable expressions (not affine)")
    sa = a.shape if isinstance(a, _Batch) else np.shape(a)
    sb = b.shape if isinstance(b, _Batch) else np.shape(b)
    if sa == () or sb == ():
        return _binary(e, [a, b], np.multiply)
    if len(sa) != 2 or len(sb) != 2:
        raise Unsupported("a product of non-matrix operands")
    if isinstance(a, _Batch):
        return _result(a.v @ b, e.shape)
    if isinstance(b, _Batch):
        return _result(a @ b.v, e.shape)
    return a @ b


def _stack(e, args, axis: int, q: int):
    shapes = [a.shape if isinstance(a, _Batch) else np.shape(a) for a in args]
    if any(len(sh) != 2 for sh in shapes):
        raise Unsupported("a stack of non-matrix blocks")
    if not any(isinstance(a, _Batch) for a in args):
        return np.hstack(args) if axis == 1 else np.vstack(args)
    vs = [a.v if isinstance(a, _Batch) else np.broadcast_to(a, (q,) + np.shape(a)) for a in args]
    return _result(np.concatenate(vs, axis=axis + 1), e.shape)


def _walk(e, slots: dict, q: int):
    """The values of expression ``e`` at the q points: an array (the same at every point) or a
    :class:`_Batch`; every operation is the one cvxpy's ``numeric`` applies."""
    if isinstance(e, cp.Variable):
        if id(e) not in slots:
            raise Unsupported(f"variable {e.name()} is not among the variables given")
        return slots[id(e)]
    if isinstance(e, (cp.Constant, cp.Parameter)):
        return _const(e.value)
    args = [_walk(a, slots, q) for a in e.args]
    name = type(e).__name__
    if name == "AddExpression":
        return _binary(e, args, lambda *vs: reduce(op.add, vs))
    if name == "NegExpression":
        a = args[0]
        return _Batch(-a.v, a.shape) if isinstance(a, _Batch) else -a
    if name == "MulExpression":
        return _matmul(e, args[0], args[1])
    if name in ("multiply", "DivExpression"):
        if name == "DivExpression" and isinstance(args[1], _Batch):
            raise Unsupported("a division by a variable expression")
        return _binary(e, args, np.multiply if name == "multiply" else np.divide)
    if name == "transpose":
        a = args[0]
        shape = a.shape if isinstance(a, _Batch) else np.shape(a)
        if len(shape) != 2 or getattr(e, "axes", None) not in (None, (1, 0), [1, 0]):
            raise Unsupported("a transpose other than of a matrix")
        return _Batch(np.swapaxes(a.v, 1, 2), e.shape) if isinstance(a, _Batch) else a.T
    if name in ("Hstack", "Vstack"):
        return _stack(e, args, 1 if name == "Hstack" else 0, q)
    if name == "Promote":
        a = args[0]
        if not isinstance(a, _Batch):
            return np.ones(e.shape) * a
        return _result(np.ones(e.shape) * a.v.reshape((q,) + (1,) * len(e.shape)), e.shape)
    if name == "index":
        a, key = args[0], e.get_data()[0]
        if not isinstance(a, _Batch):
            return np.asarray(a[key])
        return _result(a.v[(slice(None),) + tuple(key)], e.shape)
    raise Unsupported(f"atom {name}")


def affine_coefficients(variables, bases, exprs):
    """The constant term and the coefficients of affine expressions in given coordinates.

    Parameters
    ----------
    variables : list of cvxpy.Variable
        The variables, in the order of the coordinates.
    bases : list of list of numpy.ndarray
        For each variable, the basis elements of its space (coordinate k of the variable is
        the coefficient of its k-th element).
    exprs : list of cvxpy.Expression
        Affine expressions in ``variables`` (matrices or scalars).

    Returns
    -------
    tuple of list
        ``F0[j]`` (at least 2-D, symmetrized) and ``Fk[j]`` of shape (p, m, m) (symmetrized),
        with p the total number of coordinates.

    Raises
    ------
    Unsupported
        An atom or shape the batched walk does not handle.
    """
    p = sum(len(b) for b in bases)
    q = p + 1  # the point 0 and every basis element
    slots, k = {}, 1
    for v, basis in zip(variables, bases):
        if not v.shape or len(v.shape) != 2:
            raise Unsupported("a variable that is not a matrix")
        V = np.zeros((q,) + v.shape)
        V[k : k + len(basis)] = np.stack(basis)
        slots[id(v)] = _Batch(V, v.shape)
        k += len(basis)
    F0, Fk = [], []
    for e in exprs:
        val = _walk(e, slots, q)
        V = val.v if isinstance(val, _Batch) else np.broadcast_to(val, (q,) + np.shape(val))
        if V.ndim > 3:
            raise Unsupported("an expression of more than two dimensions")
        V = V.reshape((q, 1, 1)) if V.ndim == 1 else V.reshape((q, 1, -1)) if V.ndim == 2 else V
        f0 = (V[0] + V[0].T) / 2
        F0.append(f0)
        Fk.append((V[1:] + np.swapaxes(V[1:], 1, 2)) / 2 - f0)
    return F0, Fk
