"""The yaw channel of a path (drake_quad/reference/yaw.py, target_yaw.py): closed forms, smoothness
and limits, the flat reference along a turning yaw against the plant, flights, and bad input."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from pydrake.polynomial import Polynomial
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput
from pydrake.trajectories import PiecewisePolynomial
from scipy.integrate import solve_ivp

from drake_quad import cli
from drake_quad.control.mpc import MpcController
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.control.target_selection import OptimalTargetSelection
from drake_quad.model.dynamics import quadrotor_dynamics
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.plant import QuadrotorPlant
from drake_quad.model.state import PITCH, ROLL, YAW
from drake_quad.reference.feasibility import ReferenceInfeasibleError, check_reference, reference_extremes
from drake_quad.reference.linearization import ReferenceLinearization
from drake_quad.reference.paths import circle_path, figure_eight_path, zigzag_path
from drake_quad.reference.sources import ReferencePreview
from drake_quad.reference.target_yaw import TargetYaw, hover_along_yaw, turned_targets
from drake_quad.reference.tracking_reference import TrackingReference, trajectory_reference
from drake_quad.reference.trajectories import ReferenceTrajectory, time_parametrize
from drake_quad.reference.yaw import (
    MAX_YAW,
    TURN_ACCELERATION,
    TURN_RATE,
    quintic_hermite,
    with_path_yaw,
    yaw_setting,
)
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.flight_setup import build_trajectory, check_scenario, initial_state
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, Scenario

PARAMS = QuadrotorParams()
MODEL = hover_linear_model(PARAMS, dt=0.1, discretization="zoh")
RADIUS, SPEED = 3.0, 2.0  # m, m/s
OMEGA = SPEED / RADIUS
FLY = ControllerSpec(tracking="feedforward", model="along_reference", mpc=MpcConfig(horizon=20, terminal="cost"))


def exact_circle(duration: float = 12.0, piece: float = 0.1) -> ReferenceTrajectory:
    """A counter-clockwise circle of RADIUS about the origin at constant SPEED from (RADIUS, 0, 0):
    degree-13 Taylor pieces of R·(cos ωt, sin ωt) (truncation error ~1e-25 m)."""
    breaks = np.arange(0.0, duration + 0.5 * piece, piece)
    polys = []
    for t0 in breaks[:-1]:
        c, s = math.cos(OMEGA * t0), math.sin(OMEGA * t0)
        cos_k, sin_k = [c, -s, -c, s], [s, c, -s, -c]  # d^k/dt^k / ω^k of cos, sin at t0
        px = [RADIUS * OMEGA**k * cos_k[k % 4] / math.factorial(k) for k in range(14)]
        py = [RADIUS * OMEGA**k * sin_k[k % 4] / math.factorial(k) for k in range(14)]
        polys.append(np.array([[Polynomial(px)], [Polynomial(py)], [Polynomial([0.0])]]))
    pp = PiecewisePolynomial(polys, breaks.tolist())
    return ReferenceTrajectory(position_trajectory=pp, velocity_trajectory=pp.derivative(1),
                               waypoints=pp.vector_values([0.0, duration]).T, waypoint_times=[0.0, duration],
                               start_time=0.0, end_time=duration, profile="smooth")


def samples(trajectory, n=20001):
    t = np.linspace(trajectory.start_time, trajectory.end_time, n)
    return (t,) + trajectory.flat_outputs(t)


def assert_c2(yaw: PiecewisePolynomial, tol=1e-7):
    """Value, ψ̇ and ψ̈ agree from both sides at every interior break (relative to their scale)."""
    breaks = np.asarray(yaw.get_segment_times())[1:-1]
    for order in range(3):
        d = yaw.derivative(order) if order else yaw
        left = np.array([d.getPolynomialMatrix(i)[0, 0].EvaluateUnivariate(breaks[i] - yaw.start_time(i))
                         for i in range(len(breaks))])
        right = np.array([d.getPolynomialMatrix(i + 1)[0, 0].EvaluateUnivariate(0.0) for i in range(len(breaks))])
        scale = 1.0 + np.abs(right).max()
        assert np.abs(left - right).max() <= tol * scale, (order, np.abs(left - right).max())


# -- closed forms -------------------------------------------------------------------------------

def test_a_circle_with_yaw_tangent_has_the_polar_angle_plus_a_quarter_turn_and_rate_v_over_r():
    """ψ(t) = polar angle + π/2 = ωt + π/2 (unwrapped), ψ̇ = v/r = ω, ψ̈ = 0 (to 1e-9), and the flat
    state is the coordinated turn: φ = −atan(v²/(g r)), θ = 0, body rates (0, ω sin φ, ω cos φ)."""
    traj = with_path_yaw(exact_circle(), "tangent")
    t, pos, yaw = samples(traj, 2001)
    polar = np.unwrap(np.arctan2(pos[0][:, 1], pos[0][:, 0]))
    np.testing.assert_allclose(yaw[0], polar + math.pi / 2, atol=1e-9)
    np.testing.assert_allclose(yaw[0], OMEGA * t + math.pi / 2, atol=1e-9)
    np.testing.assert_allclose(yaw[1], SPEED / RADIUS, atol=1e-9)
    np.testing.assert_allclose(yaw[2], 0.0, atol=1e-7)
    assert yaw[0][-1] - yaw[0][0] > 2 * math.pi  # more than one turn, unwrapped
    state = trajectory_reference(traj, t, PARAMS).state
    phi = -math.atan(SPEED**2 / (PARAMS.gravity * RADIUS))
    np.testing.assert_allclose(state[:, ROLL], phi, atol=1e-9)
    np.testing.assert_allclose(state[:, PITCH], 0.0, atol=1e-9)
    np.testing.assert_allclose(state[:, 9:12], np.tile([0.0, OMEGA * math.sin(phi), OMEGA * math.cos(phi)],
                                                       (len(t), 1)), atol=1e-8)


def test_level_flight_turning_its_yaw_has_body_rate_r_equal_to_the_yaw_rate():
    """A straight level line at constant speed with a yaw per waypoint: φ = θ = 0, p = q = 0 and
    r = ψ̇ exactly (the flat map's yaw row ψ̇ = (sφ q + cφ r)/cθ when level)."""
    line = PiecewisePolynomial.FirstOrderHold([0.0, 10.0], np.array([[0.0, 10.0], [0.0, 0.0], [1.0, 1.0]]))
    traj = ReferenceTrajectory(position_trajectory=line, velocity_trajectory=line.derivative(1),
                               waypoints=[[0, 0, 1], [5, 0, 1], [10, 0, 1]], waypoint_times=[0.0, 5.0, 10.0],
                               start_time=0.0, end_time=10.0, profile="smooth")
    traj = with_path_yaw(traj, (0.0, 2.0, -1.0))
    t, _, yaw = samples(traj, 501)
    ref = trajectory_reference(traj, t, PARAMS)
    assert np.abs(yaw[1]).max() > 0.3  # it does turn
    np.testing.assert_allclose(ref.state[:, [ROLL, PITCH, 9, 10]], 0.0, atol=1e-12)
    np.testing.assert_allclose(ref.state[:, 11], yaw[1], atol=1e-12)
    np.testing.assert_allclose(ref.state[:, YAW], yaw[0], atol=1e-12)
    np.testing.assert_allclose(ref.input[:, 3], PARAMS.iz * yaw[2], atol=1e-12)  # u4 = I_z ψ̈, level


def test_the_quintic_hermite_matches_its_data_and_reproduces_quintics():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.05, 0.5, 12))
    y, dy, ddy = rng.normal(size=(3, 12))
    pp = quintic_hermite(t, y, dy, ddy)
    for order, data in enumerate((y, dy, ddy)):
        np.testing.assert_allclose([pp.EvalDerivative(k, order)[0, 0] for k in t], data, atol=1e-9)
    assert_c2(pp, tol=1e-9)
    q = np.polynomial.Polynomial([0.3, -1.0, 0.5, 0.2, -0.1, 0.02])
    pq = quintic_hermite(t, q(t), q.deriv(1)(t), q.deriv(2)(t))
    tt = np.linspace(t[0], t[-1], 777)
    np.testing.assert_allclose(pq.vector_values(tt)[0], q(tt), atol=1e-10)


# -- tangent on real profiles --------------------------------------------------------------------

def test_tangent_follows_the_direction_of_travel_of_min_snap_and_is_c2():
    """On the min-snap circle at 2 m/s the yaw is atan2(ẏ, ẋ) (unwrapped) to 1e-8 rad wherever the
    speed is above 0.1 m/s, two turns in all; C² at every knot; the flight starts facing along +y."""
    traj = with_path_yaw(time_parametrize(circle_path(), profile="min_snap", v_max=2.0, a_max=2.0), "tangent")
    t, pos, yaw = samples(traj)
    moving = np.linalg.norm(pos[1][:, :2], axis=1) > 0.1
    heading = np.unwrap(np.arctan2(pos[1][moving, 1], pos[1][moving, 0]))
    offset = yaw[0][moving][0] - heading[0]
    assert abs(offset - round(offset / (2 * math.pi)) * 2 * math.pi) < 1e-8
    np.testing.assert_allclose(yaw[0][moving], heading + offset, atol=1e-8)
    # Two turns; the min-snap start and end from rest leave the circle a little (about 0.03 rad each).
    assert yaw[0][-1] - yaw[0][0] == pytest.approx(4 * math.pi, abs=0.1)
    assert abs(yaw[0][0] - math.pi / 2) < 0.05
    assert_c2(traj.yaw_trajectory)


@pytest.mark.parametrize("profile", ["bang_bang", "min_snap"])
def test_tangent_turns_within_its_limits_where_the_direction_jumps(profile):
    """The zigzag (90° corners, 180° reversals over vertical climbs): |ψ̇| ≤ TURN_RATE and
    |ψ̈| ≤ TURN_ACCELERATION everywhere (they bound the followed heading and every turn), C²; on
    the bang-bang profile every cruise phase faces its segment exactly."""
    traj = with_path_yaw(time_parametrize(zigzag_path(), profile=profile, v_max=1.0, a_max=1.0), "tangent")
    t, pos, yaw = samples(traj, 60001)
    assert np.abs(yaw[1]).max() <= TURN_RATE * (1 + 1e-6)
    assert np.abs(yaw[2]).max() <= TURN_ACCELERATION * (1 + 1e-6)
    assert_c2(traj.yaw_trajectory)
    if profile == "bang_bang":
        cruise = np.linalg.norm(pos[1][:, :2], axis=1) > 0.999  # at v_max along a horizontal segment
        heading = np.arctan2(pos[1][cruise, 1], pos[1][cruise, 0])
        np.testing.assert_allclose(np.abs(np.angle(np.exp(1j * (yaw[0][cruise] - heading)))), 0.0, atol=1e-9)


def test_tangent_holds_through_a_vertical_segment_and_turns_there():
    """+x, straight up, then +y (bang-bang): yaw 0 until the climb, π/2 after it, the quarter turn
    made during the climb (where there is no horizontal direction)."""
    w = np.array([[0.0, 0, 0], [1, 0, 0], [1, 0, 2], [1, 1, 2]])
    traj = with_path_yaw(time_parametrize(w, profile="bang_bang", v_max=1.0, a_max=1.0), "tangent")
    t1, t2 = traj.waypoint_times[1], traj.waypoint_times[2]
    t = np.linspace(traj.start_time, traj.end_time, 4001)
    psi = traj.yaw(t)
    np.testing.assert_allclose(psi[t <= t1 - 0.7], 0.0, atol=1e-12)
    np.testing.assert_allclose(psi[t >= t2 + 0.7], math.pi / 2, atol=1e-12)
    climbing = (t > t1) & (t < t2)
    assert psi[climbing].min() < 0.1 and psi[climbing].max() > math.pi / 2 - 0.1
    assert float(traj.yaw(traj.start_time)) == 0.0


def test_a_path_with_no_horizontal_motion_keeps_yaw_zero():
    traj = with_path_yaw(time_parametrize([[0, 0, 0], [0, 0, 3.0]], profile="min_snap", v_max=1, a_max=1), "tangent")
    np.testing.assert_array_equal(traj.yaw(np.linspace(0, traj.end_time, 50)), 0.0)


# -- one yaw per waypoint ------------------------------------------------------------------------------

def test_a_yaw_per_waypoint_is_met_at_the_waypoint_times_by_the_shorter_turn():
    w = [[0.0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0]]
    yaws = (0.0, 3 * math.pi / 2, math.pi, -3.0)  # 0 → 3π/2 is −π/2; π → −3 is +0.14
    expected = np.array([0.0, -math.pi / 2, -math.pi, -math.pi + (math.pi - 3.0)])
    for profile in ("bang_bang", "min_snap", "smooth"):
        traj = with_path_yaw(time_parametrize(w, profile=profile, v_max=1.0, a_max=1.0, hold_start=1.0), yaws)
        np.testing.assert_allclose(traj.yaw(traj.waypoint_times), expected, atol=1e-12)
        np.testing.assert_allclose(traj.yaw(np.linspace(0.0, 1.0, 11)), 0.0, atol=1e-12)  # the hold at the start
        _, rates, _ = traj.flat_outputs(traj.waypoint_times)[1]
        if profile == "bang_bang":  # at rest at every waypoint, the yaw too
            np.testing.assert_allclose(rates, 0.0, atol=1e-12)
        else:  # through the waypoints (min-acceleration spline), at rest at the ends
            assert np.abs(rates[1:-1]).max() > 0.05 and abs(rates[0]) < 1e-12 and abs(rates[-1]) < 1e-12
        assert_c2(traj.yaw_trajectory)


def test_a_repeated_waypoint_must_repeat_its_yaw():
    w = [[0.0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0]]
    traj = time_parametrize(w, profile="bang_bang", v_max=1.0, a_max=1.0)
    assert float(with_path_yaw(traj, (0.0, 0.5, 0.5 - 2 * math.pi, 1.0)).yaw(traj.waypoint_times[2])) == 0.5
    with pytest.raises(ValueError, match=r"^path\.yaw: waypoints 1 and 2 are passed at the same time"):
        with_path_yaw(traj, (0.0, 0.5, 0.7, 1.0))


# -- the flat reference along a turning yaw against the plant -------------------------------------

def test_the_flat_reference_along_a_tangent_yaw_drives_the_plant_along_its_states():
    """The figure-eight at 2 m/s with yaw tangent (ψ̇ up to 0.9 rad/s, tilted): the flat inputs
    applied open-loop to quadrotor_dynamics from the flat state (DOP853 at 1e-12) reproduce the
    flat state 2 s later to ≤ 1e-6 (the existing flatness tests' pattern)."""
    traj = with_path_yaw(time_parametrize(figure_eight_path(), profile="min_snap", v_max=2.0, a_max=3.0),
                         "tangent")
    t0 = float(traj.waypoint_times[14])
    here = trajectory_reference(traj, np.linspace(t0, t0 + 2.0, 41), PARAMS).state
    assert np.abs(here[:, 11]).max() > 0.3 and np.abs(here[:, ROLL]).max() > 0.1  # turning and tilted
    sol = solve_ivp(lambda t, x: quadrotor_dynamics(x, trajectory_reference(traj, t, PARAMS).input, PARAMS),
                    (t0, t0 + 2.0), here[0], method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success
    err = np.abs(sol.y[:, -1] - here[-1]).max()
    assert err <= 1e-6, err


def test_the_tracking_reference_carries_the_turning_yaw_per_stage():
    traj = with_path_yaw(time_parametrize(circle_path(), profile="min_snap", v_max=2.0, a_max=2.0), "tangent")
    system = TrackingReference(traj, MODEL, horizon=10)
    context = system.CreateDefaultContext()
    context.SetTime(7.0)
    x_ref = system.get_output_port_x_ref().Eval(context).reshape(-1, 12)
    stages = 7.0 + 0.1 * np.arange(11)
    np.testing.assert_allclose(x_ref[:, YAW], traj.yaw(stages), atol=1e-12)
    np.testing.assert_allclose(x_ref, trajectory_reference(traj, stages, PARAMS).state, atol=1e-12)
    assert np.ptp(x_ref[:, YAW]) > 0.5


def test_feasibility_checks_the_yaw_torque_of_a_fast_turn():
    """A list that turns π between two waypoints 0.3 s apart needs more yaw torque than the rotors
    give; the tangent yaw of the zigzag needs at most I_z·TURN_ACCELERATION (and the rotors more)."""
    w = [[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]
    traj = with_path_yaw(time_parametrize(w, profile="bang_bang", v_max=1.0, a_max=1.0), (0.0, math.pi, math.pi))
    with pytest.raises(ReferenceInfeasibleError, match=r"(yaw torque u4|rotor \d speed)"):
        check_reference(traj, PARAMS, max_tilt=0.35, u_lower=MODEL.u_lower, u_upper=MODEL.u_upper)
    zz = with_path_yaw(time_parametrize(zigzag_path(), profile="bang_bang", v_max=1.0, a_max=1.0), "tangent")
    extremes = reference_extremes(zz, PARAMS)
    assert max(abs(extremes.u_min[3]), abs(extremes.u_max[3])) <= PARAMS.iz * TURN_ACCELERATION * 1.001 + 1e-3


# -- flights --------------------------------------------------------------------------------------

@pytest.mark.parametrize("speed", [1.0, 2.0])
def test_a_circle_flown_with_yaw_tangent_tracks_position_and_yaw(speed):
    """Feed-forward along the reference on the circle with yaw tangent (time-aligned, after 2 s):
    position RMSE < 0.2 cm and yaw RMSE < 2e-3 rad (measured 0.008 cm / 3.9e-5 rad at 1 m/s and
    0.048 cm / 2.5e-4 rad at 2 m/s); the flight starts at the reference's yaw."""
    scenario = Scenario(path=PathSpec(shape="circle", profile="min_snap", v_max=speed, a_max=2.0, yaw="tangent"),
                        controller=FLY, discretization="zoh", disturbance=DisturbanceSpec(model="input"))
    traj = build_trajectory(scenario)
    assert initial_state(scenario, traj)[YAW] == pytest.approx(float(traj.yaw(0.0)), abs=1e-15)
    result = simulate(scenario)
    late = result.t >= 2.0
    position = np.linalg.norm(result.state[late, :3] - traj.position(result.t[late]), axis=1)
    yaw = result.state[late, YAW] - traj.yaw(result.t[late])
    assert result.metrics["verdict"] == "ok"
    assert np.sqrt(np.mean(position**2)) < 0.002, np.sqrt(np.mean(position**2))
    assert np.sqrt(np.mean(yaw**2)) < 2e-3, np.sqrt(np.mean(yaw**2))
    turned = float(traj.yaw(traj.end_time) - traj.yaw(0.0))
    assert turned == pytest.approx(4 * math.pi, abs=0.1)  # two turns (the min-snap ends leave the circle a little)
    assert result.state[-1, YAW] - result.state[0, YAW] == pytest.approx(turned, abs=1e-3)


def _preview_flight(traj, *, follow_yaw: bool, duration: float) -> tuple[float, float]:
    """Hover targets per stage (preview) with each target at the reference's yaw (TargetYaw) and the
    prediction at the yaw of every stage (ReferenceLinearization of hover_along_yaw) if
    ``follow_yaw``, else the hover model at the start yaw: (position RMSE m, yaw RMSE rad) after 2 s."""
    N, dt = 20, 0.1
    model = hover_linear_model(PARAMS, dt=dt, discretization="zoh", yaw=float(traj.yaw(0.0)))
    b = DiagramBuilder()
    plant = b.AddSystem(QuadrotorPlant(PARAMS))
    wind = b.AddSystem(ConstantVectorSource(np.zeros(3)))
    b.Connect(wind.get_output_port(), plant.get_input_port_external_force())
    mpc = b.AddSystem(MpcController(model, MpcConfig(horizon=N, terminal="cost", preview=True,
                                                     prediction_model="along_reference" if follow_yaw else "hover")))
    ots = b.AddSystem(OptimalTargetSelection(model, disturbance_model="none", stages=N + 1))
    preview = b.AddSystem(ReferencePreview(traj, dt=dt, horizon=N))
    target_yaw = b.AddSystem(TargetYaw(traj, dt=dt, stages=N + 1))
    b.Connect(preview.get_output_port_y_ref_preview(), ots.get_input_port_y_ref())
    b.Connect(ots.get_output_port_x_ref(), target_yaw.get_input_port_x_ref())
    b.Connect(target_yaw.get_output_port_x_ref(), mpc.get_input_port_x_ref())
    b.Connect(ots.get_output_port_u_ref(), mpc.get_input_port_u_ref())
    b.Connect(plant.get_output_port_state(), mpc.get_input_port_state())
    b.Connect(mpc.get_output_port_u(), plant.get_input_port_u())
    if follow_yaw:
        times = dt * np.arange(int(math.ceil(duration / dt)) + N + 2)
        states, inputs = hover_along_yaw(traj, times, PARAMS)
        lin = b.AddSystem(ReferenceLinearization(times, states, inputs, dt=dt, horizon=N, params=PARAMS,
                                                 discretization="zoh"))
        b.Connect(lin.get_output_port_stage_model(), mpc.get_input_port_stage_model())
    log = LogVectorOutput(plant.get_output_port_state(), b, dt)
    simulator = Simulator(b.Build())
    ApplySimulatorConfig(SimulatorConfig(integration_scheme="runge_kutta5", accuracy=1e-8, max_step_size=0.1),
                         simulator)
    context = simulator.get_mutable_context()
    x0 = np.zeros(12)
    x0[:3], x0[YAW] = traj.position(0.0), float(traj.yaw(0.0))
    plant.GetMyMutableContextFromRoot(context).SetContinuousState(x0)
    try:
        simulator.AdvanceTo(duration)
    except RuntimeError:  # diverged far enough for the solver or the integrator to give up
        return math.inf, math.inf
    data = log.FindLog(context)
    t, x = data.sample_times(), data.data().T
    late = t >= 2.0
    position = np.linalg.norm(x[late, :3] - traj.position(t[late]), axis=1)
    yaw = x[late, YAW] - traj.yaw(t[late])
    return float(np.sqrt(np.mean(position**2))), float(np.sqrt(np.mean(yaw**2)))


def test_hover_targets_at_the_reference_yaw_track_a_turning_yaw_with_the_model_at_each_stage_yaw():
    """Preview hover targets on the 1 m/s circle: with TargetYaw and the hover model at each stage's
    yaw, yaw tangent flies as well as yaw 0 (position RMSE within 5 %; the hover targets' own lag,
    measured 23 cm) and tracks the yaw (RMSE < 0.1 rad, measured 0.05); the hover model frozen at
    the start yaw diverges (RMSE > 1 m): why a turning yaw needs the model to turn with it."""
    base = time_parametrize(circle_path(), profile="min_snap", v_max=1.0, a_max=2.0)
    duration = base.end_time + 3.0
    tangent = with_path_yaw(base, "tangent")
    still = with_path_yaw(base, float(tangent.yaw(0.0)))
    turning_position, turning_yaw = _preview_flight(tangent, follow_yaw=True, duration=duration)
    still_position, _ = _preview_flight(still, follow_yaw=True, duration=duration)
    frozen_position, _ = _preview_flight(tangent, follow_yaw=False, duration=duration)
    assert turning_position <= 1.05 * still_position, (turning_position, still_position)
    assert turning_yaw < 0.1, turning_yaw
    assert frozen_position > 1.0, frozen_position


def test_turned_targets_keep_the_tilt_direction_in_the_world_frame():
    """To first order the horizontal thrust is m·g·Rz(ψ)·[θ, −φ]: turning a tilted target's yaw
    keeps that vector (and its size), and sets the yaw."""
    x = np.zeros((3, 12))
    x[:, ROLL], x[:, PITCH], x[:, YAW] = [0.05, -0.02, 0.0], [0.03, 0.04, -0.1], [0.3, 0.3, 0.3]
    new = np.array([1.2, -2.5, 0.3])
    turned = turned_targets(x, new)
    for before, after in zip(x, turned):
        push = [np.array([[math.cos(r[YAW]), -math.sin(r[YAW])], [math.sin(r[YAW]), math.cos(r[YAW])]])
                @ [r[PITCH], -r[ROLL]] for r in (before, after)]
        np.testing.assert_allclose(push[1], push[0], atol=1e-14)
    np.testing.assert_array_equal(turned[:, YAW], new)
    np.testing.assert_array_equal(turned[2], x[2])  # the same yaw: unchanged


# -- the setting and its errors -------------------------------------------------------------------

def test_the_setting_in_python_and_yaml():
    assert yaw_setting("yaw", 0.5) == 0.5 and yaw_setting("yaw", " Tangent ") == "tangent"
    assert yaw_setting("yaw", [0, 1]) == (0.0, 1.0)
    assert PathSpec(shape="circle", yaw=[0.0] * 129).yaw == (0.0,) * 129
    assert Scenario.loads("path: {shape: circle, yaw: tangent}\ncontroller: {tracking: feedforward, model: "
                          "along_reference, mpc: {terminal: cost}}").path.yaw == "tangent"
    listed = Scenario.loads(f"path: {{shape: helix, yaw: {[0.1] * 251}}}\ncontroller: {{tracking: feedforward, "
                            "model: along_reference, mpc: {terminal: cost}}").path
    assert listed.yaw == (0.1,) * 251 and listed.every == 4  # 1000 helix samples, every 4th (and the last)
    scenario = Scenario(path=PathSpec(shape="circle", yaw="tangent"), controller=FLY)
    back = Scenario.from_dict(scenario.to_dict())
    assert back == scenario and hash(back) == hash(scenario) and back.path.yaw == "tangent"
    assert MAX_YAW == pytest.approx(2 * math.pi)


@pytest.mark.parametrize("yaw,needle", [
    (1e20, "yaw: must be within ±2π rad (one turn), got 1e+20 rad"),
    (90.0, "yaw: must be within ±2π rad (one turn), got 90 rad (90° is 1.571 rad)"),
    (math.nan, "yaw: must be finite"),
    (math.inf, "yaw: must be finite"),
    ("north", "yaw: must be a number (rad), 'tangent' or a list of one yaw per waypoint"),
    ((0.0, 1.0), "yaw: 2 yaws given for the 129 waypoints of the circle path after subsample 1; give one yaw"),
    ((0.0,) * 128 + (math.nan,), "yaw: must be finite, got nan (entry 128 of the list)"),
    ((0.0,) * 128 + (1e9,), "yaw: must be within ±2π rad"),
    ((0.5,), "yaw: a list of yaws needs one number per waypoint (at least two)"),
    (True, "yaw: must be a real number"),
])
def test_bad_yaws_are_one_error_naming_the_field(yaw, needle):
    with pytest.raises(ValueError) as e:
        PathSpec(shape="circle", yaw=yaw)
    assert str(e.value).startswith(needle.split(" (entry")[0][:20]) and needle in str(e.value), str(e.value)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("text,needle", [
    ("path: {shape: circle, yaw: 1e20}", "<yaml string>: path.yaw: must be within ±2π rad"),
    ("path: {shape: circle, yaw: .nan}", "<yaml string>: path.yaw: must be finite"),
    ("path: {shape: circle, yaw: [0, 1, 2]}", "<yaml string>: path.yaw: 3 yaws given for the 129 waypoints"),
    ("path: {shape: circle, yaw: {a: 1}}", "<yaml string>: path.yaw: must be a real number"),
    ("target_yaw: 1e20", "<yaml string>: target_yaw: must be within ±2π rad"),
    ("{path: {shape: circle, yaw: tangent}, controller: {tracking: target}}",
     "<yaml string>: path.yaw: a yaw that turns (tangent) needs controller.tracking 'feedforward' with "
     "controller.model 'along_reference'"),
])
def test_bad_yaws_in_yaml_name_the_key(text, needle):
    with pytest.raises(ValueError) as e:
        Scenario.loads(text)
    assert needle in str(e.value), str(e.value)


def test_a_yaw_list_of_the_wrong_length_for_a_path_file_is_refused_before_the_flight(tmp_path):
    f = tmp_path / "w.csv"
    f.write_text("0,0,0\n1,0,0\n1,1,0\n")
    scenario = Scenario(path=PathSpec(shape="file", file=str(f), profile="min_snap", yaw=(0.0, 1.0)), controller=FLY)
    with pytest.raises(ValueError, match=r"^path\.yaw: 2 yaws given for the 3 waypoints of the path; give one"):
        check_scenario(scenario)
    check_scenario(scenario.replace(path=PathSpec(shape="file", file=str(f), profile="min_snap", yaw=(0, 1, 2))))


@pytest.mark.parametrize("args,needle", [
    (["--yaw", "1e20"], "drake-quad fly: --yaw: must be within ±2π rad (one turn), got 1e+20 rad"),
    (["--yaw", "nan"], "drake-quad fly: --yaw: must be finite"),
    (["--yaw", "tangent"], "drake-quad fly: --yaw: tangent needs a path"),
    (["--path", "circle", "--yaw", "1e20"], "drake-quad fly: --yaw: must be within ±2π rad"),
    (["--path", "circle", "--yaw", "0,1"], "drake-quad fly: --yaw: 2 yaws given for the 129 waypoints of the circle"),
    (["--path", "circle", "--yaw=-1,inf"], "drake-quad fly: --yaw: must be finite, got inf (entry 1 of the list)"),
    (["--path", "circle", "--yaw", "up"], "argument --yaw: expected a number (rad), 'tangent' or a comma list"),
    (["--path", "circle", "--tracking", "target", "--yaw", "tangent"],
     "drake-quad fly: --yaw: a yaw that turns (tangent) needs"),
])
def test_bad_yaw_flags_exit_2_with_one_line(tmp_path, capsys, args, needle):
    assert cli.main(["fly", "--out", str(tmp_path / "x"), *args]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines
    assert not (tmp_path / "x").exists()


def test_the_yaw_flag_from_the_shell(tmp_path):
    """`fly --yaw 1e20` is refused (exit 2, one line); `--yaw tangent` with the tracking flags flies."""
    proc = subprocess.run([sys.executable, "-m", "drake_quad.cli", "fly", "--out", "x", "--yaw", "1e20"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [
        "drake-quad fly: --yaw: must be within ±2π rad (one turn), got 1e+20 rad"]
    out = tmp_path / "run"
    assert cli.main(["fly", "--path", "circle", "--profile", "min_snap", "--tracking", "feedforward", "--model",
                     "along_reference", "--terminal", "cost", "--discretization", "zoh", "--yaw", "tangent",
                     "--v-max", "2", "--a-max", "2", "--duration", "8", "--no-replay", "--no-plots", "--quiet",
                     "--out", str(out)]) == 0
    from drake_quad.simulation.result import SimulationResult
    result = SimulationResult.load(out / "result")
    assert result.scenario.path.yaw == "tangent"
    assert result.state[-1, YAW] - result.state[0, YAW] > 3.0  # it turned with the circle
