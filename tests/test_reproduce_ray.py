"""acil reproduce --backend ray on a real local Ray cluster: the same cells as the process pool.

The cluster is started as a user would (``ray start --head``) inside a network namespace of its
own that has nothing but the loopback interface, so every address Ray binds and connects to is
127.0.0.1 (Ray otherwise picks the machine's own interface address whatever
``--node-ip-address`` says). That needs ``ip netns`` and root; elsewhere the test is skipped.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("ray")

from acil.reproduce import reproduce  # noqa: E402

TINY = Path(__file__).with_name("test_reproduce.py")
RAY = Path(sys.executable).with_name("ray")


def _can_make_namespaces() -> bool:
    return (shutil.which("ip") is not None and hasattr(os, "geteuid") and os.geteuid() == 0
            and RAY.exists())


pytestmark = [pytest.mark.ray,
              pytest.mark.skipif(not _can_make_namespaces(),
                                 reason="needs root, `ip netns` and the ray command line")]


@pytest.fixture()
def loopback_namespace():
    """A network namespace with only ``lo`` up; removed afterwards."""
    name = f"acil-ray-{os.getpid()}-{secrets.token_hex(3)}"
    subprocess.run(["ip", "netns", "add", name], check=True, timeout=30)
    try:
        subprocess.run(["ip", "netns", "exec", name, "ip", "link", "set", "lo", "up"],
                       check=True, timeout=30)
        yield name
    finally:
        subprocess.run(["ip", "netns", "del", name], timeout=30)


def _tiny_protocol(tmp_path) -> Path:
    import importlib.util

    spec = importlib.util.spec_from_file_location("test_reproduce_grid", TINY)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    path = tmp_path / "tiny.toml"
    path.write_text(module.TINY.replace('methods = ["bc", "gaifo"]', 'methods = ["bc"]'))
    return path


def _finals(out: Path) -> dict[str, tuple]:
    finals = {}
    for path in sorted(out.glob("runs/**/result.json")):
        r = json.loads(path.read_text())
        finals[str(path.parent.relative_to(out))] = [r["final"], r["best_step"]]
    for path in sorted(out.glob("dtwil/**/result.json")):
        r = json.loads(path.read_text())
        finals[str(path.parent.relative_to(out))] = [r["surrogate_return_mean"],
                                                     r["best_dtw_mean"], r["env_steps"]]
    return finals


#: Runs inside the namespace: start a head node, run the grid through it, stop the node.
CLUSTER_RUN = textwrap.dedent("""
    import os, subprocess, sys
    ray_cli, protocol, out, temp = sys.argv[1:5]
    subprocess.run([ray_cli, "start", "--head", "--node-ip-address=127.0.0.1", "--port=6380",
                    "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats",
                    f"--temp-dir={temp}"], check=True, capture_output=True, timeout=180)
    try:
        from acil.reproduce import reproduce
        statuses = reproduce(protocol, out, backend="ray", address="127.0.0.1:6380",
                             log=lambda *_: None)
        print(",".join(s["status"] for s in statuses))
    finally:
        import ray
        ray.shutdown()
        subprocess.run([ray_cli, "stop", "--force"], capture_output=True, timeout=120)
""")


def test_ray_backend_gives_the_cells_of_the_process_pool(loopback_namespace, tmp_path):
    protocol = _tiny_protocol(tmp_path)
    local, remote = tmp_path / "local", tmp_path / "ray"
    a = reproduce(str(protocol), local, workers=2, log=lambda *_: None)
    # Ray >= 2.61 authenticates every cluster with a token: a fresh secret for this one
    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(16),
           "RAY_USAGE_STATS_ENABLED": "0"}
    temp = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # short: Ray's socket paths
    done = subprocess.run(["ip", "netns", "exec", loopback_namespace, sys.executable, "-c",
                           CLUSTER_RUN, str(RAY), str(protocol), str(remote), str(temp)],
                          capture_output=True, text=True, env=env, timeout=600)
    shutil.rmtree(temp, ignore_errors=True)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().splitlines()[-1] == "done,done,done"
    assert [s["status"] for s in a] == ["done"] * 3
    assert _finals(local) == _finals(remote) and len(_finals(remote)) == 3
