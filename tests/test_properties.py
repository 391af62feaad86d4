"""Property-based tests (hypothesis, derandomized: the same examples on every run).

1. Random *valid* flights (controller settings, scenario, start state inside the
   feasible set) always finish, with finite inputs inside 𝕌 (box or rotor
   polytope, as configured), valid status and fallback codes, and consistent
   fallback counts; the only exception allowed is MpcInfeasibleError in strict mode.
2. Random *invalid* values for every configuration field raise ``ValueError``
   whose message starts with the field's name (Python) or names the dotted key
   after ``<yaml string>: `` (YAML) — never another exception type.

Values that once broke that rule (found by these tests, fixed in issue 8) are
kept as explicit regression cases in ``REGRESSIONS`` and the tests below it.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from pydrake.systems.analysis import SimulatorConfig

from drake_quad.control.constraints import INPUT_CONSTRAINTS, input_polytope
from drake_quad.control.controller_base import Fallback, MpcStatus
from drake_quad.control.mpc import MpcInfeasibleError
from drake_quad.control.mpc_config import FALLBACKS, PREDICTION_MODELS, TERMINAL_MODES, MpcConfig
from drake_quad.control.terminal import LEVEL_METHODS
from drake_quad.io.typed_yaml import ConfigError
from drake_quad.model.disturbance_models import DISTURBANCE_MODELS
from drake_quad.model.linear_model import DISCRETIZATIONS, hover_linear_model
from drake_quad.model.params import QuadrotorParams
from drake_quad.reference.paths import PATH_SHAPES
from drake_quad.reference.trajectories import PROFILES
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.presets import PRESETS
from drake_quad.simulation.scenario import (
    INTEGRATION_SCHEMES,
    PLANTS,
    TRACKING_MODES,
    ControllerSpec,
    DisturbanceSpec,
    PathSpec,
    PlantErrors,
    Scenario,
)

# Deterministic: derandomize=True draws the same examples on every run, and no
# example database is read or written (so a past failure cannot change the run).
FAST = settings(derandomize=True, database=None, deadline=None, max_examples=25,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FLIGHTS = settings(FAST, max_examples=50)


@pytest.fixture(autouse=True, scope="module")
def _no_local_constants():
    """Hypothesis also draws literals it finds in the project's *loaded* modules, so
    even derandomized examples would depend on which modules other tests happened to
    import first and on everyone's edits (measured: this file's flights took 3 s in one
    run and 70 s in another). Use no local constants here, so that the examples are a
    function of this file (and Hypothesis's version) alone."""
    try:
        from hypothesis.internal.conjecture import providers
        empty = providers.Constants(integers=providers.SortedSet(),
                                    floats=providers.SortedSet(key=providers.float_to_int),
                                    bytes=providers.SortedSet(), strings=providers.SortedSet())
        original = providers._get_local_constants
    except (ImportError, AttributeError):  # another Hypothesis version: nothing to pin
        yield
        return
    providers.CONSTANTS_CACHE.cache.clear()
    providers._get_local_constants = lambda: empty
    try:
        yield
    finally:
        providers._get_local_constants = original
        providers.CONSTANTS_CACHE.cache.clear()

ANGLE_LIMIT = math.pi / 9
VALID_STATUS = {int(s) for s in MpcStatus}
VALID_FALLBACK = {int(f) for f in Fallback}
FAILED = (MpcStatus.INFEASIBLE, MpcStatus.SOLVER_FAILED)


# ----------------------------------------------------------------------------
# 1. Valid flights
# ----------------------------------------------------------------------------


def _floats(lo, hi):
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)


def _vector(n, lo, hi):
    return st.lists(_floats(lo, hi), min_size=n, max_size=n).map(tuple)


@st.composite
def controllers(draw, fixed_level: bool) -> ControllerSpec:
    """``fixed_level``: the terminal level is computed once (a fixed target and no
    disturbance estimate), the only case where "vertices" is drawn: Algorithm 2
    (terminal.vertices_level) divides c by 1.01 up to 10⁴ times over 4096 vertices,
    up to seconds per new target (measured 3 s per tick), and a moving target
    recomputes it every tick (reported in issue 8 with a closed-form patch)."""
    kind = draw(st.sampled_from(("mpc", "mpc", "mpc", "mpc", "lqr")))
    mpc = MpcConfig(
        horizon=draw(st.integers(1, 15)),
        terminal=draw(st.sampled_from(TERMINAL_MODES)),
        beta=draw(_floats(0.0, 10.0)),
        level_method=draw(st.sampled_from(LEVEL_METHODS)) if fixed_level else "exact",
        input_constraints=draw(st.sampled_from(INPUT_CONSTRAINTS)),
        Q=draw(st.sampled_from((0.1, 0.1, 0.01, 1.0, (1.0,) * 3 + (0.1,) * 9))),
        R=draw(st.sampled_from((0.01, 0.01, 0.001, 0.1))),
        fallback=draw(st.sampled_from(FALLBACKS)),
        fault_injection_period=draw(st.sampled_from((0, 0, 0, 2, 3, 7))),
    )
    tracking = draw(st.sampled_from(TRACKING_MODES if kind == "mpc" else ("target", "feedforward")))
    return ControllerSpec(kind=kind, tracking=tracking, mpc=mpc)


@st.composite
def start_states(draw, dt: float) -> tuple:
    """A state inside the feasible set: |φ|, |θ| ≤ 0.2 rad and |rate| ≤ 0.5 rad/s, so
    the first predicted step (φ + dt·p, dt ≤ 0.2 s) stays inside |φ| ≤ π/9, and the
    rotors' torque (|ṗ| up to ~340 rad/s²) can hold every later step inside too."""
    x = np.zeros(12)
    x[0:3] = draw(_vector(3, -1.0, 1.0))
    x[3:6] = draw(_vector(3, -0.5, 0.5))
    x[6:8] = draw(_vector(2, -0.2, 0.2))
    x[8] = draw(_floats(-0.5, 0.5))
    x[9:12] = draw(_vector(3, -0.5, 0.5))
    assert np.all(np.abs(x[6:8] + dt * x[9:11]) <= ANGLE_LIMIT)
    return tuple(x)


@st.composite
def scenarios(draw) -> Scenario:
    dt = draw(st.sampled_from((0.05, 0.1, 0.1, 0.2)))
    duration = dt * draw(st.integers(1, int(round(1.2 / dt))))
    reference = {}
    model = draw(st.sampled_from(DISTURBANCE_MODELS))
    if draw(st.booleans()):
        reference["target"] = draw(st.tuples(_floats(-2.0, 2.0), _floats(-2.0, 2.0), _floats(0.0, 2.0)))
    else:
        reference["path"] = PathSpec(shape=draw(st.sampled_from(("lissajous", "helix", "zigzag"))),
                                     profile=draw(st.sampled_from(PROFILES)),
                                     v_max=draw(_floats(0.5, 2.0)), a_max=draw(_floats(0.5, 2.0)))
    return Scenario(
        plant=draw(st.sampled_from(PLANTS)),
        dt=dt,
        duration=duration,
        discretization=draw(st.sampled_from(DISCRETIZATIONS)),
        initial_state=draw(start_states(dt)),
        controller=draw(controllers(fixed_level="target" in reference and model == "none")),
        disturbance=DisturbanceSpec(
            output_offset=draw(_vector(3, -0.3, 0.3)), output_step_time=draw(_floats(0.0, 1.0)),
            # (0, 2.2e-16] s breaks the flight: REGRESSIONS, closed_loop._force_source.
            wind_force=draw(_vector(3, -0.5, 0.5)), wind_step_time=draw(st.one_of(st.just(0.0), _floats(1e-3, 1.0))),
            model=model),
        noise_std=draw(st.sampled_from((0.0, 0.0, 0.01, 0.05))),
        observer_gain=draw(_floats(0.05, 1.5)),
        seed=draw(st.integers(0, 2**40)),
        plant_errors=PlantErrors(mass_scale=draw(_floats(0.8, 1.25)), inertia_scale=draw(_floats(0.8, 1.25))),
        saturate_rotors=draw(st.booleans()),
        simulator_config=SimulatorConfig(
            integration_scheme=draw(st.sampled_from(("runge_kutta3", "runge_kutta5", "runge_kutta5"))),
            accuracy=draw(st.sampled_from((1e-4, 1e-6, 1e-8))), max_step_size=0.1),
        **reference,
    )


MODEL = hover_linear_model()


@FLIGHTS
@given(scenario=scenarios())
def test_every_valid_flight_finishes_with_admissible_inputs(scenario):
    spec = scenario.controller
    try:
        result = simulate(scenario, log_plan=False)
    except MpcInfeasibleError as e:
        # Only strict mode may stop a flight, and it says why.
        assert spec.kind == "mpc" and spec.mpc.fallback == "strict", e
        assert str(e).startswith("MpcController: ")
        event("strict mode stopped the flight")
        return
    event(f"{spec.kind}, {scenario.plant} plant")
    T = int(round(scenario.duration / scenario.dt)) + 1
    stop = result.metrics.get("watchdog")
    if stop is not None:
        # The watchdog stopped a flight that lost control (e.g. the unconstrained LQR
        # tilting past 90° to reach a far path): failed, with the ticks up to the stop.
        event(f"watchdog: {stop['code']}")
        assert stop["code"] in ("tumbled", "body_rate_runaway", "position_runaway", "integrator_stalled",
                                "non_finite_state", "simulation_error"), stop
        assert result.metrics["verdict"] == "failed" and 1 <= result.num_ticks <= T
        T = result.num_ticks
    assert result.u.shape == (T, 4) and result.state.shape == (T, 12)
    assert np.all(np.isfinite(result.u)) and np.all(np.isfinite(result.state))
    assert np.all(np.isfinite(result.x_ref)) and np.all(np.isfinite(result.u_ref))
    status = result.status.astype(int)
    fallback = result.fallback.astype(int)
    assert set(status) <= VALID_STATUS and set(fallback) <= VALID_FALLBACK
    assert result.metrics["fallback_count"] == int(np.sum(fallback != Fallback.NONE))
    if spec.kind == "lqr":
        assert np.all(status == MpcStatus.UNCONSTRAINED) and np.all(fallback == Fallback.NONE)
        return  # the paper's baseline is unconstrained: only finiteness is promised
    assert MpcStatus.UNCONSTRAINED not in set(status)
    # Inside 𝕌 up to rounding (the rotor polytope's rows are in Ω², ~1e5 rad²/s²).
    polytope = input_polytope(MODEL, spec.mpc.input_constraints)
    tol = 1e-9 * max(1.0, float(np.abs(polytope.h).max()))
    assert polytope.violation_many(result.u).max() <= tol
    # A fallback is used exactly when the solve failed, and the optimal cost is
    # finite exactly when it was not.
    failed = np.isin(status, [int(s) for s in FAILED])
    event("some step used a fallback" if np.any(failed) else "no fallback")
    np.testing.assert_array_equal(fallback != Fallback.NONE, failed)
    assert np.all(np.isfinite(result.cost[~failed])) and np.all(np.isnan(result.cost[failed]))
    k = spec.mpc.fault_injection_period
    if k:
        injected = (np.arange(T) + 1) % k == 0
        assert np.all(status[injected] == MpcStatus.SOLVER_FAILED)


# ----------------------------------------------------------------------------
# 2. Invalid values
# ----------------------------------------------------------------------------

TEXT = st.text(alphabet="abcdefxyz_-. ", max_size=6)
# Values that are wrong for any numeric field. (No huge ints: > 1.8e308 they
# overflow float(); see REGRESSIONS.)
GARBAGE = st.one_of(
    st.none(), st.booleans(), TEXT, st.just("1.0"), st.just(b"1"),
    st.dictionaries(TEXT, st.integers(-3, 3), max_size=1), st.just(object()), st.just({1, 2}),
    st.lists(st.integers(-3, 3), min_size=0, max_size=2),
)
NON_FINITE = st.sampled_from((math.nan, math.inf, -math.inf, np.float64(math.nan)))
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)


def _without_none(strategy):
    return strategy.filter(lambda x: x is not None)


def positive(optional=False):
    s = st.one_of(GARBAGE, NON_FINITE, st.floats(max_value=0.0, allow_nan=False), st.integers(-10**6, 0))
    return _without_none(s) if optional else s


def nonnegative(optional=False):
    s = st.one_of(GARBAGE, NON_FINITE, st.floats(max_value=-1e-300, allow_nan=False), st.integers(-10**6, -1))
    return _without_none(s) if optional else s


def integer(minimum):
    # Floats are refused even when whole (2.0): an int field takes ints only.
    return st.one_of(_without_none(GARBAGE), st.integers(-10**12, minimum - 1), ANY_FLOAT, st.none())


def choice(allowed, optional=False):
    s = st.one_of(TEXT.filter(lambda t: t not in allowed), st.integers(), st.booleans(), st.none(),
                  st.lists(TEXT, max_size=2), st.just(b"box"), st.floats())
    return _without_none(s) if optional else s


def boolean():
    return st.one_of(st.integers(0, 1), st.floats(), TEXT, st.none(), st.just("true"),
                     st.lists(st.booleans(), max_size=1))


def vector(n, optional=False):
    wrong_length = st.integers(0, 2 * n + 1).filter(lambda k: k != n).flatmap(
        lambda k: st.lists(_floats(-5, 5), min_size=k, max_size=k))
    with_non_finite = st.tuples(st.lists(_floats(-5, 5), min_size=n, max_size=n), st.integers(0, n - 1),
                                NON_FINITE).map(lambda t: [*t[0][:t[1]], t[2], *t[0][t[1] + 1:]])
    s = st.one_of(wrong_length, with_non_finite, st.floats(), TEXT, st.none(), st.just({"x": 1.0}),
                  st.lists(st.lists(_floats(-1, 1), min_size=n, max_size=n), min_size=2, max_size=2),
                  st.lists(TEXT, min_size=n, max_size=n))
    return _without_none(s) if optional else s


def nonnegative_vector(n):
    """Not n finite numbers ≥ 0: ``vector(n)``'s, or one entry negative."""
    negative = st.tuples(st.lists(_floats(0, 5), min_size=n, max_size=n), st.integers(0, n - 1),
                         st.floats(max_value=-1e-300, min_value=-10)).map(
        lambda t: [*t[0][:t[1]], t[2], *t[0][t[1] + 1:]])
    return st.one_of(vector(n), negative)


def real(optional=False):
    """Not a finite real number."""
    s = st.one_of(GARBAGE, NON_FINITE)
    return _without_none(s) if optional else s


def weight(n, definite):
    """Q (PSD) or R (PD): negative scalars, indefinite diagonals, wrong shapes,
    asymmetric and non-finite matrices, strings."""
    bad_scalar = st.floats(max_value=0.0 if definite else -1e-6, allow_nan=False, allow_infinity=False)
    bad_diag = st.tuples(st.lists(_floats(0.1, 10), min_size=n, max_size=n), st.integers(0, n - 1),
                         st.floats(max_value=0.0 if definite else -1e-3, min_value=-10)).map(
        lambda t: [*t[0][:t[1]], t[2], *t[0][t[1] + 1:]])
    asymmetric = st.just(np.triu(np.ones((n, n))) + np.eye(n))
    wrong_shape = st.sampled_from((np.eye(n + 1), np.ones((n, n - 1)), [1.0] * (n - 1), np.ones((2, n, n))))
    # (Lists of strings, dicts and booleans: REGRESSIONS.)
    return st.one_of(bad_scalar, bad_diag, asymmetric, wrong_shape, NON_FINITE, st.just(np.full((n, n), np.nan)),
                     TEXT, st.just(b"x"))


def initial_states():
    tilted = st.tuples(st.sampled_from((6, 7)), st.floats(min_value=math.pi / 2, max_value=10.0),
                       st.sampled_from((1.0, -1.0))).map(
        lambda t: [0.0] * t[0] + [t[1] * t[2]] + [0.0] * (11 - t[0]))
    return st.one_of(vector(12, optional=True), tilted)


def simulator_configs():
    """Not a SimulatorConfig, or one with a field out of range (a scheme Drake does not have
    or that needs a MultibodyPlant, a non-positive or non-finite accuracy or step, a start
    time other than 0, a negative or non-finite real-time rate)."""
    bad_float = st.one_of(st.floats(max_value=0.0, allow_nan=False), NON_FINITE)
    return st.one_of(
        NOT_A_SPEC,
        st.one_of(TEXT.filter(lambda t: t not in INTEGRATION_SCHEMES), st.just("cenic")).map(
            lambda t: SimulatorConfig(integration_scheme=t)),
        bad_float.map(lambda a: SimulatorConfig(accuracy=a)),
        bad_float.map(lambda h: SimulatorConfig(max_step_size=h)),
        st.floats().filter(lambda t: t != 0.0).map(lambda t: SimulatorConfig(start_time=t)),
        st.one_of(st.floats(max_value=-1e-300, allow_nan=False), NON_FINITE).map(
            lambda r: SimulatorConfig(target_realtime_rate=r)),
    )


NOT_A_SPEC = st.one_of(st.integers(), TEXT, st.dictionaries(TEXT, st.integers(), max_size=2), st.booleans(),
                       st.just(QuadrotorParams()))

INVALID = {
    QuadrotorParams: {f.name: nonnegative() if f.name == "rotor_inertia" else positive()
                      for f in dataclasses.fields(QuadrotorParams)},
    MpcConfig: {
        "horizon": integer(1), "Q": weight(12, definite=False), "R": weight(4, definite=True),
        "terminal": choice(TERMINAL_MODES), "beta": nonnegative(), "level_method": choice(LEVEL_METHODS),
        "input_constraints": choice(INPUT_CONSTRAINTS),
        "solver": st.one_of(choice(("auto", "daqp", "osqp", "clarabel", "scs", "drake_osqp", "ipopt", "snopt",
                                    "mosek", "gurobi")), st.sampled_from(("mosek", "gurobi"))),
        "eps_abs": positive(), "eps_rel": positive(), "max_iterations": integer(1),
        "fallback": choice(FALLBACKS), "fault_injection_period": integer(0), "preview": boolean(),
        "prediction_model": choice(PREDICTION_MODELS),
    },
    ControllerSpec: {
        "kind": choice(("mpc", "lqr")), "tracking": choice(TRACKING_MODES, optional=True),
        "model": choice(PREDICTION_MODELS, optional=True),
        "max_tilt": st.one_of(positive(), st.floats(min_value=math.pi / 2)),
        # An MpcConfig whose preview or prediction_model is set: ControllerSpec sets them from tracking and model.
        "mpc": st.one_of(NOT_A_SPEC, st.just(MpcConfig(preview=True)),
                         st.just(MpcConfig(preview=True, prediction_model="along_reference", terminal="cost"))),
    },
    DisturbanceSpec: {
        "output_offset": vector(3), "output_step_time": nonnegative(), "wind_force": vector(3),
        "wind_step_time": nonnegative(), "model": choice(DISTURBANCE_MODELS, optional=True),
        "thrust_offset": _without_none(boolean()),  # (True alone is checked with the scenario's model)
        "rotor_drag": _without_none(boolean()),  # likewise
    },
    PathSpec: {
        "shape": choice(PATH_SHAPES), "profile": choice(PROFILES, optional=True), "v_max": positive(),
        "a_max": positive(),
        "subsample": integer(1).filter(lambda x: x is not None), "hold_start": nonnegative(),
        "yaw": real(),
    },
    PlantErrors: {"mass_scale": positive(), "inertia_scale": positive(),
                  "rotor_drag": st.one_of(vector(3), st.just([-0.1, 0.0, 0.0])),
                  "motor_time_constant": nonnegative(), "input_delay": nonnegative()},
    Scenario: {
        "plant": choice(PLANTS), "dt": positive(),
        "duration": st.one_of(positive(optional=True), st.floats(min_value=1e-6, max_value=0.0999)),
        "discretization": choice(DISCRETIZATIONS, optional=True), "initial_position": vector(3, optional=True),
        "initial_state": initial_states(), "target": vector(3, optional=True), "target_yaw": real(optional=True),
        "path": _without_none(NOT_A_SPEC), "controller": NOT_A_SPEC, "disturbance": NOT_A_SPEC,
        "plant_errors": NOT_A_SPEC, "noise_std": nonnegative(),
        "observer_gain": st.one_of(_without_none(GARBAGE), NON_FINITE, st.floats(min_value=2.0, allow_nan=False),
                                   st.floats(max_value=0.0, allow_nan=False)),
        "seed": integer(0), "saturate_rotors": boolean(), "simulator_config": simulator_configs(),
        "preset": choice(PRESETS, optional=True), "estimator": NOT_A_SPEC,
        "state_noise_std": st.one_of(vector(4), st.just([-0.01, 0.0, 0.0, 0.0])),
    },
}
# Not covered above: PathSpec.file, of which only emptiness is checked (REGRESSIONS).
FIELD_CASES = [(cls, name) for cls, fields in INVALID.items() for name in fields]


def _assert_names_field(call, field: str, value):
    try:
        call()
    except ValueError as e:
        assert str(e).startswith((f"{field}:", f"{field}.")), \
            f"{field}={value!r}: message does not start with the field: {e}"
        return
    except Exception as e:  # noqa: BLE001 - any other type is the bug this test looks for
        raise AssertionError(f"{field}={value!r} raised {type(e).__name__}: {e}") from e
    raise AssertionError(f"{field}={value!r} was accepted")


@pytest.mark.parametrize("cls,field", FIELD_CASES, ids=[f"{c.__name__}.{n}" for c, n in FIELD_CASES])
@FAST
@given(data=st.data())
def test_an_invalid_value_raises_value_error_naming_the_field(cls, field, data):
    value = data.draw(INVALID[cls][field], label=field)
    _assert_names_field(lambda: cls(**{field: value}), field, value)


def test_every_field_has_an_invalid_value_strategy():
    untested = {"PathSpec": {"file"}}
    for cls in INVALID:
        names = {f.name for f in dataclasses.fields(cls)}
        assert names - set(INVALID[cls]) == untested.get(cls.__name__, set()), cls.__name__


# YAML --------------------------------------------------------------------------

SECTIONS = {"controller": ControllerSpec, "controller.mpc": MpcConfig, "disturbance": DisturbanceSpec,
            "path": PathSpec, "plant_errors": PlantErrors}


def _yaml_value(value) -> str:
    """A value as YAML flow text: JSON (which YAML reads) with YAML's .nan/.inf."""
    if isinstance(value, (float, np.floating)) and not math.isfinite(value):
        return ".nan" if math.isnan(value) else (".inf" if value > 0 else "-.inf")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_yaml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))}: {_yaml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, np.ndarray):
        return _yaml_value(value.tolist())
    if isinstance(value, (np.integer, np.floating)):
        return json.dumps(value.item())
    return json.dumps(value)


def _yaml_representable(value) -> bool:
    if isinstance(value, (list, tuple)):
        return all(_yaml_representable(v) for v in value)
    if isinstance(value, dict):
        return all(_yaml_representable(v) for v in value.values())
    if isinstance(value, np.ndarray):
        return value.dtype != object
    return value is None or isinstance(value, (bool, int, float, str, np.integer, np.floating))


YAML_CASES = [(None, name) for name in INVALID[Scenario] if name not in SECTIONS] + [
    (section, name) for section, cls in SECTIONS.items() for name in INVALID[cls]]
YAML_CASES = [(s, n) for s, n in YAML_CASES if (s, n) not in (("controller.mpc", "Q"), ("controller.mpc", "R"))]
GROUPS = ("path", "controller", "disturbance", "plant_errors", "simulator_config", "mpc",
          "estimator")  # mappings in YAML


@pytest.mark.parametrize("section,field", YAML_CASES, ids=[f"{s}.{n}" if s else n for s, n in YAML_CASES])
@FAST
@given(data=st.data())
def test_an_invalid_yaml_value_names_the_dotted_key(section, field, data):
    cls = SECTIONS[section] if section else Scenario
    value = data.draw(INVALID[cls][field].filter(_yaml_representable), label=field)
    dotted = f"{section}.{field}" if section else field
    text = f"{field}: {_yaml_value(value)}\n"
    for group in reversed(section.split(".") if section else []):
        text = f"{group}:\n" + "".join(f"  {line}\n" for line in text.splitlines())
    if field in GROUPS and value is None:
        return  # `key: null` keeps the default for an optional section
    try:
        Scenario.loads(text)
    except ConfigError as e:
        msg = str(e)
        # "<yaml string>: key: ..." for a bad value, "... unknown key 'key.x'" inside a section.
        assert msg.startswith(f"<yaml string>: {dotted}") or f"unknown key '{dotted}." in msg, f"{text!r}: {e}"
        return
    except Exception as e:  # noqa: BLE001
        raise AssertionError(f"{text!r} raised {type(e).__name__}: {e}") from e
    if field in GROUPS:
        # A YAML mapping is a valid section whatever the Python check refuses.
        assert isinstance(value, dict) and not value, text
        return
    raise AssertionError(f"{text!r} was accepted")


# Regressions: values that used to escape as other exception types (issue 8) ---------

REGRESSIONS = [
    # mpc.py _as_weight: np.asarray(dict/object) raises TypeError, not ValueError naming Q/R.
    pytest.param(MpcConfig, "Q", {"a": 1}, id="MpcConfig.Q-dict-TypeError"),
    pytest.param(MpcConfig, "R", object(), id="MpcConfig.R-object-TypeError"),
    # mpc.py _as_weight: a boolean is taken as the number 1 (Q = I); elsewhere booleans are refused.
    # mpc.py _as_weight: numpy's "could not convert string to float" escapes for a list of strings.
    pytest.param(MpcConfig, "Q", ["a"] * 12, id="MpcConfig.Q-list-of-strings-numpy-message"),
    pytest.param(MpcConfig, "R", ["", "", "", ""], id="MpcConfig.R-list-of-strings-numpy-message"),
    pytest.param(MpcConfig, "Q", True, id="MpcConfig.Q-bool-accepted"),
    # _validation.py real_scalar/finite_vector: float(10**400) raises OverflowError.
    pytest.param(QuadrotorParams, "mass", 10**400, id="QuadrotorParams.mass-huge-int-OverflowError"),
    pytest.param(Scenario, "target", (10**400, 0.0, 0.0), id="Scenario.target-huge-int-OverflowError"),
    # scenario.py PathSpec: file is not checked to be a string (TypeError only at simulate) ...
    pytest.param(PathSpec, "file", 5, id="PathSpec.file-int-accepted"),
    # ... and a file with a non-file shape is refused only at simulate (path_from_spec).
    pytest.param(PathSpec, "file", "my_path.npy", id="PathSpec.file-with-lissajous-accepted"),
]


@pytest.mark.parametrize("cls,field,value", REGRESSIONS)
def test_former_escapes_raise_value_error_naming_the_field(cls, field, value):
    kwargs = {field: value}
    if cls is PathSpec and field == "file" and value == 5:
        kwargs["shape"] = "file"
    _assert_names_field(lambda: cls(**kwargs), field, value)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_a_huge_finite_weight_stays_finite():
    # 0.5·(W + Wᵀ), after the finite check, overflows to inf: Q = 1e308 becomes inf·I.
    assert np.all(np.isfinite(MpcConfig(Q=1e308).Q))


@pytest.mark.parametrize("step_time", [1e-300, 1e20])
def test_a_valid_wind_step_time_flies(step_time):
    # PiecewisePolynomial.ZeroOrderHold([0, t0, t0 + 1]) needs breaks ≥ 2.2e-16 apart:
    # RuntimeError "Times must be at least ... apart" / "... in increasing order".
    scenario = Scenario(plant="linear", duration=0.2,
                        controller=ControllerSpec(mpc=MpcConfig(horizon=2, terminal="cost")),
                        disturbance=DisturbanceSpec(wind_force=(0.0, 0.0, 0.5), wind_step_time=step_time))
    assert np.all(np.isfinite(simulate(scenario).u))


def test_a_huge_integer_in_yaml_names_the_key():
    with pytest.raises(ConfigError, match=r"^<yaml string>: dt:"):
        Scenario.loads("dt: 1" + "0" * 400 + "\n")


def test_a_negative_hold_start_in_yaml_names_the_key():
    # Was accepted: the check sat after a `return` (fixed in a670b32).
    with pytest.raises(ConfigError, match=r"^<yaml string>: path\.hold_start:"):
        Scenario.loads("path: {shape: zigzag, hold_start: -1.0}\n")


def test_huge_seeds_stay_distinct():
    """Seeds above 2⁵³ used to be stored as a double and merged (fixed in sensor.py)."""
    base = Scenario(plant="linear", duration=0.3, noise_std=0.01, controller=ControllerSpec(kind="lqr"))
    a = simulate(base.replace(seed=2**70))
    b = simulate(base.replace(seed=2**70 + 1))
    assert not np.array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.y, simulate(base.replace(seed=2**70)).y)


def test_a_thrust_offset_without_the_force_model_names_the_field():
    # DisturbanceSpec(thrust_offset=True) alone is valid (its model is not given yet); the
    # scenario resolves the model (the paper's "output" under its preset) and refuses the combination.
    with pytest.raises(ValueError, match=r"^disturbance\.thrust_offset: needs model 'input'"):
        Scenario(disturbance=DisturbanceSpec(thrust_offset=True), preset="paper")
    with pytest.raises(ValueError, match=r"^thrust_offset: needs model 'input'"):
        DisturbanceSpec(thrust_offset=True, model="output")
