"""A two-node Ray cluster on this machine for the tests, on loopback addresses only.

``ray start --head`` and a second ``ray start --address`` joining it, each with one CPU, in a
temporary directory, each in its own process group with ``--block`` so that the test holds the
PID of every process it started. ``stop()`` ends them by those PIDs (SIGTERM, which makes
``ray start --block`` stop the node's processes; SIGKILL of the process group after a bounded
wait), checks that none is left and removes the temporary directory.

Addresses: the head advertises 127.0.0.2 and the second node 127.0.0.3 (both loopback; Ray
replaces the literal 127.0.0.1 and ``localhost`` by the machine's outward address, which the
tests must not use), and every port is chosen free on loopback beforehand.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

HEAD_IP = "127.0.0.2"
NODE_IP = "127.0.0.3"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ports(head: bool, node_manager: int) -> list[str]:
    names = [
        "object-manager-port",
        "dashboard-agent-listen-port",
        "dashboard-agent-grpc-port",
        "runtime-env-agent-port",
        "metrics-export-port",
    ]
    if head:
        names.append("ray-client-server-port")
    out = [f"--node-manager-port={node_manager}", *(f"--{n}={_free_port()}" for n in names)]
    lo = _free_port()
    # workers take ports from a small range of their own
    return [*out, f"--min-worker-port={lo}", f"--max-worker-port={lo + 40}"]


def _listening(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex((host, port)) == 0


def _pgid_members(pgid: int) -> list[int]:
    pids = []
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            stat = Path(f"/proc/{p}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] != "Z" and int(fields[2]) == pgid:
            pids.append(int(p))
    return pids


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
    except OSError:
        return ""


def _ppid(pid: int) -> int:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return -1


class LocalCluster:
    """Start with :meth:`start`; ``address`` is the head's GCS address for ``--ray``."""

    def __init__(self, python_path: str, cpus_per_node: int = 1) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="clfray", dir="/tmp"))
        self.port = _free_port()
        self.address = f"{HEAD_IP}:{self.port}"
        self.cpus = cpus_per_node
        self.procs: list[subprocess.Popen[bytes]] = []
        self.env = dict(
            os.environ,
            PYTHONPATH=python_path,
            RAY_USAGE_STATS_ENABLED="0",
            # no token authentication (Ray turns it on when ~/.ray/auth_token exists): the
            # cluster is on loopback and lives for one test module
            RAY_AUTH_MODE="disabled",
            OMP_NUM_THREADS="1",
        )
        ray_bin = Path(sys.executable).with_name("ray")
        self.ray = [str(ray_bin)] if ray_bin.exists() else [sys.executable, "-m", "ray"]

    def _start(self, name: str, args: list[str]) -> None:
        log = open(self.dir / f"{name}.log", "wb")  # noqa: SIM115 - closed with the process
        p = subprocess.Popen(
            [
                *self.ray,
                "start",
                "--block",
                "--disable-usage-stats",
                f"--num-cpus={self.cpus}",
                f"--object-store-memory={150 * 1024 * 1024}",
                *args,
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=self.env,
            start_new_session=True,
        )
        log.close()
        self.procs.append(p)

    def _wait(self, what: str, ready: Callable[[], bool], deadline: float) -> None:
        while not ready():
            dead = [p for p in self.procs if p.poll() is not None]
            if dead:
                raise RuntimeError(f"ray start exited with {dead[0].returncode} ({what})")
            if time.monotonic() > deadline:
                raise RuntimeError(f"timed out waiting for {what}")
            time.sleep(0.5)

    def start(self, timeout_s: float = 150.0) -> LocalCluster:
        """Both nodes up and registered with this process connected as the driver, or a
        RuntimeError with the nodes' logs (and everything stopped)."""
        os.environ.setdefault("RAY_DEDUP_LOGS", "0")  # read when ray is imported
        os.environ["RAY_AUTH_MODE"] = "disabled"  # as the nodes (see __init__)
        import ray

        deadline = time.monotonic() + timeout_s
        try:
            head_nm, node_nm = _free_port(), _free_port()
            self._start(
                "head",
                [
                    "--head",
                    f"--port={self.port}",
                    f"--node-ip-address={HEAD_IP}",
                    f"--temp-dir={self.dir}",
                    "--include-dashboard=false",
                    *_ports(True, head_nm),
                ],
            )
            self._wait("the head's raylet", lambda: _listening(HEAD_IP, head_nm), deadline)
            self._start(
                "node2",
                [
                    f"--address={self.address}",
                    f"--node-ip-address={NODE_IP}",
                    *_ports(False, node_nm),
                ],
            )
            self._wait("the second raylet", lambda: _listening(NODE_IP, node_nm), deadline)
            # the GCS is up (the raylets registered with it): connecting cannot hang now
            ray.init(address=self.address, log_to_driver=True)
            self._wait(
                "two alive nodes",
                lambda: sum(1 for n in ray.nodes() if n["Alive"]) >= 2,
                deadline,
            )
        except BaseException as e:
            logs = "\n".join(
                f"--- {f.name}\n{f.read_text(errors='replace')[-2000:]}"
                for f in sorted(self.dir.glob("*.log"))
            )
            self.stop()
            raise RuntimeError(f"{e}\n{logs}") from None
        return self

    def raylet_pids(self) -> list[int]:
        return [
            pid
            for p in self.procs
            for pid in _pgid_members(p.pid)
            if "/raylet" in _cmdline(pid).split(" ")[0]
        ]

    def busy_workers(self, task_name: str) -> list[int]:
        """PIDs of this cluster's worker processes now running the task called ``task_name``
        (Ray titles a busy worker ``ray::<task name>``)."""
        raylets = set(self.raylet_pids())
        out = []
        for p in os.listdir("/proc"):
            if (
                p.isdigit()
                and _ppid(int(p)) in raylets
                and _cmdline(int(p)).startswith(f"ray::{task_name}")
            ):
                out.append(int(p))
        return out

    def leftovers(self) -> list[str]:
        return [f"{pid} {_cmdline(pid)[:80]}" for p in self.procs for pid in _pgid_members(p.pid)]

    def stop(self, timeout_s: float = 30.0) -> None:
        """Disconnect, then stop every process this cluster started (second node first), by
        their PIDs."""
        import ray

        if ray.is_initialized():
            ray.shutdown()
        for p in reversed(self.procs):
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for p in reversed(self.procs):
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(max(0.1, deadline - time.monotonic()))
        # whatever a node left behind in its process group, and a node that ignored SIGTERM
        for p in self.procs:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(5)
        end = time.monotonic() + 10
        while self.leftovers() and time.monotonic() < end:
            time.sleep(0.2)
        if not self.leftovers():
            shutil.rmtree(self.dir, ignore_errors=True)
