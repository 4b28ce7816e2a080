"""Mamdani inference: rule firing, implication and aggregation into a piecewise-linear set.

Firing (MATLAB): AND = min or prod, OR = max or probor over the antecedent's terms (NOT =
1 - mu, index 0 = not used), times the rule weight. Each output's term functions are
sampled once with skfuzzy on ``resolution`` points of its range. With max aggregation a
term's clipping level is the largest firing among the rules that conclude it; otherwise
each rule is its own level. Implication clips (min) or scales (prod) each term at its
level; aggregation is max, sum or probor. With min implication the points where a sampled
term crosses its level are inserted into the universe, as skfuzzy's ControlSystem does, and
the aggregated set is piecewise linear between the points.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .membership import InputMemberships, sample_mf
from .model import Rule, Variable


def evaluation_order(rules: Sequence[Rule], agg_method: str) -> list[Rule]:
    """Rules sorted by output 0's consequent term for max aggregation (then output 0's
    levels need no gather), else as given."""
    if agg_method != "max":
        return list(rules)
    key = [(r.consequent[0] == 0, r.consequent[0] if r.consequent[0] > 0
            else 10**6 - r.consequent[0]) for r in rules]
    return [rules[k] for k in sorted(range(len(rules)), key=lambda k: key[k])]


class RuleFiring:
    """Firing strength of every rule (in evaluation order) from the input memberships.

    Each rule reads one column per input from [mu, 1 - mu (when a NOT is used), 1, 0]:
    its term, its negated term, or the neutral element of its connection for an unused
    input (1 for AND, 0 for OR).
    """

    def __init__(self, rules: Sequence[Rule], n_inputs: int, memberships: InputMemberships,
                 and_method: str, or_method: str):
        n_terms = memberships.n_terms
        self.and_method, self.or_method = and_method, or_method
        self.uses_not = any(i < 0 for r in rules for i in r.antecedent)
        neutral_and, neutral_or = (2 * n_terms, 2 * n_terms + 1) if self.uses_not \
            else (n_terms, n_terms + 1)
        columns = np.empty((len(rules), n_inputs), np.intp)
        for k, r in enumerate(rules):
            for i, index in enumerate(r.antecedent):
                if index == 0:
                    columns[k, i] = neutral_and if r.connection == "and" else neutral_or
                elif index > 0:
                    columns[k, i] = memberships.column[(i, index - 1)]
                else:
                    columns[k, i] = n_terms + memberships.column[(i, -index - 1)]
        self.antecedent_columns = np.ascontiguousarray(columns.T)   # (n_inputs, n_rules)
        self.neutral = np.array([1.0, 0.0])
        is_or = np.array([r.connection == "or" for r in rules])
        self.is_or = is_or
        self.all_and = not is_or.any()
        self.all_or = bool(is_or.all()) and len(rules) > 0
        self.weights = np.array([r.weight for r in rules], float)
        self.unit_weights = bool(np.all(self.weights == 1.0))

    def __call__(self, mu: np.ndarray) -> np.ndarray:
        """Rule firing (..., n_rules) from memberships (..., n_terms)."""
        parts = [mu, 1.0 - mu] if self.uses_not else [mu]
        if mu.ndim == 1:            # one input vector: (n_inputs, n_rules)
            antecedents = np.concatenate(parts + [self.neutral]).take(self.antecedent_columns)
        else:                       # rows: (n_inputs, ..., n_rules)
            extended = np.concatenate(
                parts + [np.broadcast_to(self.neutral, mu.shape[:-1] + (2,))], axis=-1)
            antecedents = np.moveaxis(extended[..., self.antecedent_columns], -2, 0)
        fire_and = fire_or = None
        if not self.all_or:
            fire_and = (np.minimum.reduce(antecedents, axis=0) if self.and_method == "min"
                        else np.multiply.reduce(antecedents, axis=0))
        if not self.all_and:
            if self.or_method == "max":
                fire_or = np.maximum.reduce(antecedents, axis=0)
            else:                   # probor: a + b - ab, input by input
                fire_or = antecedents[0]
                for i in range(1, antecedents.shape[0]):
                    b = antecedents[i]
                    fire_or = fire_or + b - fire_or * b
        if fire_or is None:
            fire = fire_and
        elif fire_and is None:
            fire = fire_or
        else:
            fire = np.where(self.is_or, fire_or, fire_and)
        return fire if self.unit_weights else fire * self.weights


@dataclass
class OutputTerms:
    """One output compiled for inference: its sampled universe and, per clipping level
    (a term for max aggregation, a rule otherwise), the sampled term function."""

    universe: np.ndarray
    universe_step: np.ndarray          # np.diff(universe)
    default: float                     # the value where no rule fires
    rules: np.ndarray                  # indices (evaluation order) of the rules acting here
    rules_by_term: np.ndarray          # (max aggregation) those rules sorted by term
    term_starts: np.ndarray            # (max aggregation) reduceat starts of each term's rules
    level_terms: np.ndarray            # row in [terms; NOT terms] of each level
    term_samples: np.ndarray           # (n_levels, M) sampled term function per level
    term_slopes: np.ndarray            # (n_levels, M - 1) slopes, as np.interp computes them
    term_samples_left: np.ndarray      # term_samples[:, :-1], contiguous
    term_samples_by_point: np.ndarray  # term_samples.T, contiguous
    term_slopes_by_point: np.ndarray   # term_slopes.T, contiguous
    rules_in_term_order: bool          # rules_by_term is 0..n_rules-1 (no gather needed)
    n_levels: int
    n_intervals: int                   # M - 1


def compile_output(v: Variable, index: int, rules: Sequence[Rule], agg_method: str,
                   resolution: int) -> OutputTerms:
    """Output ``index`` (variable ``v``) for the rules in evaluation order."""
    universe = np.linspace(v.lo, v.hi, resolution)
    samples = np.array([sample_mf(t, universe) for t in v.terms])
    samples_with_not = np.vstack([samples, 1.0 - samples])
    n_terms = len(v.terms)
    acting = np.array([k for k, r in enumerate(rules) if r.consequent[index] != 0], np.intp)
    term_row = np.array([rules[k].consequent[index] - 1 if rules[k].consequent[index] > 0
                         else n_terms - rules[k].consequent[index] - 1 for k in acting], np.intp)
    if agg_method == "max":
        by_term = np.argsort(term_row, kind="stable")
        rules_by_term = acting[by_term]
        level_terms, term_starts = np.unique(term_row[by_term], return_index=True)
    else:
        rules_by_term, term_starts, level_terms = acting, np.zeros(0, np.intp), term_row
    term_samples = (samples_with_not[level_terms] if len(level_terms)
                    else np.zeros((0, len(universe))))
    term_slopes = np.diff(term_samples, axis=1) / np.diff(universe)
    default = v.default if v.default is not None else 0.5 * (v.lo + v.hi)
    return OutputTerms(
        universe=universe, universe_step=np.diff(universe), default=float(default),
        rules=acting, rules_by_term=rules_by_term, term_starts=term_starts.astype(np.intp),
        level_terms=level_terms, term_samples=term_samples, term_slopes=term_slopes,
        term_samples_left=np.ascontiguousarray(term_samples[:, :-1]),
        term_samples_by_point=np.ascontiguousarray(term_samples.T),
        term_slopes_by_point=np.ascontiguousarray(term_slopes.T),
        rules_in_term_order=bool(np.array_equal(rules_by_term, np.arange(len(rules)))),
        n_levels=len(level_terms), n_intervals=len(universe) - 1)


def clipping_levels(firing: np.ndarray, out: OutputTerms, agg_method: str) -> np.ndarray:
    """Levels (..., n_levels) of one output from rule firing (..., n_rules): per term the
    largest firing of its rules (max aggregation), else per rule."""
    if agg_method == "max":
        ordered = firing if out.rules_in_term_order else firing.take(out.rules_by_term, axis=-1)
        return np.maximum.reduceat(ordered, out.term_starts, axis=-1)
    return firing.take(out.rules, axis=-1)


def implication(term_samples: np.ndarray, levels: np.ndarray, method: str) -> np.ndarray:
    """Each term's set clipped (min) or scaled (prod) by its level."""
    return np.minimum(term_samples, levels) if method == "min" else term_samples * levels


def aggregation(implied: np.ndarray, axis: int, method: str) -> np.ndarray:
    """The implied sets combined along ``axis``: max, sum or probor."""
    if method == "max":
        return implied.max(axis=axis)
    if method == "sum":
        return implied.sum(axis=axis)
    return 1.0 - np.prod(1.0 - implied, axis=axis)


def aggregate(out: OutputTerms, levels: np.ndarray, imp_method: str,
              agg_method: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The aggregated set of one output as a polyline (points, values), the crossing points
    inserted; None where every level is zero (nothing fired)."""
    if agg_method == "max" and imp_method == "min":
        active = levels.nonzero()[0]
        if not active.size:
            return None
        # the contiguous block of terms from the first to the last active one (views);
        # zero levels inside it contribute nothing and insert no points
        first, end = int(active[0]), int(active[-1]) + 1
        levels = levels[first:end]
        samples = out.term_samples[first:end]
        samples_left = out.term_samples_left[first:end]
        slopes = out.term_slopes[first:end]
    else:
        if not levels.any():
            return None
        samples, samples_left, slopes = (out.term_samples, out.term_samples_left,
                                         out.term_slopes)
    universe = out.universe
    level_column = levels[:, None]
    values = aggregation(implication(samples, level_column, imp_method), 0, agg_method)
    if imp_method != "min":
        return universe, values
    at_or_above = samples >= level_column
    crossed = (at_or_above[:, 1:] != at_or_above[:, :-1]).ravel().nonzero()[0]
    if not crossed.size:
        return universe, values
    # the crossing of each term's sampled function with its level (as skfuzzy inserts)
    term, interval = np.divmod(crossed, out.n_intervals)
    left = universe.take(interval)
    crossing = left + ((levels.take(term) - samples_left.ravel().take(crossed))
                       / slopes.ravel().take(crossed))
    at_crossing = (slopes.take(interval, axis=1) * (crossing - left)
                   + samples_left.take(interval, axis=1))
    crossing_values = aggregation(np.minimum(at_crossing, level_column), 0, agg_method)
    points = np.concatenate((universe, crossing))
    order = points.argsort(kind="stable")
    return points.take(order), np.concatenate((values, crossing_values)).take(order)


def aggregate_rows(out: OutputTerms, levels: np.ndarray, imp_method: str,
                   agg_method: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``aggregate`` for N rows of levels (N, n_levels) at once: the N polylines stored back
    to back in (points, values), row r at [starts[r], starts[r + 1])."""
    n, m = levels.shape[0], len(out.universe)
    universe, samples = out.universe, out.term_samples
    level_column = levels[:, :, None]
    values = aggregation(implication(samples[None], level_column, imp_method), 1, agg_method)
    if imp_method == "min":
        at_or_above = samples[None] >= level_column
        row, term, interval = (at_or_above[:, :, 1:] != at_or_above[:, :, :-1]).nonzero()
    else:
        row = term = interval = np.zeros(0, np.intp)
    if row.size:
        left_value = samples[term, interval]
        crossing = universe[interval] + ((levels[row, term] - left_value) * out.universe_step[interval]
                                         / (samples[term, interval + 1] - left_value))
        at_crossing = (out.term_slopes_by_point[interval] * (crossing - universe[interval])[:, None]
                       + out.term_samples_by_point[interval])
        crossing_values = aggregation(np.minimum(at_crossing, levels[row]), 1, agg_method)
        row_interval = row * (m - 1) + interval
        order = np.lexsort((crossing, row_interval))
        row_interval, crossing, crossing_values, row, interval = (
            row_interval[order], crossing[order], crossing_values[order], row[order],
            interval[order])
        per_interval = np.bincount(row_interval, minlength=n * (m - 1)).reshape(n, m - 1)
    else:
        per_interval = np.zeros((n, m - 1), np.intp)
    inserted_before = np.zeros((n, m), np.intp)
    np.cumsum(per_interval, axis=1, out=inserted_before[:, 1:])
    row_length = m + inserted_before[:, -1]
    starts = np.zeros(n + 1, np.intp)
    np.cumsum(row_length, out=starts[1:])
    points = np.empty(int(starts[-1]))
    point_values = np.empty(int(starts[-1]))
    grid_position = starts[:-1, None] + np.arange(m)[None, :] + inserted_before
    points[grid_position] = universe[None, :]
    point_values[grid_position] = values
    if row.size:
        rank = np.arange(len(row_interval)) - np.searchsorted(row_interval, row_interval, "left")
        position = starts[row] + interval + 1 + inserted_before[row, interval] + rank
        points[position] = crossing
        point_values[position] = crossing_values
    return points, point_values, starts
