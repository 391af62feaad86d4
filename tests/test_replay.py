"""HTML replays (drake_quad/viz/replay.py): the flight's time on screen, the vehicle kept visible at the
scene's scale, and no partial file on a full disk."""

import base64
import dataclasses
import errno
import os
import re

import browser_check as bc
import numpy as np
import pytest
from disk_faults import full_disk_on_call
from synthetic_flight import synthetic_result

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.model.params import QuadrotorParams
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.scenario import ControllerSpec, Scenario
from drake_quad.viz.meshcat_scene import VEHICLE_MARKER_SHARE
from drake_quad.viz.replay import save_replay


def _commands(html: str) -> bytes:
    """The msgpack commands of Drake's StaticHtml (base64 data: URLs), joined."""
    found = re.findall(r'fetch\("data:application/octet-[a-z]+;base64,([^"]*)"\)', html)
    return b"".join(base64.b64decode(m) for m in found)


def test_the_replay_carries_a_clock_of_the_flight_time(tmp_path):
    info = save_replay(synthetic_result(duration=4.0), tmp_path / "r.html")
    html = info.path.read_text()
    assert 'id="drake-quad-clock"' in html and "viewer.animator" in html
    assert "var fps = 10, start = 0," in html  # one frame per tick at 10 Hz


def test_a_large_scene_gets_a_marker_around_the_vehicle(tmp_path):
    small = save_replay(synthetic_result(duration=4.0), tmp_path / "small.html")
    assert small.marker_radius == 0.0 and b"quadrotor/marker" not in _commands(small.path.read_text())
    flight = synthetic_result(duration=4.0)
    big = dataclasses.replace(flight, state=flight.state * np.r_[30.0, 30.0, 30.0, np.ones(9)],
                              y_ref=flight.y_ref * 30.0)
    info = save_replay(big, tmp_path / "big.html")
    diagonal = np.linalg.norm(np.ptp(np.vstack([big.state[:, :3], big.y_ref]), axis=0))
    assert info.marker_radius == pytest.approx(VEHICLE_MARKER_SHARE * diagonal)
    assert info.marker_radius > 1.45 * QuadrotorParams().arm_length
    assert b"quadrotor/marker" in _commands(info.path.read_text())


@pytest.mark.skipif(bc.find_chromium() is None and not os.environ.get("DRAKE_QUAD_REQUIRE_BROWSER"),
                    reason="Chromium is not installed (Debian: apt-get install -y chromium)")
def test_the_clock_shows_the_seeked_time_in_a_browser(tmp_path):
    info = save_replay(synthetic_result(duration=4.0), tmp_path / "r.html")
    for seek in (2.5, 3.7):
        dom = bc.dump_dom(bc.file_url(info.path, seek))
        assert f"t = {seek:.1f} s</div>" in dom


# --- A full disk -----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def flight_of_1s():
    return simulate(Scenario(duration=1.0, controller=ControllerSpec(mpc=MpcConfig(horizon=3, terminal="cost"))))


def test_a_full_disk_while_writing_a_replay_leaves_no_partial_file(flight_of_1s, tmp_path, monkeypatch):
    target = tmp_path / "replay.html"
    target.write_text("the previous replay")
    full_disk_on_call(monkeypatch, 1)
    with pytest.raises(OSError) as error:
        save_replay(flight_of_1s, target)
    monkeypatch.undo()
    assert error.value.errno == errno.ENOSPC
    assert target.read_text() == "the previous replay"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["replay.html"]
