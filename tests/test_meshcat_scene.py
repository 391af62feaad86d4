"""Meshcat scenes (drake_quad/viz/meshcat_scene.py): two flights at once, in two processes or two threads,
each get a Meshcat of their own on localhost and write their own replays."""

from __future__ import annotations

import base64
import json
import os
import re
import struct
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.scenario import ControllerSpec, Scenario
from drake_quad.viz.meshcat_scene import make_meshcat
from drake_quad.viz.replay import save_replay

REPO = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------------------
# Two flights at once, each with its own Meshcat
# ----------------------------------------------------------------------------


def _recorded_target(html: str) -> np.ndarray:
    """The target sphere's position in a replay: the translation of the msgpack
    ``set_transform`` of /drake_quad/target (16 big-endian doubles, column-major)."""
    commands = [base64.b64decode(m) for m in
                re.findall(r'fetch\("data:application/octet-[a-z]+;base64,([^"]*)"\)', html)]
    (command,) = [c for c in commands if b"set_transform" in c and b"/drake_quad/target" in c]
    i = command.index(b"matrix\xdc\x00\x10") + len(b"matrix\xdc\x00\x10")
    values = []
    for _ in range(16):
        assert command[i] == 0xCB  # msgpack float64
        values.append(struct.unpack(">d", command[i + 1:i + 9])[0])
        i += 9
    return np.array(values).reshape(4, 4, order="F")[:3, 3]


FLIGHT_SCRIPT = textwrap.dedent("""
    import json, sys, time
    from pathlib import Path
    import drake_quad as dq
    from drake_quad.viz.meshcat_scene import make_meshcat
    from drake_quad.viz.replay import save_replay
    sys.path.insert(0, sys.argv[5])
    from net_check import listening_addresses
    index, target, out, barrier = int(sys.argv[1]), json.loads(sys.argv[2]), Path(sys.argv[3]), Path(sys.argv[4])
    result = dq.simulate(dq.Scenario(target=target, duration=2.0,
                                     controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=3, terminal="cost"))))
    meshcat = make_meshcat()
    # Wait until the other flight's Meshcat is up too, so both listen at once.
    (barrier / f"ready_{index}").write_text(str(meshcat.port()))
    deadline = time.time() + 120
    while len(list(barrier.glob("ready_*"))) < 2 and time.time() < deadline:
        time.sleep(0.05)
    listening = sorted(listening_addresses(meshcat.port()))
    info = save_replay(result, out, meshcat=meshcat)
    print(json.dumps({"port": meshcat.port(), "url": meshcat.web_url(), "listening": listening,
                      "size": info.size_bytes, "final": list(result.state[-1, :3])}))
""")


def test_two_flights_in_two_processes_get_two_ports_and_their_own_replays(tmp_path):
    script = tmp_path / "fly.py"
    script.write_text(FLIGHT_SCRIPT)
    barrier = tmp_path / "barrier"
    barrier.mkdir()
    targets = [(1.0, -0.5, 1.5), (-0.75, 1.25, 0.5)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    procs = [subprocess.Popen([sys.executable, str(script), str(i), json.dumps(t), str(tmp_path / f"r{i}.html"),
                               str(barrier), str(Path(__file__).parent)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for i, t in enumerate(targets)]
    outputs = []
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        outputs.append(json.loads(out.strip().splitlines()[-1]))
    assert outputs[0]["port"] != outputs[1]["port"]
    for i, (o, target) in enumerate(zip(outputs, targets)):
        assert o["url"].startswith("http://localhost:")
        if Path("/proc/net/tcp").exists():
            # 127.0.0.1 is 0100007F, ::1 is 0…01; never 0.0.0.0 or ::.
            assert o["listening"] and set(o["listening"]) <= {"0100007F", "00000000000000000000000001000000"}
        html = (tmp_path / f"r{i}.html").read_text()
        np.testing.assert_allclose(_recorded_target(html), target, atol=1e-12)
        # Each flight went towards its own target, not the other's.
        other = targets[1 - i]
        assert np.linalg.norm(np.subtract(o["final"], target)) < np.linalg.norm(np.subtract(o["final"], other))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["barrier", "fly.py", "r0.html", "r1.html"]


def test_two_flights_in_two_threads_get_two_ports_and_their_own_replays(tmp_path):
    targets = [(0.5, 0.25, 1.0), (-1.0, 0.75, 2.0)]
    results = [simulate(Scenario(target=t, duration=1.0,
                                 controller=ControllerSpec(mpc=MpcConfig(horizon=3, terminal="cost"))))
               for t in targets]
    barrier, ports, errors = threading.Barrier(2, timeout=60), {}, []

    def replay(i):
        try:
            meshcat = make_meshcat()
            ports[i] = meshcat.port()
            barrier.wait()  # both Meshcats are up at once
            save_replay(results[i], tmp_path / f"t{i}.html", meshcat=meshcat)
            barrier.wait()
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=replay, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not errors, errors
    assert ports[0] != ports[1]
    for i, target in enumerate(targets):
        np.testing.assert_allclose(_recorded_target((tmp_path / f"t{i}.html").read_text()), target, atol=1e-12)
