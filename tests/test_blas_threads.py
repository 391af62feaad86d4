"""single_blas_thread: one BLAS thread inside a flight, restored after, overridable by the user."""

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from drake_quad.io import blas_threads
from drake_quad.io.blas_threads import ENV, blas_thread_limit, single_blas_thread
from drake_quad.io.validation import ConfigError


def _blas_threads():
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


@pytest.fixture
def many_threads():
    """BLAS at two threads (whatever the test process was started with), restored after."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(2, user_api="blas"):
        yield


def test_one_thread_inside_restored_after_and_nesting(many_threads, monkeypatch):
    monkeypatch.delenv(ENV, raising=False)
    before = _blas_threads()
    assert before and max(before) == 2
    with single_blas_thread():
        assert set(_blas_threads()) == {1}
        with single_blas_thread():
            assert set(_blas_threads()) == {1}
        assert set(_blas_threads()) == {1}  # the inner block did not restore
    assert _blas_threads() == before


def test_as_a_decorator_calls_may_nest(many_threads, monkeypatch):
    monkeypatch.delenv(ENV, raising=False)
    seen = []

    @single_blas_thread()
    def f(n):
        seen.append(max(_blas_threads()))
        return f(n - 1) if n else 0

    f(2)
    assert seen == [1, 1, 1] and max(_blas_threads()) == 2


@pytest.mark.parametrize(("raw", "limit"), [("", 1), ("1", 1), ("3", 3), (" default ", None), ("0", None),
                                            ("DEFAULT", None)])
def test_the_environment_variable(raw, limit, monkeypatch):
    monkeypatch.setenv(ENV, raw)
    assert blas_thread_limit() == limit


def test_default_leaves_blas_alone(many_threads, monkeypatch):
    monkeypatch.setenv(ENV, "default")
    with single_blas_thread():
        assert max(_blas_threads()) == 2


@pytest.mark.parametrize("raw", ["x", "-1", "1.5", "two"])
def test_a_bad_value_names_the_variable(raw, monkeypatch):
    monkeypatch.setenv(ENV, raw)
    with pytest.raises(ConfigError, match=f"^{ENV}: must be a positive integer"):
        with single_blas_thread():
            pass
    assert getattr(blas_threads._state, "depth", 0) == 0  # a refused block leaves no trace


def test_a_flight_is_built_and_flown_with_one_blas_thread(many_threads, monkeypatch):
    from drake_quad.control.mpc_config import MpcConfig
    from drake_quad.simulation import closed_loop
    from drake_quad.simulation.scenario import ControllerSpec, Scenario

    monkeypatch.delenv(ENV, raising=False)
    seen = {}
    real_model, real_simulator = closed_loop.controller_model, closed_loop.make_simulator

    def model(*args, **kwargs):
        seen["build"] = max(_blas_threads())
        return real_model(*args, **kwargs)

    def simulator(*args, **kwargs):
        seen["run"] = max(_blas_threads())
        return real_simulator(*args, **kwargs)

    monkeypatch.setattr(closed_loop, "controller_model", model)
    monkeypatch.setattr(closed_loop, "make_simulator", simulator)
    controller = ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost"))
    result = closed_loop.simulate(Scenario(duration=0.5, controller=controller))
    assert seen == {"build": 1, "run": 1} and np.isfinite(result.state).all()
    assert max(_blas_threads()) == 2
