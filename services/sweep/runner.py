"""The runs of a sweep, either mode: which files (collect), one run in its own process group
(run_one), the progress line and the summary of the finished runs (finish).

A run is `hexapod sim --scenario FILE --json` in its own session, with its own router on a port
the kernel gives it and its own robot id (`sweep<token>-<k>-<attempt>`); a run that
could not run is run again (RunSettings.retries); its files go to one folder (the local mode's
--out/runs, or a Ray task's temporary folder on its node, services/sweep/cluster.py).
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from shared.config import ConfigError
from shared.procs import RUN_TAG_ENV, die_with_parent, stop_tagged


@dataclass(frozen=True)
class RunSettings:
    """What every run of a sweep shares (sent with each Ray task)."""
    retries: int
    timeout_s: float
    sim_args: str
    record_failed: bool

    @classmethod
    def from_args(cls, args) -> RunSettings:
        return cls(args.retries, args.timeout_s, args.sim_args, args.record_failed)


@dataclass(frozen=True)
class Job:
    k: int
    file: Path
    name: str                  # unique stem for the run's files
    duration_s: float
    seed: int | None
    index: int | None
    texture: Path | None = None    # the floor's image file, when the scenario names one


def _index_meta(folder: Path) -> dict[str, tuple[int | None, int | None]]:
    """File name -> (seed, index) from a folder's index.json (`hexapod courses`); {} without one."""
    idx = folder / "index.json"
    if not idx.is_file():
        return {}
    try:
        doc = json.loads(idx.read_text())
        return {c["file"]: (doc.get("seed"), c.get("index")) for c in doc.get("courses", [])}
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ConfigError(idx, "courses", f"not a courses index ({exc})") from None


def collect(inputs: list[str]) -> list[Job]:
    """The runs: each file, or each *.toml of a folder (sorted); seeds from the index.json of the
    folder (or of a file's folder). ConfigError (file, field, why) for a missing or bad file."""
    from shared.scenario import load_scenario

    files: list[tuple[Path, int | None, int | None]] = []
    metas: dict[Path, dict[str, tuple[int | None, int | None]]] = {}

    def meta_of(folder: Path) -> dict[str, tuple[int | None, int | None]]:
        if folder not in metas:                  # each folder's index.json is read once
            metas[folder] = _index_meta(folder)
        return metas[folder]

    for item in inputs:
        p = Path(item)
        if p.is_dir():
            meta = meta_of(p)
            tomls = sorted(p.glob("*.toml"))
            if not tomls:
                raise ConfigError(p, "", "no *.toml scenario files in this folder")
            files += [(f, *meta.get(f.name, (None, None))) for f in tomls]
        elif p.is_file():
            meta = meta_of(p.parent)
            files.append((p, *meta.get(p.name, (None, None))))
        else:
            raise ConfigError(p, "", "no such file or folder")
    jobs, used = [], set()
    for k, (f, seed, index) in enumerate(files):
        sc = load_scenario(f)
        name = f.stem
        while name in used:
            name = f"{name}_{k}"
        used.add(name)
        jobs.append(Job(k, f, name, sc.duration_s, seed, index, sc.floor.texture_file))
    return jobs


class Live:
    """The runs' processes alive now, so an interrupted sweep can stop each run's whole group."""

    def __init__(self):
        self.lock = threading.Lock()
        self.procs: set[subprocess.Popen] = set()
        self.stop = threading.Event()

    def add(self, proc: subprocess.Popen) -> None:
        with self.lock:
            self.procs.add(proc)

    def remove(self, proc: subprocess.Popen) -> None:
        with self.lock:
            self.procs.discard(proc)

    def stop_all(self) -> None:
        self.stop.set()
        with self.lock:
            procs = list(self.procs)
        for proc in procs:
            _kill_group(proc)


def run_one(job: Job, settings: RunSettings, runs: Path, token: str, live: Live) -> dict:
    """One closed-loop run in its own process group (retried when it could not run); its files
    go to the folder `runs`."""
    result_file, log_file = runs / f"{job.name}.json", runs / f"{job.name}.log"
    run_record, mcap = runs / f"{job.name}.run.json", runs / f"{job.name}.mcap"
    limit_s = settings.timeout_s or (120.0 + 4.0 * job.duration_s)
    result: dict = {}
    attempts = 0
    robot_id = ""
    t0 = time.monotonic()
    while attempts <= settings.retries and not live.stop.is_set():
        attempts += 1
        run_record.unlink(missing_ok=True)          # nothing of an earlier attempt passes for this one's
        mcap.unlink(missing_ok=True)
        robot_id = f"sweep{token}-{job.k}-{attempts}"
        cmd = [sys.executable, "-m", "services.sim", "--scenario", str(job.file), "--json", "--quiet",
               "--robot-id", robot_id, "--run-record", str(run_record), *shlex.split(settings.sim_args)]
        if settings.record_failed:
            cmd += ["--record", str(mcap)]
        with open(log_file, "w" if attempts == 1 else "a") as log:
            log.write(f"sweep: attempt {attempts}: {shlex.join(cmd)}\n")
            log.flush()
            # its own session (the group is stopped whole); SIGTERMed should this process die unawares
            # the attempt's robot id marks every process of its tree (see shared.procs.tagged)
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, text=True, start_new_session=True,
                                    env=dict(os.environ, **{RUN_TAG_ENV: robot_id}), preexec_fn=die_with_parent())
            live.add(proc)
            try:
                stdout = _wait(proc, time.monotonic() + limit_s)
                if stdout is None:
                    _kill_group(proc)
                    proc.communicate()
            except BaseException:                   # interrupted (a Ray task cancelled): the run goes too
                _kill_group(proc)
                raise
            finally:
                live.remove(proc)
                _stop_leftovers(robot_id, attempts, log)
            if stdout is None:
                result = {"error": f"no result within the run's limit of {limit_s:.0f} s (wall clock)"}
                continue
        lines = [ln for ln in stdout.splitlines() if ln.strip().startswith("{")]
        try:
            result = json.loads(lines[-1]) if lines else {}
        except json.JSONDecodeError:
            result = {}
        if not result:
            result = {"error": f"hexapod sim exited with code {proc.returncode} and no result line"}
        if proc.returncode == 2:
            break                                   # a bad file: running it again changes nothing
        if "error" not in result:
            break
    result_file.write_text(json.dumps(result) + "\n")
    return {"file": str(job.file), "name": job.name, "seed": job.seed, "index": job.index, "attempts": attempts,
            "robot_id": robot_id,
            "result": result, "result_file": str(result_file), "log": str(log_file),
            "run_record": str(run_record) if run_record.exists() else None,
            "recording": str(mcap) if mcap.exists() else None, "elapsed_s": round(time.monotonic() - t0, 2)}


def _wait(proc: subprocess.Popen, deadline: float) -> str | None:
    """The run's stdout once it ends; None at the deadline. In half-second slices, so that an
    exception raised in this thread from outside (Ray's cancel of a task) lands at once."""
    while True:
        try:
            return proc.communicate(timeout=max(0.0, min(0.5, deadline - time.monotonic())))[0]
        except subprocess.TimeoutExpired:
            if time.monotonic() >= deadline:
                return None


# a stopped `hexapod sim` stops its own services first (SIGTERM, 10 s grace each, then SIGKILL):
# it gets longer than that before its group is killed, so that no service waits on its
# parent-death signal alone
STOP_GRACE_S = 30.0


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def _stop_leftovers(robot_id: str, attempt: int, log) -> None:
    """Nothing of an attempt outlives it: a sim killed before it stopped its services (or one
    that died unawares) leaves them to their parent-death signal, which this does not wait for."""
    left = stop_tagged(robot_id, STOP_GRACE_S)
    if left:
        log.write(f"sweep: attempt {attempt}: {len(left)} of its processes outlived it "
                  f"(pids {' '.join(map(str, left))}); stopped\n")
        log.flush()


def progress(say, r: dict, done: int, total: int) -> None:
    """The line per finished run on stderr."""
    from services.sweep.summary import verdict

    if say is None:
        return
    ok, reason = verdict(r["result"])
    res = r["result"]
    node = r.get("ran_on") or "local"
    where = f", on node {node[:12]}" if node != "local" else ""
    say(f"sweep: [{done}/{total}] {r['name']}: {'ok' if ok else 'FAILED: ' + reason} "
        f"(sim {res.get('sim_time_s', '-')} s, wall {r['elapsed_s']} s, attempts {r['attempts']}{where})")


def finish(runs: list[dict], out: Path, wall_s: float, jobs: int, cluster: dict) -> dict:
    """The summary of the finished runs (either mode), saved as summary.json; only the failures'
    run records and recordings are kept."""
    from services.sweep.summary import summarize

    runs.sort(key=lambda r: r["file"])
    summary = summarize(runs)
    for r in runs:                                  # keep what is saved of the failures only
        if r["success"]:
            for key in ("run_record", "recording"):
                if r[key]:
                    Path(r[key]).unlink(missing_ok=True)
                    r[key] = None
        elif r["recording"] is None:
            r["recording"] = r["run_record"]
    for f in summary["failures"]:
        match = next(r for r in runs if r["file"] == f["file"])
        f["recording"], f["run_record"] = match["recording"], match["run_record"]
    summary.update({"jobs": jobs, "cluster": cluster, "wall_time_s": round(wall_s, 1),
                    "courses_per_hour": round(3600.0 * len(runs) / wall_s, 1) if wall_s > 0 else None,
                    "out": str(out),
                    "run_list": [{"file": r["file"], "success": r["success"], "reason": r["reason"],
                                  "seed": r["seed"], "index": r["index"], "attempts": r["attempts"],
                                  "robot_id": r["robot_id"], "log": r["log"], "ran_on": r["ran_on"],
                                  **{k: r["result"].get(k) for k in ("sim_time_s", "wall_time_s", "realtime_factor",
                                                                     "path_error_mm_max_3s", "min_clearance_m",
                                                                     "max_torque_ratio")}} for r in runs]})
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary
