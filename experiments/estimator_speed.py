"""How fast the force observer estimates a wind step and a mass error: designed gain vs fixed L.

The loop is composed by hand (``DiagramBuilder``, no ``build_closed_loop``): the nonlinear
plant hovering at [0, 0, 1] m, a ``StateSensor`` between it and everything that reads the
state, the MPC (N = 10, terminal cost, ZOH hover model, a flat reference per stage from
``TrackingReference``) and the force observer with its thrust offset
(``InputDisturbanceObserver(..., thrust_offset=True)``), whose d̂ and δT̂ feed the MPC and
the reference. Two disturbances, each alone:

* ``wind``: a world force [F, 0, 0] that appears at t = 1 s (F = 1 N, 16 % of the weight);
  the estimate is ŵ_x, the truth F;
* ``mass``: a plant heavier than the controller's model by 10 % from t = 0; the estimate is
  the thrust offset δT̂, the truth −Δm·g (the thrust the model is short of in hover).

Time to estimate: from the onset until the estimate stays within 10 % of the truth for the
rest of the flight (``None`` if it is not within 10 % at the end), and until it first comes
within 10 % (with state noise a fast gain gets there early and leaves again). Gains: the paper's L = 0.1,
L = 0.5, and the Kalman gain of ``design_observer_gain`` with ``EstimatorSpec()``'s
defaults and the sensor's own noise as ``measurement_std``; each without state noise and with
``NOISE`` (seeded). The estimate's standard deviation over the flight's last 3 s (the error
about the truth there) is reported beside the time.

    python -m drake_quad_experiments.estimator_speed [--smoke] [--out numbers.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_quad.control.mpc import MpcController
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.estimation.observer import InputDisturbanceObserver
from drake_quad.estimation.observer_design import EstimatorSpec, design_observer_gain
from drake_quad.estimation.state_sensor import StateSensor
from drake_quad.io.result_files import atomic_write_bytes, jsonable
from drake_quad.model.input_delay import InputDelay
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.motor_lag import MotorLag
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.plant import QuadrotorPlant
from drake_quad.model.rotor_drag import add_rotor_drag
from drake_quad.reference.tracking_reference import TrackingReference
from drake_quad.reference.trajectories import constant_reference

DT = 0.1  # s
HORIZON = 10
TARGET = (0.0, 0.0, 1.0)  # m
WIND = 1.0  # N, along x
WIND_ONSET = 1.0  # s
MASS_SCALE = 1.1
NOISE = (0.005, 0.02, 0.005, 0.01)  # m, m/s, rad, rad/s
TOLERANCE = 0.1  # of the true value
DURATION = 12.0  # s
SMOKE_DURATION = 3.0  # s
TAIL = 3.0  # s: the window of the estimate's spread
GAINS = ("L = 0.1", "L = 0.5", "designed")
DISTURBANCES = ("wind", "mass")


@dataclass(frozen=True)
class Flight:
    """One flight's estimate: t (T,), estimate (T,) and its truth, the onset (s), the true
    position's distance from the target (T,), m, and the commanded thrust u1 (T,), N."""

    t: np.ndarray
    estimate: np.ndarray
    truth: float
    onset: float
    position_error: np.ndarray
    thrust: np.ndarray


def gain_for(name: str, model, state_noise_std) -> np.ndarray:
    """The 3×3 observer gain a column of the table uses."""
    if name == "designed":
        spec = EstimatorSpec().with_measurement_std(state_noise_std)
        return design_observer_gain(model, spec, thrust_offset=True)
    return float(name.split("=")[1]) * np.eye(3)


def fly(disturbance: str, gain, *, state_noise_std=(0.0,) * 4, duration: float = DURATION, seed: int = 0,
        params: QuadrotorParams | None = None, rotor_drag=None, motor_time_constant: float = 0.0,
        input_delay: float = 0.0) -> Flight:
    """Hover at TARGET under one disturbance ("wind" or "mass") with the observer gain ``gain``
    (scalar or 3×3); returns the estimate of the disturbed component and its truth.

    ``rotor_drag`` (3,), ``motor_time_constant`` (s) and ``input_delay`` (s) add the vehicle's
    unmodelled dynamics between the controller and the plant (0 / None: left out), wired as
    the closed loop will: controller u → InputDelay → MotorLag → plant u; plant state →
    RotorDrag → Adder(+ wind) → plant external_force."""
    nominal = QuadrotorParams() if params is None else params
    true = dataclasses.replace(nominal, mass=nominal.mass * MASS_SCALE) if disturbance == "mass" else nominal
    model = hover_linear_model(nominal, dt=DT, discretization="zoh")

    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("plant", QuadrotorPlant(true))
    force = WIND if disturbance == "wind" else 0.0
    wind = PiecewisePolynomial.ZeroOrderHold([0.0, WIND_ONSET, duration + 1.0],
                                             np.array([[0.0, force, force], [0.0] * 3, [0.0] * 3]))
    wind_source = builder.AddNamedSystem("wind", TrajectorySource(wind))
    sensor = builder.AddNamedSystem("state_sensor", StateSensor(state_noise_std, period=DT, seed=seed))
    reference = builder.AddNamedSystem("tracking_reference", TrackingReference(
        constant_reference(TARGET, duration + 1.0), model, horizon=HORIZON, disturbance_model="input"))
    controller = builder.AddNamedSystem("controller", MpcController(
        model, MpcConfig(horizon=HORIZON, terminal="cost", preview=True)))
    observer = builder.AddNamedSystem("observer", InputDisturbanceObserver(model, gain, thrust_offset=True))

    add_rotor_drag(builder, plant, wind_source.get_output_port(), () if rotor_drag is None else rotor_drag, params=true)
    applied = controller.get_output_port_u()
    if input_delay > 0.0:
        delay = builder.AddNamedSystem("input_delay", InputDelay(input_delay, period=DT, params=nominal))
        builder.Connect(applied, delay.get_input_port_u())
        applied = delay.get_output_port_u_delayed()
    if motor_time_constant > 0.0:
        lag = builder.AddNamedSystem("motor_lag", MotorLag(motor_time_constant, params=true,
                                                           initial_input=nominal.hover_input))
        builder.Connect(applied, lag.get_input_port_u())
        applied = lag.get_output_port_u_applied()
    builder.Connect(plant.get_output_port_state(), sensor.get_input_port_state())
    measured = sensor.get_output_port_measured_state()
    builder.Connect(measured, controller.get_input_port_state())
    builder.Connect(measured, observer.get_input_port_state())
    builder.Connect(applied, plant.get_input_port_u())
    builder.Connect(controller.get_output_port_u(), observer.get_input_port_u())
    builder.Connect(reference.get_output_port_x_ref(), controller.get_input_port_x_ref())
    builder.Connect(reference.get_output_port_u_ref(), controller.get_input_port_u_ref())
    builder.Connect(observer.get_output_port_d_hat(), controller.get_input_port_disturbance_force())
    builder.Connect(observer.get_output_port_d_hat(), reference.get_input_port_d_hat())
    offset = observer.get_output_port_input_disturbance()
    builder.Connect(offset, controller.get_input_port_input_disturbance())
    builder.Connect(offset, reference.get_input_port_input_disturbance())
    # The observer's outputs are direct feedthrough: a log at t_k shows the estimate of tick k.
    force_log = LogVectorOutput(observer.get_output_port_d_hat(), builder, DT)
    offset_log = LogVectorOutput(offset, builder, DT)
    state_log = LogVectorOutput(plant.get_output_port_state(), builder, DT)
    u_log = LogVectorOutput(controller.get_output_port_u(), builder, DT)
    diagram = builder.Build()

    simulator = Simulator(diagram)
    ApplySimulatorConfig(SimulatorConfig(integration_scheme="runge_kutta3", accuracy=1e-6, max_step_size=DT,
                                         use_error_control=True), simulator)
    context = simulator.get_mutable_context()
    x0 = np.zeros(12)
    x0[:3] = TARGET
    plant.GetMyMutableContextFromRoot(context).SetContinuousState(x0)
    simulator.AdvanceTo(duration)
    logs = {"position_error": np.linalg.norm(state_log.FindLog(context).data()[:3].T - TARGET, axis=1),
            # the logger reads the held input before each tick's update: sample k + 1 is u_k
            "thrust": np.append(u_log.FindLog(context).data()[0, 1:], np.nan)}
    if disturbance == "wind":
        log = force_log.FindLog(context)
        return Flight(t=log.sample_times(), estimate=log.data()[0], truth=WIND, onset=WIND_ONSET, **logs)
    log = offset_log.FindLog(context)
    return Flight(t=log.sample_times(), estimate=log.data()[0], truth=-(true.mass - nominal.mass) * nominal.gravity,
                  onset=0.0, **logs)


def time_to_estimate(flight: Flight, tolerance: float = TOLERANCE) -> float | None:
    """From the onset until the estimate stays within ``tolerance``·|truth| of the truth, s;
    None if it is outside at the end."""
    after = flight.t >= flight.onset - 1e-9
    t, err = flight.t[after], np.abs(flight.estimate[after] - flight.truth)
    outside = np.flatnonzero(err > tolerance * abs(flight.truth))
    if outside.size == 0:
        return 0.0
    if outside[-1] == t.size - 1:
        return None
    return float(t[outside[-1] + 1] - flight.onset)


def time_to_first_reach(flight: Flight, tolerance: float = TOLERANCE) -> float | None:
    """From the onset until the estimate first comes within ``tolerance``·|truth| of the
    truth, s (with state noise it may leave again: ``time_to_estimate`` waits for good); None
    if it never does."""
    after = flight.t >= flight.onset - 1e-9
    t, err = flight.t[after], np.abs(flight.estimate[after] - flight.truth)
    inside = np.flatnonzero(err <= tolerance * abs(flight.truth))
    return None if inside.size == 0 else float(t[inside[0]] - flight.onset)


def tail_spread(flight: Flight, tail: float = TAIL) -> float:
    """The estimate's RMS error about the truth over the last ``tail`` seconds, in N."""
    late = flight.t >= flight.t[-1] - tail
    return float(np.sqrt(np.mean((flight.estimate[late] - flight.truth) ** 2)))


def thrust_jitter(flight: Flight, tail: float = TAIL) -> float:
    """The standard deviation of the commanded thrust u1 over the last ``tail`` seconds, N:
    what the estimate's noise costs the motors."""
    late = (flight.t >= flight.t[-1] - tail) & np.isfinite(flight.thrust)
    return float(np.std(flight.thrust[late]))


def estimate_rms_error(flight: Flight) -> float:
    """The estimate's RMS error about the truth from the onset to the end, relative to |truth|:
    what a Kalman filter minimises (the transient and the noise together)."""
    after = flight.t >= flight.onset - 1e-9
    return float(np.sqrt(np.mean((flight.estimate[after] - flight.truth) ** 2)) / abs(flight.truth))


def _row(disturbance, noise, name, gain, flight) -> dict:
    after = flight.t >= flight.onset - 1e-9
    return {"disturbance": disturbance, "state_noise_std": list(noise), "gain": name,
            "gain_diagonal": np.diag(gain).tolist(), "truth": flight.truth,
            "time_to_10_percent": time_to_estimate(flight), "first_within_10_percent": time_to_first_reach(flight),
            "tail_rms_error": tail_spread(flight),
            "estimate_rms_error": estimate_rms_error(flight),
            "position_rmse": float(np.sqrt(np.mean(flight.position_error[after] ** 2))),
            "thrust_jitter": thrust_jitter(flight)}


def measure(*, smoke: bool = False, seed: int = 0) -> list[dict]:
    """One row per (disturbance, noise, gain): time to within 10 % (s or None), the last 3 s'
    RMS error (N), the relative RMS error after the onset, the position RMSE (m), the gain's
    diagonal."""
    duration = SMOKE_DURATION if smoke else DURATION
    model = hover_linear_model(dt=DT, discretization="zoh")
    rows = []
    for disturbance in DISTURBANCES:
        for noise in ((0.0,) * 4, NOISE):
            for name in GAINS:
                gain = gain_for(name, model, noise)
                flight = fly(disturbance, gain, state_noise_std=noise, duration=duration, seed=seed)
                rows.append(_row(disturbance, noise, name, gain, flight))
    return rows


SWEEP_RATES = (0.05, 0.1, 0.2, 0.3, 0.5, 1.0)  # N/√s
SWEEP_NOISE_SCALES = (0.5, 1.0, 2.0)  # × NOISE


def sweep(*, rates=SWEEP_RATES, noise_scales=SWEEP_NOISE_SCALES, seeds=(0, 1, 2), smoke: bool = False) -> list[dict]:
    """How ``EstimatorSpec.disturbance_rate_std`` was chosen: the designed gain (the sensor's
    noise declared) at each rate and noise level, one row per (rate, noise scale) with the
    relative estimate RMS error after the onset averaged over both disturbances and the seeds."""
    duration = SMOKE_DURATION if smoke else DURATION
    model = hover_linear_model(dt=DT, discretization="zoh")
    rows = []
    for scale in noise_scales:
        noise = tuple(scale * np.asarray(NOISE))
        for rate in rates:
            spec = EstimatorSpec(disturbance_rate_std=rate, measurement_std=noise)
            gain = design_observer_gain(model, spec, thrust_offset=True)
            errors, times = [], []
            for disturbance in DISTURBANCES:
                for seed in seeds:
                    flight = fly(disturbance, gain, state_noise_std=noise, duration=duration, seed=seed)
                    errors.append(estimate_rms_error(flight))
                    times.append(time_to_estimate(flight))
            rows.append({"disturbance_rate_std": rate, "noise_scale": scale, "gain_diagonal": np.diag(gain).tolist(),
                         "estimate_rms_error": float(np.mean(errors)),
                         "settled_share": float(np.mean([t is not None for t in times]))})
    return rows


def table(rows: list[dict]) -> str:
    """The rows as a Markdown table."""
    lines = ["| disturbance | state noise | gain | L (diagonal) | first within 10 % | within 10 % for good | "
             f"estimate RMS error, last {TAIL:g} s | relative RMS error after onset | position RMSE | thrust jitter "
             f"(std of u1, last {TAIL:g} s) |", "|---|---|---|---|---|---|---|---|---|---|"]

    def seconds(time):
        return "never" if time is None else f"{time:.1f} s"

    for r in rows:
        noise = "none" if not any(r["state_noise_std"]) else str(tuple(r["state_noise_std"]))
        lines.append(f"| {r['disturbance']} | {noise} | {r['gain']} | {np.round(r['gain_diagonal'], 3).tolist()} | "
                     f"{seconds(r['first_within_10_percent'])} | {seconds(r['time_to_10_percent'])} | "
                     f"{r['tail_rms_error']:.3f} N | "
                     f"{r['estimate_rms_error']:.3f} | {100 * r['position_rmse']:.2f} cm | "
                     f"{r['thrust_jitter']:.3f} N |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--smoke", action="store_true", help=f"{SMOKE_DURATION:g} s flights instead of {DURATION:g} s")
    p.add_argument("--seed", type=int, default=0, help="the state noise's seed")
    p.add_argument("--sweep", action="store_true", help="instead, the sweep that chose disturbance_rate_std")
    p.add_argument("--out", help="write the rows as JSON to this file")
    a = p.parse_args(argv)
    if a.sweep:
        rows = sweep(smoke=a.smoke)
        print("| σ_w (N/√s) | noise × | L (diagonal) | relative RMS error | settled |\n|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['disturbance_rate_std']:g} | {r['noise_scale']:g} | "
                  f"{np.round(r['gain_diagonal'], 3).tolist()} | {r['estimate_rms_error']:.3f} | "
                  f"{r['settled_share']:.0%} |")
    else:
        rows = measure(smoke=a.smoke, seed=a.seed)
        print(table(rows))
    if a.out:
        atomic_write_bytes(a.out, (json.dumps(jsonable(rows), indent=1) + "\n").encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
