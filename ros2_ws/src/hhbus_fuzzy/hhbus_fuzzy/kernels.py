"""The compiled single-input kernel (numba, issue 15): ``fast_path``'s arithmetic, compiled.

The Mamdani evaluation of one input vector (thesis sections 7.3-7.4: the fuzzy driver and the
fuzzy displacement controller) where ``fast_path`` applies whole: sparse firing
(``SparseRules``: trimf/trapmf inputs, AND rules without NOT, max aggregation) and the fast
centroid on every output (``FastCentroid``: min implication, centroid, unimodal terms). The
tables are the fast path's own, packed into one integer and one float array
(``CompiledSystem``); the kernel repeats the fast path's operations in the same order, so its
outputs equal the fast path's bit for bit (tests/test_kernels.py). Where the fast path sums
the clipped terms with numpy (more than four active terms: ``FastCentroid._grid_sums_numpy``,
whose last step is a BLAS dot product) the kernel hands back the aggregate it computed,
``CompiledSystem.evaluate`` takes the same dot product and the kernel runs again with it.

numba compiles the kernel at its first call (``CompiledSystem.warm_up``, called when a system is
built, so never inside a realtime period) and caches the machine code on disk
(``cache=True``: ``__pycache__`` beside this file), so later processes load it in milliseconds.
``NUMBA_DISABLE_JIT=1`` runs the same code as plain Python (the tests' second oracle:
``evaluate_kernel.py_func``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .defuzzify import EPS

# status codes of the kernel: NEEDS_GRID_SUMS returns [output, first point, end point, aggregate...]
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
"""Output terms per output the kernel handles (its overlap table has 2**n entries)."""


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


class CompiledSystem:
    """The packed tables of one ``FuzzySystem``'s fast path and the compiled evaluation.

    Build with ``CompiledSystem.build(system)`` (None where the kernel does not apply)."""

    def __init__(self, ints: np.ndarray, floats: np.ndarray, n_inputs: int, point_weights):
        self.ints, self.floats, self.n_inputs = ints, floats, n_inputs
        self.shape = (n_inputs,)
        self.point_weights = point_weights       # per output, FastCentroid.point_weights or None
        self.no_sums = np.full(2 * len(point_weights), np.nan)

    @staticmethod
    def applies(fast) -> bool:
        """The kernel covers ``fast`` (a ``FastPath``) whole."""
        if fast is None or fast.sparse_rules is None:
            return False
        for (out, centroid) in fast.outputs:
            if out.n_levels and (centroid is None or out.n_levels > MAX_LEVELS):
                return False
        return True

    @classmethod
    def build(cls, system) -> "CompiledSystem | None":
        fast = system.fast_path
        if not cls.applies(fast):
            return None
        compiled = cls._pack(system, fast)
        compiled.warm_up([0.5 * (v.lo + v.hi) for v in system.inputs])
        return compiled

    @classmethod
    def _pack(cls, system, fast) -> "CompiledSystem":
        p = _Packer()
        header = [0] * HEADER_SIZE
        p.put_ints(header)
        sparse = fast.sparse_rules
        n_inputs, n_outputs = len(system.inputs), len(system.outputs)
        header[N_INPUTS], header[N_OUTPUTS] = n_inputs, n_outputs
        header[PRODUCT] = int(sparse.product)
        header[LO], header[HI] = p.put_floats(fast.lo), p.put_floats(fast.hi)
        # input terms: per input its breakpoints and cells (fast_path.TrapezoidCells)
        term_start = [0]
        for v in system.inputs:
            term_start.append(term_start[-1] + len(v.terms))
        header[N_TERMS], header[TERM_START] = term_start[-1], p.put_ints(term_start)
        bp_start, bp_values, cell_start, entry_start = [0], [], [0], [0]
        entry_term, entry_has_point, entry_origin, entry_run, entry_point = [], [], [], [], []
        for i, (breakpoints, cells) in enumerate(sparse.cells.inputs):
            bp_values += breakpoints
            bp_start.append(len(bp_values))
            for cell in cells:
                for (j,), origin, run, point in cell:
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
        # rules, as SparseRules groups them: (used inputs, their terms) -> conclusions
        rule_terms, conclusion_start = [], [0]
        conclusion_output, conclusion_level, conclusion_weight = [], [], []
        for first, rest, table in sparse.groups:
            used = (first,) + tuple(rest)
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
        # outputs: the fast centroid's tables; the clipped rows in one pool
        level_start = [0]
        for out, _ in fast.outputs:
            level_start.append(level_start[-1] + out.n_levels)
        header[LEVEL_START] = p.put_ints(level_start)
        clip_table, clip_totals = [], []

        def put_clip(clip) -> int:
            sums = clip.area_sums + clip.area_weight_sums + clip.moment_sums + clip.moment_weight_sums
            clip_table.extend([clip.start, clip.peak, p.put_floats(clip.rise), len(clip.rise),
                               p.put_floats(clip.negated_fall), len(clip.negated_fall),
                               p.put_floats(sums), len(clip.area_sums)])
            clip_totals.extend([clip.twice_area, clip.six_moment])
            return len(clip_totals) // 2 - 1

        blocks = []
        for out, centroid in fast.outputs:
            block = [0] * O_BLOCK_SIZE
            block[O_N_LEVELS] = out.n_levels
            if out.n_levels:
                n_points = len(centroid.universe)
                block[O_N_POINTS] = n_points
                block[O_UNIVERSE] = p.put_floats(centroid.universe)
                block[O_DEFAULT] = p.put_floats([centroid.default])
                block[O_SAMPLES] = p.put_floats([s for row in centroid.samples for s in row])
                block[O_SLOPES] = p.put_floats([s for row in centroid.slopes for s in row])
                block[O_ROW_CLIP] = p.put_ints([put_clip(c) if c is not None else -1
                                                for c in centroid.row_clips])
                block[O_START], block[O_END] = p.put_ints(centroid.start), p.put_ints(centroid.end)
                neighbour_start = [0]
                for row in centroid.neighbours:
                    neighbour_start.append(neighbour_start[-1] + len(row))
                block[O_NEIGHBOUR_START] = p.put_ints(neighbour_start)
                block[O_NEIGHBOURS] = p.put_ints([m for row in centroid.neighbours for m in row])
                overlaps = centroid.overlap_sets
                block[O_HAS_OVERLAPS] = int(overlaps is not None)
                index = [-1] * (2 ** out.n_levels)
                for members, clip in (overlaps or {}).items():
                    index[sum(1 << k for k in members)] = put_clip(clip)
                block[O_OVERLAP_INDEX] = p.put_ints(index)
            else:
                block[O_DEFAULT] = p.put_floats([out.default])
            blocks += block
        header[OUTPUT_BLOCKS] = p.put_ints(blocks)
        header[CLIP_TABLE] = p.put_ints(clip_table)
        header[CLIP_TOTALS] = p.put_floats(clip_totals)
        ints = np.array(p.ints, dtype=np.int64)
        ints[:HEADER_SIZE] = header
        return cls(ints, np.array(p.floats, dtype=np.float64), n_inputs,
                   [c.point_weights if c is not None else None for _, c in fast.outputs])

    def warm_up(self, x) -> None:
        """Compile (or load from the on-disk cache) before the first realtime period."""
        evaluate_kernel(np.asarray(x, dtype=np.float64), self.ints, self.floats, self.no_sums)

    def evaluate(self, x):
        """(status, crisp outputs) for one input vector, status OK or NON_FINITE; None where
        ``x`` is not one vector of ``n_inputs`` numbers (the caller's other paths then raise
        the error)."""
        try:
            values = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if values.shape != self.shape:
            return None
        status, crisp = evaluate_kernel(values, self.ints, self.floats, self.no_sums)
        if status != NEEDS_GRID_SUMS:
            return status, crisp
        sums = self.no_sums.copy()
        while status == NEEDS_GRID_SUMS:
            # FastCentroid._grid_sums_numpy's dot product, on the aggregate the kernel computed
            o, first_point, end_point = int(crisp[0]), int(crisp[1]), int(crisp[2])
            aggregate = crisp[3:].copy()
            sums[2 * o:2 * o + 2] = np.dot(self.point_weights[o][:, first_point:end_point], aggregate)
            status, crisp = evaluate_kernel(values, self.ints, self.floats, sums)
        return status, crisp


# --- the kernel ------------------------------------------------------------------------------

@njit(cache=True)
def _clipped(I, F, clip, level):
    """fast_path.ClippedRow.clipped of pooled row ``clip``: (twice the area, six times the
    moment, first, last)."""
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
    """FastCentroid._aggregate_at."""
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
    """FastCentroid._shared_interval for the crossings shared_*[g0:g1] of one interval."""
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
    """FastCentroid._remove_overlaps: inclusion-exclusion over three or four active rows,
    the layers in the fast path's order (members as bit masks)."""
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
    """FastCentroid._grid_sums_numpy's aggregate (max over the rows from the first to the last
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
    """FastCentroid.centroid of output ``o`` from its levels: (status, crisp value, grid
    aggregate when status is NEEDS_GRID_SUMS and ``sums`` has no grid sums for ``o``)."""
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
            # the fast path sums the grid polyline afresh with numpy (a BLAS dot product)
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
            # insert in (interval, x) order, as the fast path's sort of the tuples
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


@njit(cache=True)
def evaluate_kernel(x, I, F, sums):
    """Crisp outputs of the packed system ``(I, F)`` at the input vector ``x``: (status, outputs);
    status OK, NON_FINITE, or NEEDS_GRID_SUMS (outputs: [output, first point, end point, the
    aggregate]; call again with ``sums[2 output:2 output + 2]`` set to its grid sums, NaN where
    not known)."""
    n_inputs, n_outputs = I[N_INPUTS], I[N_OUTPUTS]
    crisp = np.empty(n_outputs)
    # inputs: finite, clipped to the ranges
    values = np.empty(n_inputs)
    for i in range(n_inputs):
        v = x[i]
        if not math.isfinite(v):
            return NON_FINITE, crisp
        lo, hi = F[I[LO] + i], F[I[HI] + i]
        values[i] = lo if v < lo else (hi if v > hi else v)
    # memberships of every input term (TrapezoidCells: zero outside the cell's entries)
    mu = np.zeros(I[N_TERMS])
    for i in range(n_inputs):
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
    # rule firing (AND: min or product in input order) into the output levels (max)
    levels = np.zeros(I[I[LEVEL_START] + n_outputs])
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
    # defuzzification: the fast centroid of each output
    for o in range(n_outputs):
        block = I[OUTPUT_BLOCKS] + o * O_BLOCK_SIZE
        if I[block + O_N_LEVELS] == 0:
            crisp[o] = F[I[block + O_DEFAULT]]
            continue
        first = I[I[LEVEL_START] + o]
        status, value, aggregate = _centroid(I, F, block, levels[first:first + I[block + O_N_LEVELS]],
                                             sums, o)
        if status != OK:
            return status, aggregate
        crisp[o] = value
    return OK, crisp


def warm_up() -> None:
    """Compile the kernel into numba's on-disk cache (tools/setup.sh calls this once per change
    of this file, so that no run compiles): a small system whose inputs reach every branch type
    the kernel has (one argument type set: the cache entry every system uses)."""
    from .engine import FuzzySystem

    spec = {"name": "warm_up",
            "inputs": [{"name": "a", "range": [0.0, 1.0],
                        "terms": {"low": ["trapmf", [0.0, 0.0, 0.2, 0.6]], "mid": ["trimf", [0.2, 0.5, 0.8]],
                                  "high": ["trapmf", [0.4, 0.8, 1.0, 1.0]]}},
                       {"name": "b", "range": [0.0, 1.0],
                        "terms": {"low": ["trimf", [0.0, 0.0, 1.0]], "high": ["trimf", [0.0, 1.0, 1.0]]}}],
            "outputs": [{"name": "y", "range": [0.0, 1.0],
                         "terms": {f"t{k}": ["trimf", [k / 6 - 0.2, k / 6, k / 6 + 0.2]] for k in range(7)}}],
            "rules": [{"if": {"a": a, "b": b}, "then": {"y": f"t{k}"}}
                      for k, (a, b) in enumerate([(a, b) for a in ("low", "mid", "high") for b in ("low", "high")])]}
    system = FuzzySystem.from_spec(spec)
    for x in np.linspace(0.0, 1.0, 11):
        system.evaluate([x, 1.0 - x], path="compiled")


__all__ = ["CompiledSystem", "evaluate_kernel", "warm_up", "OK", "NEEDS_GRID_SUMS", "NON_FINITE"]
