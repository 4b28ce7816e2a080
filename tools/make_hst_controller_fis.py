#!/usr/bin/env python3
"""Generate maps/hst_controller.fis: the fuzzy displacement controller of thesis section 7.4.

Inputs (figs 7.16-7.18): tractive torque demand at the wheels (N m), vehicle velocity (km/h)
and the relative e-motor speed error e = (w_EM - w_EM_opt) / w_EM_opt (w_EM_opt from the
optimisation map). Output (fig 7.19, here incremental): the motor displacement rate as a
fraction of the actuator's rate limit, -1 (close at full rate) .. +1 (open at full rate).

Since w_EM ~ Dm at a given speed (eq. 5.12, 5.19), e ~ Dm / Dm_opt - 1: a positive error
(e-motor too fast) asks to reduce Dm. Torque and velocity schedule the action: at high torque
the pressure is near the relief setting, so an e-motor that turns too slowly (Dm too small)
is corrected at full rate; at low velocity the same relative error is a small absolute
speed error, so the action is gentler. While crawling (launch, below ~5 km/h) the leakage
flow dominates the pump flow, so the e-motor speed FALLS as Dm rises (lower pressure, less
leakage, eq. 5.12): the speed error then has the wrong sign for the rule base, and the map's
optimum there is full displacement anyway, so the crawl rules open the motor at full rate. Run: .venv/bin/python tools/make_hst_controller_fis.py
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
ERROR = Variable("emotor_speed_error", -0.5, 0.5, (
    Term("NegBig", "trapmf", (-0.5, -0.5, -0.25, -0.1)),
    Term("NegSmall", "trimf", (-0.2, -0.08, 0.0)),
    Term("Zero", "trimf", (-0.04, 0.0, 0.04)),
    Term("PosSmall", "trimf", (0.0, 0.08, 0.2)),
    Term("PosBig", "trapmf", (0.1, 0.25, 0.5, 0.5)),
))
RATE = Variable("motor_displacement_rate", -1.0, 1.0, (
    Term("DecFast", "trimf", (-1.0, -1.0, -0.5)),
    Term("DecSlow", "trimf", (-0.7, -0.3, 0.0)),
    Term("Hold", "trimf", (-0.1, 0.0, 0.1)),
    Term("IncSlow", "trimf", (0.0, 0.3, 0.7)),
    Term("IncFast", "trimf", (0.5, 1.0, 1.0)),
), default=0.0)

E = {name: i + 1 for i, name in enumerate(ERROR.term_names)}
R = {name: i + 1 for i, name in enumerate(RATE.term_names)}

# error term -> output term, per (torque, velocity) schedule
NOMINAL = {"NegBig": "IncFast", "NegSmall": "IncSlow", "Zero": "Hold", "PosSmall": "DecSlow", "PosBig": "DecFast"}
HIGH_TORQUE = dict(NOMINAL, NegSmall="IncFast")          # near the relief pressure: open quickly
LOW_VELOCITY = dict(NOMINAL, PosBig="DecSlow", NegBig="IncSlow")  # small absolute errors: gently


def rules() -> list[Rule]:
    out = []
    crawl = VELOCITY.term_names.index("Crawl") + 1
    out.append(Rule(antecedent=(0, crawl, 0), consequent=(R["IncFast"],)))
    for t, tname in enumerate(TORQUE.term_names, start=1):
        for v, vname in enumerate(VELOCITY.term_names, start=1):
            if vname == "Crawl":
                continue
            table = HIGH_TORQUE if tname == "High" else LOW_VELOCITY if (vname == "Low" and tname == "Low") else NOMINAL
            for ename, oname in table.items():
                out.append(Rule(antecedent=(t, v, E[ename]), consequent=(R[oname],)))
    return out


def system() -> FuzzySystem:
    return FuzzySystem("hst_controller", (TORQUE, VELOCITY, ERROR), (RATE,), rules())


if __name__ == "__main__":
    path = ROOT / "maps" / "hst_controller.fis"
    write_fis(system(), path)
    print(f"wrote {path} ({len(rules())} rules)")
