"""MATLAB .fis text files (Mamdani) <-> FuzzySystem.

Read: [System], [InputN], [OutputN], [Rules] sections as written by MATLAB's Fuzzy Logic
Designer / writefis. Unknown keys are ignored; every error names the file and line.
hhbus extensions (written only when they differ from the defaults): ``Resolution`` in
[System] (output universe points, default 201) and ``Default`` in [OutputN] (value where
no rule fires, default the range midpoint).
"""
from __future__ import annotations

import copy
import re
from pathlib import Path

from hhbus_common.errors import FisError
from hhbus_common.files import atomic_write

from .engine import FuzzySystem
from .model import (AGG_METHODS, AND_METHODS, DEFAULT_RESOLUTION, DEFUZZ_METHODS,
                    IMP_METHODS, OR_METHODS, Rule, Term, Variable, check_term)

_SECTION = re.compile(r"^\[(System|Input(\d+)|Output(\d+)|Rules)\]$")
_MF = re.compile(r"^'([^']*)'\s*:\s*'([^']*)'\s*,\s*\[([^\]]*)\]$")
_RULE = re.compile(r"^([-\d\s.,]+?)\s*\(\s*([^)]*)\)\s*:\s*(\S+)$")
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def _err(path, line, what):
    return FisError(f"{path}:{line}: {what}")


def _string(path, line, key, value):
    if len(value) < 2 or value[0] != "'" or value[-1] != "'":
        raise _err(path, line, f"{key} must be a quoted string like '...', got {value}")
    return value[1:-1]


def _number(path, line, key, value):
    if not re.fullmatch(_NUM, value.strip()):
        raise _err(path, line, f"{key} must be a number, got '{value}'")
    return float(value)


def _vector(path, line, key, text):
    parts = text.replace(",", " ").split()
    for p in parts:
        if not re.fullmatch(_NUM, p):
            raise _err(path, line, f"{key}: '{p}' is not a number")
    return tuple(float(p) for p in parts)


_CACHE: dict = {}


def read_fis_cached(path) -> FuzzySystem:
    """`read_fis(path)` (its tables built) kept per process while the file's size and modification
    time are unchanged; each call returns its own shallow copy (the tables
    shared, the attributes its own). A study builds a driver and a strategy at every run: the parse
    and the tables once instead (~0.1 s a file). The numba kernels load at the first evaluation
    (~0.2 s a system), or at `FuzzySystem.warm_up()`, which the driver and controller nodes call at
    configure; a study on the compiled loop never evaluates here and never loads them."""
    path = Path(path)
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    except OSError:
        key = None
    system = _CACHE.get(key) if key is not None else None
    if system is None:
        system = read_fis(path)
        if key is not None:
            _CACHE[key] = system
    return copy.copy(system)


def read_fis(path, resolution: int | None = None) -> FuzzySystem:
    """Parse a Mamdani .fis file; ``resolution`` overrides the output universe points."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise FisError(f"{path}: cannot read FIS file ({e})") from None
    sections: list[tuple[str, int, list[tuple[int, str]]]] = []
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("%") or line.startswith("#"):
            continue
        m = _SECTION.match(line)
        if m:
            sections.append((m.group(1), n, []))
        elif line.startswith("["):
            raise _err(path, n, f"unknown section {line}")
        elif not sections:
            raise _err(path, n, "content before the first [System] section")
        else:
            sections[-1][2].append((n, line))
    names = [s[0] for s in sections]
    if "System" not in names:
        raise FisError(f"{path}:1: no [System] section")
    for dup in {s for s in names if names.count(s) > 1}:
        line = [s[1] for s in sections if s[0] == dup][1]
        raise _err(path, line, f"section [{dup}] appears twice")

    def keyvals(body):
        kv = {}
        for n, line in body:
            if "=" not in line:
                raise _err(path, n, f"expected Key=value, got '{line}'")
            k, v = line.split("=", 1)
            kv[k.strip()] = (n, v.strip())
        return kv

    sec = {s[0]: s for s in sections}
    _, sys_line, sys_body = sec["System"]
    sysk = keyvals(sys_body)

    def need(kv, key, sec_line, sec_name):
        if key not in kv:
            raise _err(path, sec_line, f"[{sec_name}] has no {key}")
        return kv[key]

    def sys_str(key, default=None):
        if key not in sysk:
            if default is None:
                raise _err(path, sys_line, f"[System] has no {key}")
            return default
        n, v = sysk[key]
        return _string(path, n, key, v)

    def sys_int(key):
        n, v = need(sysk, key, sys_line, "System")
        x = _number(path, n, key, v)
        if x != int(x) or x < 0:
            raise _err(path, n, f"{key} must be a non-negative integer, got {v}")
        return n, int(x)

    name = sys_str("Name")
    n_type = sysk.get("Type", (sys_line, "'mamdani'"))
    ftype = _string(path, n_type[0], "Type", n_type[1])
    if ftype.lower() != "mamdani":
        raise _err(path, n_type[0], f"Type '{ftype}' is not supported (only 'mamdani')")
    version = sysk.get("Version", (sys_line, "2.0"))[1].strip("'")
    methods = {}
    for key, allowed, default in (("AndMethod", AND_METHODS, "min"), ("OrMethod", OR_METHODS, "max"),
                                  ("ImpMethod", IMP_METHODS, "min"), ("AggMethod", AGG_METHODS, "max"),
                                  ("DefuzzMethod", DEFUZZ_METHODS, "centroid")):
        n, raw = sysk.get(key, (sys_line, f"'{default}'"))
        val = _string(path, n, key, raw)
        if val not in allowed:
            raise _err(path, n, f"unknown {key} '{val}' (supported: {', '.join(allowed)})")
        methods[key] = val
    if resolution is None and "Resolution" in sysk:
        n, v = sysk["Resolution"]
        r = _number(path, n, "Resolution", v)
        if r != int(r) or r < 3:
            raise _err(path, n, f"Resolution must be an integer >= 3, got {v}")
        resolution = int(r)
    n_in_line, n_in = sys_int("NumInputs")
    n_out_line, n_out = sys_int("NumOutputs")
    n_rules_line, n_rules = sys_int("NumRules")

    def variable(kind, k, count_line):
        key = f"{kind}{k}"
        if key not in sec:
            raise _err(path, count_line, f"Num{kind}s requires a [{key}] section, not found")
        _, line0, body = sec[key]
        kv = {}
        mfs = {}
        for n, line in body:
            if "=" not in line:
                raise _err(path, n, f"expected Key=value, got '{line}'")
            k_, v = (s.strip() for s in line.split("=", 1))
            m = re.fullmatch(r"MF(\d+)", k_)
            if m:
                mm = _MF.match(v)
                if not mm:
                    raise _err(path, n, f"{k_} must look like 'name':'type',[p1 p2 ...], got {v}")
                t = Term(mm.group(1), mm.group(2), _vector(path, n, k_, mm.group(3)))
                check_term(t, f"{path}:{n}")
                if int(m.group(1)) in mfs:
                    raise _err(path, n, f"{k_} defined twice in [{key}]")
                mfs[int(m.group(1))] = (n, t)
            else:
                kv[k_] = (n, v)
        n_name, raw_name = need(kv, "Name", line0, key)
        vname = _string(path, n_name, "Name", raw_name)
        n_r, rng = need(kv, "Range", line0, key)
        if not (rng.startswith("[") and rng.endswith("]")):
            raise _err(path, n_r, f"Range must look like [lo hi], got {rng}")
        lohi = _vector(path, n_r, "Range", rng[1:-1])
        if len(lohi) != 2 or not lohi[0] < lohi[1]:
            raise _err(path, n_r, f"Range must be [lo hi] with lo < hi, got {rng}")
        n_n, nm = need(kv, "NumMFs", line0, key)
        nmf = _number(path, n_n, "NumMFs", nm)
        if nmf != len(mfs) or sorted(mfs) != list(range(1, len(mfs) + 1)):
            raise _err(path, n_n, f"NumMFs={nm} but [{key}] defines MF{sorted(mfs)}")
        if not mfs:
            raise _err(path, n_n, f"[{key}] has no membership functions")
        terms = tuple(mfs[i][1] for i in range(1, len(mfs) + 1))
        if len({t.name for t in terms}) != len(terms):
            raise _err(path, n_n, f"[{key}] repeats a membership function name")
        default = None
        if kind == "Output" and "Default" in kv:
            default = _number(path, kv["Default"][0], "Default", kv["Default"][1])
        return Variable(vname, lohi[0], lohi[1], terms, default)

    inputs = [variable("Input", k, n_in_line) for k in range(1, n_in + 1)]
    outputs = [variable("Output", k, n_out_line) for k in range(1, n_out + 1)]
    for s_name, s_line, _ in sections:
        m = _SECTION.match(f"[{s_name}]")
        for grp, limit in ((2, n_in), (3, n_out)):
            if m.group(grp) and not 1 <= int(m.group(grp)) <= limit:
                raise _err(path, s_line, f"section [{s_name}] beyond NumInputs={n_in}/NumOutputs={n_out}")

    rules = []
    body = sec["Rules"][2] if "Rules" in sec else []
    for n, line in body:
        rules.append(_parse_rule(path, n, line, inputs, outputs))
    if len(rules) != n_rules:
        raise _err(path, n_rules_line, f"NumRules={n_rules} but [Rules] has {len(rules)} rule lines")
    try:
        return FuzzySystem(name, inputs, outputs, rules, and_method=methods["AndMethod"],
                           or_method=methods["OrMethod"], imp_method=methods["ImpMethod"],
                           agg_method=methods["AggMethod"], defuzz_method=methods["DefuzzMethod"],
                           resolution=resolution or DEFAULT_RESOLUTION, version=version,
                           source=str(path))
    except FisError:
        raise
    except (ValueError, TypeError) as e:
        raise FisError(f"{path}: {e}") from None


def _parse_rule(path, n, line, inputs, outputs):
    m = _RULE.match(line)
    if not m:
        raise _err(path, n, f"rule must look like '1 2 0, 3 (1) : 1', got '{line}'")
    lhs, w, conn = m.groups()
    ni, no = len(inputs), len(outputs)
    if "," in lhs:
        a, c = lhs.split(",", 1)
        ante, cons = a.split(), c.replace(",", " ").split()
    else:
        vals = lhs.split()
        ante, cons = vals[:ni], vals[ni:]
    if len(ante) != ni or len(cons) != no:
        raise _err(path, n, f"rule needs {ni} antecedent and {no} consequent indices, "
                   f"got {len(ante)} and {len(cons)}")
    idx = []
    for tok in ante + cons:
        if not re.fullmatch(r"-?\d+(\.0*)?", tok):
            raise _err(path, n, f"rule index '{tok}' is not an integer")
        idx.append(int(float(tok)))
    for k, (i, v) in enumerate(zip(idx, list(inputs) + list(outputs))):
        if abs(i) > len(v.terms):
            side = "input" if k < ni else "output"
            raise _err(path, n, f"rule index {i} out of range for {side} '{v.name}' "
                       f"({len(v.terms)} membership functions)")
    if all(i == 0 for i in idx[:ni]):
        raise _err(path, n, "rule has no antecedent (all indices 0)")
    if all(i == 0 for i in idx[ni:]):
        raise _err(path, n, "rule has no consequent (all indices 0)")
    weight = _number(path, n, "rule weight", w)
    if not 0.0 <= weight <= 1.0:
        raise _err(path, n, f"rule weight {w} must be in [0, 1]")
    if conn not in ("1", "2"):
        raise _err(path, n, f"rule connection must be 1 (AND) or 2 (OR), got '{conn}'")
    return Rule(tuple(idx[:ni]), tuple(idx[ni:]), weight, "and" if conn == "1" else "or")


def _fmt(v: float) -> str:
    v = float(v)
    return str(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)


def _quote(name: str, what: str) -> str:
    if "'" in name or "\n" in name or "\r" in name:
        raise FisError(f"{what} '{name}' cannot be written to a .fis file (quote or newline)")
    return f"'{name}'"


def fis_text(system: FuzzySystem) -> str:
    """The .fis text of a system (what write_fis writes)."""
    out = ["[System]", f"Name={_quote(system.name, 'system name')}", "Type='mamdani'",
           f"Version={system.version}", f"NumInputs={len(system.inputs)}",
           f"NumOutputs={len(system.outputs)}", f"NumRules={len(system.rules)}",
           f"AndMethod='{system.and_method}'", f"OrMethod='{system.or_method}'",
           f"ImpMethod='{system.imp_method}'", f"AggMethod='{system.agg_method}'",
           f"DefuzzMethod='{system.defuzz_method}'"]
    if system.resolution != DEFAULT_RESOLUTION:
        out.append(f"Resolution={system.resolution}")
    for kind, vs in (("Input", system.inputs), ("Output", system.outputs)):
        for k, v in enumerate(vs, 1):
            out += ["", f"[{kind}{k}]", f"Name={_quote(v.name, kind.lower() + ' name')}",
                    f"Range=[{_fmt(v.lo)} {_fmt(v.hi)}]", f"NumMFs={len(v.terms)}"]
            out += [f"MF{j}={_quote(t.name, 'term name')}:'{t.kind}',[{' '.join(map(_fmt, t.params))}]"
                    for j, t in enumerate(v.terms, 1)]
            if kind == "Output" and v.default is not None:
                out.append(f"Default={_fmt(v.default)}")
    out += ["", "[Rules]"]
    for r in system.rules:
        out.append(f"{' '.join(map(str, r.antecedent))}, {' '.join(map(str, r.consequent))} "
                   f"({_fmt(r.weight)}) : {1 if r.connection == 'and' else 2}")
    return "\n".join(out) + "\n"


def write_fis(system: FuzzySystem, path) -> Path:
    """Write ``system`` as a .fis file atomically (temp file, then os.replace)."""
    return atomic_write(Path(path).absolute(), fis_text(system))
