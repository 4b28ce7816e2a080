"""``FuzzySystem``: a Mamdani fuzzy system compiled for evaluation (thesis sections 7.3-7.4:
the fuzzy driver and the fuzzy displacement controller are two such systems).

The jobs live in their own modules, the way scikit-fuzzy keeps membership, defuzzification
and control apart (docs/fuzzy.md):

- ``model``: terms, variables, rules, the operator names and their checks;
- ``membership``: membership functions (skfuzzy primitives; crisp-point evaluation);
- ``inference``: rule firing, implication, aggregation into a polyline;
- ``defuzzify``: centroid, bisector, mom, som, lom of that polyline;
- ``kernels``: the single-input evaluation over the active terms and rules, compiled with numba
  (the 100 Hz call of the nodes, the in-process loop and the compiled loop; issues 15, 25).

Semantics: inputs are clipped to their ranges (as skfuzzy's ``clip_to_bounds``); input
memberships are evaluated exactly at the crisp point; output terms are sampled on
``resolution`` points (default 201) and, with min implication, the crossing points are
inserted as skfuzzy's ControlSystem does; where no rule fires an output takes its
``default``, else the midpoint of its range.

``evaluate(x, path=...)`` chooses the single-input path: "auto" (the kernels where they apply,
whole or in part, else the reference), "compiled" (the whole-system kernel; an error where it does
not apply), "fast" (the kernels one part at a time, ``CompiledSystem.evaluate_parts``; an error
where no part applies) or "reference" (numpy, any operators: the oracle). The kernels and the
reference agree to 1e-12 and both equal scikit-fuzzy to 1e-9 (tests/test_fuzzy_engine.py); the
whole-system kernel equals its parts and its own source run uncompiled bit for bit
(tests/test_kernels.py).
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from hhbus_common.errors import FisError

from .defuzzify import crisp_output, crisp_rows
from .inference import (RuleFiring, clipping_levels, compile_output, evaluation_order)
from .kernels import CompiledSystem
from .membership import InputMemberships, sample_mf
from .model import (AGG_METHODS, AND_METHODS, DEFAULT_RESOLUTION, DEFUZZ_METHODS,
                    IMP_METHODS, MF_PARAM_COUNTS, OR_METHODS, Rule, Term, Variable,
                    check_system, check_term, rule_from_names, variable_from_spec,
                    variable_to_spec)

__all__ = ["FuzzySystem", "Term", "Variable", "Rule", "sample_mf", "check_term",
           "rule_from_names", "DEFAULT_RESOLUTION", "MF_PARAM_COUNTS", "AND_METHODS",
           "OR_METHODS", "IMP_METHODS", "AGG_METHODS", "DEFUZZ_METHODS", "EVALUATION_PATHS"]

EVALUATION_PATHS = ("auto", "compiled", "fast", "reference")
BATCH_BYTES = 32 * 2**20
"""Working-set bound per chunk of ``evaluate_batch``."""


class FuzzySystem:
    """A compiled Mamdani fuzzy system (see the module docstring for semantics).

    Compiled parts (read-only): ``memberships`` (input fuzzification), ``firing`` (rule
    firing), ``output_terms`` (per output, the sampled terms), ``kernels`` (the packed tables
    and the numba kernels, loaded from their on-disk cache at the first evaluation, or None where no part of
    them applies), ``compiled`` (``kernels`` where they apply to the whole system, else None).
    """

    def __init__(self, name: str, inputs: Sequence[Variable], outputs: Sequence[Variable],
                 rules: Sequence[Rule], and_method="min", or_method="max", imp_method="min",
                 agg_method="max", defuzz_method="centroid", resolution=DEFAULT_RESOLUTION,
                 version="2.0", source="<programmatic>"):
        self.name = str(name)
        self.inputs = tuple(inputs)
        self.outputs = tuple(outputs)
        self.rules = tuple(rules)
        self.and_method, self.or_method = and_method, or_method
        self.imp_method, self.agg_method = imp_method, agg_method
        self.defuzz_method = defuzz_method
        self.resolution = int(resolution)
        self.version = str(version)
        self.source = source
        check_system(self)
        self._compile()

    def _compile(self):
        rules = evaluation_order(self.rules, self.agg_method)
        self._input_shape = (len(self.inputs),)
        self._lo = np.array([v.lo for v in self.inputs], float)
        self._hi = np.array([v.hi for v in self.inputs], float)
        self.memberships = InputMemberships(self.inputs, self._lo, self._hi)
        self.firing = RuleFiring(rules, len(self.inputs), self.memberships,
                                 self.and_method, self.or_method)
        self.output_terms = [compile_output(v, o, rules, self.agg_method, self.resolution)
                             for o, v in enumerate(self.outputs)]
        self.kernels = CompiledSystem.build(
            self.inputs, self.outputs, self.rules, self.output_terms,
            (self.and_method, self.imp_method, self.agg_method, self.defuzz_method), self._levels)
        self.compiled = self.kernels if self.kernels is not None and self.kernels.whole else None

    def _levels(self, values: np.ndarray) -> list[np.ndarray]:
        """Per output, the clipping levels of the reference firing at clipped inputs."""
        firing = self.firing(self.memberships(values))
        return [clipping_levels(firing, out, self.agg_method) if out.n_levels else np.zeros(0)
                for out in self.output_terms]

    # --- introspection -----------------------------------------------------
    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.inputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.outputs)

    def output_universe(self, output: int | str = 0) -> np.ndarray:
        """The sampled universe of an output (a copy)."""
        return self.output_terms[self._index(output, self.outputs)].universe.copy()

    def default_of(self, output: int | str = 0) -> float:
        """The value an output takes where no rule fires."""
        return self.output_terms[self._index(output, self.outputs)].default

    def _index(self, key, variables):
        if isinstance(key, (int, np.integer)):
            return int(key)
        for i, v in enumerate(variables):
            if v.name == key:
                return i
        raise FisError(f"system '{self.name}': no variable named '{key}'")

    def __repr__(self):
        return (f"FuzzySystem({self.name!r}, inputs={list(self.input_names)}, "
                f"outputs={list(self.output_names)}, rules={len(self.rules)})")

    # --- evaluation ----------------------------------------------------------
    def warm_up(self) -> None:
        """Load the numba kernels now (one evaluation at the middle of every input's universe, and
        the kernels' parts), not at the first evaluation: a node calls it at configure, so that its
        first answer to a realtime graph or a bench is not a ~0.2 s load. Pure: no state changes."""
        middle = [0.5 * (v.lo + v.hi) for v in self.inputs]
        if self.kernels is not None:
            self.kernels.warm_up(middle)
        self.evaluate(middle)

    def check_input(self, x: Sequence[float]) -> np.ndarray:
        """``x`` as an array; FisError unless it is one vector of finite inputs."""
        x = np.asarray(x, dtype=float)
        if x.shape != self._input_shape:
            raise FisError(f"system '{self.name}': expected {len(self.inputs)} inputs "
                           f"{list(self.input_names)}, got shape {x.shape}")
        if not np.isfinite(x).all():
            bad = [n for n, val in zip(self.input_names, x) if not np.isfinite(val)]
            raise FisError(f"system '{self.name}': non-finite value for input(s) {bad}")
        return x

    def evaluate(self, x: Sequence[float], path: str = "auto") -> np.ndarray:
        """Crisp outputs (n_outputs,) for one input vector (clipped to the ranges).

        ``path``: "auto" (the kernels where they apply, whole or in part), "compiled" (FisError
        if the whole-system kernel does not apply), "fast" (the kernels one part at a time;
        FisError if no part applies) or "reference" (the numpy path, any operators)."""
        if path == "auto" or path == "compiled":
            compiled = self.compiled
            if compiled is not None:
                answer = compiled.evaluate(x)
            elif path == "compiled":
                raise FisError(f"system '{self.name}': the compiled kernel does not apply (it "
                               "needs max aggregation, min implication, centroid, unimodal "
                               "output terms and trimf/trapmf inputs with AND rules)")
            elif self.kernels is not None:
                answer = self.kernels.evaluate_parts(x)
            else:
                answer = None
        elif path == "fast":
            if self.kernels is None:
                raise FisError(f"system '{self.name}': no part of the kernels applies (they "
                               "need max aggregation and trimf/trapmf inputs with AND rules or "
                               "min implication with centroid)")
            answer = self.kernels.evaluate_parts(x)
        elif path == "reference":
            answer = None
        else:
            raise FisError(f"system '{self.name}': unknown evaluation path '{path}' "
                           f"(known: {', '.join(EVALUATION_PATHS)})")
        if answer is not None:
            status, crisp = answer
            if not status:                         # OK
                return crisp
            self.check_input(x)                    # NON_FINITE: raises the error naming the inputs
        return self._evaluate_reference(x)

    def _clipped_firing(self, x) -> np.ndarray:
        """Rule firing (evaluation order) at the input vector x, checked and clipped."""
        x = np.asarray(x, dtype=float)
        if x.shape != self._input_shape or not np.isfinite(x).all():
            x = self.check_input(x)               # raises: wrong shape, NaN or inf somewhere
        x = np.minimum(np.maximum(x, self._lo), self._hi)
        return self.firing(self.memberships(x))

    def clipping_levels(self, x: Sequence[float]) -> list[np.ndarray]:
        """Per output, the clipping levels at input vector x: per consequent term that some
        rule concludes (max aggregation), else per rule acting on the output."""
        firing = self._clipped_firing(x)
        return [clipping_levels(firing, out, self.agg_method) for out in self.output_terms]

    def _evaluate_reference(self, x: Sequence[float]) -> np.ndarray:
        firing = self._clipped_firing(x)
        crisp = np.empty(len(self.output_terms))
        for o, out in enumerate(self.output_terms):
            if not out.n_levels:
                crisp[o] = out.default
            else:
                crisp[o] = crisp_output(out, clipping_levels(firing, out, self.agg_method),
                                        self.imp_method, self.agg_method, self.defuzz_method)
        return crisp

    def evaluate_batch(self, X: np.ndarray, chunk_rows: int | None = None) -> np.ndarray:
        """Crisp outputs (N, n_outputs) for inputs (N, n_inputs), vectorised in chunks."""
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != len(self.inputs):
            raise FisError(f"system '{self.name}': expected an (N, {len(self.inputs)}) array "
                           f"of inputs {list(self.input_names)}, got shape {X.shape}")
        if not np.isfinite(X).all():
            rows = np.nonzero(~np.isfinite(X).all(axis=1))[0][:5]
            raise FisError(f"system '{self.name}': non-finite inputs in rows {rows.tolist()}")
        crisp = np.empty((X.shape[0], len(self.output_terms)))
        if chunk_rows is None:
            width = max([out.n_levels for out in self.output_terms] + [len(self.rules), 1])
            per_row = 8 * (4 * width * self.resolution + 3 * len(self.rules) * len(self.inputs))
            chunk_rows = max(1, min(4096, BATCH_BYTES // per_row))
        for s in range(0, X.shape[0], chunk_rows):
            crisp[s:s + chunk_rows] = self._evaluate_rows(X[s:s + chunk_rows])
        return crisp

    def _evaluate_rows(self, X):
        firing = self.firing(self.memberships(np.minimum(np.maximum(X, self._lo), self._hi)))
        crisp = np.empty((X.shape[0], len(self.output_terms)))
        for o, out in enumerate(self.output_terms):
            if not out.n_levels:
                crisp[:, o] = out.default
            else:
                crisp[:, o] = crisp_rows(out, clipping_levels(firing, out, self.agg_method),
                                         self.imp_method, self.agg_method, self.defuzz_method)
        return crisp

    def evaluate_dict(self, inputs: Mapping[str, float]) -> dict[str, float]:
        """Evaluate with named inputs; returns {output name: crisp value}."""
        missing = [n for n in self.input_names if n not in inputs]
        extra = [k for k in inputs if k not in self.input_names]
        if missing or extra:
            raise FisError(f"system '{self.name}': inputs missing {missing}, unknown {extra}")
        y = self.evaluate([inputs[n] for n in self.input_names])
        return dict(zip(self.output_names, map(float, y)))

    # --- plain-dict form -------------------------------------------------------
    @classmethod
    def from_spec(cls, spec: Mapping[str, Any], source: str = "<spec>") -> "FuzzySystem":
        """Build from a plain dict (see docs/fuzzy.md): terms and rules by name."""
        inputs = [variable_from_spec(d, "input", k, source)
                  for k, d in enumerate(spec.get("inputs", []))]
        outputs = [variable_from_spec(d, "output", k, source)
                   for k, d in enumerate(spec.get("outputs", []))]
        rules = [rule_from_names(inputs, outputs, r, f"{source}: rules[{k}]")
                 for k, r in enumerate(spec.get("rules", []))]
        options = {k: spec[k] for k in ("and_method", "or_method", "imp_method", "agg_method",
                                        "defuzz_method", "resolution", "version") if k in spec}
        return cls(spec.get("name", "fis"), inputs, outputs, rules, source=source, **options)

    def to_spec(self) -> dict[str, Any]:
        """Plain-dict description (inverse of from_spec, rules as MATLAB index lists)."""
        return {"name": self.name, "and_method": self.and_method, "or_method": self.or_method,
                "imp_method": self.imp_method, "agg_method": self.agg_method,
                "defuzz_method": self.defuzz_method, "resolution": self.resolution,
                "version": self.version,
                "inputs": [variable_to_spec(v, "input") for v in self.inputs],
                "outputs": [variable_to_spec(v, "output") for v in self.outputs],
                "rules": [list(r.antecedent) + list(r.consequent)
                          + [r.weight, 1 if r.connection == "and" else 2] for r in self.rules]}
