#!/usr/bin/env python3
"""Generate maps/hst_controller.fis: the fuzzy displacement controller of thesis section 7.4.

Inputs (figs 7.16-7.18): tractive torque demand at the wheels (N m), vehicle velocity (km/h)
and the relative e-motor speed error e = (w_EM - w_EM_opt) / w_EM_opt (w_EM_opt from the
optimisation map). Output (fig 7.19, here incremental): the motor displacement rate as a
fraction of the actuator's rate limit, -1 (close at full rate) .. +1 (open at full rate).

Since w_EM ~ Dm at a given speed (eq. 5.12, 5.19), e ~ Dm / Dm_opt - 1: a positive error
(e-motor too fast) asks to reduce Dm. While crawling (launch, below ~5 km/h) the leakage flow
dominates the pump flow, so the e-motor speed FALLS as Dm rises (lower pressure, less leakage,
eq. 5.12): the speed error then has the wrong sign for the rule base, and the map's optimum there
is full displacement anyway, so the crawl rule opens the motor at full rate.

The surface is designed from the loop analysis (docs/controller.md, "Loop analysis"; issue 24):
- smooth and close to linear about e = 0: the error sets are a partition of unity with peaks at
  0, +-ERROR_SMALL, +-ERROR_BIG, and the output sets are equal symmetric triangles at 0,
  +-RATE_SLOW, +-RATE_FAST, so the centroid interpolates between the peaks; the small-signal slope
  is RATE_SLOW / ERROR_SMALL = 4.2 (rate limit fractions per unit relative error). The previous
  surface (46 rules, a narrow Hold set beside wide Slow sets) rose to 0.11 at e = 0.005 (a slope
  of 21) and then stayed flat at 0.33 up to e = 0.1: a relay-like characteristic that, through the
  servo, the inverter's speed loop and the one-step command delay, made a 4 Hz limit cycle
  (phase margin -40 deg at a 9 Hz crossover);
- the same action at every torque and speed: the loop's gain changes over the map through
  d e / d Dm = 1 / Dm_opt, which FuzzyStrategy schedules out by scaling the output with Dm_opt
  (hhbus_hst_ctrl.kernels.fuzzy_motor_fraction); the torque and velocity inputs keep the crawl
  rule (section 7.4's inputs).
Run: .venv/bin/python tools/make_hst_controller_fis.py
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in (ROOT / "ros2_ws" / "src").iterdir():
    sys.path.insert(0, str(pkg))

from hhbus_fuzzy.engine import FuzzySystem, Rule, Term, Variable  # noqa: E402
from hhbus_fuzzy.fis import write_fis  # noqa: E402

TORQUE = Variable("tractive_torque", 0.0, 5200.0, (
    Term("Low", "trapmf", (0.0, 0.0, 600.0, 1600.0)),
    Term("Med", "trimf", (600.0, 1800.0, 3200.0)),
    Term("High", "trapmf", (2200.0, 3600.0, 5200.0, 5200.0)),
))
VELOCITY = Variable("velocity", 0.0, 80.0, (
    Term("Crawl", "trapmf", (0.0, 0.0, 3.0, 6.0)),
    Term("Low", "trapmf", (3.0, 6.0, 10.0, 20.0)),
    Term("Med", "trimf", (8.0, 30.0, 55.0)),
    Term("High", "trapmf", (35.0, 55.0, 80.0, 80.0)),
))
ERROR_SMALL, ERROR_BIG = 0.12, 0.35   # relative e-motor speed error at the Small / Big set peaks
RATE_SLOW, RATE_FAST = 0.5, 1.0        # rate-limit fractions at the Slow / Fast set peaks
RATE_HALF_WIDTH = 0.3                  # every output set: a symmetric triangle of this half-width

ERROR = Variable("emotor_speed_error", -0.5, 0.5, (
    Term("NegBig", "trapmf", (-0.5, -0.5, -ERROR_BIG, -ERROR_SMALL)),
    Term("NegSmall", "trimf", (-ERROR_BIG, -ERROR_SMALL, 0.0)),
    Term("Zero", "trimf", (-ERROR_SMALL, 0.0, ERROR_SMALL)),
    Term("PosSmall", "trimf", (0.0, ERROR_SMALL, ERROR_BIG)),
    Term("PosBig", "trapmf", (ERROR_SMALL, ERROR_BIG, 0.5, 0.5)),
))


def _rate_term(name: str, peak: float) -> Term:
    return Term(name, "trimf", (peak - RATE_HALF_WIDTH, peak, peak + RATE_HALF_WIDTH))


RATE = Variable("motor_displacement_rate", -1.0, 1.0, (
    _rate_term("DecFast", -RATE_FAST), _rate_term("DecSlow", -RATE_SLOW), _rate_term("Hold", 0.0),
    _rate_term("IncSlow", RATE_SLOW), _rate_term("IncFast", RATE_FAST),
), default=0.0)

E = {name: i + 1 for i, name in enumerate(ERROR.term_names)}
R = {name: i + 1 for i, name in enumerate(RATE.term_names)}

# error term -> output term, the same at every (torque, velocity) above the crawl
RULE_TABLE = {"NegBig": "IncFast", "NegSmall": "IncSlow", "Zero": "Hold", "PosSmall": "DecSlow", "PosBig": "DecFast"}


def rules() -> list[Rule]:
    crawl = VELOCITY.term_names.index("Crawl") + 1
    out = [Rule(antecedent=(0, crawl, 0), consequent=(R["IncFast"],))]
    for t, _ in enumerate(TORQUE.term_names, start=1):
        for v, vname in enumerate(VELOCITY.term_names, start=1):
            if vname == "Crawl":
                continue
            for ename, oname in RULE_TABLE.items():
                out.append(Rule(antecedent=(t, v, E[ename]), consequent=(R[oname],)))
    return out


def system() -> FuzzySystem:
    return FuzzySystem("hst_controller", (TORQUE, VELOCITY, ERROR), (RATE,), rules())


if __name__ == "__main__":
    path = ROOT / "maps" / "hst_controller.fis"
    write_fis(system(), path)
    print(f"wrote {path} ({len(rules())} rules)")
