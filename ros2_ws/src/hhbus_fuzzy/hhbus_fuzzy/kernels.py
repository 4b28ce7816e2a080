"""The fuzzy engine's single-input evaluation (numba): the one implementation that the graph's
nodes, the in-process loop and the compiled loop share (thesis sections 7.3-7.4: the fuzzy driver
and the fuzzy displacement controller are two such systems; issues 15 and 25).

Mamdani min/max with centroid, computed only over the active terms and rules, on the same points
and with the same formulas as the reference path (``inference``/``defuzzify``, numpy, any
operators), which is the oracle (1e-12; it against scikit-fuzzy, 1e-9: tests/test_fuzzy_engine.py):

- firing (every input term trimf/trapmf, every rule an AND without NOT, max aggregation): each
  input's terms as cells between its sorted breakpoints (``_input_cells``: one bisection gives the
  non-zero terms and the one expression each needs, the arithmetic of
  ``membership.TrapezoidTerms``), then only the rules whose terms are all non-zero, grouped by the
  inputs they read (``_rule_groups``);
- the centroid of an output (min implication, max aggregation, centroid, unimodal sampled terms):
  each term clipped at its level from prefix sums (``_clipped_row``: clipping replaces one run of
  samples by the level), the max of the clipped terms by inclusion-exclusion over the precomputed
  mins of overlapping terms (``_overlap_sets``; more than four active terms: their grid aggregate,
  whose sums the caller takes with numpy's dot product, status NEEDS_GRID_SUMS), then the points
  where a term crosses its level (as skfuzzy's ControlSystem inserts them).

``CompiledSystem.build`` packs a system's tables into one integer and one float array;
``evaluate_kernel`` evaluates a system to which both parts apply whole (``CompiledSystem.whole``,
``FuzzySystem.compiled``). Where only one part applies (Gaussian inputs, OR or NOT rules, another
defuzzifier on some output) ``CompiledSystem.evaluate_parts`` runs that part's kernel and the
reference computation of the other. Outputs of more than ``MAX_LEVELS`` concluded terms take the
reference defuzzification.

numba compiles the kernels at their first call (``CompiledSystem.warm_up``, called when a system
is built, so never inside a realtime period) and caches the machine code on disk (``cache=True``:
``__pycache__`` beside this file). The uncompiled oracle of a kernel is its own source run as
Python: ``NUMBA_DISABLE_JIT=1`` (tests/test_kernels.py) or ``evaluate_kernel.py_func``.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np
from numba import njit

from .defuzzify import EPS, crisp_output
from .inference import OutputTerms, compile_output, evaluation_order
from .model import (DEFAULT_RESOLUTION, Rule, Variable, rule_from_names, trapezoid_corners,
                    variable_from_spec)

# status codes of the kernels: NEEDS_GRID_SUMS returns [output, first point, end point, aggregate...]
OK, NEEDS_GRID_SUMS, NON_FINITE = 0, 1, 2

# integer header slots of the packed system
(N_INPUTS, N_OUTPUTS, N_RULES, PRODUCT, LO, HI, BP_START, BP_VALUES, CELL_START,
 ENTRY_START, ENTRY_TERM, ENTRY_HAS_POINT, ENTRY_ORIGIN, ENTRY_RUN, ENTRY_POINT, N_TERMS,
 TERM_START, RULE_TERMS, CONCLUSION_START, CONCLUSION_OUTPUT, CONCLUSION_LEVEL,
 CONCLUSION_WEIGHT, OUTPUT_BLOCKS, CLIP_TABLE, CLIP_TOTALS, LEVEL_START, HEADER_SIZE) = range(27)

# per output block (integers)
(O_N_LEVELS, O_N_POINTS, O_UNIVERSE, O_DEFAULT, O_SAMPLES, O_SLOPES, O_ROW_CLIP, O_START,
 O_END, O_NEIGHBOUR_START, O_NEIGHBOURS, O_HAS_OVERLAPS, O_OVERLAP_INDEX, O_BLOCK_SIZE) = range(14)

# per clipped row (integers): start, peak, rise offset/length, negated fall offset/length,
# prefix sums offset/length (the four sums back to back)
CLIP_FIELDS = 8

MAX_LEVELS = 16
"""Concluded terms per output the centroid kernel handles (its overlap table has 2**n entries)."""
MAX_OVERLAP_SETS = 4096
"""Sets of overlapping output terms precomputed per output; beyond, the grid aggregate is summed."""


# --- the tables (built once per system, in Python) -----------------------------------------------

def _input_cells(v: Variable):
    """(breakpoints, cells) of an input's trimf/trapmf terms: cell c holds left <= x < right
    between consecutive breakpoints (-inf and inf at the ends), as entries (term, origin, run,
    point): membership (x - origin) / run clipped to 1 when ``point`` is None, else 1 at
    x == point only (a vertical right edge inside the range)."""
    inf = float("inf")
    corners = [tuple(map(float, trapezoid_corners(t))) for t in v.terms]
    breakpoints = sorted({c for term in corners for c in term})
    edges = [-inf] + breakpoints + [inf]
    cells = []
    for left, right in zip(edges[:-1], edges[1:]):
        cell = []
        for j, (left_foot, left_top, right_top, right_foot) in enumerate(corners):
            if left_foot == left_top and left_foot <= v.lo:    # left shoulder: 1 from -inf
                left_foot = left_top = -inf
            if right_top == right_foot and right_foot >= v.hi:  # right shoulder: 1 to +inf
                right_top = right_foot = inf
            if right <= left_foot:
                continue                                        # x < left foot
            if left >= right_foot:
                if right_top == right_foot and left == right_foot:
                    cell.append((j, 0.0, 1.0, right_foot))      # vertical right edge
                continue
            if right <= left_top:                               # rising
                cell.append((j, left_foot, left_top - left_foot, None))
            elif left >= right_top:                             # falling: (x - d) / -(d - c)
                cell.append((j, right_foot, -(right_foot - right_top), None))
            else:                                               # flat top: inf, clipped to 1
                cell.append((j, -inf, 1.0, None))
        cells.append(cell)
    return breakpoints, cells


def _rule_groups(outputs: Sequence[Variable], rules: Sequence[Rule],
                 output_terms: Sequence[OutputTerms]) -> dict:
    """{inputs a rule reads: {their term indices: [(output, level row, weight)]}}."""
    level_of_row = [{int(row): k for k, row in enumerate(out.level_terms)} for out in output_terms]
    groups: dict[tuple, dict] = {}
    for r in rules:
        used = tuple(i for i, j in enumerate(r.antecedent) if j)
        terms = tuple(r.antecedent[i] - 1 for i in used)
        conclusions = []
        for o, (index, v) in enumerate(zip(r.consequent, outputs)):
            if index:
                row = index - 1 if index > 0 else len(v.terms) - index - 1
                conclusions.append((o, level_of_row[o][row], float(r.weight)))
        groups.setdefault(used, {}).setdefault(terms, []).extend(conclusions)
    return groups


def is_unimodal(samples: np.ndarray) -> bool:
    """Non-decreasing up to the first maximum, non-increasing after it."""
    peak = int(np.argmax(samples))
    return bool(np.all(np.diff(samples[:peak + 1]) >= 0.0)
                and np.all(np.diff(samples[peak:]) <= 0.0))


class ClippedRow(NamedTuple):
    """A non-negative unimodal sampled row (zero outside [start, end)) with the prefix sums that
    give sum_i w_i min(samples_i, level) for twice the area and six times the moment (``_clipped``)."""
    start: int
    peak: int
    rise: list            # samples[start:peak + 1], non-decreasing
    negated_fall: list    # -samples[peak:end], non-decreasing
    sums: list            # area, area weight, moment, moment weight prefix sums, back to back
    n_sums: int
    twice_area: float
    six_moment: float


def _clipped_row(samples: np.ndarray, point_weights: np.ndarray) -> ClippedRow:
    nonzero = np.flatnonzero(samples > 0.0)
    start, end = int(nonzero[0]), int(nonzero[-1]) + 1
    peak = int(np.argmax(samples))
    zero = np.zeros(1)
    area_w, moment_w = point_weights
    area_sums, moment_sums = (np.concatenate((zero, np.cumsum(w[start:end] * samples[start:end]))).tolist()
                              for w in (area_w, moment_w))
    area_weight_sums, moment_weight_sums = (np.concatenate((zero, np.cumsum(w[start:end]))).tolist()
                                            for w in (area_w, moment_w))
    return ClippedRow(start, peak, samples[start:peak + 1].tolist(), (-samples[peak:end]).tolist(),
                      area_sums + area_weight_sums + moment_sums + moment_weight_sums, len(area_sums),
                      area_sums[-1], moment_sums[-1])


def _point_weights(universe: np.ndarray) -> np.ndarray:
    """(2, M): twice the area = [0] @ f and six times the moment = [1] @ f of the grid polyline f."""
    step = np.diff(universe)
    area_weights = np.zeros(len(universe))
    area_weights[1:] += step
    area_weights[:-1] += step
    moment_weights = np.zeros(len(universe))
    moment_weights[1:] += step * (universe[:-1] + 2.0 * universe[1:])
    moment_weights[:-1] += step * (2.0 * universe[:-1] + universe[1:])
    return np.vstack([area_weights, moment_weights])


def _overlap_sets(term_samples, row_clips, start, end, point_weights):
    """{rows (ascending tuple of >= 2): ClippedRow of their min} for every set of rows with a
    common support (the min of clipped unimodal rows is their min clipped at the lowest level);
    None when there are too many or a min is not unimodal."""
    sets: dict[tuple, ClippedRow] = {}
    rows = [k for k, clip in enumerate(row_clips) if clip]
    stack = [((k,), start[k], end[k]) for k in rows]
    while stack:
        members, lo, hi = stack.pop()
        for k in rows:
            if k > members[-1] and max(lo, start[k]) < min(hi, end[k]):
                grown = members + (k,)
                common = np.minimum.reduce(term_samples[list(grown)], axis=0)
                if len(sets) >= MAX_OVERLAP_SETS or not is_unimodal(common):
                    return None
                sets[grown] = _clipped_row(common, point_weights)
                stack.append((grown, max(lo, start[k]), min(hi, end[k])))
    return sets


class _Packer:
    """Integer and float arrays grown section by section; ``put`` returns the offset."""

    def __init__(self):
        self.ints: list[int] = []
        self.floats: list[float] = []

    def put_ints(self, values) -> int:
        offset = len(self.ints)
        self.ints.extend(int(v) for v in values)
        return offset

    def put_floats(self, values) -> int:
        offset = len(self.floats)
        self.floats.extend(float(v) for v in values)
        return offset


def _pack_firing(p, header, inputs, outputs, rules, output_terms):
    """The input cells and the rule groups into the packed arrays."""
    n_inputs = len(inputs)
    term_start = [0]
    for v in inputs:
        term_start.append(term_start[-1] + len(v.terms))
    header[N_TERMS], header[TERM_START] = term_start[-1], p.put_ints(term_start)
    bp_start, bp_values, cell_start, entry_start = [0], [], [0], [0]
    entry_term, entry_has_point, entry_origin, entry_run, entry_point = [], [], [], [], []
    for i, v in enumerate(inputs):
        breakpoints, cells = _input_cells(v)
        bp_values += breakpoints
        bp_start.append(len(bp_values))
        for cell in cells:
            for j, origin, run, point in cell:
                entry_term.append(term_start[i] + j)
                entry_has_point.append(point is not None)
                entry_origin.append(origin)
                entry_run.append(run)
                entry_point.append(0.0 if point is None else point)
            entry_start.append(len(entry_term))
        cell_start.append(len(entry_start) - 1)
    header[BP_START], header[BP_VALUES] = p.put_ints(bp_start), p.put_floats(bp_values)
    header[CELL_START], header[ENTRY_START] = p.put_ints(cell_start), p.put_ints(entry_start)
    header[ENTRY_TERM] = p.put_ints(entry_term)
    header[ENTRY_HAS_POINT] = p.put_ints(entry_has_point)
    header[ENTRY_ORIGIN], header[ENTRY_RUN] = p.put_floats(entry_origin), p.put_floats(entry_run)
    header[ENTRY_POINT] = p.put_floats(entry_point)
    rule_terms, conclusion_start = [], [0]
    conclusion_output, conclusion_level, conclusion_weight = [], [], []
    for used, table in _rule_groups(outputs, rules, output_terms).items():
        for terms, conclusions in table.items():
            row = [-1] * n_inputs
            for i, j in zip(used, terms):
                row[i] = term_start[i] + j
            rule_terms += row
            for o, level, weight in conclusions:
                conclusion_output.append(o)
                conclusion_level.append(level)
                conclusion_weight.append(weight)
            conclusion_start.append(len(conclusion_output))
    header[N_RULES] = len(conclusion_start) - 1
    header[RULE_TERMS] = p.put_ints(rule_terms)
    header[CONCLUSION_START] = p.put_ints(conclusion_start)
    header[CONCLUSION_OUTPUT] = p.put_ints(conclusion_output)
    header[CONCLUSION_LEVEL] = p.put_ints(conclusion_level)
    header[CONCLUSION_WEIGHT] = p.put_floats(conclusion_weight)


def _pack_centroid(p, out: OutputTerms, put_clip) -> tuple[list, np.ndarray]:
    """One output's centroid block and its point weights."""
    universe, term_samples = out.universe, out.term_samples
    n_points = len(universe)
    point_weights = _point_weights(universe)
    row_clips = [_clipped_row(row, point_weights) if (row > 0.0).any() else None for row in term_samples]
    start = [clip.start if clip else -1 for clip in row_clips]
    end = [int(np.flatnonzero(row > 0.0)[-1]) + 1 if clip else -1 for row, clip in zip(term_samples, row_clips)]
    # rows that can be non-zero in an interval where row k crosses its level
    neighbours = [[m for m, clip_m in enumerate(row_clips) if clip_m and m != k
                   and start[m] <= end[k] and end[m] >= start[k]] if clip else []
                  for k, clip in enumerate(row_clips)]
    overlaps = _overlap_sets(term_samples, row_clips, start, end, point_weights)
    block = [0] * O_BLOCK_SIZE
    block[O_N_LEVELS], block[O_N_POINTS] = out.n_levels, n_points
    block[O_UNIVERSE] = p.put_floats(universe.tolist())
    block[O_DEFAULT] = p.put_floats([out.default])
    block[O_SAMPLES] = p.put_floats([s for row in term_samples.tolist() for s in row])
    block[O_SLOPES] = p.put_floats([s for row in out.term_slopes.tolist() for s in row])
    block[O_ROW_CLIP] = p.put_ints([put_clip(c) if c is not None else -1 for c in row_clips])
    block[O_START], block[O_END] = p.put_ints(start), p.put_ints(end)
    neighbour_start = [0]
    for row in neighbours:
        neighbour_start.append(neighbour_start[-1] + len(row))
    block[O_NEIGHBOUR_START] = p.put_ints(neighbour_start)
    block[O_NEIGHBOURS] = p.put_ints([m for row in neighbours for m in row])
    block[O_HAS_OVERLAPS] = int(overlaps is not None)
    index = [-1] * (2 ** out.n_levels)
    for members, clip in (overlaps or {}).items():
        index[sum(1 << k for k in members)] = put_clip(clip)
    block[O_OVERLAP_INDEX] = p.put_ints(index)
    return block, point_weights


class CompiledSystem:
    """One system's packed tables and its evaluation by the kernels. Build with
    ``CompiledSystem.build`` (None where no part applies).

    ``ints``, ``floats``: the packed tables; ``sparse``: the firing kernel applies;
    ``centroids``: per output, the centroid kernel applies; ``whole``: both apply to every output
    (``evaluate_kernel`` then evaluates the system in one call); ``point_weights``: per output
    with the centroid kernel, its (2, M) grid weights (else None); ``no_sums``: the grid sums
    argument of the kernels (NaN: not known)."""

    def __init__(self, ints, floats, n_inputs, sparse, centroids, point_weights, output_terms,
                 methods, clipped_levels):
        self.ints, self.floats, self.n_inputs = ints, floats, n_inputs
        self.shape = (n_inputs,)
        self.sparse, self.centroids = sparse, centroids
        self.whole = sparse and all(c or not out.n_levels for c, out in zip(centroids, output_terms))
        self.point_weights = point_weights
        self.no_sums = np.full(2 * len(point_weights), np.nan)
        self.output_terms, self.methods = output_terms, methods
        self.clipped_levels = clipped_levels
        level_start = [0]
        for out in output_terms:
            level_start.append(level_start[-1] + out.n_levels)
        self.level_start = level_start

    @classmethod
    def build(cls, inputs: Sequence[Variable], outputs: Sequence[Variable], rules: Sequence[Rule],
              output_terms: Sequence[OutputTerms], methods: tuple[str, str, str, str],
              clipped_levels=None) -> "CompiledSystem | None":
        """The tables of a system: its inputs, outputs, rules (as given), ``output_terms``
        (``inference.compile_output`` in evaluation order), ``methods`` (and, implication,
        aggregation, defuzzification); ``clipped_levels(values)``: the reference firing's levels
        per output at clipped inputs, for systems the firing kernel does not cover."""
        and_method, imp_method, agg_method, defuzz_method = methods
        if agg_method != "max":
            return None
        centroid = imp_method == "min" and defuzz_method == "centroid"
        centroids = [centroid and 0 < out.n_levels <= MAX_LEVELS
                     and all(is_unimodal(row) for row in out.term_samples) for out in output_terms]
        sparse = (all(t.kind in ("trimf", "trapmf") for v in inputs for t in v.terms)
                  and all(r.connection == "and" and min(r.antecedent) >= 0 for r in rules))
        if not sparse and not any(centroids) or not sparse and clipped_levels is None:
            return None
        p = _Packer()
        header = [0] * HEADER_SIZE
        p.put_ints(header)
        header[N_INPUTS], header[N_OUTPUTS] = len(inputs), len(outputs)
        header[PRODUCT] = int(and_method == "prod")
        header[LO], header[HI] = p.put_floats([v.lo for v in inputs]), p.put_floats([v.hi for v in inputs])
        if sparse:
            _pack_firing(p, header, inputs, outputs, rules, output_terms)
        level_start = [0]
        for out in output_terms:
            level_start.append(level_start[-1] + out.n_levels)
        header[LEVEL_START] = p.put_ints(level_start)
        clip_table, clip_totals = [], []

        def put_clip(clip: ClippedRow) -> int:
            clip_table.extend([clip.start, clip.peak, p.put_floats(clip.rise), len(clip.rise),
                               p.put_floats(clip.negated_fall), len(clip.negated_fall),
                               p.put_floats(clip.sums), clip.n_sums])
            clip_totals.extend([clip.twice_area, clip.six_moment])
            return len(clip_totals) // 2 - 1

        blocks, point_weights = [], []
        for out, has_centroid in zip(output_terms, centroids):
            if has_centroid:
                block, weights = _pack_centroid(p, out, put_clip)
            else:
                block, weights = [0] * O_BLOCK_SIZE, None
                block[O_DEFAULT] = p.put_floats([out.default])
            blocks += block
            point_weights.append(weights)
        header[OUTPUT_BLOCKS] = p.put_ints(blocks)
        header[CLIP_TABLE] = p.put_ints(clip_table)
        header[CLIP_TOTALS] = p.put_floats(clip_totals)
        ints = np.array(p.ints, dtype=np.int64)
        ints[:HEADER_SIZE] = header
        compiled = cls(ints, np.array(p.floats, dtype=np.float64), len(inputs), sparse, centroids,
                       point_weights, list(output_terms), methods, clipped_levels)
        return compiled

    def warm_up(self, x) -> None:
        """Compile (or load from the on-disk cache) now rather than at the first evaluation (setup's
        `warm_up`; `build` leaves it to the first evaluation, which a compiled-loop study never makes)."""
        if self.whole:
            self.evaluate(x)
        self.evaluate_parts(x)

    def _grid_sums(self, sums, answer):
        """The grid sums the kernel asks for (numpy's dot product), into a copy of ``sums``."""
        if sums is self.no_sums:
            sums = sums.copy()
        o, first_point, end_point = int(answer[0]), int(answer[1]), int(answer[2])
        aggregate = answer[3:].copy()
        sums[2 * o:2 * o + 2] = np.dot(self.point_weights[o][:, first_point:end_point], aggregate)
        return sums

    def evaluate(self, x):
        """(status, crisp outputs) for one input vector by ``evaluate_kernel`` (``whole`` systems
        only), status OK or NON_FINITE; None where ``x`` is not one vector of ``n_inputs`` numbers
        (the caller then raises the error)."""
        try:
            values = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if values.shape != self.shape:
            return None
        status, crisp = evaluate_kernel(values, self.ints, self.floats, self.no_sums)
        if status != NEEDS_GRID_SUMS:
            return status, crisp
        sums = self.no_sums
        while status == NEEDS_GRID_SUMS:
            sums = self._grid_sums(sums, crisp)
            status, crisp = evaluate_kernel(values, self.ints, self.floats, sums)
        return status, crisp

    def evaluate_parts(self, x):
        """``evaluate`` by the kernels one part at a time: the inputs clipped, the levels (the
        firing kernel, else ``clipped_levels``), each output's centroid kernel (else the
        reference defuzzification of its levels). Equal to ``evaluate_kernel`` where it applies."""
        try:
            values = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if values.shape != self.shape:
            return None
        I, F = self.ints, self.floats
        finite, values = clip_inputs(values, I, F)
        if not finite:
            return NON_FINITE, values
        if self.sparse:
            levels = firing_levels(input_memberships(values, I, F), I, F)
        else:
            levels = np.concatenate(self.clipped_levels(values))
        crisp = np.empty(len(self.output_terms))
        for o, (out, centroid) in enumerate(zip(self.output_terms, self.centroids)):
            if not out.n_levels:
                crisp[o] = out.default
            elif centroid:
                sums = self.no_sums
                status, crisp[o], aggregate = output_centroid(levels, I, F, sums, o)
                while status == NEEDS_GRID_SUMS:
                    sums = self._grid_sums(sums, aggregate)
                    status, crisp[o], aggregate = output_centroid(levels, I, F, sums, o)
            else:
                first = self.level_start[o]
                crisp[o] = crisp_output(out, levels[first:first + out.n_levels], *self.methods[1:])
        return OK, crisp


# --- the kernels ------------------------------------------------------------------------------

@njit(cache=True)
def _clipped(I, F, clip, level):
    """Pooled row ``clip`` (a ClippedRow) clipped at ``level``: (twice the area, six times the
    moment) of min(samples, level) on the grid, and the first and last samples >= level (-1, -1
    when the level is above the maximum): one bisection into the rise and one into the fall."""
    t = I[CLIP_TABLE] + clip * CLIP_FIELDS
    start, peak = I[t], I[t + 1]
    totals = I[CLIP_TOTALS] + 2 * clip
    twice_area, six_moment = F[totals], F[totals + 1]
    first = np.searchsorted(F[I[t + 2]:I[t + 2] + I[t + 3]], level, side="left")      # bisect_left
    if first + start > peak:
        return twice_area, six_moment, -1, -1
    end = peak - start + np.searchsorted(F[I[t + 4]:I[t + 4] + I[t + 5]], -level, side="right")
    s, n = I[t + 6], I[t + 7]
    area_sums, area_weight_sums, moment_sums, moment_weight_sums = s, s + n, s + 2 * n, s + 3 * n
    return (twice_area - (F[area_sums + end] - F[area_sums + first])
            + level * (F[area_weight_sums + end] - F[area_weight_sums + first]),
            six_moment - (F[moment_sums + end] - F[moment_sums + first])
            + level * (F[moment_weight_sums + end] - F[moment_weight_sums + first]),
            start + first, start + end - 1)


@njit(cache=True)
def _segment_sums(x1, x2, y1, y2):
    width = x2 - x1
    y_sum = y1 + y2
    return width * y_sum, width * (x1 * (y1 + y_sum) + x2 * (y2 + y_sum))


@njit(cache=True)
def _aggregate_at(I, F, block, levels, active, n_active, i, offset):
    """The aggregate at universe[i] + offset, inside interval i: the max over the active rows
    non-zero there of the row's interpolated sample clipped at its level."""
    n_points = I[block + O_N_POINTS]
    samples, slopes = I[block + O_SAMPLES], I[block + O_SLOPES]
    start, end = I[block + O_START], I[block + O_END]
    value = 0.0
    for a in range(n_active):
        k = active[a]
        if I[start + k] <= i + 1 and I[end + k] > i:
            v = F[slopes + k * (n_points - 1) + i] * offset + F[samples + k * n_points + i]
            level = levels[k]
            if level < v:
                v = level
            if v > value:
                value = v
    return value


@njit(cache=True)
def _shared_interval(I, F, block, levels, active, n_active, shared_i, shared_x, g0, g1,
                     twice_area, six_moment):
    """One grid interval shared by active rows, with its crossings shared_*[g0:g1] (sorted by x):
    the aggregate at its ends and at the crossings, re-summed."""
    n_points = I[block + O_N_POINTS]
    universe, samples, slopes = I[block + O_UNIVERSE], I[block + O_SAMPLES], I[block + O_SLOPES]
    start, end = I[block + O_START], I[block + O_END]
    i, xc = shared_i[g0], shared_x[g0]
    x1, x2 = F[universe + i], F[universe + i + 1]
    offset = xc - x1
    y1 = y2 = yc = 0.0
    for a in range(n_active):
        k = active[a]
        if I[start + k] <= i + 1 and I[end + k] > i:
            level = levels[k]
            row = samples + k * n_points
            v = F[row + i]
            if level < v:
                v = level
            if v > y1:
                y1 = v
            v = F[row + i + 1]
            if level < v:
                v = level
            if v > y2:
                y2 = v
            v = F[slopes + k * (n_points - 1) + i] * offset + F[row + i]
            if level < v:
                v = level
            if v > yc:
                yc = v
    if g1 - g0 == 1:
        area = (xc - x1) * (yc - y2) + (x2 - xc) * (yc - y1)
        return twice_area + area, six_moment + area * (x1 + xc + x2)
    area, moment = _segment_sums(x1, x2, y1, y2)
    twice_area -= area
    six_moment -= moment
    xa, ya = x1, y1
    for n in range(g0, g1):
        xc = shared_x[n]
        if n > g0:
            yc = _aggregate_at(I, F, block, levels, active, n_active, i, xc - x1)
        area, moment = _segment_sums(xa, xc, ya, yc)
        twice_area += area
        six_moment += moment
        xa, ya = xc, yc
    area, moment = _segment_sums(xa, x2, ya, y2)
    return twice_area + area, six_moment + moment


@njit(cache=True)
def _remove_overlaps(I, F, block, levels, active, n_active, twice_area, six_moment):
    """Inclusion-exclusion over three or four active rows: the clipped rows' sums minus their
    pairwise mins, plus the triple mins, ...; the min of a set is its precomputed row clipped at
    its lowest level (members as bit masks)."""
    overlap_index = I[block + O_OVERLAP_INDEX]
    size = 1 << n_active
    layer_mask = np.empty(size, np.int64)
    layer_last = np.empty(size, np.int64)
    layer_lowest = np.empty(size)
    next_mask = np.empty(size, np.int64)
    next_last = np.empty(size, np.int64)
    next_lowest = np.empty(size)
    n_layer = n_active
    for a in range(n_active):
        k = active[a]
        layer_mask[a], layer_last[a], layer_lowest[a] = 1 << k, k, levels[k]
    sign = -1.0
    while n_layer:
        n_next = 0
        for e in range(n_layer):
            lowest = layer_lowest[e]
            for a in range(n_active):
                k = active[a]
                if k > layer_last[e]:
                    grown = layer_mask[e] | (1 << k)
                    clip = I[overlap_index + grown]
                    if clip >= 0:
                        level_k = levels[k]
                        grown_lowest = level_k if level_k < lowest else lowest
                        area, moment, _, _ = _clipped(I, F, clip, grown_lowest)
                        twice_area += sign * area
                        six_moment += sign * moment
                        next_mask[n_next], next_last[n_next] = grown, k
                        next_lowest[n_next] = grown_lowest
                        n_next += 1
        sign = -sign
        for e in range(n_next):
            layer_mask[e], layer_last[e], layer_lowest[e] = next_mask[e], next_last[e], next_lowest[e]
        n_layer = n_next
    return twice_area, six_moment


@njit(cache=True)
def _grid_aggregate(I, F, block, levels, active, n_active, o):
    """The grid aggregate (max over the rows from the first to the last
    active one of the rows clipped at their levels, on the points the active rows cover), as
    [o, first point, end point, aggregate...]; its dot product is taken by the caller."""
    n_points, samples = I[block + O_N_POINTS], I[block + O_SAMPLES]
    start, end = I[block + O_START], I[block + O_END]
    first_point, end_point = n_points, 0
    for a in range(n_active):
        k = active[a]
        if I[start + k] < first_point:
            first_point = I[start + k]
        if I[end + k] > end_point:
            end_point = I[end + k]
    answer = np.empty(3 + end_point - first_point)
    answer[0], answer[1], answer[2] = o, first_point, end_point
    first_row, end_row = active[0], active[n_active - 1] + 1
    for q in range(first_point, end_point):
        value = 0.0
        for k in range(first_row, end_row):
            v = F[samples + k * n_points + q]
            level = levels[k]
            if level < v:
                v = level
            if k == first_row or v > value:
                value = v
        answer[3 + q - first_point] = value
    return answer


@njit(cache=True)
def _centroid(I, F, block, levels, sums, o):
    """The centroid of output ``o`` from its levels (per level row): (status, crisp value, grid
    aggregate when status is NEEDS_GRID_SUMS and ``sums`` has no grid sums for ``o``). The same
    point set and values as the reference path (the sampled universe plus the points where each
    clipped term crosses its level), integrated the same way (trapezoids of the polyline)."""
    n_levels, n_points = I[block + O_N_LEVELS], I[block + O_N_POINTS]
    default = F[I[block + O_DEFAULT]]
    row_clip = I[block + O_ROW_CLIP]
    active = np.empty(n_levels, np.int64)
    n_active = 0
    for k in range(n_levels):
        if levels[k] > 0.0 and I[row_clip + k] >= 0:
            active[n_active] = k
            n_active += 1
    no_aggregate = np.empty(0)
    if n_active == 0:
        return OK, default, no_aggregate
    # 1. each active row clipped at its level, and its crossings (row, interval)
    twice_area = six_moment = 0.0
    crossing_row = np.empty(2 * n_active, np.int64)
    crossing_interval = np.empty(2 * n_active, np.int64)
    n_crossings = 0
    last_point = n_points - 1
    for a in range(n_active):
        k = active[a]
        area, moment, first, last = _clipped(I, F, I[row_clip + k], levels[k])
        twice_area += area
        six_moment += moment
        if first >= 0:
            if first:
                crossing_row[n_crossings], crossing_interval[n_crossings] = k, first - 1
                n_crossings += 1
            if last < last_point:
                crossing_row[n_crossings], crossing_interval[n_crossings] = k, last
                n_crossings += 1
    # 2. their max: remove the overlaps
    if n_active > 1:
        if I[block + O_HAS_OVERLAPS] == 0 or n_active > 4:
            # the grid polyline summed afresh by the caller (numpy's dot product)
            if sums[2 * o] != sums[2 * o]:
                return NEEDS_GRID_SUMS, 0.0, _grid_aggregate(I, F, block, levels, active, n_active, o)
            twice_area, six_moment = sums[2 * o], sums[2 * o + 1]
        elif n_active == 2:
            a0, a1 = active[0], active[1]
            clip = I[I[block + O_OVERLAP_INDEX] + ((1 << a0) | (1 << a1))]
            if clip >= 0:
                level_a, level_b = levels[a0], levels[a1]
                area, moment, _, _ = _clipped(I, F, clip, level_a if level_a < level_b else level_b)
                twice_area -= area
                six_moment -= moment
        else:
            twice_area, six_moment = _remove_overlaps(I, F, block, levels, active, n_active,
                                                      twice_area, six_moment)
    # 3. the crossing points
    universe, samples, slopes = I[block + O_UNIVERSE], I[block + O_SAMPLES], I[block + O_SLOPES]
    start, end = I[block + O_START], I[block + O_END]
    neighbour_start, neighbours = I[block + O_NEIGHBOUR_START], I[block + O_NEIGHBOURS]
    shared_i = np.empty(max(n_crossings, 1), np.int64)
    shared_x = np.empty(max(n_crossings, 1))
    n_shared = 0
    for c in range(n_crossings):
        k, i = crossing_row[c], crossing_interval[c]
        level = levels[k]
        row = samples + k * n_points
        slope = F[slopes + k * (n_points - 1) + i]
        x1 = F[universe + i]
        y1 = F[row + i]
        xc = x1 + (level - y1) / slope
        alone = True
        if n_active > 1:
            for q in range(I[neighbour_start + k], I[neighbour_start + k + 1]):
                m = I[neighbours + q]
                if levels[m] > 0.0 and I[start + m] <= i + 1 and I[end + m] > i:
                    alone = False
                    break
        if not alone:
            # insert in (interval, x) order
            n = n_shared
            while n > 0 and (shared_i[n - 1] > i or (shared_i[n - 1] == i and shared_x[n - 1] > xc)):
                shared_i[n], shared_x[n] = shared_i[n - 1], shared_x[n - 1]
                n -= 1
            shared_i[n], shared_x[n] = i, xc
            n_shared += 1
            continue
        yc = slope * (xc - x1) + y1
        if level < yc:
            yc = level
        x2 = F[universe + i + 1]
        y2 = F[row + i + 1]
        area = ((xc - x1) * (yc - (y2 if y2 < level else level))
                + (x2 - xc) * (yc - (y1 if y1 < level else level)))
        twice_area += area
        six_moment += area * (x1 + xc + x2)
    g0 = 0
    while g0 < n_shared:
        g1 = g0 + 1
        while g1 < n_shared and shared_i[g1] == shared_i[g0]:
            g1 += 1
        twice_area, six_moment = _shared_interval(I, F, block, levels, active, n_active,
                                                  shared_i, shared_x, g0, g1, twice_area, six_moment)
        g0 = g1
    half_area = 0.5 * twice_area
    return OK, (six_moment / 6.0) / (EPS if EPS > half_area else half_area), no_aggregate  # max(., EPS)


@njit(cache=True, inline="always")
def clip_inputs(x, I, F):
    """(finite, the inputs clipped to their ranges, as skfuzzy's ``clip_to_bounds``)."""
    n_inputs = I[N_INPUTS]
    values = np.empty(n_inputs)
    for i in range(n_inputs):
        v = x[i]
        if not math.isfinite(v):
            return False, values
        lo, hi = F[I[LO] + i], F[I[HI] + i]
        values[i] = lo if v < lo else (hi if v > hi else v)
    return True, values


@njit(cache=True, inline="always")
def input_memberships(values, I, F):
    """The memberships of every input term at the clipped inputs (zero outside its cell's
    entries; the arithmetic of ``membership.TrapezoidTerms``, bit for bit)."""
    mu = np.zeros(I[N_TERMS])
    for i in range(I[N_INPUTS]):
        v = values[i]
        bp0 = I[I[BP_START] + i]
        n_bp = I[I[BP_START] + i + 1] - bp0
        breakpoints = F[I[BP_VALUES] + bp0:I[BP_VALUES] + bp0 + n_bp]
        cell = I[I[CELL_START] + i] + np.searchsorted(breakpoints, v, side="right")
        for e in range(I[I[ENTRY_START] + cell], I[I[ENTRY_START] + cell + 1]):
            term = I[I[ENTRY_TERM] + e]
            if I[I[ENTRY_HAS_POINT] + e] == 0:
                m = (v - F[I[ENTRY_ORIGIN] + e]) / F[I[ENTRY_RUN] + e]
                if m > 0.0:
                    mu[term] = m if m < 1.0 else 1.0
            elif v == F[I[ENTRY_POINT] + e]:
                mu[term] = 1.0
    return mu


@njit(cache=True, inline="always")
def firing_levels(mu, I, F):
    """Rule firing (AND: min or product in input order, times the weight) into every output's
    clipping levels (max aggregation), the outputs back to back (LEVEL_START)."""
    n_inputs = I[N_INPUTS]
    levels = np.zeros(I[I[LEVEL_START] + I[N_OUTPUTS]])
    product = I[PRODUCT] != 0
    rule_terms = I[RULE_TERMS]
    for r in range(I[N_RULES]):
        fire = -1.0
        for i in range(n_inputs):
            term = I[rule_terms + r * n_inputs + i]
            if term < 0:
                continue
            m = mu[term]
            if fire < 0.0:
                fire = m
            elif product:
                fire = fire * m
            else:
                fire = fire if fire < m else m
            if fire == 0.0:
                break
        if not fire > 0.0:
            continue
        for c in range(I[I[CONCLUSION_START] + r], I[I[CONCLUSION_START] + r + 1]):
            level = I[I[LEVEL_START] + I[I[CONCLUSION_OUTPUT] + c]] + I[I[CONCLUSION_LEVEL] + c]
            value = fire * F[I[CONCLUSION_WEIGHT] + c]
            if value > levels[level]:
                levels[level] = value
    return levels


@njit(cache=True, inline="always")
def output_centroid(levels, I, F, sums, o):
    """``_centroid`` of output ``o`` from the levels of every output (back to back)."""
    block = I[OUTPUT_BLOCKS] + o * O_BLOCK_SIZE
    first = I[I[LEVEL_START] + o]
    return _centroid(I, F, block, levels[first:first + I[block + O_N_LEVELS]], sums, o)


@njit(cache=True)
def evaluate_kernel(x, I, F, sums):
    """Crisp outputs of the packed system ``(I, F)`` (``CompiledSystem.whole``) at the input
    vector ``x``: (status, outputs); status OK, NON_FINITE, or NEEDS_GRID_SUMS (outputs: [output,
    first point, end point, the aggregate]; call again with ``sums[2 output:2 output + 2]`` set to
    its grid sums, NaN where not known)."""
    n_outputs = I[N_OUTPUTS]
    crisp = np.empty(n_outputs)
    finite, values = clip_inputs(x, I, F)
    if not finite:
        return NON_FINITE, crisp
    levels = firing_levels(input_memberships(values, I, F), I, F)
    for o in range(n_outputs):
        block = I[OUTPUT_BLOCKS] + o * O_BLOCK_SIZE
        if I[block + O_N_LEVELS] == 0:
            crisp[o] = F[I[block + O_DEFAULT]]
            continue
        status, value, aggregate = output_centroid(levels, I, F, sums, o)
        if status != OK:
            return status, aggregate
        crisp[o] = value
    return OK, crisp


WARM_UP_SPEC = {
    "name": "warm_up",
    "inputs": [{"name": "a", "range": [0.0, 1.0],
                "terms": {"low": ["trapmf", [0.0, 0.0, 0.2, 0.6]], "mid": ["trimf", [0.2, 0.5, 0.8]],
                          "high": ["trapmf", [0.4, 0.8, 1.0, 1.0]]}},
               {"name": "b", "range": [0.0, 1.0],
                "terms": {"low": ["trimf", [0.0, 0.0, 1.0]], "high": ["trimf", [0.0, 1.0, 1.0]]}}],
    "outputs": [{"name": "y", "range": [0.0, 1.0],
                 "terms": {f"t{k}": ["trimf", [k / 6 - 0.2, k / 6, k / 6 + 0.2]] for k in range(7)}}],
    "rules": [{"if": {"a": a, "b": b}, "then": {"y": f"t{k}"}}
              for k, (a, b) in enumerate([(a, b) for a in ("low", "mid", "high") for b in ("low", "high")])]}
"""A small system whose inputs reach every branch type of the kernels (one argument type set:
the cache entry every system uses)."""


def warm_up() -> None:
    """Compile the kernels into numba's on-disk cache (tools/setup.sh calls this once per change
    of this file, so that no run compiles), on ``WARM_UP_SPEC``."""
    inputs = [variable_from_spec(d, "input", k, "warm_up") for k, d in enumerate(WARM_UP_SPEC["inputs"])]
    outputs = [variable_from_spec(d, "output", k, "warm_up") for k, d in enumerate(WARM_UP_SPEC["outputs"])]
    rules = [rule_from_names(inputs, outputs, r, "warm_up") for r in WARM_UP_SPEC["rules"]]
    output_terms = [compile_output(v, o, evaluation_order(rules, "max"), "max", DEFAULT_RESOLUTION)
                    for o, v in enumerate(outputs)]
    compiled = CompiledSystem.build(inputs, outputs, rules, output_terms, ("min", "min", "max", "centroid"))
    for x in np.linspace(0.0, 1.0, 11):
        compiled.evaluate([x, 1.0 - x])
        compiled.evaluate_parts([x, 1.0 - x])


__all__ = ["CompiledSystem", "evaluate_kernel", "clip_inputs", "input_memberships", "firing_levels",
           "output_centroid", "warm_up", "OK", "NEEDS_GRID_SUMS", "NON_FINITE", "MAX_LEVELS"]
