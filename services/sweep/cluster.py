"""`hexapod sweep --ray ADDRESS|ray://HOST:PORT|auto`: the same runs as Ray tasks on a cluster's nodes.

The sweep joins the cluster as a driver on one of its nodes (ADDRESS: the head's HOST:PORT, or
`auto`), or from any machine that reaches the head through Ray Client (`ray://HOST:PORT`, the
head's `--ray-client-server-port`, 10001 by default): the tasks, and the runs, are the same.

Each run is one task that asks for --ray-cpus CPUs (a run is about six processes) and runs
`run_one`, the local mode's run, on whichever node Ray picks (spread over the nodes): the same
isolation there (its own router on a port the node's kernel gives, its own robot id), the same
retries of a run that could not run. The node needs the project installed (the same venv, any
path: the task runs `python -m services.sim` with the node's own Python) but no files of the
sweep: the task carries its scenario's text (and the floor's image, if it names one), works in
a temporary folder of its own and sends back its files in its result (the result line, the
log, and for a failure the run record and with --record-failed the MCAP), which the driver
writes into --out/runs as the local mode would. Results come back as they finish (ray.wait), a
line each. A task whose worker process or node died is run again by Ray (--ray-retries, on any
node that has the CPUs); one still lost after those counts as an error. The summary is the
local mode's, with `cluster` naming the address and nodes and each run's `ran_on` its node id.

Ray is imported here only: `pip install '.[cluster]'` adds it; the local mode never needs it.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import signal
import socket
import tempfile
import time
from pathlib import Path

from services.sweep.runner import STOP_GRACE_S, Job, Live, RunSettings, finish, progress, run_one

INSTALL_HINT = "pip install '.[cluster]'"


class ClusterError(Exception):
    """The cluster cannot be used (Ray missing, no head at the address, no node big enough)."""


def pack(job: Job) -> dict:
    """What a task needs to run `job` on a node that has none of the sweep's files: the
    scenario's text and, when its floor names an image, that image (by its base name)."""
    text = job.file.read_text()
    files: dict[str, bytes] = {}
    if job.texture is not None:
        files[job.texture.name] = job.texture.read_bytes()
        text, n = re.subn(r"(?m)^(\s*texture\s*=\s*)(\"[^\"]*\"|'[^']*')", lambda m: f'{m.group(1)}"{job.texture.name}"',
                          text)
        if n != 1:
            raise ClusterError(f"{job.file}: floor.texture: cannot send its image to a node "
                               f"(write it as one line `texture = \"FILE\"` in [floor])")
    return {"k": job.k, "name": job.name, "file_name": job.file.name, "duration_s": job.duration_s,
            "seed": job.seed, "index": job.index, "toml": text, "files": files}


def materialize(packed: dict, folder: Path) -> Job:
    """The packed scenario (and its image) as files in `folder`; the Job that runs it there."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in packed["files"].items():
        (folder / Path(name).name).write_bytes(data)
    file = folder / Path(packed["file_name"]).name
    file.write_text(packed["toml"])
    return Job(packed["k"], file, packed["name"], packed["duration_s"], packed["seed"], packed["index"])


def run_packed(packed: dict, settings: RunSettings, token: str) -> dict:
    """The task's body on a node: run the scenario in a temporary folder; return the result and
    the files to keep (a failure's run record and recording too), as bytes."""
    import ray

    from services.sweep.summary import verdict

    ctx = ray.get_runtime_context()
    # under the node's Ray folder (--temp-dir, /tmp/ray by default): what a task killed with its
    # worker could not remove lies beside Ray's own logs and goes with them
    under = Path(ctx.get_temp_dir()) / "hexapod-sweep"
    under.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"{packed['name']}-", dir=under))
    try:
        job = materialize(packed, work / "in")
        (work / "runs").mkdir()
        entry = run_one(job, settings, work / "runs", token, Live())
        keep = ["log"] if verdict(entry["result"])[0] else ["log", "run_record", "recording"]
        files = {Path(entry[k]).name: Path(entry[k]).read_bytes() for k in keep if entry[k]}
        return {"result": entry["result"], "attempts": entry["attempts"], "robot_id": entry["robot_id"],
                "elapsed_s": entry["elapsed_s"], "files": files, "node_id": ctx.get_node_id(),
                "node_ip": ray.util.get_node_ip_address(), "host": socket.gethostname()}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def receive(job: Job, got: dict, runs: Path) -> dict:
    """A finished task's files written into `runs` (--out/runs here); its run entry, as the
    local mode's run_one returns it, with the node it ran on."""
    paths: dict[str, str | None] = {"run_record": None, "recording": None}
    for name, data in got["files"].items():
        name = Path(name).name
        (runs / name).write_bytes(data)
        if name.endswith(".run.json"):
            paths["run_record"] = str(runs / name)
        elif name.endswith(".mcap"):
            paths["recording"] = str(runs / name)
    result = dict(got["result"])
    if "file" in result:
        result["file"] = str(job.file)              # the node's copy was a temporary file
    result_file = runs / f"{job.name}.json"
    result_file.write_text(json.dumps(result) + "\n")
    return {"file": str(job.file), "name": job.name, "seed": job.seed, "index": job.index,
            "attempts": got["attempts"], "robot_id": got["robot_id"], "result": result,
            "result_file": str(result_file), "log": str(runs / f"{job.name}.log"), **paths,
            "elapsed_s": got["elapsed_s"], "ran_on": got["node_id"]}


def lost(job: Job, exc: BaseException, tries: int, runs: Path, elapsed_s: float) -> dict:
    """The run entry of a task that brought no result: Ray gave up on it (its worker or node
    lost every time, `tries` tries) or its code raised (RayTaskError, not retried)."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).strip()
    if isinstance(exc, _ray_task_error()):
        what, cause = "failed on its node", getattr(exc, "cause", None)
        detail = f"{type(cause).__name__}: {cause}" if cause is not None else (text.splitlines() or [""])[-1]
    else:
        what, detail = f"was lost after {tries} tries", f"{type(exc).__name__}: {(text.splitlines() or [''])[0]}"
    result = {"error": f"ray: the run's task {what} ({detail[:300]})"}
    result_file, log = runs / f"{job.name}.json", runs / f"{job.name}.log"
    result_file.write_text(json.dumps(result) + "\n")
    log.write_text(f"sweep: the Ray task of {job.file} {what}:\n{text}\n")
    return {"file": str(job.file), "name": job.name, "seed": job.seed, "index": job.index, "attempts": tries,
            "robot_id": "", "result": result, "result_file": str(result_file), "log": str(log),
            "run_record": None, "recording": None, "elapsed_s": round(elapsed_s, 2), "ran_on": None}


def _ray_task_error() -> type:
    import ray

    return ray.exceptions.RayTaskError


def import_ray():
    try:
        import ray
    except ImportError:
        raise ClusterError(f"--ray needs Ray, which is not installed: {INSTALL_HINT}") from None
    return ray


CLIENT_SCHEME = "ray://"


def probe(address: str, timeout_s: float = 5.0) -> None:
    """A head must answer at HOST:PORT, or its Ray Client server at ray://HOST:PORT (Ray itself
    would retry for minutes); `auto` is Ray's."""
    if address == "auto":
        return
    client = address.startswith(CLIENT_SCHEME)
    host, sep, port = address.removeprefix(CLIENT_SCHEME).rpartition(":")
    if not sep or not host or "/" in host or not port.isdigit():
        raise ClusterError(f"--ray {address}: not HOST:PORT (the head's address, e.g. 127.0.0.1:6379), "
                           f"ray://HOST:PORT (its Ray Client server, e.g. ray://127.0.0.1:10001) or auto")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        start = f"--ray-client-server-port={port}" if client else f"--port={port}"
        what = "Ray Client server" if client else "Ray head"
        raise ClusterError(f"--ray {address}: no {what} answers there ({exc.strerror or exc}); "
                           f"start one with `ray start --head {start}`") from None


CONNECT_TRIES = 3          # a head's Ray Client server that failed to start this client's server


def _reason(exc: BaseException) -> str:
    """One line: what the exception says, with the cause a server sends after its own header
    (Ray Client's "Initialization failure from server:" is followed by the server's traceback,
    whose last line names what failed)."""
    lines = [ln.strip() for ln in str(exc).strip().splitlines() if ln.strip()]
    if not lines:
        return type(exc).__name__
    return lines[0] if len(lines) == 1 else f"{lines[0]} {lines[-1]}"


def connect(address: str, say=None, tries: int = CONNECT_TRIES, pause_s: float = 3.0):
    """ray, connected to the cluster at `address`; ClusterError (one line) when it cannot be.

    Through Ray Client the head's client server starts a server process for each client; on a
    loaded head that start can fail once (ConnectionAbortedError, "Initialization failure from
    server"), and a new connection is a new start: tried `tries` times in all, `pause_s` more
    between each, each retry said on `say`."""
    ray = import_ray()
    probe(address)
    on_term = signal.getsignal(signal.SIGTERM)
    try:
        for attempt in range(1, tries + 1):
            try:
                ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
                break
            except ConnectionAbortedError as exc:     # the server's start for this client failed
                if attempt == tries:
                    raise ClusterError(f"--ray {address}: cannot join the cluster after {tries} tries: "
                                       f"{_reason(exc)} (the head's logs: ray_client_server*.err)") from None
                if say is not None:
                    say(f"sweep: --ray {address}: the head could not start a client server for this "
                        f"sweep ({_reason(exc)}); trying again ({attempt + 1} of {tries})")
                time.sleep(pause_s * attempt)
    except ImportError as exc:                    # ray:// without Ray's client part (grpcio)
        raise ClusterError(f"--ray {address}: Ray's client is not installed ({exc}): {INSTALL_HINT}") from None
    except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
        raise ClusterError(f"--ray {address}: cannot join the cluster: {_reason(exc)}") from None
    finally:
        # Ray's core worker takes SIGTERM over (it would end the process at once): the sweep's own
        # handler again, so a stopped sweep cancels its tasks and says so
        signal.signal(signal.SIGTERM, on_term)
    return ray


def cpus_of(ray) -> dict[str, float]:
    """node id -> CPUs, of the nodes alive now."""
    return {n["NodeID"]: float(n.get("Resources", {}).get("CPU", 0.0)) for n in ray.nodes() if n.get("Alive")}


def sweep_ray(jobs: list[Job], args, out: Path, say=None) -> dict:
    """Run the jobs as Ray tasks on the cluster at args.ray; returns the summary."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")    # a sweep sends nothing anywhere but its cluster
    packed = [pack(j) for j in jobs]                         # a bad file stops us before the cluster is joined
    ray = connect(args.ray, say)
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    try:
        nodes = cpus_of(ray)
        if not any(c >= args.ray_cpus for c in nodes.values()):
            raise ClusterError(f"--ray {args.ray}: no node has the {args.ray_cpus:g} CPUs a run asks for "
                               f"(--ray-cpus; the nodes have {sorted(nodes.values())}): the runs would wait forever")
        at_once = sum(int(c // args.ray_cpus) for c in nodes.values())
        if say is not None:
            say(f"sweep: {len(jobs)} runs on the Ray cluster at {args.ray} ({len(nodes)} nodes, "
                f"{sum(nodes.values()):g} CPUs, {args.ray_cpus:g} a run: up to {at_once} at a time); "
                f"files in {out}/")
        task = ray.remote(run_packed)
        settings = RunSettings.from_args(args)
        token = str(os.getpid())
        t0 = time.monotonic()
        refs = {task.options(num_cpus=args.ray_cpus, max_retries=args.ray_retries, retry_exceptions=False,
                             scheduling_strategy="SPREAD", name=f"sweep {j.name}").remote(p, settings, token): j
                for j, p in zip(jobs, packed)}
        pending = list(refs)
        runs: list[dict] = []
        starved_since: float | None = None
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1, timeout=1.0)
                for ref in done:
                    job = refs[ref]
                    try:
                        r = receive(job, ray.get(ref), runs_dir)
                    except ray.exceptions.RayError as exc:
                        r = lost(job, exc, args.ray_retries + 1, runs_dir, time.monotonic() - t0)
                    runs.append(r)
                    progress(say, r, len(runs), len(jobs))
                if pending and not done:
                    starved_since = _starving(ray, args, say, starved_since)
        except KeyboardInterrupt:
            _cancel(ray, pending)
            raise
        wall_s = time.monotonic() - t0
        cluster = {"mode": "ray", "address": args.ray, "cpus_per_run": args.ray_cpus,
                   "nodes": {nid: cpus for nid, cpus in sorted(nodes.items())}}
        return finish(runs, out, wall_s, at_once, cluster)
    finally:
        ray.shutdown()


def _starving(ray, args, say, since: float | None) -> float | None:
    """Say once (then every minute) when no node alive now could take a waiting run."""
    now = time.monotonic()
    if since is not None and now - since < 60.0:
        return since
    if any(c >= args.ray_cpus for c in cpus_of(ray).values()):
        return None
    if say is not None:
        say(f"sweep: waiting: no node of the cluster has {args.ray_cpus:g} CPUs now (a node lost?); "
            "the runs left start when one joins")
    return now


def _cancel(ray, pending: list) -> None:
    """Stop the tasks still running: a KeyboardInterrupt in each (its run stops its process
    group, giving the sim STOP_GRACE_S to stop its services), then, for what is still there
    10 s after that, its worker killed."""
    for ref in pending:
        ray.cancel(ref)
    if not pending:
        return
    _, still = ray.wait(pending, num_returns=len(pending), timeout=STOP_GRACE_S + 10.0)
    for ref in still:                               # only those not finished: a finished task is left alone
        ray.cancel(ref, force=True)
