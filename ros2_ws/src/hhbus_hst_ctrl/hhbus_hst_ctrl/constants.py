"""The displacement strategies' constants (issue 25/26): the one place the classes
(hhbus_hst_ctrl.strategies, .fuzzy_thesis) and their kernels (hhbus_hst_ctrl.kernels) read them, so
neither imports the other for a number (no import circle). strategies.py re-exports them.
"""
from __future__ import annotations

COAST_POLICIES = ("hold", "destroke", "freewheel")
DESTROKE_MIN_SPEED = 2.0  # m/s: below this `destroke` strokes the motor back to 1 (ready to launch)
REENGAGE_SPEED = 25.0  # m/s: below this a released brake strokes the motor back (the next press; issue 26): above every urban cycle's top speed (68 km/h)
REENGAGE_POWER = 40e3  # W at the wheels: a released brake strokes the motor back to the Dm that carries this at
#   the pressure margin (kernels.ready_motor_fraction): ~140-195 rad/s of e-motor, not a full stroke's ~10x (30 kW left
#   vecto_urban_9m at 281 bar, 40 kW gives the full stroke's 239 bar; bench/reengagement.py)
COAST_DELAY = 1.0  # s: no drive demand for this long is a coast (the coast policy acts); a shorter lift-off is not
LAUNCH_ASSIST_SPEED = 50.0 / 3.6  # m/s: the accumulator drives the bus below this speed (launch assist)
ASSIST_MIN_STATE_OF_CHARGE = 0.02  # 1: below this the accumulator is left alone (the plant also refuses)
ASSIST_START_STATE_OF_CHARGE = 0.05  # 1: a discharge begins only above this (hysteresis: an emptied
#   accumulator whose gas warms back past 0.02 no longer re-requests DISCHARGE every few seconds in cruise)
ASSIST_START_SPEED = 10.0  # m/s: a discharge begins only below this (a launch; it may go on up to LAUNCH_ASSIST_SPEED):
#   begun at any speed below 50 km/h it engaged in cruise (bogota_urban 250-257 s, 42 km/h), emptied the accumulator
#   and handed 5 -> 97 kW to the e-motor in one step. 10 m/s: the sweep's point where VECTO's energy is the old one
#   and bogota's cruise ripple stays at fuzzy's (docs/controller.md, bench/valve_modes.py --start-speeds)
ASSIST_MIN_SPEED = 0.1  # m/s: a discharge begins only once the bus moves (the plant refuses it at standstill, and a
#   refused discharge is given up and held off: a launch's assist asked for at standstill was lost)
ASSIST_REENTRY_HOLD = 2.0  # s: after a discharge ends no new one begins for this long (the launch's pedal wavers)
PRESTROKE_TOLERANCE = 0.15  # 1: a DISCHARGE's valve opens once the measured Dm is within 15 % of the Dm carrying the
#   demand at the accumulator's pressure (kernels.valve_mode_select's pre-stroke; the motor's torque then within ~15 %
#   of the demand as the valve opens). Opened at once, at the drive loop's Dm, it gave 5.4 x the demand. The same for
#   a REGENERATION, at the Dm of the driver's brake torque (opened at once: 4 x a light pedal's braking)
EQUALISED_PRESSURE_RATIO = 0.85  # 1: a DISCHARGE's valve A opens once the line is at this x the accumulator's pressure
#   (kernels.valve_mode_select): the motor's torque steps by Dm (p_acc - p_line) as it opens (a launch opened at 178 of
#   326 bar: 1.63 -> 2.82 kN m in 10 ms, bogota_urban 682.00 s); not while the e-motor is at its envelope
PRESTROKE_MIN_BAND = 0.02  # 1: the pre-stroke's band is at least this wide (a sensed Dm's noise never holds a mode off)
ASSIST_ACCELERATOR = (0.15, 0.10)  # a discharge begins above 15 % accelerator and ends below 10 %: it
#   assists launches and accelerations, not a cruise (issue 24: a discharge running out in cruise was a
#   mode-switch transient of 14-30 % power ripple)
EMOTOR_SPEED_FLOOR = 10.0  # rad/s: the relative speed error is normalised by at least this speed
PRESSURE_MARGIN = 0.9  # the feedback strategies keep Dm large enough for the demand at 90 % of the pressure limit
ASSIST_TORQUE_MARGIN = (0.8, 0.95)  # discharge begins below 80 % of what the accumulator can give, ends above 95 %
MODE_DWELL = 0.5  # s: a valve mode is kept at least this long (no valve chatter)
REFUSED_HOLD = 1.0  # s: a mode the plant refused is not asked for again before this
REGENERATION_MAX_STATE_OF_CHARGE = 0.999  # 1: regeneration is asked for below this state of charge
REGENERATION_RESUME_STATE_OF_CHARGE = 0.98  # 1: once full, regeneration resumes only below this (hysteresis: a
#   full accumulator flipped REGENERATION/DRIVE every 0.1-0.25 s in a braking, bogota_urban 358-362 and 652-655 s)
BRAKE_PEDAL_DEADBAND = 1e-3  # 1: the valve-mode selector takes a brake pedal at or below this as released (the
#   driver's pedal decays towards 0 and rests at ~1e-18 in cruise: it asked for REGENERATION every 1.4 s at 547-575 s
#   of bogota_urban). `destroke` re-engages at 0 (the deadband there cost 1e-4 kWh/km: stroked while the foot is on)
REENGAGE_BRAKE_RELEASED = 1e-9  # 1: `destroke` re-engages at a brake pedal at or below this (the driver's released pedal
#   rests at ~1e-18, not 0: the ready stroke began at 0 and was undone 0.08 s later, vecto_urban_9m 30.16-30.24 s)
REGENERATION_BRAKE_ON = 0.03  # 1: regeneration begins past this brake pedal, ends at BRAKE_PEDAL_DEADBAND (hysteresis:
#   the driver's speed-holding brake of 0.1-2 % in cruise met the accumulator's braking, far more than it asked, and
#   flipped REGENERATION/DRIVE every 0.06-1.4 s, bogota_urban 547-575 s)

# the feedback strategies' gains (their classes' attributes; a subclass may set its own)
FUZZY_SCHEDULE_FRACTION = 1.0   # 1: the surface's gain is the design's at Dm_opt = 1 (scaled by Dm_opt / 1)
FUZZY_PROPORTIONAL_GAIN = 0.45  # 1 per unit relative error, times Dm_opt: Kp of the loop (its phase lead)
PI_PROPORTIONAL_GAIN = 0.15     # 1 per unit relative error
PI_INTEGRAL_GAIN = 8.0          # 1/s per unit relative error
PI_FLOOR_PRESSURE_MARGIN = 0.7  # pi's torque floor carries the demand at this x the pressure limit (PRESSURE_MARGIN for
#   the others): the PI sits on its floor in a hard press after a fade, the servo lags the floor, and the pressure
#   overshot 0.9 x 350 bar to 340.6 bar (vecto_urban_9m 1779.3 s); 0.8: 326 bar, 0.75: 315, 0.7: 300 (bench/valve_modes.py)

THESIS_CONTROLLER_FIS = "hst_controller_thesis.fis"  # fuzzy_thesis' system, beside hst_controller.fis

__all__ = [name for name in dir() if name.isupper()]
