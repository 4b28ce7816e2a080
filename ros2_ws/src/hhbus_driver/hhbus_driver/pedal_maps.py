"""Theoretical pedal maps over (vehicle velocity, acceleration) (thesis section 7.3, figs 7.5, 7.6).

F_T is the tractive force of eq. 5.9 (`hhbus_plant.vehicle.tractive_force`: m a + rolling +
grade + drag; flat road unless a grade is given). Three maps:

- ``accelerator_power``: fig 7.5, "the ratio between the product of traction force and vehicle
  velocity and the power that the motor can deliver": F_T v / P_avail(v). The available power is
  ``max_tractive_torque(v) * omega_w`` (omega_w = v / R_w, eq. 5.13), i.e. the e-motor's maximum
  power through a 100 % efficient transmission (as the thesis' Torque_traction.m), capped at low
  speed by the HST's torque capacity (350 bar on the full motor displacement). Above ~41 km/h the
  cap is inactive and P_avail = the e-motor's 151 kW.
- ``brake``: fig 7.6, -F_T / (mu m g); zero where F_T >= 0, i.e. where rolling resistance and
  drag alone give the deceleration (the zero-brake region).
- ``accelerator_linear``: the pedal the plant's linear accelerator model actually needs
  (section 7.3, fig 7.14; `Plant.step`: torque demand = pedal x max_tractive_torque(v)):
  pedal = T_T / max_tractive_torque(v) with T_T = F_T R_w + I_w a / R_w (eq. 5.11). In the
  power-limited region it equals ``accelerator_power`` (up to the wheel-inertia term); at low
  speed it stays finite where ``accelerator_power`` -> 0 with v.

All values are fractions, NOT clipped to [0, 1] unless ``clip=True`` (so a map shows where a
demand is beyond the powertrain). SI inputs (m/s, m/s^2, rad).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hhbus_common.figures import pyplot
from hhbus_plant.hst import max_tractive_torque
from hhbus_plant.params import BusParameters, load_parameters
from hhbus_plant.vehicle import road_load, tractive_force, tractive_torque, wheel_speed

KMH = 1.0 / 3.6


def available_power(params: BusParameters, speed) -> np.ndarray:
    """P_avail(v) = max_tractive_torque(v) * omega_w (W): e-motor power, HST-capped at low speed."""
    return np.asarray(max_tractive_torque(params, speed), dtype=float) * wheel_speed(params.vehicle, speed)


def accelerator_power(params: BusParameters, speed, acceleration, road_grade=0.0, clip=False):
    """Fig 7.5: F_T v / P_avail(v) where F_T > 0, else 0 (fraction)."""
    v = np.asarray(speed, dtype=float)
    f_t = tractive_force(params.vehicle, v, acceleration, road_grade)
    p_avail = available_power(params, v)
    with np.errstate(divide="ignore", invalid="ignore"):
        pedal = np.where(p_avail > 0.0, np.maximum(f_t, 0.0) * v / p_avail, 0.0)
    return np.clip(pedal, 0.0, 1.0) if clip else pedal


def brake(params: BusParameters, speed, acceleration, road_grade=0.0, clip=False):
    """Fig 7.6: -F_T / (mu m g) where F_T < 0, else 0 (fraction)."""
    f_t = tractive_force(params.vehicle, speed, acceleration, road_grade)
    pedal = np.maximum(-f_t, 0.0) / params.vehicle.max_braking_force
    return np.clip(pedal, 0.0, 1.0) if clip else pedal


def accelerator_linear(params: BusParameters, speed, acceleration, road_grade=0.0, clip=False):
    """The linear accelerator model's pedal: T_T(v, a) / max_tractive_torque(v), 0 where T_T <= 0."""
    t_t = tractive_torque(params.vehicle, speed, acceleration, road_grade)
    pedal = np.maximum(t_t, 0.0) / np.asarray(max_tractive_torque(params, speed), dtype=float)
    return np.clip(pedal, 0.0, 1.0) if clip else pedal


def signed_pedal(params: BusParameters, speed, acceleration, road_grade=0.0):
    """The signed pedal compression the plant needs: +accelerator_linear or -brake, in [-1, 1]."""
    return np.clip(accelerator_linear(params, speed, acceleration, road_grade)
                   - brake(params, speed, acceleration, road_grade), -1.0, 1.0)


def zero_brake_deceleration(params: BusParameters, speed, road_grade=0.0) -> np.ndarray:
    """Deceleration (m/s^2, > 0) that rolling + drag (+ grade) give alone: the edge of fig 7.6's
    zero region (brake = 0 for any deceleration up to this)."""
    return np.asarray(road_load(params.vehicle, speed, road_grade).total, dtype=float) / params.vehicle.mass


@dataclass(frozen=True)
class PedalMaps:
    speed: np.ndarray  # m/s, (n_v,)
    acceleration: np.ndarray  # m/s^2, (n_a,)
    accelerator_power: np.ndarray  # (n_a, n_v)
    accelerator_linear: np.ndarray  # (n_a, n_v)
    brake: np.ndarray  # (n_a, n_v)


def pedal_maps(params: BusParameters, speed=None, acceleration=None) -> PedalMaps:
    """The three maps on a grid (default 0-80 km/h x -2..2 m/s^2, flat road)."""
    v = np.linspace(0.0, 80.0 * KMH, 81) if speed is None else np.asarray(speed, float)
    a = np.linspace(-2.0, 2.0, 81) if acceleration is None else np.asarray(acceleration, float)
    V, A = np.meshgrid(v, a)
    return PedalMaps(speed=v, acceleration=a, accelerator_power=accelerator_power(params, V, A),
                     accelerator_linear=accelerator_linear(params, V, A), brake=brake(params, V, A))


def plot_pedal_maps(params: BusParameters, directory) -> list[Path]:
    """docs/figures/pedal_accelerator.png (fig 7.5 + the linear-model map) and pedal_brake.png (fig 7.6)."""
    plt = pyplot()  # the backend is the caller's (the CLI: Agg)

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    maps = pedal_maps(params, acceleration=np.linspace(0.0, 2.0, 81))
    vk = maps.speed / KMH
    levels = np.linspace(0, 100, 11)
    out = []
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    for ax, data, title in ((axes[0], maps.accelerator_power, "fig 7.5: F_T v / P_avail(v)"),
                            (axes[1], maps.accelerator_linear, "linear model: T_T / T_max(v)")):
        cs = ax.contourf(vk, maps.acceleration, np.clip(data, 0, 1) * 100, levels=levels, cmap="viridis")
        lines = ax.contour(vk, maps.acceleration, data * 100, levels=[10, 30, 50, 70, 100], colors="w",
                           linewidths=0.8)
        ax.clabel(lines, fmt="%g %%", fontsize=8)
        ax.plot([40], [0.6], "r+", ms=12, mew=2)
        ax.set_xlabel("vehicle velocity (km/h)")
        ax.set_ylabel("acceleration (m/s$^2$)")
        ax.set_title(f"accelerator pedal, {title}")
    fig.colorbar(cs, ax=axes, label="accelerator pedal (%), clipped at 100")
    path = directory / "pedal_accelerator.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    out.append(path)

    maps = pedal_maps(params, acceleration=np.linspace(-3.0, 0.0, 121))
    fig, ax = plt.subplots(figsize=(7, 4.8), constrained_layout=True)
    cs = ax.contourf(vk, maps.acceleration, maps.brake * 100, levels=np.linspace(0, 45, 10), cmap="magma_r")
    ax.plot(vk, -zero_brake_deceleration(params, maps.speed), "c-", lw=2,
            label="zero-brake edge: rolling + drag suffice above it")
    ax.set_xlabel("vehicle velocity (km/h)")
    ax.set_ylabel("acceleration (m/s$^2$)")
    ax.set_title(f"brake pedal, fig 7.6: -F_T / (mu m g), mu m g = {params.vehicle.max_braking_force / 1e3:.1f} kN")
    ax.legend(loc="lower right", fontsize=8)
    fig.colorbar(cs, ax=ax, label="brake pedal (%)")
    path = directory / "pedal_brake.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    out.append(path)
    return out


def main(argv=None) -> int:
    """python -m hhbus_driver.pedal_maps [figure directory] (default docs/figures)."""
    import sys
    argv = sys.argv[1:] if argv is None else argv
    directory = argv[0] if argv else Path(__file__).resolve().parents[4] / "docs" / "figures"
    params = load_parameters()
    for path in plot_pedal_maps(params, directory):
        print(path)
    for v_kmh, a in ((40.0, 0.6), (20.0, 0.6), (40.0, 0.0), (60.0, 0.5)):
        v = v_kmh * KMH
        print(f"v = {v_kmh:g} km/h, a = {a:g} m/s^2: fig 7.5 {100 * float(accelerator_power(params, v, a)):.1f} %, "
              f"linear model {100 * float(accelerator_linear(params, v, a)):.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
