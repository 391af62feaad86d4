"""Which integrator the nonlinear plant's flights get by default: a measured study (issue 21).

Every candidate Drake ``SimulatorConfig`` (``CANDIDATES``) flies the three standard flights
(``standard_flights``: a fixed target, the paper's Lissajous path, a min-snap flight along
the reference) and, with ``--section5``, every nonlinear-plant flight of the §V studies
(``section5_flights``). Each flight is compared with a tight reference solution of the same
scenario (``REFERENCE``: RK5, error-controlled at accuracy 1e-12) and reported with:

* ``position_error``: the largest ‖p − p_ref‖ over the flight's ticks, m;
* ``input_error``: the largest |u − u_ref| over the ticks, as a fraction of the input range;
* ``steps`` and ``derivatives``: the integrator's steps and derivative evaluations;
* ``cpu_s``: the CPU time of ``simulate_loop`` (building the loop excluded: it does not
  depend on the integrator), the median of ``repeats`` interleaved runs, BLAS on one thread.

A candidate is acceptable when every flight stays within ``TOLERANCE`` (1e-6 m) of the
reference. docs/performance.md has the table and the choice.

    python -m drake_quad_experiments.integrator_study [--out results/integrator_study.json] [--repeats 3]
                                           [--section5] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import SimulatorConfig

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.io.result_files import atomic_write_bytes, jsonable
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.simulation.closed_loop import build_closed_loop, make_simulator, simulate_loop
from drake_quad.simulation.scenario import DEFAULT_SIMULATOR_CONFIG, ControllerSpec, DisturbanceSpec, PathSpec, Scenario

TOLERANCE = 1e-6  # m, the largest position difference to the reference a default may make
REFERENCE = {"integration_scheme": "runge_kutta5", "accuracy": 1e-12, "use_error_control": True,
             "max_step_size": 0.1}
# name → SimulatorConfig fields; "fixed" candidates take steps of max_step_size (the control
# period dt = 0.1 s, or half of it), the others are error-controlled at the given accuracy.
CANDIDATES = {
    "rk3 1e-4": {"integration_scheme": "runge_kutta3", "accuracy": 1e-4},
    "rk3 1e-6": {"integration_scheme": "runge_kutta3", "accuracy": 1e-6},
    "rk3 1e-8": {"integration_scheme": "runge_kutta3", "accuracy": 1e-8},
    "rk5 1e-6": {"integration_scheme": "runge_kutta5", "accuracy": 1e-6},
    "rk5 1e-8": {"integration_scheme": "runge_kutta5", "accuracy": 1e-8},
    "rk5 1e-10": {"integration_scheme": "runge_kutta5", "accuracy": 1e-10},
    "rk5 fixed 0.1 s": {"integration_scheme": "runge_kutta5", "use_error_control": False, "max_step_size": 0.1},
    "rk5 fixed 0.05 s": {"integration_scheme": "runge_kutta5", "use_error_control": False, "max_step_size": 0.05},
}
SMOKE_CANDIDATES = ("rk3 1e-6", "rk5 1e-8")


def config(fields: dict) -> SimulatorConfig:
    """A SimulatorConfig: ``fields`` over error control with steps of at most 0.1 s."""
    return SimulatorConfig(**{"max_step_size": 0.1, "use_error_control": True, **fields})


def standard_flights(*, smoke: bool = False) -> dict[str, Scenario]:
    """The three flights of issue 21 (shorter with ``smoke``)."""
    return {
        "fixed target [1, 1, 1], N = 10, cost, β = 4, noise 0.01, 10 s": Scenario(
            target=(1.0, 1.0, 1.0), duration=2.0 if smoke else 10.0, noise_std=0.01,
            controller=ControllerSpec(mpc=MpcConfig(horizon=10, terminal="cost", beta=4.0))),
        "the paper's Lissajous, bang-bang, N = 5, cost, β = 4, 122 s": Scenario(
            path=PathSpec(shape="lissajous", profile="bang_bang"), duration=3.0 if smoke else None,
            controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost", beta=4.0))),
        "figure-eight min-snap 2 m/s, feed-forward along the reference, force model": Scenario(
            path=PathSpec(shape="figure_eight", profile="min_snap", v_max=2.0, a_max=3.0), discretization="zoh",
            duration=3.0 if smoke else None,
            controller=ControllerSpec(tracking="feedforward", model="along_reference",
                                      mpc=MpcConfig(horizon=10, terminal="cost")),
            disturbance=DisturbanceSpec(model="input")),
    }


def section5_flights() -> dict[str, Scenario]:
    """Every nonlinear-plant flight of the §V studies (as ``drake-quad reproduce`` flies them)."""
    from . import fig04_05_horizon, fig06_07_mpc_vs_lqr, fig08_09_beta, fig11_13_disturbance, fig14_17_paths, robustness

    flights = {}
    for name, module in (("fig04_05", fig04_05_horizon), ("fig06_07", fig06_07_mpc_vs_lqr),
                         ("fig08_09", fig08_09_beta)):
        for i, s in enumerate(module.scenarios(smoke=False)):
            flights[f"{name} #{i}"] = s
    for key in fig11_13_disturbance.FLIGHTS:
        flights[f"fig11_13 {key}"] = fig11_13_disturbance.scenario(*key, duration=fig11_13_disturbance.DURATION)
    for shape, setting, plant in fig14_17_paths.runs(smoke=False):
        flights[f"fig14_17 {shape} {setting} {plant}"] = fig14_17_paths.scenario_for(shape, setting, plant)
    for condition in robustness.CONDITIONS:
        for model in robustness.MODELS:
            flights[f"robustness {condition} {model}"] = robustness.scenario(condition, model,
                                                                               duration=robustness.DURATION)
    return {name: s for name, s in flights.items() if s.plant == "nonlinear"}


@dataclass
class Flight:
    state: np.ndarray
    u: np.ndarray
    cpu_s: float
    steps: int
    derivatives: int
    verdict: str


def fly(scenario: Scenario, fields: dict) -> Flight:
    """Fly ``scenario`` with the SimulatorConfig of ``fields``; the CPU time is the simulation's."""
    loop = build_closed_loop(scenario.replace(simulator_config=config(fields)), log_plan=False)
    simulator = make_simulator(loop)
    start = time.process_time()
    result = simulate_loop(loop, simulator=simulator)
    cpu = time.process_time() - start
    integrator = simulator.get_integrator()
    return Flight(state=result.state, u=result.u, cpu_s=cpu, steps=integrator.get_num_steps_taken(),
                  derivatives=integrator.get_num_derivative_evaluations(), verdict=result.metrics["verdict"])


def _difference(a: Flight, reference: Flight, u_range: np.ndarray) -> tuple[float, float]:
    if a.state.shape != reference.state.shape:  # a watchdog stop at another tick
        return float("inf"), float("inf")
    position = float(np.max(np.linalg.norm(a.state[:, :3] - reference.state[:, :3], axis=1)))
    return position, float(np.max(np.abs(a.u - reference.u) / u_range))


def study(flights: dict[str, Scenario], candidates: dict[str, dict], *, repeats: int = 1, progress=None) -> dict:
    """Fly every flight with the reference and every candidate (``repeats`` times each,
    interleaved: every repeat flies all candidates in a rotated order); returns
    {"rows": [...], "summary": {candidate: ...}, "tolerance_m", "reference"}."""
    model = hover_linear_model()
    u_range = model.u_upper - model.u_lower
    rows = []
    names = list(candidates)
    for flight_name, scenario in flights.items():
        reference = fly(scenario, REFERENCE)
        cpu = {name: [] for name in names}
        last: dict[str, Flight] = {}
        for r in range(repeats):
            for name in names[r % len(names):] + names[:r % len(names)]:
                last[name] = fly(scenario, candidates[name])
                cpu[name].append(last[name].cpu_s)
        for name in names:
            position, inputs = _difference(last[name], reference, u_range)
            rows.append({"flight": flight_name, "candidate": name, "position_error_m": position,
                         "input_error": inputs, "steps": last[name].steps, "derivatives": last[name].derivatives,
                         "cpu_s": statistics.median(cpu[name]), "verdict": last[name].verdict,
                         "reference_verdict": reference.verdict, "ticks": int(reference.state.shape[0])})
        if progress is not None:
            progress(flight_name)
    summary = {}
    for name in names:
        mine = [r for r in rows if r["candidate"] == name]
        summary[name] = {"max_position_error_m": max(r["position_error_m"] for r in mine),
                         "max_input_error": max(r["input_error"] for r in mine),
                         "total_cpu_s": sum(r["cpu_s"] for r in mine),
                         "within_tolerance": all(r["position_error_m"] <= TOLERANCE for r in mine),
                         "verdicts_unchanged": all(r["verdict"] == r["reference_verdict"] for r in mine)}
    return {"rows": rows, "summary": summary, "tolerance_m": TOLERANCE, "reference": REFERENCE,
            "candidates": candidates, "default": DEFAULT_SIMULATOR_CONFIG}


def table(result: dict) -> str:
    """The rows as a Markdown table, flight by flight."""
    lines = [r"| flight | candidate | max ‖Δp‖ (m) | max \|Δu\| / range | steps | derivatives | CPU (s) |",
             "|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        lines.append(f"| {r['flight']} | {r['candidate']} | {r['position_error_m']:.1e} | {r['input_error']:.1e} | "
                     f"{r['steps']} | {r['derivatives']} | {r['cpu_s']:.2f} |")
    lines += ["", r"| candidate | worst ‖Δp‖ (m) | worst \|Δu\| / range | total CPU (s) | within 1e-6 m | verdicts |",
              "|---|---|---|---|---|---|"]
    for name, s in result["summary"].items():
        lines.append(f"| {name} | {s['max_position_error_m']:.1e} | {s['max_input_error']:.1e} | "
                     f"{s['total_cpu_s']:.2f} | {'yes' if s['within_tolerance'] else 'no'} | "
                     f"{'same' if s['verdicts_unchanged'] else 'changed'} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument("--out", default=None, help="write the rows as JSON to this file")
    p.add_argument("--repeats", type=int, default=3, help="interleaved runs per candidate (the CPU time's median)")
    p.add_argument("--section5", action="store_true", help="also every nonlinear flight of the §V studies")
    p.add_argument("--smoke", action="store_true", help="short flights, two candidates, one repeat (seconds)")
    p.add_argument("--candidates", nargs="+", choices=list(CANDIDATES), metavar="NAME",
                   help=f"fly only these candidates ({', '.join(CANDIDATES)})")
    p.add_argument("--only-section5", action="store_true", help="the §V flights without the standard ones")
    a = p.parse_args(argv)
    from threadpoolctl import threadpool_limits
    flights = {} if a.only_section5 else standard_flights(smoke=a.smoke)
    names = SMOKE_CANDIDATES if a.smoke else (a.candidates or list(CANDIDATES))
    candidates = {k: CANDIDATES[k] for k in names}
    if (a.section5 or a.only_section5) and not a.smoke:
        flights.update(section5_flights())
    with threadpool_limits(1):
        result = study(flights, candidates, repeats=1 if a.smoke else a.repeats,
                       progress=lambda name: print(f"  flown: {name}", flush=True))
    print(table(result))
    if a.out:
        atomic_write_bytes(Path(a.out), json.dumps(jsonable(result), indent=1).encode())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
