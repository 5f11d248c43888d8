"""Ray on loopback: a local Ray started by the project binds 127.0.0.1 only, starts no dashboard and removes its
session folder at shutdown; ``--address`` is probed first and an unreachable one is one line, before any run folder."""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import evaluate  # noqa: E402
import train  # noqa: E402
from baselines.jobs import ray_backend  # noqa: E402
from sddc_gym import ray_cluster  # noqa: E402


def _closed_port() -> int:
    """A local TCP port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_local_ray_arguments_keep_it_on_loopback_without_a_dashboard(tmp_path) -> None:
    kw = ray_backend.local_ray_kwargs(2, str(tmp_path))
    assert kw["_node_ip_address"] == "127.0.0.1" and kw["include_dashboard"] is False and kw["_temp_dir"] == str(tmp_path)
    assert kw["num_cpus"] == 2


@pytest.mark.parametrize(
    ("address", "endpoint"),
    [("10.0.0.5:6379", ("10.0.0.5", 6379)), ("ray://head:10001", ("head", 10001)), ("[::1]:6379", ("::1", 6379)), ("auto", None)],
)
def test_address_endpoint_parses_the_documented_forms(address, endpoint) -> None:
    assert ray_backend.address_endpoint(address) == endpoint


@pytest.mark.parametrize("address", ["nohost", "host:", ":6379", "host:99999", "host:port"])
def test_a_malformed_address_is_one_line_naming_the_flag(address) -> None:
    with pytest.raises(ValueError, match=r"^--address: must be host:port"):
        ray_backend.address_endpoint(address)


def test_an_unreachable_address_is_one_line_before_any_run_folder(tmp_path, capsys) -> None:
    pytest.importorskip("ray")
    address = f"127.0.0.1:{_closed_port()}"
    out = tmp_path / "runs"
    argv = ["--algo", "ppo", "--timesteps", "64", "--no-progress", "--backend", "ray", "--address", address, "--out", str(out)]
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        train.main(argv)
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and "--address" in err and address in err
    assert not out.exists()
    with pytest.raises(SystemExit) as exc:
        evaluate.main(["--runs", str(out), "--out", str(tmp_path / "eval"), "--backend", "ray", "--address", address])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and address in err and not (tmp_path / "eval").exists()


def test_a_port_that_accepts_but_is_no_ray_is_one_line_within_the_timeout() -> None:
    """A listener that accepts TCP connections and never speaks Ray (as a proxy or a firewall can):
    the Ray handshake in the child process is killed at the deadline."""
    pytest.importorskip("ray")
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(16)
        address = f"127.0.0.1:{server.getsockname()[1]}"
        with pytest.raises(ValueError) as exc:
            ray_backend.probe_address(address, timeout=3)
    msg = str(exc.value)
    assert msg.startswith("--address: ") and address in msg and "\n" not in msg


def _descendants(pid: int) -> set[int]:
    """``pid``'s descendant processes (Linux ``/proc``)."""
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(d.name))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_local_ray_listens_on_loopback_only_and_leaves_no_session_folder() -> None:
    ray = pytest.importorskip("ray")
    if shutil.which("ss") is None:
        pytest.skip("ss (iproute2) is not installed")
    ray_cluster.stop_ray()  # waits for a shutdown still under way in the background (a pool's close)
    system_tmp = Path("/tmp/ray")
    before = set(system_tmp.iterdir()) if system_tmp.is_dir() else set()
    assert ray_backend.start_ray(1, None)
    try:
        temp_dir = Path(ray_cluster.session_dirs()[-1])
        assert ray.get(ray.remote(lambda: os.getpid()).remote()) > 0  # a worker exists and listens too
        mine = _descendants(os.getpid()) | {os.getpid()}
        listening = []
        for line in subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True, check=True).stdout.splitlines():
            pids = {int(p) for p in re.findall(r"pid=(\d+)", line)}
            if pids & mine:
                listening.append(line.split()[3])
        assert len(listening) >= 4, listening  # GCS, raylet, agents, worker
        loopback = re.compile(r"^(127\.0\.0\.1|\[::ffff:127\.0\.0\.1\]|\[::1\]):\d+$")
        assert all(loopback.match(a) for a in listening), listening
        assert temp_dir.is_dir()
    finally:
        ray_backend.stop_ray()
    assert not temp_dir.exists()
    after = set(system_tmp.iterdir()) if system_tmp.is_dir() else set()
    assert after == before


#: A fresh interpreter (its own environment): a local Ray's worker sees WORKER_ENV, the driver keeps its own values.
_ENV_CHILD = """
import json, os, sys
sys.path.insert(0, sys.argv[1])
import ray
from sddc_gym import ray_cluster
ray_cluster.start_ray(1, None)
keys = sorted(ray_cluster.WORKER_ENV)
worker = ray.get(ray.remote(lambda: {k: os.environ.get(k) for k in keys}).remote())
driver = {k: os.environ.get(k) for k in keys}
ray_cluster.stop_ray()
print(json.dumps({"worker": worker, "driver": driver}))
"""


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_local_rays_workers_get_one_thread_and_the_driver_keeps_its_environment() -> None:
    pytest.importorskip("ray")
    env = {k: v for k, v in os.environ.items() if k not in ray_cluster.WORKER_ENV}
    env["OMP_NUM_THREADS"] = "3"  # the caller's own value: restored; MKL_NUM_THREADS, OMP_WAIT_POLICY: unset
    proc = subprocess.run([sys.executable, "-c", _ENV_CHILD, str(ROOT)], capture_output=True, text=True, timeout=280, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["worker"] == ray_cluster.WORKER_ENV
    assert got["driver"] == {"MKL_NUM_THREADS": None, "OMP_NUM_THREADS": "3", "OMP_WAIT_POLICY": None}


#: A fresh interpreter: Ray started in a thread and shut down there in the background (as a pool's close does), then
#: either started again at once ("restart") or left to the exit ("exit").
_BACKGROUND_STOP_CHILD = """
import json, os, sys
from concurrent.futures import ThreadPoolExecutor
sys.path.insert(0, sys.argv[1])
import ray
from sddc_gym import ray_cluster
ex = ThreadPoolExecutor(1)
assert ex.submit(ray_cluster.start_ray, 1, None).result()
first = ray_cluster.session_dirs()[-1]
ray_cluster.stop_ray_in(ex)
ex.shutdown(wait=False)
out = {"first": first}
if sys.argv[2] == "restart":
    out["started_anew"] = ray_cluster.start_ray(1, None)
    out["first_left"] = os.path.exists(first)
    out["task"] = ray.get(ray.remote(lambda: 7).remote())
    second = ray_cluster.session_dirs()[-1]
    ray_cluster.stop_ray()
    out["second_left"] = os.path.exists(second)
print(json.dumps(out), flush=True)
"""


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize("mode", ["restart", "exit"])
def test_a_background_shutdown_is_waited_for_by_the_next_start_and_by_the_exit(mode: str) -> None:
    """Without the wait the next start would find Ray still initialised and not start; at the exit the shutdown in
    flight is finished (the executor's thread is joined) and the session folder removed."""
    pytest.importorskip("ray")
    proc = subprocess.run([sys.executable, "-c", _BACKGROUND_STOP_CHILD, str(ROOT), mode], capture_output=True, text=True, timeout=280)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert not Path(got["first"]).exists()
    if mode == "restart":
        assert got == {"first": got["first"], "started_anew": True, "first_left": False, "task": 7, "second_left": False}
