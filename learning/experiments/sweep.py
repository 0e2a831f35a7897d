r"""Sweeps: the grid of methods and seeds of one experiment, run on Ray, then one aggregate.

A sweep is a list of :class:`SweepRun` (method, seed, run folder ``<root>/<method>_seed<seed>``). Each run is
one Ray task that calls the sweep's *run function* ``run_fn(method, seed, run_dir) -> dict`` (train, resuming
from the run folder's checkpoints, then evaluate; its result is the run's evaluation documents by split) and
writes the result atomically to ``<run_dir>/sweep_result.json``. That file marks the run finished:

* rerunning a sweep skips finished runs (no Ray task is started for them);
* a run killed in the middle, by ``kill -9`` of the whole sweep included, continues from its last checkpoint
  on the next call, because training resumes by itself in its run folder;
* while a task works in a run folder it holds an exclusive lock on ``<run_dir>/.sweep.lock``
  (``fcntl.flock``, released by the kernel when the process dies), so two sweeps over the same root never
  train one run twice at the same time; the second reports it ``busy``.

Every run gets a worker process of its own (Ray's ``max_calls=1``): a run sees the project's code and data
files as they stood when it started, both of them, never code imported for an earlier run beside data edited
since. Ray runs embedded on the local machine by default, as many runs at once as ``num_cpus / cpus_per_run``
allows; ``address`` connects to an existing cluster instead (``ray start --head`` on one machine, ``ray
start --address=...`` on the others, then ``hybrid-transport sweep ... --address auto``); the run folders
must then lie on storage every node sees. Each run's summary names the Ray node that ran it (``node``).

Ray on the loopback address: by itself Ray takes ``127.0.0.1`` to mean this machine's network address (the
interface of its route to 8.8.8.8) and binds its servers to every interface, unless its cluster mode is off. Every
sweep imports and starts Ray with ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` and usage statistics off
(:data:`RAY_ENVIRONMENT`, :func:`import_ray`), so the embedded Ray (node ``127.0.0.1``, no dashboard) advertises
and listens on 127.0.0.1 alone: its GCS, raylet, workers and agents. A cluster's nodes take their addresses when
they start; one on a single machine stays on the loopback address with its head started as
``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 ray start --head --node-ip-address 127.0.0.1``; ``ray start --address``
refuses that variable and without it turns ``--node-ip-address 127.0.0.1`` into the network address, so a second
node on the same machine needs Ray's lookup of its node address answered with 127.0.0.1
(``tests/test_ray_cluster.py`` starts such a two-node cluster). Joining a cluster, the driver takes
``127.0.0.1:PORT`` for that address, not for the network one.

An unreachable cluster fails fast, in one line (:class:`ClusterUnreachable`, an ``InputError``): the address must
accept a connection within :data:`CONNECT_TIMEOUT_S` (:func:`check_cluster_address`; a closed port is refused at
once), and Ray's own connection to the cluster's GCS, where something else answers, is bounded by
:data:`RAY_CONNECT_ENVIRONMENT`: one attempt of about 6 s instead of Ray's 20 attempts, over a minute.

Model-based controllers (``scripted``, ``mpc``, ``oracle``) have no training seed: each is one cell,
:func:`model_based_runs`, in ``<root>/model_based/<name>`` with the same result file and lock, evaluated once
on the same episodes as every policy.

Aggregate (:func:`aggregate_sweep`): per method, per object and per split, the mean success over the seeds
with a 95 % t confidence interval (:func:`~learning.experiments.statistics.mean_interval`); the paired difference of
every method to a reference method over the seeds they share (the evaluation episodes are the same for every
method, so a seed's difference compares the same episodes), with its interval; each run's own counts
(``per_seed_trials``: successes, trials and their Wilson interval), so that the noise of one run's
success over its trials can be set beside the spread over the seeds; written as JSON and as a Table-I-style
Markdown table. A model-based controller's interval is over its trials instead (one evaluation,
``k`` successes in ``n`` episodes): the Wilson score interval
(:func:`~learning.experiments.statistics.wilson_interval`).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from hybrid_transport.config.schema import InputError
from hybrid_transport.extras import require
from learning.experiments.statistics import interval_cell, mean_interval, pm_cell, success_rate

RESULT_FILE = "sweep_result.json"
LOCK_FILE = ".sweep.lock"
MODEL_BASED_DIR = "model_based"
SPLITS = ("seen", "unseen")
#: the methods of the paper's failure figure (Fig. 4), in its order
PAPER_FAILURE_METHODS = ("mappo_wo_pi", "mappo_wo_ae", "mappo_w_pi", "dereco")

RunFunction = Callable[[str, int, Path], dict]

#: the address every process of the embedded Ray takes, and advertises
LOOPBACK = "127.0.0.1"
#: the environment Ray is imported and started with (module docstring): cluster mode off, so that Ray keeps
#: ``127.0.0.1`` for itself instead of this machine's network address (Ray's ``services.get_node_ip_address``),
#: and no usage statistics
RAY_ENVIRONMENT = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}
#: Ray's own bounds on connecting to a cluster's GCS, where the environment does not set them: attempts (Ray's
#: ``node.py`` counts one a second, default 20) and the seconds each may wait for the connection and for the
#: cluster's answer (``ray_config_def.h``, defaults 5 and 30). Ray reads the last two when it is first imported.
RAY_CONNECT_ENVIRONMENT = {"RAY_gcs_server_port_wait_time_s": "1", "RAY_gcs_rpc_server_connect_timeout_s": "2",
                           "RAY_py_gcs_connect_timeout_s": "2"}
#: seconds a cluster address may take to accept a connection (:func:`check_cluster_address`)
CONNECT_TIMEOUT_S = 3.0


class ClusterUnreachable(InputError):
    """No Ray cluster answers at the address a sweep was given; one line (the command line prints it, exit 2)."""


@dataclass(frozen=True)
class SweepRun:
    """One cell of the grid: ``method`` trained with ``seed`` in ``run_dir``."""

    method: str
    seed: int
    run_dir: Path

    @property
    def result_path(self) -> Path:
        return self.run_dir / RESULT_FILE

    @property
    def finished(self) -> bool:
        return self.result_path.is_file()


def sweep_runs(methods: Sequence[str], seeds: Sequence[int], root: str | Path) -> list[SweepRun]:
    """The grid ``methods x seeds`` under ``root`` (every method gets the same seeds), seed-major: every method's
    first seed comes before any method's second, so a sweep stopped part-way has compared all methods once."""
    if not methods or not seeds:
        raise ValueError(f"a sweep needs at least one method and one seed, got {list(methods)} and {list(seeds)}")
    for name, values in (("methods", methods), ("seeds", seeds)):
        if len(set(values)) != len(values):
            raise ValueError(f"sweep {name} repeat an entry: {list(values)}")
    root = Path(root)
    return [SweepRun(m, int(s), root / f"{m}_seed{int(s)}") for s in seeds for m in methods]


def run_progress(run: SweepRun) -> str:
    """A cell's state from its folder alone, for the sweep's status lines: ``finished``, ``in progress:
    STAGE at N of BUDGET M environment steps`` (its latest checkpoint against ``budget.steps`` of its
    ``run.json``), ``started`` (a folder without a checkpoint yet) or ``not started``."""
    from learning.runs.checkpoints import LATEST, RUN_SETTINGS, load_checkpoint

    if run.finished:
        return "finished"
    if not (run.run_dir / LATEST).is_file():
        return "started" if run.run_dir.is_dir() else "not started"
    state = load_checkpoint(run.run_dir / LATEST)
    steps = int(state.get("total_env_steps", state.get("env_steps", 0)))
    settings_file = run.run_dir / RUN_SETTINGS
    budget = json.loads(settings_file.read_text()).get("budget.steps") if settings_file.is_file() else None
    of_budget = f" of {budget / 1e6:.2f} M" if budget else ""
    return f"in progress: {state.get('stage', '?')} at {steps / 1e6:.2f} M{of_budget} environment steps"


def model_based_runs(names: Sequence[str], root: str | Path) -> list[SweepRun]:
    """One cell per model-based controller, ``<root>/model_based/<name>``, seed 0 (they are not trained; the
    evaluation episodes fix everything random they meet)."""
    if len(set(names)) != len(names):
        raise ValueError(f"sweep controllers repeat an entry: {list(names)}")
    return [SweepRun(name, 0, Path(root) / MODEL_BASED_DIR / name) for name in names]


def _write_json_atomic(path: Path, document: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(document, indent=1))
    os.replace(tmp, path)


def execute_run(run_fn: RunFunction, run: SweepRun) -> dict:
    """Run one cell in this process: skip it if finished, refuse it if another process holds its lock.

    Returns ``{"method", "seed", "run_dir", "status"}`` with status ``finished`` (just now), ``skipped``
    (finished before) or ``busy`` (locked by another process); ``result`` holds the run function's result.
    """
    summary: dict[str, Any] = {"method": run.method, "seed": run.seed, "run_dir": str(run.run_dir)}
    if run.finished:
        return summary | {"status": "skipped", "result": json.loads(run.result_path.read_text())}
    run.run_dir.mkdir(parents=True, exist_ok=True)
    with open(run.run_dir / LOCK_FILE, "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            if error.errno in (errno.EAGAIN, errno.EACCES):
                return summary | {"status": "busy"}
            raise
        if run.finished:  # finished by another process between the check and the lock
            return summary | {"status": "skipped", "result": json.loads(run.result_path.read_text())}
        result = run_fn(run.method, run.seed, run.run_dir)
        _write_json_atomic(run.result_path, result)
    return summary | {"status": "finished", "result": result}


@contextlib.contextmanager
def _ray_environment(address: str | None) -> Iterator[None]:
    """:data:`RAY_ENVIRONMENT` (and, to join the cluster at ``address``, :data:`RAY_CONNECT_ENVIRONMENT` where the
    environment does not set it) in ``os.environ`` while the block runs, the environment as it was after it: what
    Ray starts inside the block inherits the settings, nothing started later does."""
    settings = dict(RAY_ENVIRONMENT)
    if address is not None:
        settings |= {name: os.environ.get(name, value) for name, value in RAY_CONNECT_ENVIRONMENT.items()}
    before = {name: os.environ.get(name) for name in settings}
    os.environ.update(settings)
    try:
        yield
    finally:
        for name, value in before.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def import_ray(address: str | None = None) -> ModuleType:
    """The ``ray`` module, imported with the sweep's settings (:func:`_ray_environment`; Ray reads its cluster mode
    and its GCS connection timeouts when it is first imported). Without Ray installed (the extra ``sweep``),
    :class:`~hybrid_transport.extras.MissingExtra`; RuntimeError if Ray was imported before with its cluster mode
    on, since it would then take this machine's network address for the loopback one."""
    with _ray_environment(address):
        ray = require("ray", "sweep", "sweep")
    from ray._private import ray_constants  # the setting has no public accessor

    if ray_constants.ENABLE_RAY_CLUSTER:
        raise RuntimeError("ray was imported before learning.experiments.sweep.import_ray with its cluster mode on, "
                           "so it would advertise this machine's network address; import it through import_ray, or "
                           "set RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 before importing it")
    return ray


def check_cluster_address(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """:class:`ClusterUnreachable` unless something accepts a connection at ``address`` (``HOST:PORT``, or
    ``ray://HOST:PORT``) within ``timeout_s``; ``auto`` (Ray finds a cluster started on this machine) is left to
    Ray. Milliseconds where the port is closed, where Ray would retry for over a minute."""
    if address == "auto":
        return
    host, colon, port = address.split("://", 1)[-1].rpartition(":")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ClusterUnreachable(f"Ray cluster address {address!r}: expected HOST:PORT (or auto)")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as error:
        raise ClusterUnreachable(
            f"no Ray cluster answers at {address} ({error.strerror or error}, waited up to {timeout_s:g} s): start "
            "one (ray start --head) or give the address of a running one") from None


@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None, progress: bool = True) -> Iterator[ModuleType]:
    """Ray for one sweep, shut down when the block ends; yields the ``ray`` module. Joined to the cluster at
    ``address`` (:class:`ClusterUnreachable` when nothing answers there, or what answers is no Ray cluster), or
    started on this machine with ``num_cpus`` (default: its cores), no dashboard, every process on
    :data:`LOOPBACK` (module docstring). ``progress`` passes the workers' output on to this process."""
    ray = import_ray(address)
    with _ray_environment(address):
        if address is None:
            ray.init(num_cpus=num_cpus if num_cpus is not None else os.cpu_count() or 1, include_dashboard=False,
                     _node_ip_address=LOOPBACK, log_to_driver=progress)
        else:
            check_cluster_address(address)
            try:
                ray.init(address=address, log_to_driver=progress)
            except ConnectionError as error:  # something answers, but no Ray cluster's GCS
                raise ClusterUnreachable(f"Ray cluster address {address}: {error}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _execute_on_node(run_fn: RunFunction, run: SweepRun) -> dict:
    """:func:`execute_run` as a Ray task: its summary also names the Ray node that ran it (``node``, its ID)."""
    import ray

    return execute_run(run_fn, run) | {"node": ray.get_runtime_context().get_node_id()}


def run_sweep(
    runs: Sequence[SweepRun],
    run_fn: RunFunction,
    *,
    address: str | None = None,
    num_cpus: int | None = None,
    cpus_per_run: float = 2.0,
    progress: bool = True,
) -> list[dict]:
    """Run every unfinished cell of ``runs`` as a Ray task (module docstring); returns :func:`execute_run`'s
    summaries in the order of ``runs``, each cell run now naming its Ray ``node``. ``run_fn`` must be picklable (a
    module-level function or a ``functools.partial`` of one). Embedded Ray gets ``num_cpus`` (default: this
    machine's) unless ``address`` names a cluster (:func:`ray_session`). Without Ray installed (the extra
    ``sweep``), :class:`~hybrid_transport.extras.MissingExtra` before any cell runs."""
    if not cpus_per_run > 0:
        raise ValueError(f"cpus_per_run must be > 0, got {cpus_per_run}")
    import_ray(address)
    summaries: dict[int, dict] = {}
    pending = [k for k, run in enumerate(runs) if not run.finished]
    for k, run in enumerate(runs):
        if k not in pending:
            summaries[k] = execute_run(run_fn, run)
    if pending:
        from tqdm import tqdm

        if address is None:
            num_cpus = num_cpus if num_cpus is not None else os.cpu_count() or 1
            if num_cpus < cpus_per_run:
                raise ValueError(f"a run needs {cpus_per_run} CPUs, the sweep has {num_cpus}")
        with ray_session(address, num_cpus, progress) as ray:
            # a fresh worker process per run (module docstring)
            task = ray.remote(num_cpus=cpus_per_run, max_calls=1)(_execute_on_node)
            handles = {task.remote(run_fn, runs[k]): k for k in pending}
            with tqdm(total=len(runs), initial=len(runs) - len(pending), desc="sweep", unit="run",
                      disable=not progress) as bar:
                remaining = list(handles)
                while remaining:
                    done, remaining = ray.wait(remaining, num_returns=1)
                    summaries[handles[done[0]]] = ray.get(done[0])
                    bar.update(1)
    return [summaries[k] for k in range(len(runs))]


# ------------------------------------------------------------------------------------------------- aggregate

def _controller_result(document: dict) -> dict:
    """The one controller's result inside an evaluation document ``{"controllers": {label: result}}``."""
    controllers = document.get("controllers", {})
    if len(controllers) != 1:
        raise ValueError(f"an evaluation document must hold exactly one controller, got {list(controllers)}")
    return next(iter(controllers.values()))


def aggregate_sweep(summaries: Sequence[dict], reference: str | None = None) -> dict:
    """Statistics over the finished runs' results (module docstring).

    Each summary's ``result`` maps a split name to an evaluation document. ``reference`` (default: the first
    method) is the method every other is compared with, seed by seed. Summaries with ``"kind": "model_based"``
    go to ``model_based`` with intervals over their trials, not into the seed statistics.
    """
    finished = [s for s in summaries if "result" in s and s.get("kind") != "model_based"]
    model_based = {s["method"]: _model_based_statistics(s["result"]) for s in summaries
                   if "result" in s and s.get("kind") == "model_based"}
    if not finished:
        raise ValueError("no finished training run to aggregate")
    methods = list(dict.fromkeys(s["method"] for s in finished))
    reference = reference if reference is not None else methods[0]
    if reference not in methods:
        raise ValueError(f"reference method {reference!r} has no finished run; finished: {methods}")
    # success[method][key][seed], key = object name or "<split> avg"
    success: dict[str, dict[str, dict[int, float]]] = {m: {} for m in methods}
    # counts[method][key][seed] = [successes, trials] of one run, pooled over a split's objects for "<split> avg"
    counts: dict[str, dict[str, dict[int, list[int]]]] = {m: {} for m in methods}
    failures: dict[str, dict[str, dict[str, list[float]]]] = {m: {} for m in methods}
    splits_of: dict[str, str] = {}
    for summary in finished:
        table = success[summary["method"]]
        for split, document in summary["result"].items():
            result = _controller_result(document)
            for name, entry in result["objects"].items():
                table.setdefault(name, {})[summary["seed"]] = float(entry["success_rate"])
                splits_of[name] = entry.get("split", split)
                if "successes" in entry and "trials" in entry:
                    k, n = int(entry["successes"]), int(entry["trials"])
                    counts[summary["method"]].setdefault(name, {})[summary["seed"]] = [k, n]
                    pooled = counts[summary["method"]].setdefault(f"{splits_of[name]} avg", {}).setdefault(
                        summary["seed"], [0, 0])
                    pooled[0] += k
                    pooled[1] += n
                for kind, rate in entry["failures"].items():
                    failures[summary["method"]].setdefault(name, {}).setdefault(kind, []).append(float(rate))
            if result.get(f"{split}_avg") is not None:
                table.setdefault(f"{split} avg", {})[summary["seed"]] = float(result[f"{split}_avg"])
    keys = [k for k in splits_of] + [f"{s} avg" for s in SPLITS if any(f"{s} avg" in success[m] for m in methods)]
    per_method = {
        m: {key: mean_interval(list(success[m][key].values()))
            | {"seeds": sorted(success[m][key]), "per_seed": dict(sorted(success[m][key].items()))}
            | ({"per_seed_trials": {seed: success_rate(k, n) for seed, (k, n) in sorted(counts[m][key].items())}}
               if key in counts[m] else {})
            for key in keys if key in success[m]}
        for m in methods
    }
    paired = {}
    for m in methods:
        if m == reference:
            continue
        paired[m] = {}
        for key in keys:
            shared = sorted(set(success[m].get(key, {})) & set(success[reference].get(key, {})))
            if shared:
                diffs = [success[m][key][s] - success[reference][key][s] for s in shared]
                paired[m][key] = mean_interval(diffs) | {"seeds": shared}
    failure_means = {m: {name: {kind: float(np.mean(v)) for kind, v in kinds.items()}
                         for name, kinds in failures[m].items()} for m in methods}
    return {"reference": reference, "columns": keys, "splits": splits_of, "success": per_method,
            "paired_difference_to_reference": paired, "failures": failure_means, "model_based": model_based}


def _model_based_statistics(result: dict) -> dict:
    """One model-based controller's success per object and per split average (pooled over the split's
    objects), each with its Wilson interval over the trials; and its failure rates per object."""
    objects, failures, pooled = {}, {}, {}
    for split, document in result.items():
        for name, entry in _controller_result(document)["objects"].items():
            k, n = int(entry["successes"]), int(entry["trials"])
            objects[name] = success_rate(k, n) | {"split": entry.get("split", split)}
            failures[name] = {kind: float(rate) for kind, rate in entry["failures"].items()}
            counts = pooled.setdefault(objects[name]["split"], [0, 0])
            counts[0] += k
            counts[1] += n
    return {"objects": objects, "failures": failures,
            "splits": {f"{split} avg": success_rate(k, n) for split, (k, n) in pooled.items()}}


def aggregate_markdown(aggregate: dict) -> str:
    """Table I: success (mean ± 95 % CI over seeds) per method and object, then the paired differences."""
    columns = aggregate["columns"]
    lines = ["| method | seeds | " + " | ".join(columns) + " |", "|" + " --- |" * (len(columns) + 2)]
    for method, table in aggregate["success"].items():
        seeds = max((len(s["seeds"]) for s in table.values()), default=0)
        lines.append(f"| {method} | {seeds} | " + " | ".join(pm_cell(table.get(c)) for c in columns) + " |")
    if aggregate["paired_difference_to_reference"]:
        reference = aggregate["reference"]
        lines += ["", f"Paired difference to {reference} (same seeds, same evaluation episodes):", "",
                  "| method | " + " | ".join(columns) + " |", "|" + " --- |" * (len(columns) + 1)]
        for method, table in aggregate["paired_difference_to_reference"].items():
            cells = [pm_cell(table.get(c)) for c in columns]
            lines.append(f"| {method} - {reference} | " + " | ".join(cells) + " |")
    if aggregate.get("model_based"):
        lines += ["", "Model-based controllers on the same episodes (one evaluation; Wilson 95 % interval over the "
                  "trials):", "", "| controller | " + " | ".join(columns) + " |", "|" + " --- |" * (len(columns) + 1)]
        for name, stats_of in aggregate["model_based"].items():
            table = stats_of["objects"] | stats_of["splits"]
            cells = [interval_cell(table.get(c)) for c in columns]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_aggregate(summaries: Sequence[dict], out_dir: str | Path, reference: str | None = None) -> list[Path]:
    """Aggregate, then write ``aggregate.json``, ``table.md``, Table I's ``summary.json`` and ``table1.md``
    (:mod:`learning.experiments.table1`), the learning curves of the trained runs (DeReCo as its stage 3, its teacher
    beside), the success per method and object with the seeds' range (``success_per_object.png``), the failure
    types on the unseen objects of the paper's four methods (``failure_types.png``, its
    Fig. 4) and of every method and controller (``failure_types_all.png``)."""
    from learning.dereco.methods import METHODS
    from learning.experiments.plots import plot_failure_bars, plot_learning_curves, plot_success_heatmap, run_curves
    from learning.experiments.table1 import method_diagnostics, table1_markdown, table1_summary

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    aggregate = aggregate_sweep(summaries, reference)
    trained = [s for s in summaries if "result" in s and s.get("kind") != "model_based"]
    summary = table1_summary(aggregate, method_diagnostics([(s["method"], s["run_dir"]) for s in trained]))
    written = [out / "aggregate.json", out / "table.md", out / "summary.json", out / "table1.md"]
    _write_json_atomic(written[0], aggregate)
    written[1].write_text(aggregate_markdown(aggregate) + "\n")
    _write_json_atomic(written[2], summary)
    written[3].write_text(table1_markdown(summary) + "\n")
    run_dirs = [Path(s["run_dir"]) for s in trained]
    for column, name in (("tracking_reward", "tracking_reward.png"), ("success", "training_success.png")):
        written.append(plot_learning_curves(run_curves(run_dirs, y=column), out / name,
                                            y_label=column.replace("_", " ")))
    failures = {METHODS[m].label if m in METHODS else m: kinds for m, kinds in aggregate["failures"].items()}
    failures |= {name: stats_of["failures"] for name, stats_of in aggregate["model_based"].items()}
    splits = aggregate["splits"] | {name: entry["split"] for stats_of in aggregate["model_based"].values()
                                    for name, entry in stats_of["objects"].items()}

    def bars(labels: Sequence[str]) -> dict:
        return {"controllers": {label: {"objects": {name: {"failures": kinds, "split": splits[name]}
                                                    for name, kinds in failures[label].items()}}
                                for label in labels}}

    heat_rows = {METHODS[m].label if m in METHODS else m: {key: list(stat["per_seed"].values())
                                                            for key, stat in table.items()}
                 for m, table in aggregate["success"].items()}
    heat_rows |= {name: {key: [stat["mean"]] for key, stat in (stats_of["objects"] | stats_of["splits"]).items()}
                  for name, stats_of in aggregate["model_based"].items()}
    written.append(plot_success_heatmap(heat_rows, aggregate["columns"], out / "success_per_object.png"))
    paper_four = [METHODS[m].label for m in PAPER_FAILURE_METHODS if METHODS[m].label in failures]
    if paper_four:
        written.append(plot_failure_bars(bars(paper_four), out / "failure_types.png"))
    written.append(plot_failure_bars(bars(list(failures)), out / "failure_types_all.png"))
    return written
