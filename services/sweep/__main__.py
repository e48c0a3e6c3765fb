"""`hexapod sweep FILES|DIR ... [--jobs N | --ray ADDRESS|auto] [--out DIR] [--json] [--record-failed]`:
many closed-loop runs, summarized, on this machine or on a Ray cluster.

Each scenario file (a folder: its *.toml, e.g. what `hexapod courses` wrote) is one run of
`hexapod sim --scenario FILE --json`, each its own process tree: the run's own router on a port
the kernel gives it, its own robot id (`sweep<pid>-<k>-<attempt>`, so a run that found another's
router would not hear it), its own services. N runs go at once (--jobs). A run that could not
run (a service died, the lockstep stalled, the router lost its port to another run, or the run's
time limit) is run again up to --retries times; then it counts as a failure (an error).

Success: the goal reached, no collision, not fallen. The summary: the success rate with a 95 %
Wilson interval; n, min, median, p90 and max of the path errors, clearance, peak torque ratio,
simulated and wall time, realtime factor; every failure with its reason, its course's seed and
index (from the folder's index.json) and what was saved of it. Saved under --out:
runs/NAME.json (each run's result line), runs/NAME.log (its command and stderr, every attempt),
runs/NAME.run.json (the run record `hexapod report` draws figures from; kept for failures only)
and, with --record-failed, runs/NAME.mcap (every key, `hexapod replay`; kept for failures only:
it costs a recorder process per run); summary.json. Prints a table, or with --json the summary as one JSON line.
Exit code 0 when the sweep ran, whatever its outcome; 2 for a bad input (file, field, why).

With --ray ADDRESS (a head's host:port, `ray://host:port` of its Ray Client server from any
machine, or `auto`: the cluster this machine is a node of) each run is a Ray task that needs
--ray-cpus CPUs (services/sweep/cluster.py): the same run on a node, its files sent back in
the task's result into --out here, a task lost with its node run again (--ray-retries), the same
summary. Ray is an extra: pip install '.[cluster]'.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from services.sweep.runner import Job, Live, RunSettings, collect, finish, progress, run_one
from shared.config import ConfigError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hexapod sweep", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("inputs", nargs="+", metavar="FILES|DIR", help="scenario files, or folders of them")
    p.add_argument("--jobs", "-j", type=int, default=max(1, (os.cpu_count() or 2) // 2),
                   help="runs at once (default: half the CPU cores; each run is about six processes)")
    p.add_argument("--out", metavar="DIR", default="out/sweep", help="where the runs' files and summary.json go")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line (else a table)")
    p.add_argument("--record-failed", action="store_true",
                   help="record every run to MCAP (hexapod sim --record) and keep the failed runs' recordings")
    p.add_argument("--retries", type=int, default=1, help="re-runs of a run that could not run (default 1)")
    p.add_argument("--timeout-s", type=float, default=0.0,
                   help="wall-clock limit of one run (default 0: 120 s + 4 x the scenario's duration_s)")
    p.add_argument("--sim-args", default="", metavar="ARGS",
                   help="more options for every `hexapod sim` run, e.g. \"--controller pid\"")
    p.add_argument("--quiet", action="store_true", help="no progress line per finished run on stderr")
    p.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run on a Ray cluster: its head's HOST:PORT (from a node), ray://HOST:PORT (its Ray "
                        "Client server, from any machine) or auto (needs pip install '.[cluster]'; --jobs is "
                        "then unused)")
    p.add_argument("--ray-cpus", type=float, default=2.0,
                   help="CPUs one run asks of its Ray node (default 2: a run is about six processes)")
    p.add_argument("--ray-retries", type=int, default=3,
                   help="times Ray runs a task again when its worker or node was lost (default 3)")
    return p


def sweep(jobs: list[Job], args, out: Path, say=None) -> dict:
    """Run the jobs, `args.jobs` at a time on this machine; returns the summary (services/sweep/summary.py)."""
    (out / "runs").mkdir(parents=True, exist_ok=True)
    token = str(os.getpid())
    settings = RunSettings.from_args(args)
    live = Live()
    runs: list[dict] = []
    t0 = time.monotonic()
    pool = ThreadPoolExecutor(max_workers=max(1, args.jobs))
    try:
        futures = [pool.submit(run_one, j, settings, out / "runs", token, live) for j in jobs]
        for fut in as_completed(futures):
            r = fut.result()
            r["ran_on"] = "local"
            runs.append(r)
            progress(say, r, len(runs), len(jobs))
    except KeyboardInterrupt:
        live.stop_all()                             # the runs are in their own sessions: stop them here
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return finish(runs, out, time.monotonic() - t0, args.jobs, {"mode": "local"})


def main(argv: list[str] | None = None) -> int:
    from services.sweep.summary import table

    args = build_parser().parse_args(argv)
    if args.jobs < 1 or args.retries < 0 or args.timeout_s < 0 or not math.isfinite(args.timeout_s) or \
            args.ray_retries < 0 or not (args.ray_cpus > 0 and math.isfinite(args.ray_cpus)):
        print("hexapod sweep: error: --jobs must be >= 1, --ray-cpus > 0, --retries, --ray-retries and "
              "--timeout-s >= 0", file=sys.stderr)
        return 2
    try:
        jobs = collect(args.inputs)
    except ConfigError as exc:
        print(f"hexapod sweep: error: {exc}", file=sys.stderr)
        return 2
    def on_signal(signum, _frame):
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, on_signal)
    say = None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    try:
        if args.ray is not None:
            from services.sweep.cluster import ClusterError, sweep_ray
            try:
                summary = sweep_ray(jobs, args, Path(args.out), say)
            except ClusterError as exc:
                print(f"hexapod sweep: error: {exc}", file=sys.stderr)
                return 2
        else:
            if say is not None:
                say(f"sweep: {len(jobs)} runs, {args.jobs} at a time; files in {args.out}/")
            summary = sweep(jobs, args, Path(args.out), say)
    except KeyboardInterrupt:
        print("hexapod sweep: interrupted; the runs started were stopped", file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        print(table(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
