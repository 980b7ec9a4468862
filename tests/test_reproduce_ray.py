"""acil reproduce --backend ray on a real local Ray cluster (``ray start --head`` on
127.0.0.1): the same cells as the process-pool backend."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from acil.reproduce import reproduce  # noqa: E402

TINY = Path(__file__).with_name("test_reproduce.py")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A one-node Ray cluster started as a user would, stopped after the tests."""
    ray_cli = Path(sys.executable).with_name("ray")
    if not ray_cli.exists():
        pytest.skip("the ray command line is not installed beside this Python")
    port = _free_port()
    temp = tmp_path_factory.mktemp("ray")
    # Ray >= 2.61 authenticates every cluster with a token: a fresh secret for this one, given
    # to the cluster and to this process (the client) alike
    token = secrets.token_hex(16)
    auth = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": token, "RAY_USAGE_STATS_ENABLED": "0"}
    saved = {k: os.environ.get(k) for k in auth}
    os.environ.update(auth)
    env = dict(os.environ)
    cmd = [str(ray_cli), "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}",
           "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats",
           f"--temp-dir={temp}"]
    started = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    if started.returncode != 0:
        raise RuntimeError(f"ray start failed: {started.stderr[-2000:]}")
    yield f"127.0.0.1:{port}"
    if ray.is_initialized():
        ray.shutdown()
    subprocess.run([str(ray_cli), "stop", "--force"], capture_output=True, env=env, timeout=60)
    shutil.rmtree(temp, ignore_errors=True)
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


def _tiny_protocol(tmp_path) -> Path:
    import importlib.util

    spec = importlib.util.spec_from_file_location("test_reproduce_grid", TINY)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    path = tmp_path / "tiny.toml"
    path.write_text(module.TINY.replace('methods = ["bc", "gaifo"]', 'methods = ["bc"]'))
    return path


def _finals(out: Path) -> dict[str, dict]:
    finals = {}
    for path in sorted(out.glob("runs/**/result.json")):
        r = json.loads(path.read_text())
        finals[str(path.parent.relative_to(out))] = (r["final"], r["best_step"])
    for path in sorted(out.glob("dtwil/**/result.json")):
        r = json.loads(path.read_text())
        finals[str(path.parent.relative_to(out))] = (r["surrogate_return_mean"],
                                                     r["best_dtw_mean"], r["env_steps"])
    return finals


def test_ray_backend_gives_the_cells_of_the_process_pool(cluster, tmp_path):
    protocol = _tiny_protocol(tmp_path)
    local, remote = tmp_path / "local", tmp_path / "ray"
    a = reproduce(str(protocol), local, workers=2, log=lambda *_: None)
    b = reproduce(str(protocol), remote, backend="ray", address=cluster, log=lambda *_: None)
    assert [s["status"] for s in a] == [s["status"] for s in b] == ["done"] * 3
    assert _finals(local) == _finals(remote)
    assert len(_finals(remote)) == 3
