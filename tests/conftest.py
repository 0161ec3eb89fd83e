"""Shared fixtures of the descent tests: configs and the (expensive) descent setups."""

from __future__ import annotations

from pathlib import Path

import pytest

from lunarmc.config import load_config

ROOT = Path(__file__).resolve().parents[1]


def load_cfg(name, overrides=()):
    """A shipped config (``config/<name>``) with ``dotted=value`` overrides, validated."""
    return load_config(ROOT / "config" / name, list(overrides))


@pytest.fixture(scope="module")
def ref_setup():
    from lunarmc.descent import simulate as sim

    return sim.build_setup(load_cfg("reference_problem.yaml"), terrain=None)


@pytest.fixture(scope="module")
def def_setup():
    from lunarmc.descent import simulate as sim

    return sim.build_setup(load_cfg("default.yaml"), terrain=None)


@pytest.fixture
def rerun_server(tmp_path):
    """A headless Rerun server (``rerun --port P --save FILE``) standing in for the viewer:
    yields ``(url, rrd_path)``; the file is complete once the fixture has stopped the server
    (read it after the ``with``/test body via :func:`stop`)."""
    import os
    import signal
    import socket
    import subprocess
    import time

    from lunarmc.recording.readback import rerun_cli

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "live.rrd"
    srv = subprocess.Popen([rerun_cli(), "--port", str(port), "--save", str(out)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)

    def stop():
        if srv.poll() is not None:
            return out
        time.sleep(1.0)  # let the last messages land
        os.killpg(srv.pid, signal.SIGINT)
        try:
            srv.wait(timeout=20)
        except subprocess.TimeoutExpired:  # pragma: no cover
            os.killpg(srv.pid, signal.SIGKILL)
            srv.wait()
        return out

    deadline = time.time() + 20
    while time.time() < deadline:
        with socket.socket() as c:
            if c.connect_ex(("127.0.0.1", port)) == 0:
                break
        time.sleep(0.1)
    try:
        yield f"rerun+http://127.0.0.1:{port}/proxy", stop
    finally:
        stop()
