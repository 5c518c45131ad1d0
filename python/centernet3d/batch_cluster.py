"""A real Ray cluster on this machine for tests and benchmarks: a head node and worker nodes,
each a separate raylet started with ``ray start`` on 127.0.0.1, torn down by process id.

    with LocalCluster(worker_nodes=1, cpus_per_node=1) as cluster:
        batch.run(..., address=cluster.address)

Ray's token authentication stays on: the cluster gets a fresh random token, which every process
that joins it needs in its environment (``cluster.env``, RAY_AUTH_TOKEN). Every step is bounded in time (``timeout``); ``stop()`` ends this cluster's processes by their
ids (not ``ray stop``, which would end every Ray cluster on the machine).
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _ray_command() -> list[str]:
    ray = Path(sys.executable).with_name("ray")
    return [str(ray)] if ray.exists() else [sys.executable, "-m", "ray.scripts.scripts"]


class LocalCluster:
    def __init__(self, worker_nodes: int = 1, cpus_per_node: int = 1, timeout: float = 120,
                 object_store_bytes: int = 200_000_000):
        self.worker_nodes, self.cpus, self.timeout = worker_nodes, cpus_per_node, timeout
        self.object_store = object_store_bytes
        self.address = ""
        self.temp_dir = tempfile.mkdtemp(prefix="cn3d-ray-")
        self.env = dict(os.environ, RAY_AUTH_TOKEN=secrets.token_hex(32), RAY_USAGE_STATS_ENABLED="0")

    def _start(self, args: list[str]) -> None:
        common = ["--node-ip-address", "127.0.0.1", "--num-cpus", str(self.cpus),
                  "--num-gpus", "0", "--object-store-memory", str(self.object_store),
                  "--disable-usage-stats"]
        proc = subprocess.run([*_ray_command(), "start", *args, *common], env=self.env,
                              capture_output=True, text=True, timeout=self.timeout, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"ray start {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")

    def start(self) -> LocalCluster:
        port = _free_port()
        self.address = f"127.0.0.1:{port}"
        try:
            self._start(["--head", "--port", str(port), "--include-dashboard", "false",
                         "--temp-dir", self.temp_dir])
            for _ in range(self.worker_nodes):
                self._start(["--address", self.address])
            self.wait_for_nodes(1 + self.worker_nodes)
        except BaseException:
            self.stop()
            raise
        return self

    def alive_nodes(self) -> list[dict]:
        """The cluster's live nodes, asked from a separate process (this one stays Ray-free)."""
        code = ("import json, ray; ray.init(address=%r, log_to_driver=False); "
                "print(json.dumps([{'id': n['NodeID'], 'cpus': n['Resources'].get('CPU', 0)} "
                "for n in ray.nodes() if n['Alive']]))" % self.address)
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              env=self.env, timeout=self.timeout, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"cannot reach the Ray cluster at {self.address}: {proc.stderr[-2000:]}")
        return json.loads(proc.stdout.strip().splitlines()[-1])

    def wait_for_nodes(self, count: int) -> None:
        deadline = time.monotonic() + self.timeout
        while len(self.alive_nodes()) < count:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the Ray cluster at {self.address} has not {count} nodes "
                                   f"after {self.timeout} s")
            time.sleep(1)

    def processes(self) -> list[int]:
        """This cluster's processes: those naming its temp dir (GCS, raylets, agents) and their
        descendants (the workers). Other Ray clusters on the machine are left alone."""
        parents: dict[int, int] = {}
        ours: set[int] = set()
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                cmdline = (entry / "cmdline").read_bytes()
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            parents[int(entry.name)] = ppid
            if self.temp_dir.encode() in cmdline:
                ours.add(int(entry.name))
        grown = True
        while grown:
            children = {pid for pid, ppid in parents.items() if ppid in ours} - ours
            ours |= children
            grown = bool(children)
        ours.discard(os.getpid())
        return sorted(ours)

    def stop(self) -> None:
        """Ends this cluster's processes by their ids: SIGTERM, then SIGKILL what is left."""
        for sig in (signal.SIGTERM, signal.SIGKILL):
            pids = self.processes()
            for pid in pids:
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + 10
            while self.processes() and time.monotonic() < deadline:
                time.sleep(0.5)
            if not self.processes():
                return

    def __enter__(self) -> LocalCluster:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def actor_processes(marker: str = "DetectActor") -> list[int]:
    """PIDs of this machine's Ray worker processes running a batch actor (named ray::MapWorker...)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if cmdline.startswith("ray::") and marker in cmdline:
            pids.append(int(entry.name))
    return sorted(pids)
