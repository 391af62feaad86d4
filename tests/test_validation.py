"""The checks of drake_quad/io/validation.py as the systems use them: a NaN or Inf at a port is an error of
that system naming the port; a diverged plant state is named; the float-only checks leave the other scalar
types alone."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_quad.control.lqr import LqrController
from drake_quad.control.mpc import MpcController
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.control.target_selection import OptimalTargetSelection
from drake_quad.estimation.observer import DisturbanceObserver, InputDisturbanceObserver
from drake_quad.estimation.sensor import OutputSensor
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.linear_plant import LinearQuadrotorPlant
from drake_quad.model.plant import QuadrotorPlant

MODEL = hover_linear_model()


# ----------------------------------------------------------------------------
# NaN or Inf at a port: an error from that system, naming the port
# ----------------------------------------------------------------------------


def _tick(system, context, t: float = 0.07) -> None:
    """Run the system's updates at t = 0 (and the linear plant's at dt/2)."""
    Simulator(system, context).AdvanceTo(t)


def _fixed(system, values: dict):
    context = system.CreateDefaultContext()
    for name, value in values.items():
        system.GetInputPort(name).FixValue(context, np.asarray(value, float))
    return context


CONTROLLER_INPUTS = {"state": np.zeros(12), "x_ref": np.r_[1.0, 1.0, 1.0, np.zeros(9)], "u_ref": MODEL.u_op,
                     "disturbance_force": np.zeros(3)}

SYSTEMS = {
    # name: (factory, valid inputs, how to make it read them)
    "MpcController": (lambda: MpcController(MODEL, MpcConfig(horizon=3, terminal="cost")), CONTROLLER_INPUTS, "tick"),
    "LqrController": (lambda: LqrController(MODEL, horizon=3), CONTROLLER_INPUTS, "tick"),
    "OptimalTargetSelection": (lambda: OptimalTargetSelection(MODEL), {"y_ref": [1.0, 1.0, 1.0], "d_hat": np.zeros(3)},
                               "x_ref"),
    "DisturbanceObserver": (lambda: DisturbanceObserver(MODEL), {"y": np.zeros(3), "state": np.zeros(12)}, "d_hat"),
    "InputDisturbanceObserver": (lambda: InputDisturbanceObserver(MODEL), {"state": np.zeros(12), "u": MODEL.u_op},
                                 "tick"),
    "OutputSensor": (lambda: OutputSensor(MODEL, noise_std=0.01), {"state": np.zeros(12)}, "y"),
    "QuadrotorPlant": (lambda: QuadrotorPlant(), {"u": MODEL.u_op, "external_force": np.zeros(3)}, "tick"),
    "LinearQuadrotorPlant": (lambda: LinearQuadrotorPlant(MODEL), {"u": MODEL.u_op, "external_force": np.zeros(3)},
                             "tick"),
}
PORT_CASES = [(name, port) for name, (_, inputs, _) in SYSTEMS.items() for port in inputs]


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("name,port", PORT_CASES, ids=[f"{n}.{p}" for n, p in PORT_CASES])
def test_a_non_finite_port_value_is_an_error_of_that_system_naming_the_port(name, port, bad):
    factory, inputs, read = SYSTEMS[name]
    system = factory()
    values = {k: np.array(v, float) for k, v in inputs.items()}
    values[port][len(values[port]) // 2] = bad
    context = _fixed(system, values)
    with pytest.raises(ValueError, match=rf"^{name}: input port '{port}' has a non-finite value"):
        if read == "tick":
            _tick(system, context)
        else:
            system.GetOutputPort(read).Eval(context)


def test_the_valid_inputs_of_the_port_table_raise_nothing():
    for _name, (factory, inputs, read) in SYSTEMS.items():
        system = factory()
        context = _fixed(system, inputs)
        _tick(system, context) if read == "tick" else system.GetOutputPort(read).Eval(context)


def test_a_diverged_plant_state_is_named():
    plant = QuadrotorPlant()
    context = _fixed(plant, {"u": MODEL.u_op})
    context.SetContinuousState(np.full(12, np.nan))
    with pytest.raises(ValueError, match=r"^QuadrotorPlant: state: the time derivative is not finite"):
        plant.EvalTimeDerivatives(context)


def test_the_plant_still_converts_to_autodiff_and_symbolic():
    """The float-only check must not touch the other scalar types."""
    from pydrake.symbolic import Variable
    from pydrake.systems.primitives import Linearize

    plant = QuadrotorPlant()
    context = _fixed(plant, {"u": MODEL.u_op, "external_force": np.zeros(3)})
    assert Linearize(plant, context).A().shape == (12, 12)
    symbolic = plant.ToSymbolic()
    sc = symbolic.CreateDefaultContext()
    symbolic.get_input_port(0).FixValue(sc, [Variable(f"u{i}") for i in range(4)])
    xdot = symbolic.EvalTimeDerivatives(sc).CopyToVector()
    assert "u0" in str(xdot[5])
