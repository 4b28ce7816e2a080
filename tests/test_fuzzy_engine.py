"""hhbus_fuzzy.engine against scikit-fuzzy's ControlSystemSimulation (the oracle) and a
plain per-rule reference for the operators skfuzzy's control API lacks."""
import itertools
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
import skfuzzy
from skfuzzy import control as ctrl
from skfuzzy.control.controlsystem import RuleOrderGenerator
from skfuzzy.fuzzymath.fuzzy_ops import _interp_universe_fast

from hhbus_fuzzy.fis import read_fis
from hhbus_fuzzy.engine import FuzzySystem, Rule, Term, Variable, MF_PARAM_COUNTS, sample_mf
from hhbus_fuzzy import kernels as K
from hhbus_fuzzy.membership import FormulaTerms, TrapezoidTerms
from hhbus_fuzzy.model import trapezoid_corners
from hhbus_common.errors import FisError

# skfuzzy 0.5.0 calls np.maximum with three positional arguments (its own deprecation)
pytestmark = pytest.mark.filterwarnings("ignore:Passing more than 2 positional:DeprecationWarning")

# --- system generators ----------------------------------------------------------


def _terms(rng, lo, hi, n, kinds):
    """n overlapping terms covering [lo, hi] with kinds drawn from ``kinds``."""
    centers = np.linspace(lo, hi, n)
    step = (hi - lo) / (n - 1)
    out = []
    for j, c in enumerate(centers):
        kind = kinds[j % len(kinds)]
        w = step * rng.uniform(0.8, 1.6)
        if kind == "trimf":
            p = (c - w, c + rng.uniform(-0.2, 0.2) * step, c + w)
            if j == 0:
                p = (lo, lo, c + w)            # left shoulder (vertical edge)
        elif kind == "trapmf":
            h = step * rng.uniform(0.05, 0.3)
            p = (c - w, c - h, c + h, c + w)
            if j == n - 1:
                p = (c - w, c - h, hi, hi)     # right shoulder
        else:
            p = (w * rng.uniform(0.4, 0.8), c)
        p = tuple(sorted(p)) if kind in ("trimf", "trapmf") else p
        out.append(Term(f"t{j}", kind, tuple(float(v) for v in p)))
    return tuple(out)


def _system(rng, sizes, out_terms=7, kinds=("trimf", "trapmf", "gaussmf"), n_rules=None,
            connection="and", weights=False, negate=False, **kw):
    ranges = [(-1.5, 1.5), (0.0, 22.0), (-1.0, 1.0), (0.0, 5.0)]
    inputs = [Variable(f"in{i}", *ranges[i], _terms(rng, *ranges[i], n, kinds))
              for i, n in enumerate(sizes)]
    outputs = [Variable("out", -1.0, 1.0, _terms(rng, -1.0, 1.0, out_terms, kinds))]
    combos = list(itertools.product(*[range(1, n + 1) for n in sizes]))
    if n_rules is not None:
        combos = [combos[i] for i in rng.choice(len(combos), n_rules, replace=False)]
    rules = []
    for combo in combos:
        ante = list(combo)
        if negate and rng.random() < 0.2:
            ante[0] = -ante[0]
        if rng.random() < 0.1 and len(ante) > 1:
            ante[-1] = 0
        cons = (int(rng.integers(1, out_terms + 1)),)
        w = float(rng.uniform(0.3, 1.0)) if weights and rng.random() < 0.5 else 1.0
        conn = connection if connection != "mixed" else ("or" if rng.random() < 0.5 else "and")
        rules.append(Rule(tuple(ante), cons, w, conn))
    return FuzzySystem("rand", inputs, outputs, rules, **kw)


def _points(rng, system, n):
    """Random points across the universes, edges and slightly outside included."""
    lo = np.array([v.lo for v in system.inputs])
    hi = np.array([v.hi for v in system.inputs])
    P = lo + (hi - lo) * rng.uniform(-0.05, 1.05, (n, len(lo)))
    P[0], P[1] = lo, hi
    P[2] = lo - 1.0
    P[3] = hi + 1.0
    # exact MF breakpoints
    for k in range(4, min(n, 12)):
        for i, v in enumerate(system.inputs):
            t = v.terms[rng.integers(len(v.terms))]
            P[k, i] = t.params[rng.integers(len(t.params))] if t.kind != "gaussmf" else t.params[1]
    return P


def _sk_rules(system, points):
    """The system's rules in skfuzzy.control; antecedent universes contain every test
    point, so skfuzzy's interpolated fuzzification equals the MF at the point."""
    ants = []
    for i, v in enumerate(system.inputs):
        pts = np.clip(points[:, i], v.lo, v.hi)
        u = np.union1d(np.linspace(v.lo, v.hi, 101), pts)
        a = ctrl.Antecedent(u, v.name)
        for t in v.terms:
            a[t.name] = sample_mf(t, u)
        ants.append(a)
    cons = []
    for o, v in enumerate(system.outputs):
        c = ctrl.Consequent(system.output_universe(o), v.name,
                            defuzzify_method=system.defuzz_method)
        for t in v.terms:
            c[t.name] = sample_mf(t, c.universe)
        cons.append(c)
    and_f = np.fmin if system.and_method == "min" else np.multiply
    or_f = np.fmax if system.or_method == "max" else (lambda a, b: a + b - a * b)
    rules = []
    for k, r in enumerate(system.rules):
        parts = []
        for idx, a, v in zip(r.antecedent, ants, system.inputs):
            if idx:
                term = a[v.terms[abs(idx) - 1].name]
                parts.append(~term if idx < 0 else term)
        ante = parts[0]
        for p in parts[1:]:
            ante = (ante & p) if r.connection == "and" else (ante | p)
        conseq = [c[v.terms[idx - 1].name] % r.weight
                  for idx, c, v in zip(r.consequent, cons, system.outputs) if idx > 0]
        rules.append(ctrl.Rule(ante, conseq, label=f"r{k}", and_func=and_f, or_func=or_f))
    return rules


class _OracleSystem(ctrl.ControlSystem):
    """skfuzzy's ControlSystem, with two costs of the stock class removed (the arithmetic
    of a compute is untouched; ``test_oracle_shortcuts_equal_plain_skfuzzy`` checks the
    outputs equal the stock class's exactly):

    - ``rules`` returns one persistent ``RuleOrderGenerator``. skfuzzy caches the rule
      order inside the generator (keyed on the graph object), but the stock property
      makes a new generator on every access, so every ``compute`` re-derives the order
      through networkx graph compositions (~0.1 s per compute for 100 rules);
    - built from the rules by composing their graphs at once. The stock constructor
      composes them one by one and, before each, checks label uniqueness by iterating
      ``self.rules``: O(n^2) graph compositions, seconds for 100 rules (labels are
      unique by construction here; the visualisation graph ``graph_n`` is left out).
    """

    def __init__(self, rules):
        super().__init__()
        self.graph = nx.compose_all([self.graph] + [r.graph for r in rules])
        self.persistent_rule_order = RuleOrderGenerator(self)

    @property
    def rules(self):
        return self.persistent_rule_order


def _sk_system(system, points):
    """The oracle simulation of ``system`` (see ``_OracleSystem``)."""
    return ctrl.ControlSystemSimulation(_OracleSystem(_sk_rules(system, points)))


def _sk_sim(system, points):
    """A simulation built with skfuzzy's stock ControlSystem."""
    return ctrl.ControlSystemSimulation(ctrl.ControlSystem(_sk_rules(system, points)))


def _oracle(system, sim, x):
    used = {i for r in system.rules for i, index in enumerate(r.antecedent) if index}
    for i, (v, val) in enumerate(zip(system.inputs, x)):
        if i in used:                   # skfuzzy knows only the inputs some rule reads
            sim.input[v.name] = float(val)
    sim.compute()
    return np.array([sim.output.get(v.name, np.nan) for v in system.outputs])


def _check_against_skfuzzy(system, rng, n=60, sim=None, pts=None):
    """Our outputs (fast single-input path, general path, batch) equal skfuzzy's to 1e-9;
    where skfuzzy has no output (nothing fired) ours is the default. Returns that count."""
    if pts is None:
        pts = _points(rng, system, n)
    if sim is None:
        sim = _sk_system(system, pts)
    batch = system.evaluate_batch(pts)
    fired_default = 0
    for x, b in zip(pts, batch):
        ref = _oracle(system, sim, x)
        ours, general = system.evaluate(x), system.evaluate(x, path="reference")
        for o in range(len(ref)):
            if np.isnan(ref[o]):          # skfuzzy could not defuzzify: nothing fired
                fired_default += 1
                assert ours[o] == general[o] == b[o] == system.default_of(o)
            else:
                assert abs(ours[o] - ref[o]) <= 1e-9, (x, ours, ref)
                assert abs(general[o] - ref[o]) <= 1e-9, (x, general, ref)
                assert abs(b[o] - ref[o]) <= 1e-9, (x, b, ref)
    return fired_default


# --- the oracle tests -----------------------------------------------------------------

def test_two_inputs_100_rules_matches_skfuzzy():
    rng = np.random.default_rng(1)
    system = _system(rng, (10, 10))
    assert len(system.rules) == 100
    _check_against_skfuzzy(system, rng, n=24)


def test_three_inputs_100_rules_matches_skfuzzy():
    rng = np.random.default_rng(3)
    system = _system(rng, (5, 5, 4), out_terms=9)
    assert len(system.rules) == 100
    _check_against_skfuzzy(system, rng, n=24)


@pytest.mark.parametrize("method", ["mom", "som", "lom"])
def test_max_defuzzifiers_match_skfuzzy(method):
    rng = np.random.default_rng(11)
    system = _system(rng, (5, 4), out_terms=5, defuzz_method=method)
    _check_against_skfuzzy(system, rng, n=40)


def test_weights_not_or_prod_probor_match_skfuzzy():
    rng = np.random.default_rng(5)
    for kw in (dict(connection="mixed", weights=True, negate=True),
               dict(connection="or", and_method="prod", or_method="probor", weights=True),
               dict(connection="mixed", and_method="prod", or_method="max", negate=True)):
        system = _system(rng, (4, 5, 3), n_rules=30, **kw)
        _check_against_skfuzzy(system, rng, n=16)


def test_all_mf_kinds_match_skfuzzy():
    rng = np.random.default_rng(6)
    terms = (Term("a", "gauss2mf", (0.2, -0.8, 0.3, -0.5)), Term("b", "gbellmf", (0.3, 2.5, -0.2)),
             Term("c", "sigmf", (8.0, 0.1)), Term("d", "dsigmf", (9.0, -0.2, 7.0, 0.6)),
             Term("e", "psigmf", (9.0, -0.6, -7.0, 0.3)), Term("f", "pimf", (-0.2, 0.1, 0.3, 0.9)),
             Term("g", "smf", (0.4, 1.2)), Term("h", "zmf", (-1.4, -0.6)),
             Term("i", "trimf", (-1.5, -1.5, 0.0)), Term("j", "trapmf", (0.5, 1.0, 1.5, 1.5)))
    x1 = Variable("x1", -1.5, 1.5, terms)
    x2 = Variable("x2", -1.5, 1.5, terms[::-1])
    out = Variable("y", 0.0, 10.0, (Term("lo", "trimf", (0, 0, 5)), Term("mid", "gaussmf", (1.5, 5)),
                                    Term("hi", "gbellmf", (2, 3, 10))))
    rules = [Rule((i + 1, j + 1), (int(rng.integers(1, 4)),)) for i in range(10) for j in range(10)
             if rng.random() < 0.5]
    system = FuzzySystem("kinds", [x1, x2], [out], rules)
    _check_against_skfuzzy(system, rng, n=30)


def test_no_rule_fires_returns_default_where_skfuzzy_cannot():
    ins = [Variable("a", 0.0, 10.0, (Term("low", "trimf", (0, 0, 3)), Term("high", "trimf", (7, 10, 10))))]
    outs = [Variable("y", -1.0, 1.0, (Term("neg", "trimf", (-1, -1, 0)), Term("pos", "trimf", (0, 1, 1))))]
    rules = [Rule((1,), (1,)), Rule((2,), (2,))]
    system = FuzzySystem("gap", ins, outs, rules)
    sim = _sk_sim(system, np.array([[5.0]]))
    sim.input["a"] = 5.0
    sim.compute()
    with pytest.raises(KeyError):      # skfuzzy leaves no output: nothing fired
        sim.output["y"]
    assert system.evaluate([5.0])[0] == 0.0                       # midpoint of [-1, 1]
    with_default = FuzzySystem("gap", ins, [Variable("y", -1.0, 1.0, outs[0].terms, default=-0.25)], rules)
    assert with_default.evaluate([5.0])[0] == -0.25
    assert with_default.evaluate_batch(np.array([[5.0], [1.0]]))[0, 0] == -0.25
    assert with_default.evaluate([1.0])[0] < -0.3                 # something fired
    rng = np.random.default_rng(0)
    assert _check_against_skfuzzy(system, rng, n=30) > 0


def test_oracle_shortcuts_equal_plain_skfuzzy():
    # _OracleSystem (persistent rule order, graphs composed at once) against skfuzzy's
    # stock ControlSystem: the same outputs, bit for bit, where something fires or not
    rng = np.random.default_rng(4)
    for kw in (dict(connection="mixed", weights=True, negate=True),
               dict(connection="or", and_method="prod", or_method="probor", weights=True),
               dict(defuzz_method="mom")):
        system = _system(rng, (4, 3), n_rules=10, out_terms=5, **kw)
        pts = _points(rng, system, 14)
        pts[-1] = [v.lo - 1.0 for v in system.inputs]
        stock, ours = _sk_sim(system, pts), _sk_system(system, pts)
        for x in pts:
            np.testing.assert_array_equal(_oracle(system, ours, x), _oracle(system, stock, x))
    ins = [Variable("a", 0.0, 10.0, (Term("low", "trimf", (0, 0, 3)), Term("high", "trimf", (7, 10, 10))))]
    outs = [Variable("y", -1.0, 1.0, (Term("neg", "trimf", (-1, -1, 0)), Term("pos", "trimf", (0, 1, 1))))]
    gap = FuzzySystem("gap", ins, outs, [Rule((1,), (1,)), Rule((2,), (2,))])
    pts = np.array([[5.0], [1.0], [8.5]])
    stock, ours = _sk_sim(gap, pts), _sk_system(gap, pts)
    got = [_oracle(gap, ours, x) for x in pts]
    assert np.isnan(got[0][0]) and not np.isnan(got[1][0])     # nothing fires at 5
    for x, g in zip(pts, got):
        np.testing.assert_array_equal(g, _oracle(gap, stock, x))


ROOT = Path(__file__).resolve().parents[1]
MAP_FIS = {path.stem: path for path in sorted((ROOT / "maps").glob("*.fis"))}


@pytest.fixture(scope="module")
def map_systems():
    """The .fis files of maps/ (read once per module)."""
    return {name: read_fis(path) for name, path in MAP_FIS.items() if path.exists()}


@pytest.mark.parametrize("name", sorted(MAP_FIS))
def test_map_fis_files_match_skfuzzy(map_systems, name):
    system = map_systems[name]
    rng = np.random.default_rng(21)
    _check_against_skfuzzy(system, rng, n=60)


# --- the kernels (whole and in parts) equal the general path ----------------------------

def _fast_cases():
    """Systems covering every branch of the kernels, whole and in parts (name, system)."""
    rng = np.random.default_rng(30)
    trap = ("trimf", "trapmf")
    cases = [
        ("gauss inputs, 100 rules (numpy firing, inclusion-exclusion, numpy grid)",
         _system(rng, (10, 10))),
        ("trap inputs, 3 inputs (sparse firing)", _system(rng, (5, 5, 4), out_terms=9, kinds=trap)),
        ("trap inputs, prod AND, 301 points", _system(rng, (6, 5), kinds=trap, and_method="prod",
                                                     resolution=301)),
        ("weights (sparse)", _system(rng, (5, 4, 3), n_rules=40, kinds=trap, weights=True)),
        ("OR, NOT, weights (numpy firing)", _system(rng, (4, 5, 3), n_rules=40, kinds=trap,
                                                    connection="mixed", negate=True, weights=True)),
        ("gauss outputs only", _system(rng, (5, 5), kinds=("gaussmf",))),
        ("prod implication (general defuzzification)", _system(rng, (5, 4), kinds=trap,
                                                               imp_method="prod")),
        ("bisector (general defuzzification)", _system(rng, (5, 4), kinds=trap,
                                                       defuzz_method="bisector")),
    ]
    s = _system(rng, (4, 4), n_rules=12, kinds=trap)
    rules = [Rule(r.antecedent, (-r.consequent[0],) if k % 3 == 0 else r.consequent, r.weight)
             for k, r in enumerate(s.rules)]
    cases.append(("NOT consequents (non-unimodal rows: general defuzzification)",
                  FuzzySystem("negc", s.inputs, s.outputs, rules)))
    # vertical edges inside the range, a point MF, shoulders inside and beyond the range,
    # a plateau output and an output term narrower than the grid step (sampled all zero)
    edge_terms = (Term("sl", "trapmf", (-2.0, -2.0, -1.2, -0.6)), Term("vr", "trapmf", (-1.0, -0.7, -0.4, -0.4)),
                  Term("vl", "trapmf", (-0.4, -0.4, 0.0, 0.3)), Term("pt", "trimf", (0.2, 0.2, 0.2)),
                  Term("tri", "trimf", (0.0, 0.5, 1.0)), Term("sr", "trapmf", (0.6, 1.1, 1.5, 1.5)))
    x1 = Variable("x1", -1.5, 1.5, edge_terms)
    x2 = Variable("x2", 0.0, 1.0, (Term("lo", "trimf", (0.0, 0.0, 0.6)), Term("hi", "trapmf", (0.3, 0.8, 1.0, 1.0))))
    y = Variable("y", -1.0, 1.0, (Term("left", "trimf", (-1.0, -1.0, -0.2)), Term("flat", "trapmf", (-0.6, -0.3, 0.1, 0.4)),
                                  Term("tiny", "trimf", (0.501, 0.502, 0.503)), Term("right", "trapmf", (0.0, 0.7, 1.0, 1.0))))
    rules = [Rule((i + 1, j + 1), (int(rng.integers(1, 5)),)) for i in range(6) for j in range(2)]
    rules += [Rule((4, 0), (3,)), Rule((0, 2), (2,), 0.7)]
    cases.append(("vertical edges, point MF, shoulders, tiny output term",
                  FuzzySystem("edges", [x1, x2], [y], rules)))
    return cases


FAST_CASES = _fast_cases()


def _fast_points(rng, system, n):
    """_points plus every input breakpoint crossed with random values of the others."""
    P = _points(rng, system, n)
    extra = []
    for i, v in enumerate(system.inputs):
        for t in v.terms:
            for p in t.params:
                row = P[rng.integers(len(P))].copy()
                row[i] = p
                extra.append(row)
    return np.vstack([P] + extra) if extra else P


@pytest.mark.parametrize("name", sorted(MAP_FIS))
def test_kernels_equal_general_path_on_map_fis_files(map_systems, name):
    # every .fis in maps/: the kernels apply whole (sparse firing, centroid kernel) and
    # equal the reference path, their parts equal the whole, and the batch equals both, on
    # 3,000 seeded random inputs and every breakpoint (tests/fuzzy_golden.py keeps these
    # outputs bit for bit)
    system = map_systems[name]
    assert system.compiled is system.kernels and system.kernels.whole
    X = _fast_points(np.random.default_rng(31), system, 3000)
    single = np.array([system.evaluate(x, path="fast") for x in X])
    reference = np.array([system.evaluate(x, path="reference") for x in X])
    np.testing.assert_allclose(single, reference, atol=1e-12, rtol=0)
    np.testing.assert_array_equal(np.array([system.evaluate(x) for x in X]), single)
    np.testing.assert_array_equal(np.array([system.evaluate(x, path="compiled") for x in X]), single)
    np.testing.assert_allclose(system.evaluate_batch(X), reference, atol=1e-10, rtol=0)


@pytest.mark.parametrize("case", range(len(FAST_CASES)), ids=[c[0] for c in FAST_CASES])
def test_kernels_equal_general_path(case):
    name, system = FAST_CASES[case]
    rng = np.random.default_rng(32 + case)
    n_default = 0
    for x in _fast_points(rng, system, 600):
        fast, general = system.evaluate(x, path="fast"), system.evaluate(x, path="reference")
        np.testing.assert_allclose(fast, general, atol=1e-12, rtol=0, err_msg=f"{name} at {x}")
        n_default += int(fast[0] == system.default_of(0))
    assert n_default < 600


def _overlap_masks(system):
    """The sets (bit masks of level rows) of output 0 whose min the centroid kernel
    precomputed; None when it sums the grid aggregate instead."""
    I = system.kernels.ints
    block = I[K.OUTPUT_BLOCKS]
    if not I[block + K.O_HAS_OVERLAPS]:
        return None
    index = I[block + K.O_OVERLAP_INDEX]
    return [m for m in range(2 ** I[block + K.O_N_LEVELS]) if I[index + m] >= 0]


def test_kernel_branches_are_exercised():
    by_name = dict(FAST_CASES)
    gauss = by_name["gauss inputs, 100 rules (numpy firing, inclusion-exclusion, numpy grid)"]
    assert not gauss.kernels.sparse and gauss.kernels.centroids[0] and gauss.compiled is None
    assert by_name["trap inputs, 3 inputs (sparse firing)"].kernels.sparse
    assert not by_name["OR, NOT, weights (numpy firing)"].kernels.sparse
    for name in ("prod implication (general defuzzification)", "bisector (general defuzzification)",
                 "NOT consequents (non-unimodal rows: general defuzzification)"):
        assert not by_name[name].kernels.centroids[0] and by_name[name].compiled is None, name
    edges = by_name["vertical edges, point MF, shoulders, tiny output term"].kernels
    I = edges.ints
    block = I[K.OUTPUT_BLOCKS]
    row_clip = I[block + K.O_ROW_CLIP]
    assert edges.whole and min(I[row_clip:row_clip + I[block + K.O_N_LEVELS]]) == -1   # the tiny term
    # one active row, 2..4 (inclusion-exclusion, with a set of >= 3 overlapping rows) and
    # more than four (numpy grid window) all occur on the test points
    rng = np.random.default_rng(33)
    counts, triple = set(), False
    for _, system in FAST_CASES:
        if system.kernels is None or not system.kernels.centroids[0]:
            continue
        seen = {int((system.clipping_levels(x)[0] > 0).sum()) for x in _points(rng, system, 200)}
        counts |= seen
        masks = _overlap_masks(system)
        triple |= bool(masks) and max(seen) >= 3 and any(bin(m).count("1") >= 3 for m in masks)
    assert {1, 2, 3, 4} <= counts and max(counts) > 4 and triple


def test_no_kernel_and_unknown_path():
    rng = np.random.default_rng(35)
    system = _system(rng, (3, 3), agg_method="sum")
    assert system.kernels is None and system.compiled is None
    x = [0.1, 5.0]
    assert system.evaluate(x)[0] == system.evaluate(x, path="reference")[0]
    with pytest.raises(FisError, match="no part of the kernels applies"):
        system.evaluate(x, path="fast")
    with pytest.raises(FisError, match="unknown evaluation path 'quick'"):
        FAST_CASES[1][1].evaluate([0.0, 1.0, 0.0], path="quick")


def test_kernel_memberships_equal_trapezoid_terms():
    # the cell-wise memberships of the kernel are bit-identical to TrapezoidTerms (= skfuzzy)
    rng = np.random.default_rng(34)
    for _, system in FAST_CASES:
        if system.kernels is None or not system.kernels.sparse:
            continue
        I, F = system.kernels.ints, system.kernels.floats
        term_start = I[I[K.TERM_START]:I[K.TERM_START] + len(system.inputs) + 1]
        middle = np.array([0.5 * (v.lo + v.hi) for v in system.inputs])
        for i, v in enumerate(system.inputs):
            corners = [trapezoid_corners(t) for t in v.terms]
            terms = TrapezoidTerms([0] * len(corners), corners, [v.lo], [v.hi])
            bps = [p for q in corners for p in q]
            x = np.clip(np.concatenate([bps, np.nextafter(bps, np.inf), np.nextafter(bps, -np.inf),
                                        rng.uniform(v.lo, v.hi, 300), [v.lo, v.hi]]), v.lo, v.hi)
            for xk, ref in zip(x, terms(x[:, None])):
                values = middle.copy()
                values[i] = xk
                got = K.input_memberships(values, I, F)[term_start[i]:term_start[i + 1]]
                np.testing.assert_array_equal(got, ref, err_msg=f"{v.name} at {xk!r}")


def test_single_input_forms_and_shapes():
    system = FAST_CASES[1][1]
    x = [0.3, 7.0, -0.2]
    y = system.evaluate(x)
    assert isinstance(y, np.ndarray) and y.shape == (1,)
    for form in (tuple(x), np.array(x), [np.float64(v) for v in x]):
        np.testing.assert_array_equal(system.evaluate(form), y)
    with pytest.raises(FisError, match="expected 3 inputs"):
        system.evaluate(np.array(x)[:, None])
    with pytest.raises(FisError, match="expected 3 inputs"):
        system.evaluate(x[:2])
    with pytest.raises(FisError, match="non-finite"):
        system.evaluate([0.3, np.inf, 0.0])
    assert system.evaluate([1e308, 1e308, 1e308])[0] == system.evaluate([v.hi for v in system.inputs])[0]


# --- crisp-point memberships equal skfuzzy's primitives ---------------------------

def test_vectorised_memberships_equal_skfuzzy_primitives():
    rng = np.random.default_rng(7)
    cases = {
        "trimf": [(-1, 0, 1), (-1, -1, 0.5), (0, 1, 1), (0.2, 0.2, 0.2), (-0.5, 0.3, 0.3),
                  (-1.5, -1.5, 0.0), (0.5, 1.5, 1.5), (-2.0, -2.0, 0.0)],
        "trapmf": [(-1, -0.5, 0.5, 1), (-1, -1, 0, 1), (0, 0.5, 1, 1), (0.1, 0.1, 0.1, 0.1),
                   (-0.3, 0.0, 0.0, 0.4), (-1.5, -1.5, -1.0, 0.0), (0.2, 1.0, 1.5, 1.5),
                   (0.2, 1.0, 2.5, 2.5)],
        "gaussmf": [(0.3, 0.1), (1.0, -1.0)],
        "gauss2mf": [(0.2, -0.3, 0.4, 0.2), (0.3, 0.1, 0.3, 0.1)],
        "gbellmf": [(0.4, 2, 0.0), (0.2, 1.3, -0.5)],
        "sigmf": [(5, 0.2), (-3, -0.4)],
        "dsigmf": [(5, -0.5, 5, 0.5)],
        "psigmf": [(5, -0.5, -5, 0.5)],
        "pimf": [(-1, -0.5, 0.2, 0.9)],
        "smf": [(-0.4, 0.6)],
        "zmf": [(-0.4, 0.6)],
    }
    assert set(cases) == set(MF_PARAM_COUNTS)
    for kind, plist in cases.items():
        bps = np.array([v for p in plist for v in p] + [(p[0] + p[1]) / 2 for p in plist])
        x = np.concatenate([rng.uniform(-1.5, 1.5, 400), bps, np.linspace(-1.5, 1.5, 61)])
        x = np.clip(x, -1.5, 1.5)           # the engine clips inputs before fuzzifying
        terms = [Term(f"{kind}{k}", kind, tuple(float(v) for v in p)) for k, p in enumerate(plist)]
        if kind in ("trimf", "trapmf"):
            group = TrapezoidTerms([0] * len(terms), [trapezoid_corners(t) for t in terms],
                                   [-1.5], [1.5])
        else:
            group = FormulaTerms(kind, [0] * len(terms), [t.params for t in terms])
        ours = group(x[:, None])                       # (n_points, n_terms)
        for k, t in enumerate(terms):
            ref = sample_mf(t, x)
            if kind in ("trimf", "trapmf"):
                np.testing.assert_array_equal(ours[:, k], ref, err_msg=str(t))
            else:
                np.testing.assert_allclose(ours[:, k], ref, rtol=1e-15, atol=1e-16, err_msg=str(t))


# --- a plain reference for MATLAB operators skfuzzy.control lacks -------------------

def _reference(system, x):
    """Per-rule loop: MATLAB Mamdani, with skfuzzy's crossing-point universe refinement."""
    x = np.clip(np.asarray(x, float), [v.lo for v in system.inputs], [v.hi for v in system.inputs])
    mu = [[sample_mf(t, np.array([xi]))[0] for t in v.terms] for xi, v in zip(x, system.inputs)]
    out = []
    for o, v in enumerate(system.outputs):
        u = system.output_universe(o)
        mfs = [sample_mf(t, u) for t in v.terms]
        implied = []                                    # (level, sampled MF) per rule
        for r in system.rules:
            vals = [mu[i][abs(k) - 1] if k > 0 else 1 - mu[i][abs(k) - 1]
                    for i, k in enumerate(r.antecedent) if k]
            fire = vals[0]
            for b in vals[1:]:
                if r.connection == "and":
                    fire = min(fire, b) if system.and_method == "min" else fire * b
                else:
                    fire = max(fire, b) if system.or_method == "max" else fire + b - fire * b
            k = r.consequent[o]
            if k:
                mf = mfs[k - 1] if k > 0 else 1 - mfs[-k - 1]
                implied.append((fire * r.weight, mf))
        if system.agg_method == "max" and system.imp_method == "min":
            best = {}
            for lev, mf in implied:
                key = mf.tobytes()
                best[key] = (max(lev, best.get(key, (0, mf))[0]), mf)
            implied = list(best.values())
        xs = [u]
        if system.imp_method == "min":
            xs += [_interp_universe_fast(u, mf, lev) for lev, mf in implied if lev > 0]
        U = np.union1d(u, np.concatenate(xs))
        agg = np.zeros_like(U)
        for lev, mf in implied:
            m = np.interp(U, u, mf)
            g = np.minimum(lev, m) if system.imp_method == "min" else lev * m
            agg = {"max": np.maximum, "sum": np.add,
                   "probor": lambda a, b: a + b - a * b}[system.agg_method](agg, g)
        if not agg.any():
            out.append(system.default_of(o))
        elif system.defuzz_method == "bisector":
            area = np.concatenate([[0], np.cumsum(np.diff(U) * (agg[1:] + agg[:-1]) / 2)])
            # the point where the cumulative area reaches half (piecewise quadratic, solved finely)
            fine = np.linspace(U[0], U[-1], 200001)
            A = np.interp(fine, U, area)
            out.append(fine[np.searchsorted(A, area[-1] / 2)])
        else:
            out.append(skfuzzy.defuzz(U, agg, system.defuzz_method))
    return np.array(out)


@pytest.mark.parametrize("kw", [dict(imp_method="prod"), dict(agg_method="sum"),
                                dict(agg_method="probor"),
                                dict(imp_method="prod", agg_method="sum", connection="mixed",
                                     negate=True, weights=True),
                                dict(defuzz_method="bisector"),
                                dict(defuzz_method="mom", imp_method="prod")])
def test_other_operators_match_reference(kw):
    rng = np.random.default_rng(8)
    system = _system(rng, (4, 5, 3), n_rules=45, **kw)
    tol = 2e-4 if system.defuzz_method == "bisector" else 1e-9
    for x in _points(rng, system, 40):
        np.testing.assert_allclose(system.evaluate(x), _reference(system, x), atol=tol, rtol=0)


def test_negative_consequent_matches_reference():
    rng = np.random.default_rng(9)
    system = _system(rng, (4, 4), n_rules=12)
    rules = [Rule(r.antecedent, (-r.consequent[0],) if k % 3 == 0 else r.consequent, r.weight)
             for k, r in enumerate(system.rules)]
    system = FuzzySystem("negc", system.inputs, system.outputs, rules)
    for x in _points(rng, system, 30):
        np.testing.assert_allclose(system.evaluate(x), _reference(system, x), atol=1e-9, rtol=0)


def test_bisector_matches_skfuzzy_on_contiguous_output():
    # skfuzzy's bisector is exact when the aggregated MF has no interior zero gap
    rng = np.random.default_rng(10)
    system = _system(rng, (4, 4), out_terms=5, kinds=("gaussmf",), defuzz_method="bisector")
    _check_against_skfuzzy(system, rng, n=30)


# --- batch == single ------------------------------------------------------------------

@pytest.mark.parametrize("kw", [dict(), dict(defuzz_method="bisector"), dict(defuzz_method="mom"),
                                dict(defuzz_method="som"), dict(defuzz_method="lom"),
                                dict(imp_method="prod", agg_method="probor"),
                                dict(agg_method="sum", connection="mixed", negate=True, weights=True)])
def test_batch_equals_single(kw):
    rng = np.random.default_rng(12)
    system = _system(rng, (5, 5, 4), **kw)
    X = _points(rng, system, 300)
    single = np.array([system.evaluate(x) for x in X])
    for chunk in (None, 7, 1):
        np.testing.assert_allclose(system.evaluate_batch(X, chunk_rows=chunk), single,
                                   atol=1e-10, rtol=0)


def test_batch_default_and_empty():
    rng = np.random.default_rng(13)
    system = _system(rng, (3, 3), n_rules=2, kinds=("trimf", "trapmf"))
    X = _points(rng, system, 200)
    single = np.array([system.evaluate(x) for x in X])
    np.testing.assert_allclose(system.evaluate_batch(X), single, atol=1e-10, rtol=0)
    assert (single == system.default_of(0)).any()
    assert system.evaluate_batch(np.zeros((0, 2))).shape == (0, 1)


# --- API and input errors ---------------------------------------------------------------

def test_named_inputs_and_spec_builder():
    spec = {
        "name": "tip", "resolution": 101,
        "inputs": [{"name": "service", "range": [0, 10],
                    "terms": {"poor": ["trimf", [0, 0, 5]], "good": ["trimf", [0, 5, 10]],
                              "great": ["trimf", [5, 10, 10]]}},
                   {"name": "food", "range": [0, 10],
                    "terms": [["bad", "trapmf", [0, 0, 2, 6]], ["tasty", "trapmf", [4, 8, 10, 10]]]}],
        "outputs": [{"name": "tip", "range": [0, 30], "default": 5.0,
                     "terms": {"low": ["trimf", [0, 0, 15]], "high": ["trimf", [15, 30, 30]]}}],
        "rules": [{"if": {"service": "poor", "food": "bad"}, "then": {"tip": "low"}, "connection": "or"},
                  {"if": {"service": "not poor"}, "then": {"tip": "high"}, "weight": 0.5},
                  [0, 2, 2, 1.0, 1]],
    }
    s = FuzzySystem.from_spec(spec)
    assert s.input_names == ("service", "food") and s.output_names == ("tip",)
    assert s.rules[1] == Rule((-1, 0), (2,), 0.5, "and")
    assert s.rules[0].connection == "or"
    y = s.evaluate_dict({"service": 9.0, "food": 9.0})
    assert y["tip"] == pytest.approx(s.evaluate([9.0, 9.0])[0], abs=0)
    assert y["tip"] > 15
    assert len(s.output_universe("tip")) == 101
    again = FuzzySystem.from_spec(s.to_spec())
    assert again.evaluate([3.0, 4.0])[0] == s.evaluate([3.0, 4.0])[0]
    with pytest.raises(FisError, match="has no term 'meh'"):
        FuzzySystem.from_spec({**spec, "rules": [{"if": {"service": "meh"}, "then": {"tip": "low"}}]})
    with pytest.raises(FisError, match="unknown variable 'price'"):
        FuzzySystem.from_spec({**spec, "rules": [{"if": {"price": "poor"}, "then": {"tip": "low"}}]})
    with pytest.raises(FisError, match="missing"):
        s.evaluate_dict({"service": 1.0})


def test_inputs_are_clipped_and_bad_inputs_rejected():
    rng = np.random.default_rng(14)
    s = _system(rng, (4, 4))
    assert s.evaluate([-100.0, 1e6])[0] == s.evaluate([-1.5, 22.0])[0]
    with pytest.raises(FisError, match="non-finite"):
        s.evaluate([np.nan, 1.0])
    with pytest.raises(FisError, match="expected 2 inputs"):
        s.evaluate([1.0])
    with pytest.raises(FisError, match="non-finite"):
        s.evaluate_batch(np.array([[0.0, 1.0], [np.inf, 0.0]]))
    with pytest.raises(FisError, match=r"\(N, 2\)"):
        s.evaluate_batch(np.zeros((3, 3)))


@pytest.mark.parametrize("change, match", [
    (dict(and_method="avg"), "unknown AndMethod 'avg'"),
    (dict(defuzz_method="wtaver"), "unknown DefuzzMethod"),
    (dict(rules=[Rule((5, 1), (1,))]), "out of range for input 'in0'"),
    (dict(rules=[Rule((1, 1), (9,))]), "out of range for output 'out'"),
    (dict(rules=[Rule((0, 0), (1,))]), "no antecedent"),
    (dict(rules=[Rule((1,), (1,))]), "needs 2 antecedent"),
    (dict(rules=[Rule((1, 1), (1,), 1.5)]), "weight"),
])
def test_invalid_systems_raise_fis_error(change, match):
    rng = np.random.default_rng(15)
    s = _system(rng, (4, 4), n_rules=3)
    kw = dict(name="bad", inputs=s.inputs, outputs=s.outputs, rules=s.rules)
    kw.update(change)
    with pytest.raises(FisError, match=match):
        FuzzySystem(**kw)


@pytest.mark.parametrize("term, match", [
    (Term("x", "trimf", (0, 2, 1)), "non-decreasing"),
    (Term("x", "trimf", (0, 1)), "needs 3 parameters"),
    (Term("x", "gaussmf", (0.0, 1)), "sigma"),
    (Term("x", "foomf", (0, 1)), "unknown membership function type 'foomf'"),
])
def test_invalid_terms_raise_fis_error(term, match):
    v = Variable("a", 0.0, 10.0, (term,))
    out = Variable("y", 0.0, 1.0, (Term("t", "trimf", (0, 0.5, 1)),))
    with pytest.raises(FisError, match=match):
        FuzzySystem("bad", [v], [out], [Rule((1,), (1,))])


def test_sampled_trapezoids_equal_skfuzzys_bit_for_bit():
    """sample_mf's trimf and trapmf (TrapezoidTerms over the universe, no scikit-fuzzy import) equal
    skfuzzy.membership's samples bit for bit: 5,000 random terms, vertical edges, shoulders at and
    beyond the range, corners on a sample and feet outside the universe."""
    rng = np.random.default_rng(3)
    for _ in range(5000):
        lo, hi = sorted(rng.uniform(-5.0, 5.0, 2))
        if hi - lo < 1e-3:
            continue
        kind = "trimf" if rng.random() < 0.5 else "trapmf"
        n = 3 if kind == "trimf" else 4
        points = np.sort(rng.uniform(lo - 2.0, hi + 2.0, n))
        universe = np.linspace(lo, hi, int(rng.integers(2, 400)))
        if rng.random() < 0.3:
            points[1] = points[0]            # a vertical left edge
        if rng.random() < 0.3:
            points[-1] = points[-2]          # a vertical right edge
        if rng.random() < 0.2:
            points[0] = lo                   # a shoulder at the range's end
        if rng.random() < 0.3:
            points[int(rng.integers(0, n))] = universe[int(rng.integers(0, universe.size))]   # on a sample
        points = np.sort(points)
        term = Term("t", kind, tuple(float(p) for p in points))
        reference = getattr(skfuzzy.membership, kind)(universe, list(points))
        assert np.array_equal(sample_mf(term, universe), reference), (kind, points, lo, hi, universe.size)


def test_kernels_load_at_the_first_evaluation_or_at_warm_up():
    """A built system loads no kernel (a study on the compiled loop never evaluates one in Python:
    the process pool's warm-up 0.89 -> 0.48 s); `warm_up()` loads them, as the driver and controller
    nodes do at configure, so that their first answer is not a load. In a fresh process."""
    import subprocess
    import sys
    code = (
        "from hhbus_fuzzy import kernels as K\n"
        "from hhbus_plant.params import load_parameters\n"
        "from hhbus_driver.driver import make_driver\n"
        "from hhbus_hst_ctrl.strategies import make_strategy\n"
        "params = load_parameters()\n"
        "driver, strategy = make_driver(params, 0.01), make_strategy('fuzzy', params, 0.01)\n"
        "assert not K.evaluate_kernel.signatures, 'loaded at build'\n"
        "driver.warm_up()\n"
        "assert K.evaluate_kernel.signatures, 'not loaded by warm_up'\n"
        "before = (strategy.motor_fraction, strategy.pump_fraction)\n"
        "strategy.warm_up()\n"
        "assert (strategy.motor_fraction, strategy.pump_fraction) == before\n"
        "print('ok')\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]
