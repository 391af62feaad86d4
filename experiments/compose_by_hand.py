"""Compose the loop by hand with DiagramBuilder, without build_closed_loop.

The public systems are ordinary Drake systems: wire them yourself, swap a block
(here the LQR for the MPC, with the same ports), and log with LogVectorOutput.

    python -m drake_quad_experiments.compose_by_hand [--controller mpc|lqr] [--duration 10]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

import drake_quad as dq


def fly_by_hand(*, controller: str = "mpc", target=(1.0, 1.0, 1.0), offset=(0.0, 0.5, 0.0),
                noise_std: float = 0.01, duration: float = 10.0, seed: int = 0) -> dict:
    """Hover at the origin → ``target`` (m) with an offset on the measured position.
    Returns the logged arrays: t (T,), state (T×12), d_hat (T×3), u (T×4)."""
    params = dq.QuadrotorParams()
    model = dq.hover_linear_model(params, dt=0.1)

    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("plant", dq.QuadrotorPlant(params))
    if controller == "mpc":
        ctrl = builder.AddNamedSystem("controller", dq.MpcController(model, dq.MpcConfig(horizon=10, terminal="cost",
                                                                                          beta=4.0)))
    else:
        ctrl = builder.AddNamedSystem("controller", dq.LqrController(model))  # same ports
    sensor = builder.AddNamedSystem("sensor", dq.OutputSensor(model, offset=offset, noise_std=noise_std, seed=seed))
    observer = builder.AddNamedSystem("observer", dq.DisturbanceObserver(model, L=0.1))
    ots = builder.AddNamedSystem("ots", dq.OptimalTargetSelection(model))
    reference = builder.AddNamedSystem("reference", ConstantVectorSource(np.asarray(target, float)))

    state = plant.get_output_port_state()
    builder.Connect(reference.get_output_port(), ots.get_input_port_y_ref())
    builder.Connect(state, sensor.get_input_port_state())
    builder.Connect(sensor.get_output_port_y(), observer.get_input_port_y())
    builder.Connect(state, observer.get_input_port_state())
    builder.Connect(observer.get_output_port_d_hat(), ots.get_input_port_d_hat())
    builder.Connect(ots.get_output_port_x_ref(), ctrl.get_input_port_x_ref())
    builder.Connect(ots.get_output_port_u_ref(), ctrl.get_input_port_u_ref())
    builder.Connect(state, ctrl.get_input_port_state())
    builder.Connect(ctrl.get_output_port_u(), plant.get_input_port_u())
    # plant.external_force is left unconnected: zero.

    state_log = LogVectorOutput(state, builder, model.dt)
    dhat_log = LogVectorOutput(observer.get_output_port_d_hat(), builder, model.dt)
    u_log = LogVectorOutput(ctrl.get_output_port_u(), builder, model.dt)
    diagram = builder.Build()

    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    context = simulator.get_context()
    state = state_log.FindLog(context)
    return {"t": state.sample_times(), "state": state.data().T, "d_hat": dhat_log.FindLog(context).data().T,
            # The logger reads the held input before each tick's update: sample k+1 is u_k.
            "u": u_log.FindLog(context).data().T[1:]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controller", choices=["mpc", "lqr"], default="mpc")
    p.add_argument("--duration", type=float, default=10.0, help="simulated time, s")
    a = p.parse_args(argv)
    logs = fly_by_hand(controller=a.controller, duration=a.duration)
    p_end, d_end = logs["state"][-1, :3], logs["d_hat"][-1]
    print(f"{a.controller}: final position {np.round(p_end, 3)} m (target [1, 1, 1] − d = [1, 0.5, 1]), "
          f"d̂ = {np.round(d_end, 3)} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
