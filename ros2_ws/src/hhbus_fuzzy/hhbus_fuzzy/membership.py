"""Membership functions: sampled on the output universes, and evaluated at crisp points.

The crisp-point evaluators (fuzzification of the inputs, MATLAB's semantics) are vectorised
copies of scikit-fuzzy's formulas over all terms of one kind at once: bit-identical to skfuzzy for
trimf/trapmf, within 1e-15 for the smooth kinds (tests/test_fuzzy_engine.py). ``sample_mf``
samples a term on an array: a trimf or trapmf through the same evaluator (`TrapezoidTerms`,
bit-identical to ``skfuzzy.membership``'s samples: tests/test_fuzzy_engine.py), every other kind
with ``skfuzzy.membership`` itself. Our .fis files are trimf and trapmf only, so building them
imports no scikit-fuzzy (which imports scipy.linalg and scipy.spatial: 0.3-0.4 s of every node's
and every study worker's start).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from hhbus_common.errors import FisError

from .model import Term, Variable, trapezoid_corners


def sample_mf(term: Term, x: np.ndarray) -> np.ndarray:
    """Membership of ``term`` on the array ``x`` (ascending): a trimf or trapmf by `TrapezoidTerms`
    over x's range, any other kind by its skfuzzy primitive."""
    x = np.asarray(x, dtype=float)
    k = term.kind
    if k in ("trimf", "trapmf"):
        if x.size == 0:
            return np.zeros(0)
        return TrapezoidTerms([0], [trapezoid_corners(term)], [float(x.min())], [float(x.max())])(x[:, None])[:, 0]
    import skfuzzy  # deferred: scikit-fuzzy imports scipy.linalg and scipy.spatial (0.3-0.4 s), only for the smooth kinds
    p, m = term.params, skfuzzy.membership
    if k == "gaussmf":
        return m.gaussmf(x, p[1], p[0])
    if k == "gauss2mf":
        return m.gauss2mf(x, p[1], p[0], p[3], p[2])
    if k == "gbellmf":
        return m.gbellmf(x, p[0], p[1], p[2])
    if k == "sigmf":
        return m.sigmf(x, p[1], p[0])
    if k == "dsigmf":
        return m.dsigmf(x, p[1], p[0], p[3], p[2])
    if k == "psigmf":
        return m.psigmf(x, p[1], p[0], p[3], p[2])
    if k == "pimf":
        return m.pimf(x, *p)
    if k == "smf":
        return m.smf(x, *p)
    if k == "zmf":
        return m.zmf(x, *p)
    raise FisError(f"membership function '{term.name}': unknown type '{k}'")


class TrapezoidTerms:
    """trimf/trapmf terms as trapezoids (left foot, left top, right top, right foot), with
    skfuzzy's arithmetic: rise = (x - left foot) / (left top - left foot) and
    fall = (right foot - x) / (right foot - right top), clipped to [0, 1].

    Both edges are one stacked division ((x - right foot) / -(right foot - right top) is
    bit-identical to the fall). A vertical edge at or beyond the input range (a shoulder)
    gets an origin far outside, which keeps it at 1 for every clipped input; a vertical edge
    inside the range takes a slower path (a step at the edge).
    """

    def __init__(self, input_columns: Sequence[int], corners: Sequence[Sequence[float]],
                 lo: Sequence[float], hi: Sequence[float]):
        """``corners`` per term (``model.trapezoid_corners``), ``input_columns`` the input
        each term belongs to, ``lo``/``hi`` the ranges of all inputs."""
        corners = np.array(corners, float).reshape(-1, 4)
        self.input_columns = np.asarray(input_columns, np.intp)
        lo = np.asarray(lo, float)[self.input_columns]
        hi = np.asarray(hi, float)[self.input_columns]
        left_foot, left_top, right_top, right_foot = corners.T.copy()
        self.left_foot, self.right_foot = left_foot, right_foot
        vertical_left, vertical_right = left_top == left_foot, right_foot == right_top
        shoulder_left = vertical_left & (left_foot <= lo)
        shoulder_right = vertical_right & (right_foot >= hi)
        self.step_left = vertical_left & ~shoulder_left
        self.step_right = vertical_right & ~shoulder_right
        self.has_steps = bool(self.step_left.any() or self.step_right.any())
        offset = 2.0 * (np.abs(left_foot) + np.abs(right_foot) + (hi - lo) + 1.0)
        self.n_terms = len(left_foot)
        self.edge_columns = np.concatenate((self.input_columns, self.input_columns))
        self.edge_origin = np.concatenate((np.where(shoulder_left, left_foot - offset, left_foot),
                                           np.where(shoulder_right, right_foot + offset,
                                                    right_foot)))
        self.edge_run = np.concatenate((np.where(vertical_left, 1.0, left_top - left_foot),
                                        -np.where(vertical_right, 1.0, right_foot - right_top)))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Memberships (..., n_terms) for inputs x (..., n_inputs) already clipped."""
        edges = (x[..., self.edge_columns] - self.edge_origin) / self.edge_run
        n = self.n_terms
        rise, fall = edges[..., :n], edges[..., n:]
        if self.has_steps:
            x_term = x[..., self.input_columns]
            rise = np.where(self.step_left, (x_term >= self.left_foot) * 2.0 - 1.0, rise)
            fall = np.where(self.step_right, (x_term <= self.right_foot) * 2.0 - 1.0, fall)
        return np.maximum(np.minimum(np.minimum(rise, fall), 1.0), 0.0)


def _gauss(x, mean, sigma):
    return np.exp(-((x - mean) ** 2.) / (2 * sigma ** 2.))


def _sigmoid(x, center, slope):
    return 1. / (1. + np.exp(- slope * (x - center)))


def _smf(x, a, b):
    y = np.where(x <= a, 0.0, 1.0)
    y = np.where((a <= x) & (x <= (a + b) / 2.), 2. * ((x - a) / (b - a)) ** 2., y)
    return np.where(((a + b) / 2. <= x) & (x <= b), 1 - 2. * ((x - b) / (b - a)) ** 2., y)


def _zmf(x, a, b):
    y = np.ones(np.broadcast(x, a).shape)
    y = np.where((a <= x) & (x < (a + b) / 2.), 1 - 2. * ((x - a) / (b - a)) ** 2., y)
    y = np.where(((a + b) / 2. <= x) & (x <= b), 2. * ((x - b) / (b - a)) ** 2., y)
    return np.where(x >= b, 0.0, y)


def _pimf(x, a, b, c, d):
    y = np.where(x <= a, 0.0, 1.0)
    y = np.where((a <= x) & (x <= (a + b) / 2.), 2. * ((x - a) / (b - a)) ** 2., y)
    y = np.where(((a + b) / 2. < x) & (x <= b), 1 - 2. * ((x - b) / (b - a)) ** 2., y)
    y = np.where((c <= x) & (x < (c + d) / 2.), 1 - 2. * ((x - c) / (d - c)) ** 2., y)
    y = np.where(((c + d) / 2. <= x) & (x <= d), 2. * ((x - d) / (d - c)) ** 2., y)
    return np.where(x >= d, 0.0, y)


def _formula(kind, params):
    """Vectorised membership of one kind; ``params`` is (n_terms, n_params) in MATLAB order."""
    q = [params[:, i].copy() for i in range(params.shape[1])]
    if kind == "gaussmf":
        return lambda x: _gauss(x, q[1], q[0])
    if kind == "gauss2mf":
        return lambda x: np.where(x <= q[1], _gauss(x, q[1], q[0]),
                                  np.where(x > q[3], _gauss(x, q[3], q[2]), 1.0))
    if kind == "gbellmf":
        return lambda x: 1. / (1. + np.abs((x - q[2]) / q[0]) ** (2 * q[1]))
    if kind == "sigmf":
        return lambda x: _sigmoid(x, q[1], q[0])
    if kind == "dsigmf":
        return lambda x: _sigmoid(x, q[1], q[0]) - _sigmoid(x, q[3], q[2])
    if kind == "psigmf":
        return lambda x: _sigmoid(x, q[1], q[0]) * _sigmoid(x, q[3], q[2])
    if kind == "pimf":
        return lambda x: _pimf(x, *q)
    if kind == "smf":
        return lambda x: _smf(x, *q)
    if kind == "zmf":
        return lambda x: _zmf(x, *q)
    raise AssertionError(kind)


class FormulaTerms:
    """Terms of one smooth kind (gaussmf, sigmf, ...), evaluated at crisp points."""

    def __init__(self, kind: str, input_columns: Sequence[int],
                 params: Sequence[Sequence[float]]):
        self.input_columns = np.asarray(input_columns, np.intp)
        self.membership = _formula(kind, np.array(params, float))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.membership(x[..., self.input_columns])


class InputMemberships:
    """Fuzzification of all inputs: the memberships (..., n_terms) of every input term at
    clipped crisp inputs (..., n_inputs). Terms are grouped by formula (trimf and trapmf
    share one); ``column[(input, term)]`` is a term's position in the result."""

    def __init__(self, inputs: Sequence[Variable], lo: np.ndarray, hi: np.ndarray):
        groups: dict[str, list] = {}
        for i, v in enumerate(inputs):
            for j, t in enumerate(v.terms):
                kind = "trapezoid" if t.kind in ("trimf", "trapmf") else t.kind
                groups.setdefault(kind, []).append((i, j, t))
        self.column: dict[tuple[int, int], int] = {}
        self.groups = []
        for kind, items in groups.items():
            for i, j, _ in items:
                self.column[(i, j)] = len(self.column)
            columns = [i for i, _, _ in items]
            if kind == "trapezoid":
                self.groups.append(TrapezoidTerms(columns, [trapezoid_corners(t) for *_, t in items],
                                                  lo, hi))
            else:
                self.groups.append(FormulaTerms(kind, columns, [t.params for *_, t in items]))
        self.n_terms = len(self.column)
        self._single_group = len(self.groups) == 1

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self._single_group:
            return self.groups[0](x)
        return np.concatenate([g(x) for g in self.groups], axis=-1)
