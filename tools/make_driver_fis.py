#!/usr/bin/env python3
"""Build maps/driver.fis and maps/driver_thesis.fis, the fuzzy drivers of thesis section 7.3 (figs 7.7-7.11).

    .venv/bin/python tools/make_driver_fis.py [--out maps/driver.fis] [--thesis-out maps/driver_thesis.fis]

The committed .fis is the data the driver loads; this script is how it was made (docs/driver.md):

- inputs: acceleration (m/s^2, 11 sets), velocity (km/h, 9 sets), error (eq. 7.1 made safe,
  5 sets); output: signed pedal compression in [-1, 1] (11 sets, BrakeVeryHigh .. AccVeryHigh).
- rules: the 99 rules of fig 7.11 exactly (error "don't care") + the error rules (ours, for large
  errors, each only where the reference's acceleration allows that pedal; issue 24);
  driver_thesis.fis: the 99 rules of fig 7.11 alone (the thesis gives no error rule).
- the top accelerator term AccFull is a shoulder from AccVeryHigh's peak to 100 % pedal (and on to
  the universe's end, 1.5), so a fully firing AccFull defuzzifies above 1 and the driver's clip gives
  the whole pedal (the error rule "too slow" asks for it).
- output set peaks follow the linear-accelerator pedal map (`pedal_maps.signed_pedal`): each
  label's peak is the mean of the map over the fig 7.11 cells (acceleration-set centre x
  velocity-set centre) that carry that label (Zero pinned at 0). Input set centres follow the
  map's structure (see docs/driver.md).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("hhbus_plant", "hhbus_fuzzy", "hhbus_driver", "hhbus_hst_ctrl", "hhbus_bringup"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / _pkg))

from hhbus_fuzzy.engine import FuzzySystem  # noqa: E402

ACC_TERMS = ("NegVeryHigh", "NegHigh", "NegMed", "NegLow", "NegVeryLow", "Zero",
             "PosVeryLow", "PosLow", "PosMed", "PosHigh", "PosVeryHigh")
VEL_TERMS = ("VeryLow", "Low", "LowHigh", "MedLow", "Med", "MedHigh", "HighLow", "High", "VeryHigh")
ERR_TERMS = ("NegHigh", "NegLow", "Zero", "PosLow", "PosHigh")
PEDAL_TERMS = ("BrakeVeryHigh", "BrakeHigh", "BrakeMed", "BrakeLow", "BrakeVeryLow", "Zero",
               "AccVeryLow", "AccLow", "AccMed", "AccHigh", "AccVeryHigh", "AccFull")

_B, _Z = "BrakeVeryLow", "Zero"
_AVL, _AL, _AM, _AH, _AVH = "AccVeryLow", "AccLow", "AccMed", "AccHigh", "AccVeryHigh"
# Fig 7.11, rows = acceleration, columns = velocity (VeryLow .. VeryHigh)
FIG_7_11 = {
    "NegVeryHigh": [_B] * 9,
    "NegHigh": [_B] * 9,
    "NegMed": [_B] * 9,
    "NegLow": [_Z] * 9,
    "NegVeryLow": [_Z] * 9,
    "Zero": [_Z, _Z, _Z, _AVL, _AL, _AL, _AM, _AH, _AVH],
    "PosVeryLow": [_AVL, _AVL, _AVL, _AVL, _AL, _AM, _AH, _AVH, _AVH],
    "PosLow": [_AL, _AL, _AL, _AM, _AH, _AVH, _AVH, _AVH, _AVH],
    "PosMed": [_AM, _AM, _AM, _AH, _AVH, _AVH, _AVH, _AVH, _AVH],
    "PosHigh": [_AH, _AH, _AH, _AVH, _AVH, _AVH, _AVH, _AVH, _AVH],
    "PosVeryHigh": [_AVH] * 9,
}

# Design choices (docs/driver.md). Acceleration set centres (m/s^2): the fig 7.6 zero-brake edge
# (rolling + drag ~0.1 m/s^2) between NegVeryLow and NegLow; the cycles span -1.4..+1.1 m/s^2.
ACC_CENTRES = (-1.2, -0.9, -0.6, -0.3, -0.1, 0.0, 0.15, 0.35, 0.6, 0.85, 1.1)
ACC_RANGE = (-1.5, 1.5)
# Velocity set centres (km/h): VeryLow..LowHigh cover the constant-torque (HST pressure-capped)
# region below ~41 km/h where the map depends on the acceleration only (the table's first three
# columns are equal); MedLow..VeryHigh the power-limited region where the pedal grows with v.
VEL_CENTRES = (0.0, 14.0, 28.0, 40.0, 46.0, 52.0, 58.0, 64.0, 70.0)
VEL_RANGE = (0.0, 70.0)
# Error of eq. 7.1 made safe: (v - v_target) / max(v_ref, v_floor); set centres (1). Issue 24: the
# small errors are the driver's preview acceleration's (hhbus_driver.driver, PREVIEW_TIME), the
# error rules act on large ones only (before: NegHigh -0.12, NegLow -0.04, PosLow 0.04, PosHigh
# 0.12 with fixed-label rules, whose centroid pull made the surface non-monotonic and the launch
# loop's phase margin negative).
ERR_CENTRES = (-0.29, -0.08, 0.0, 0.08, 0.25)
ERR_RANGE = (-0.3, 0.3)
_NEG = ACC_TERMS[:ACC_TERMS.index("Zero") + 1]        # the reference does not accelerate: brake allowed
_NOT_BRAKING = ACC_TERMS[ACC_TERMS.index("NegVeryLow"):]  # coast or accelerate: accelerator allowed
_HARD = ACC_TERMS[ACC_TERMS.index("PosMed"):]  # hard accelerations: fig 7.11's top label (AccVeryHigh, 0.55) is
#   below what the power-limited bus needs above ~40 km/h, so a small shortfall already pulls towards AccFull
NEG_LOW_WEIGHT = 0.1  # the small shortfall's pull (0.2: the SORT launches zig-zag, 14 reversals)
# Error rules (ours; the thesis gives none): (acceleration terms the rule applies in, error term,
# pedal term, weight). Too fast -> brake, only while the reference does not accelerate; far too slow
# -> the whole pedal (weight 0.3: a pull, not a jump), only while it does not brake. So a foot never
# crosses to the other pedal against the reference's acceleration (no brake-to-accelerator jab at the
# end of a stop), and the pedal dwell of the driver does the rest.
ERROR_RULES = ((_NEG, "PosLow", "BrakeLow", 1.0), (_NEG, "PosHigh", "BrakeHigh", 1.0),
               (_NOT_BRAKING, "NegHigh", "AccFull", 0.3), (_HARD, "NegLow", "AccFull", NEG_LOW_WEIGHT))
# Peaks of the output sets used only by the error rules (not by fig 7.11); signed pedal.
EXTRA_PEAKS = {"BrakeVeryHigh": -0.9, "BrakeHigh": -0.55, "BrakeMed": -0.35, "BrakeLow": -0.22}
PEDAL_RANGE = (-1.0, 1.5)  # signed pedal; above 1 only the AccFull shoulder (the driver clips to 1)
FULL_PEDAL = 1.0  # AccFull: membership 1 from the whole pedal on
# The thesis driver's error, eq. 7.1: (v - v_ref) / v_actual, floored at standstill; set centres (1).
# Beside our error it is larger when the bus is slow (divided by v < v_ref) and unbounded at rest.
THESIS_ERR_CENTRES = (-0.12, -0.04, 0.0, 0.04, 0.12)  # as before issue 24 (it fires no rule)


def _partition(name, centres, lo, hi, names):
    """Triangles between neighbouring centres; shoulders (trapmf) at both ends of the range."""
    c = list(centres)
    terms = {}
    for i, t in enumerate(names):
        if i == 0:
            terms[t] = ["trapmf", [lo - 1.0, lo - 0.5, c[0], c[1]]] if c[0] > lo else ["trapmf", [lo - 1.0, lo, c[0], c[1]]]
        elif i == len(names) - 1:
            terms[t] = ["trapmf", [c[-2], c[-1], hi + 0.5, hi + 1.0]]
        else:
            terms[t] = ["trimf", [c[i - 1], c[i], c[i + 1]]]
    return {"name": name, "range": [lo, hi], "terms": terms}


def output_peaks(params, acc_centres=ACC_CENTRES, vel_centres=VEL_CENTRES, extra=EXTRA_PEAKS):
    """Peak of each output set from the pedal map (mean over the fig 7.11 cells with that label)."""
    from hhbus_driver.pedal_maps import KMH, signed_pedal
    cells = {}
    for i, acc_term in enumerate(ACC_TERMS):
        for j, label in enumerate(FIG_7_11[acc_term]):
            p = float(signed_pedal(params, vel_centres[j] * KMH, acc_centres[i]))
            cells.setdefault(label, []).append(p)
    peaks = dict(extra)
    for label, values in cells.items():
        peaks[label] = float(np.mean(values))
    peaks["Zero"] = 0.0
    peaks["AccFull"] = FULL_PEDAL
    return peaks


def _output(peaks):
    """Symmetric triangles around each peak (half-width = distance to the nearer neighbour, so a
    single fully firing set defuzzifies to its own peak)."""
    names = sorted(PEDAL_TERMS, key=lambda t: peaks[t])
    if list(names) != list(PEDAL_TERMS):
        raise ValueError(f"output peaks are not ordered as {PEDAL_TERMS}: {peaks}")
    c = [peaks[t] for t in PEDAL_TERMS]
    terms = {}
    for i, t in enumerate(PEDAL_TERMS):
        if t == "AccFull":  # the shoulder: rises from AccVeryHigh's peak to the whole pedal, flat beyond
            terms[t] = ["trapmf", [c[i - 1], FULL_PEDAL, PEDAL_RANGE[1], PEDAL_RANGE[1] + 0.5]]
            continue
        left = c[i] - c[i - 1] if i > 0 else c[1] - c[0]
        right = c[i + 1] - c[i] if i < len(c) - 1 else c[-1] - c[-2]
        if PEDAL_TERMS[i + 1:i + 2] == ("AccFull",):
            right = left  # AccVeryHigh stays symmetric about its (map) peak
        w = min(left, right)
        terms[t] = ["trimf", [c[i] - w, c[i], c[i] + w]]
    return {"name": "pedal", "range": list(PEDAL_RANGE), "terms": terms, "default": 0.0}


def driver_spec(params, acc_centres=ACC_CENTRES, vel_centres=VEL_CENTRES, err_centres=ERR_CENTRES,
                error_rules=ERROR_RULES, extra=EXTRA_PEAKS):
    """The driver system as a FuzzySystem.from_spec dict."""
    peaks = output_peaks(params, acc_centres, vel_centres, extra)
    rules = []
    for acc_term in ACC_TERMS:
        for vel_term, label in zip(VEL_TERMS, FIG_7_11[acc_term]):
            rules.append({"if": {"acceleration": acc_term, "velocity": vel_term}, "then": {"pedal": label}})
    for acc_terms, err_term, label, weight in error_rules:
        for acc_term in acc_terms:
            rules.append({"if": {"acceleration": acc_term, "error": err_term}, "then": {"pedal": label},
                          "weight": weight})
    return {
        "name": "driver",
        "inputs": [_partition("acceleration", acc_centres, *ACC_RANGE, ACC_TERMS),
                   _partition("velocity", vel_centres, *VEL_RANGE, VEL_TERMS),
                   _partition("error", err_centres, *ERR_RANGE, ERR_TERMS)],
        "outputs": [_output(peaks)],
        "rules": rules,
    }


def build(params, **kw) -> FuzzySystem:
    return FuzzySystem.from_spec(driver_spec(params, **kw), source="make_driver_fis")


def build_thesis(params) -> FuzzySystem:
    """The thesis driver: fig 7.11's rules alone (no error rule), the same sets (error = eq. 7.1)."""
    spec = driver_spec(params, err_centres=THESIS_ERR_CENTRES, error_rules=())
    spec["name"] = "driver_thesis"
    return FuzzySystem.from_spec(spec, source="make_driver_fis --thesis")


def plot_run(result, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = np.array([s.time for s in result.states[1:]])
    v = np.array([s.vehicle_speed for s in result.states[1:]])
    ref = np.array([r.reference_speed for r in result.references[1:]] + [result.references[-1].reference_speed])
    acc = np.array([c.accelerator_pedal for c in result.driver_commands])
    brk = np.array([c.brake_pedal for c in result.driver_commands])
    err = result.summary()["speed_error_pct"]
    fig, ax = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True, constrained_layout=True)
    ax[0].plot(t, ref * 3.6, "k--", lw=1.2, label="reference")
    ax[0].plot(t, v * 3.6, "r", lw=1.0, label=f"actual (speed error {err:.2f} %)")
    ax[0].set_ylabel("velocity (km/h)")
    ax[0].set_title(title)
    ax[0].legend(loc="upper right")
    ax[1].plot(t, acc * 100, "g", lw=1.0, label="accelerator pedal")
    ax[1].plot(t, brk * 100, "b", lw=1.0, label="brake pedal")
    ax[1].set_ylabel("pedal compression (%)")
    ax[1].set_xlabel("time (s)")
    ax[1].legend(loc="upper right")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(params) -> int:
    """Closed-loop speed errors of the committed drivers (fixed HST, Dm = Dp = 1, dt = 0.01)."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycles import list_cycles, load_cycle
    from hhbus_driver.driver import make_driver
    figures = ROOT / "docs" / "figures"
    for name, variant in ((n, d) for n in list_cycles() if n != "vecto_urban_9m" for d in ("ours", "thesis")):
        result = run_closed_loop(load_cycle(name), "fixed", params, dt=0.01,
                                 driver=make_driver(params, 0.01, variant=variant))
        s = result.summary()
        acc = max(c.accelerator_pedal for c in result.driver_commands)
        v = np.array([st.vehicle_speed for st in result.states[1:]])
        ref = np.array([r.reference_speed for r in result.references[1:]] + [result.references[-1].reference_speed])
        print(f"{name:13s} {variant:6s} speed error {s['speed_error_pct']:.2f} %  max |v - v_ref| "
              f"{np.max(np.abs(v - ref)) * 3.6:.2f} km/h  max accelerator {acc:.2f}  "
              f"rejected {result.states[-1].rejected_commands}", flush=True)
        if name in ("square", "bogota_urban"):
            suffix = "" if variant == "ours" else "_thesis"
            plot_run(result, figures / f"driver_{name}{suffix}.png",
                     f"fuzzy driver ({variant}), {name} cycle, fixed HST (Dm = Dp = 1), dt = 0.01 s")
    return 0


def main(argv=None) -> int:
    from hhbus_fuzzy.fis import read_fis, write_fis
    from hhbus_plant.params import load_parameters
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "maps" / "driver.fis"))
    ap.add_argument("--thesis-out", default=str(ROOT / "maps" / "driver_thesis.fis"))
    ap.add_argument("--report", action="store_true",
                    help="run the committed driver in the closed loop (fixed HST, dt = 0.01) on every "
                         "built-in cycle, print the speed errors, write docs/figures/driver_*.png")
    args = ap.parse_args(argv)
    params = load_parameters()
    if args.report:
        return report(params)
    for system, out in ((build(params), args.out), (build_thesis(params), args.thesis_out)):
        path = write_fis(system, out)
        back = read_fis(path)
        assert len(back.rules) == len(system.rules)
        for t in system.outputs[0].terms:
            print(f"  {t.name:14s} {t.kind} {[round(p, 4) for p in t.params]}")
        print(f"wrote {path}: {len(system.rules)} rules")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
