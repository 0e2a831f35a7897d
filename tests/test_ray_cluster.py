"""The sweep's Ray on the loopback address only: a two-node cluster started on this machine (``ray start --head``
and ``ray start --address``) runs a tiny sweep through ``address`` on both nodes with the embedded sweep's results;
the cluster and the embedded Ray advertise and listen on 127.0.0.0/8 alone; an address where no cluster answers
fails in one line within seconds. Nothing here contacts an address outside 127.0.0.0/8.

``pytest -m ray_cluster`` runs these tests alone."""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import ipaddress
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import shortened_scenario_text

from learning.cli.sweep import train_and_evaluate
from learning.experiments.sweep import (
    CONNECT_TIMEOUT_S,
    RAY_ENVIRONMENT,
    ClusterUnreachable,
    check_cluster_address,
    ray_session,
    run_sweep,
    sweep_runs,
)

# a check, not an import: Ray imported before import_ray would keep its cluster mode on (import_ray refuses that)
pytestmark = [pytest.mark.ray_cluster,
              pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs the 'sweep' extra (Ray)")]

LOOPBACK = ipaddress.ip_network("127.0.0.0/8")
ITERATIONS = 1  # of 2 environments x 10 steps per run
#: seconds a node may take to start, the machine busy with other work
NODE_START_S = 120

#: Ray's command line, as ``ray`` runs it
RAY = "import sys\nfrom ray.scripts.scripts import main\nsys.exit(main())\n"
#: Ray's command line for a node joining the head on 127.0.0.1. With its cluster mode on (``ray start --address``
#: refuses it off), Ray takes ``127.0.0.1`` for this machine's network address; its lookup of the node's address
#: here answers the loopback address instead, what it answers with the cluster mode off.
RAY_JOIN_ON_LOOPBACK = ("import sys\nfrom ray._private import services\n"
                        "services.get_node_ip_address = lambda address=None: '127.0.0.1'\n"
                        "from ray.scripts.scripts import main\nsys.exit(main())\n")


def _free_ports(count: int) -> list[int]:
    """Ports free on 127.0.0.1 now (closed: nothing listens on them until someone binds them)."""
    with contextlib.ExitStack() as stack:
        sockets = [stack.enter_context(socket.socket()) for _ in range(count)]
        for s in sockets:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]


def _processes(root: int) -> list[int]:
    """``root`` and every process below it (from ``/proc``)."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError):
                parents[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
    family, frontier = [root], [root]
    while frontier:
        frontier = [pid for pid, parent in parents.items() if parent in frontier]
        family += frontier
    return family


def _listening_addresses(pids: list[int]) -> list[ipaddress.IPv4Address | ipaddress.IPv6Address]:
    """The local addresses of the TCP sockets the processes ``pids`` listen on (``/proc/net/tcp``, ``tcp6``)."""
    inodes = set()
    for pid in pids:
        with contextlib.suppress(OSError):
            for fd in os.listdir(f"/proc/{pid}/fd"):
                with contextlib.suppress(OSError):
                    link = os.readlink(f"/proc/{pid}/fd/{fd}")
                    if link.startswith("socket:["):
                        inodes.add(link[len("socket:["):-1])
    addresses = []
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:  # state LISTEN
                raw = bytes.fromhex(fields[1].split(":")[0])
                if sys.byteorder == "little":  # the kernel writes each 32-bit word in host order
                    raw = b"".join(raw[k:k + 4][::-1] for k in range(0, len(raw), 4))
                address = ipaddress.ip_address(raw)
                addresses.append(getattr(address, "ipv4_mapped", None) or address)
    return addresses


def _argument_addresses(pids: list[int]) -> list[str]:
    """The IPv4 addresses in the ``--...ip...=``, ``--...address...=`` and ``--...host...=`` arguments the
    processes ``pids`` were started with (the node and GCS addresses Ray hands its processes)."""
    found = []
    for pid in pids:
        with contextlib.suppress(OSError):
            for argument in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0"):
                if re.match(r"--[\w-]*(ip|address|host)[\w-]*=", argument):
                    found += re.findall(r"\d+\.\d+\.\d+\.\d+", argument)
    return found


def _advertised(ray) -> list[str]:
    """Every address the Ray this process is connected to advertises: the GCS's, each node's, and the node
    address a task sees."""
    addresses = [ray.get_runtime_context().gcs_address.rsplit(":", 1)[0]]
    for node in ray.nodes():
        addresses += [node["NodeManagerAddress"], node["NodeName"]]
    addresses.append(ray.get(ray.remote(num_cpus=0)(ray.util.get_node_ip_address).remote()))
    return addresses


def _assert_on_loopback(advertised: list[str], pids: list[int]) -> None:
    listening = _listening_addresses(pids)
    arguments = _argument_addresses(pids)
    assert advertised and listening and arguments
    assert [a for a in advertised if ipaddress.ip_address(a) not in LOOPBACK] == []
    assert [a for a in listening if a not in LOOPBACK] == []
    assert [a for a in arguments if ipaddress.ip_address(a) not in LOOPBACK] == []


@dataclass
class Cluster:
    """A Ray cluster of this machine: ``ray start`` processes (each its own process group) and the head's address."""

    address: str
    processes: list[subprocess.Popen]


def _start_node(code: str, arguments: list[str], env: dict, folder: Path) -> subprocess.Popen:
    """``ray start ARGUMENTS --block`` in a process group of its own; returns once the node is up."""
    log = folder.with_suffix(".log")
    with open(log, "w") as out:
        process = subprocess.Popen([sys.executable, "-c", code, "start", *arguments, "--block", "--node-ip-address",
                                    "127.0.0.1", "--num-cpus", "1", "--object-store-memory", str(100_000_000),
                                    "--disable-usage-stats", "--temp-dir", str(folder)],
                                   env=env, cwd=folder.parent, stdout=out, stderr=subprocess.STDOUT,
                                   start_new_session=True)
    deadline = time.monotonic() + NODE_START_S
    while "Ray runtime started" not in log.read_text():
        if process.poll() is not None or time.monotonic() > deadline:
            _stop([process])
            pytest.fail(f"ray start {' '.join(arguments)} did not start a node:\n{log.read_text()[-3000:]}")
        time.sleep(0.2)
    return process


def _stop(processes: list[subprocess.Popen]) -> None:
    """End the process groups of ``processes`` (Ray's processes and the workers they started): SIGTERM, then
    SIGKILL whatever is left after a few seconds."""
    for process in processes:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGTERM)
    for process in processes:
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(timeout=10)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()


@pytest.fixture
def loopback_cluster() -> Iterator[Cluster]:
    """A head and a second node joining it, on 127.0.0.1 alone, with one CPU each, no dashboard and Ray's files
    in a temporary folder; stopped afterwards, whatever the test did."""
    root = Path(tempfile.mkdtemp(prefix="rc", dir="/tmp"))  # Ray's socket paths must stay short
    base = {name: value for name, value in os.environ.items()
            if name not in ("RAY_ADDRESS", *RAY_ENVIRONMENT)} | {"RAY_USAGE_STATS_ENABLED": "0",
                                                                  "RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S": "0"}
    port, client_port, dashboard_port = _free_ports(3)
    processes: list[subprocess.Popen] = []
    try:
        processes.append(_start_node(RAY, ["--head", "--port", str(port), "--ray-client-server-port",
                                           str(client_port), "--dashboard-port", str(dashboard_port),
                                           "--include-dashboard", "false"],
                                     base | RAY_ENVIRONMENT, root / "head"))
        processes.append(_start_node(RAY_JOIN_ON_LOOPBACK, ["--address", f"127.0.0.1:{port}"], base, root / "node"))
        yield Cluster(f"127.0.0.1:{port}", processes)
    finally:
        _stop(processes)
        shutil.rmtree(root, ignore_errors=True)


def _result(summary: dict, root: Path) -> dict:
    """A run's result, its run folder's root replaced and the code's git state left out (the two sweeps of a test
    may straddle a commit to this working tree)."""
    text = json.dumps(summary["result"]).replace(str(root), "ROOT")
    return json.loads(text, object_hook=lambda d: {k: v for k, v in d.items() if k not in ("git_commit", "git_dirty")})


def test_a_tiny_sweep_on_a_two_node_loopback_cluster_runs_on_both_nodes_with_the_embedded_sweeps_results(
        tmp_path, tiny_experiment, loopback_cluster):
    experiment = tiny_experiment("tiny", ["mappo_wo_pi"], [0, 1], ITERATIONS)
    (tmp_path / "unseen.toml").write_text(shortened_scenario_text(
        "eval_unseen.toml",
        ('names = ["hexagon", "triangle", "l_bar", "thick_bar", "octagon", "semi_ellipse"]', 'names = ["hexagon"]')))
    # the sweep command's run function: train, then evaluate on one unseen object, one trial
    run_fn = functools.partial(train_and_evaluate, str(experiment), (), (("unseen", str(tmp_path / "unseen.toml")),), 1)
    with ray_session(loopback_cluster.address, progress=False) as ray:
        deadline = time.monotonic() + 60
        while len([n for n in ray.nodes() if n["Alive"]]) < 2 and time.monotonic() < deadline:
            time.sleep(0.5)
        nodes = {node["NodeID"] for node in ray.nodes() if node["Alive"]}
        advertised = _advertised(ray)
    assert len(nodes) == 2

    clustered = run_sweep(sweep_runs(["mappo_wo_pi"], [0, 1], tmp_path / "cluster"), run_fn,
                          address=loopback_cluster.address, cpus_per_run=1, progress=False)
    embedded = run_sweep(sweep_runs(["mappo_wo_pi"], [0, 1], tmp_path / "embedded"), run_fn, num_cpus=2,
                         cpus_per_run=1, progress=False)
    assert [s["status"] for s in clustered + embedded] == ["finished"] * 4
    assert {s["node"] for s in clustered} == nodes  # one run on each node
    assert [_result(s, tmp_path / "cluster") for s in clustered] == [_result(s, tmp_path / "embedded")
                                                                     for s in embedded]
    unseen = clustered[0]["result"]["unseen"]["controllers"]
    assert next(iter(unseen.values()))["objects"]["hexagon"]["trials"] == 1
    _assert_on_loopback(advertised, [pid for p in loopback_cluster.processes for pid in _processes(p.pid)])


def test_the_embedded_ray_of_a_sweep_advertises_and_listens_on_the_loopback_address_alone():
    before = {name: os.environ.get(name) for name in RAY_ENVIRONMENT}
    with ray_session(num_cpus=1, progress=False) as ray:
        _assert_on_loopback(_advertised(ray), _processes(os.getpid()))
    assert {name: os.environ.get(name) for name in RAY_ENVIRONMENT} == before  # Ray's settings, for Ray alone


def test_a_sweep_given_a_closed_port_fails_in_one_line_at_once(tmp_path, tiny_experiment):
    experiment = tiny_experiment("tiny", ["mappo_wo_pi"], [0], ITERATIONS)
    (work := tmp_path / "work").mkdir()
    address = f"127.0.0.1:{_free_ports(1)[0]}"
    message = (f"no Ray cluster answers at {address} (Connection refused, waited up to {CONNECT_TIMEOUT_S:g} s): "
               "start one (ray start --head) or give the address of a running one")
    started = time.monotonic()
    with pytest.raises(ClusterUnreachable) as error:
        check_cluster_address(address)
    assert str(error.value) == message and time.monotonic() - started < 1

    started = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "hybrid_transport.cli", "sweep", str(experiment), "--address",
                           address], cwd=work, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.splitlines() == [f"error: {message}"], done.stderr
    assert time.monotonic() - started < 30  # the interpreter and the command's imports: no Ray, no retries
    assert list(work.iterdir()) == []  # no sweep folder (runs/tiny) either


def test_an_address_where_something_else_answers_fails_within_ray_s_bounded_connection_time(tmp_path):
    """A listening socket that never answers as a GCS: Ray's own connection gives up within its bounds
    (RAY_CONNECT_ENVIRONMENT), in one ClusterUnreachable; a fresh interpreter, since Ray reads some of them when
    first imported."""
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        address = f"127.0.0.1:{listener.getsockname()[1]}"
        started = time.monotonic()
        done = subprocess.run([sys.executable, "-c", "import sys\nfrom learning.experiments.sweep import ray_session\n"
                               "with ray_session(sys.argv[1], progress=False):\n    pass\n", address],
                              cwd=tmp_path, capture_output=True, text=True, timeout=120)
        elapsed = time.monotonic() - started
    assert done.returncode == 1
    assert done.stderr.splitlines()[-1] == (f"learning.experiments.sweep.ClusterUnreachable: Ray cluster address "
                                            f"{address}: Failed to connect to Ray cluster at {address}")
    assert elapsed < 40  # Ray's defaults take over a minute
