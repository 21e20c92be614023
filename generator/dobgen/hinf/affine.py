"""Affine cvxpy expressions as numbers: F(x) = F0 + sum_k x_k F_k, every F_k at once.

The analytic center (:mod:`dobgen.hinf.determinism`) needs, for each constraint block, the
constant term and the coefficient matrix of every coordinate of the variables.  Evaluating
the cvxpy expression once per basis element costs one walk of the expression tree per
coordinate (a few hundred walks of a tree of a few hundred nodes); here the tree is walked
once with every node carried as the pair (constant, coefficients), the coefficients stacked
along a leading axis of length p (the number of coordinates).  Each coefficient is then the
exact linear part: it is not obtained as the difference F(E_k) - F(0), which would round
every entry where the constant term is nonzero.

Only the atoms that the synthesis LMIs use are handled (sums, negation, products with a
constant, division by a constant, transposes, horizontal and vertical stacks, scalar
promotion, indexing); :class:`Unsupported` is raised for anything else, and the caller then
falls back to evaluating the expression at each basis element.
"""

from __future__ import annotations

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


def _lin(node, p: int):
    """The node's coefficient stack, zeros for a constant node."""
    c, L = node
    return np.zeros((p,) + np.shape(c)) if L is None else L


def _matmul(a, b, p: int):
    (ca, La), (cb, Lb) = a, b
    if np.ndim(ca) != 2 or np.ndim(cb) != 2:
        raise Unsupported("a product of non-matrix operands")
    if La is not None and Lb is not None:
        raise Unsupported("a product of two variable expressions (not affine)")
    c = ca @ cb
    if La is None and Lb is None:
        return c, None
    return c, (ca @ Lb if La is None else La @ cb)


def _multiply(a, b):
    (ca, La), (cb, Lb) = a, b
    if La is not None and Lb is not None:
        raise Unsupported("an elementwise product of two variable expressions")
    c = ca * cb
    if La is None and Lb is None:
        return c, None
    return c, (ca * Lb if La is None else La * cb)


def _stack(nodes, axis: int, p: int):
    if any(np.ndim(n[0]) != 2 for n in nodes):
        raise Unsupported("a stack of non-matrix blocks")
    c = np.concatenate([n[0] for n in nodes], axis=axis)
    if all(n[1] is None for n in nodes):
        return c, None
    return c, np.concatenate([_lin(n, p) for n in nodes], axis=axis + 1)


def _walk(e, slots: dict, p: int):
    """(constant, coefficients or None) of expression ``e``."""
    if isinstance(e, cp.Variable):
        if id(e) not in slots:
            raise Unsupported(f"variable {e.name()} is not among the variables given")
        return np.zeros(e.shape), slots[id(e)]
    if isinstance(e, (cp.Constant, cp.Parameter)):
        return _const(e.value), None
    args = [_walk(a, slots, p) for a in e.args]
    name = type(e).__name__
    if name == "AddExpression":
        c = sum(a[0] for a in args)
        c = np.broadcast_to(c, e.shape).copy()
        if all(a[1] is None for a in args):
            return c, None
        L = sum(np.broadcast_to(_lin(a, p), (p,) + e.shape) for a in args if a[1] is not None)
        return c, L
    if name == "NegExpression":
        c, L = args[0]
        return -c, (None if L is None else -L)
    if name == "MulExpression":
        return _matmul(args[0], args[1], p)
    if name == "multiply":
        return _multiply(args[0], args[1])
    if name == "DivExpression":
        (c, L), (cd, Ld) = args
        if Ld is not None:
            raise Unsupported("a division by a variable expression")
        return c / cd, (None if L is None else L / cd)
    if name == "transpose":
        c, L = args[0]
        if np.ndim(c) != 2 or getattr(e, "axes", None) not in (None, (1, 0), [1, 0]):
            raise Unsupported("a transpose other than of a matrix")
        return c.T, (None if L is None else np.swapaxes(L, 1, 2))
    if name == "Hstack":
        return _stack(args, 1, p)
    if name == "Vstack":
        return _stack(args, 0, p)
    if name == "Promote":
        c, L = args[0]
        if np.size(c) != 1:
            raise Unsupported("a promotion of a non-scalar")
        cs = np.full(e.shape, float(np.ravel(c)[0]))
        if L is None:
            return cs, None
        Lf = L.reshape(p)
        return cs, np.broadcast_to(Lf.reshape((p,) + (1,) * len(e.shape)), (p,) + e.shape).copy()
    if name == "index":
        c, L = args[0]
        key = e.get_data()[0]
        return np.asarray(c[key]), (None if L is None else L[(slice(None),) + tuple(key)])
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
    slots, k = {}, 0
    for v, basis in zip(variables, bases):
        if not v.shape or len(v.shape) != 2:
            raise Unsupported("a variable that is not a matrix")
        L = np.zeros((p,) + v.shape)
        L[k : k + len(basis)] = np.stack(basis)
        slots[id(v)] = L
        k += len(basis)
    F0, Fk = [], []
    for e in exprs:
        c, L = _walk(e, slots, p)
        if np.ndim(c) > 2:
            raise Unsupported("an expression of more than two dimensions")
        c = np.atleast_2d(c)
        L = np.zeros((p,) + c.shape) if L is None else L.reshape((p,) + c.shape)
        F0.append((c + c.T) / 2)
        Fk.append((L + np.swapaxes(L, 1, 2)) / 2)
    return F0, Fk
