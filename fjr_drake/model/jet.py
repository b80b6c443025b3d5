"""Second-order jets: truncated Taylor series in time, (f, df/dt, d2f/dt2).

Backstepping (Theorem 1) needs d/dt u_f1 and d/dt u_f2, i.e. the first and
second time derivatives of the fictitious control along the nominal model.
Differentiating the nested symbolic expression with a generic Jacobian blows
up (docs/paper.md, "Computing the certainty-equivalence terms"). Instead every
intermediate value carries its own time derivatives, propagated with the
product and chain rules, so one evaluation costs a small multiple of the
plain equations.

`Jet` is a scalar type: numpy object arrays of Jets go through the pure
functions of `fjr_drake.model.dynamics` unchanged (`dynamics.cos` calls `Jet.cos`, `@`
uses `+` and `*`). Its components can be floats, AutoDiffXd or symbolic
Expressions, so the same code yields numbers or expressions.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Jet", "deriv1", "deriv2", "jet_array", "value"]


def _apply(name, x):
    """np.<name>(x), or x.<name>() for traced scalars that carry their own rule."""
    method = getattr(x, name, None)
    return method() if method is not None else getattr(np, name)(x)


class Jet:
    """A scalar with its first two time derivatives."""

    __slots__ = ("d1", "d2", "v")
    # Let numpy defer to our reflected operators (ndarray * Jet -> Jet.__rmul__).
    __array_ufunc__ = None

    def __init__(self, v, d1=0.0, d2=0.0):
        self.v = v
        self.d1 = d1
        self.d2 = d2

    def __repr__(self) -> str:
        return f"Jet({self.v!r}, {self.d1!r}, {self.d2!r})"

    # -- arithmetic -----------------------------------------------------------
    def __add__(self, other):
        if isinstance(other, Jet):
            return Jet(self.v + other.v, self.d1 + other.d1, self.d2 + other.d2)
        return Jet(self.v + other, self.d1, self.d2)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.v, -self.d1, -self.d2)

    def __sub__(self, other):
        if isinstance(other, Jet):
            return Jet(self.v - other.v, self.d1 - other.d1, self.d2 - other.d2)
        return Jet(self.v - other, self.d1, self.d2)

    def __rsub__(self, other):
        return Jet(other - self.v, -self.d1, -self.d2)

    def __mul__(self, other):
        if isinstance(other, Jet):
            return Jet(
                self.v * other.v,
                self.d1 * other.v + self.v * other.d1,
                self.d2 * other.v + 2.0 * (self.d1 * other.d1) + self.v * other.d2,
            )
        return Jet(self.v * other, self.d1 * other, self.d2 * other)

    __rmul__ = __mul__

    def reciprocal(self):
        r = 1.0 / self.v
        r2 = r * r
        return Jet(r, -self.d1 * r2, (2.0 * self.d1 * self.d1 * r - self.d2) * r2)

    def __truediv__(self, other):
        if isinstance(other, Jet):
            return self * other.reciprocal()
        return Jet(self.v / other, self.d1 / other, self.d2 / other)

    def __rtruediv__(self, other):
        return self.reciprocal() * other

    def __pow__(self, n):
        if isinstance(n, Jet):
            raise TypeError("Jet ** Jet is not supported")
        if n == 2:
            return self * self
        vn1 = self.v ** (n - 1)
        vn2 = self.v ** (n - 2) if n != 1 else 0.0
        return Jet(
            self.v**n,
            n * vn1 * self.d1,
            n * vn1 * self.d2 + n * (n - 1) * vn2 * self.d1 * self.d1,
        )

    # -- functions (called by numpy ufuncs on object arrays) -------------------
    def sin(self):
        s, c = _apply("sin", self.v), _apply("cos", self.v)
        return Jet(s, c * self.d1, c * self.d2 - s * self.d1 * self.d1)

    def cos(self):
        s, c = _apply("sin", self.v), _apply("cos", self.v)
        return Jet(c, -s * self.d1, -s * self.d2 - c * self.d1 * self.d1)

    def sqrt(self):
        r = _apply("sqrt", self.v)
        return Jet(
            r, 0.5 * self.d1 / r, 0.5 * self.d2 / r - 0.25 * self.d1 * self.d1 / (r * self.v)
        )


def jet_array(values, d1, d2=None):
    """A vector (object array) of Jets from vectors of values and derivatives.

    Entries may be scalars of any type or batch arrays (shape (N,)).
    """
    if d2 is None:
        return np.array([Jet(v, d) for v, d in zip(values, d1, strict=True)] + [None])[:-1]
    return np.array([Jet(v, a, b) for v, a, b in zip(values, d1, d2, strict=True)] + [None])[:-1]


def _part(arr, name):
    items = [
        getattr(x, name) if isinstance(x, Jet) else (x if name == "v" else 0.0 * x) for x in arr
    ]
    return np.array(items)


def value(arr):
    """The values of a vector of Jets (constants pass through)."""
    return _part(arr, "v")


def deriv1(arr):
    """The first time derivatives of a vector of Jets (zero for constants)."""
    return _part(arr, "d1")


def deriv2(arr):
    """The second time derivatives of a vector of Jets (zero for constants)."""
    return _part(arr, "d2")
