"""`hexapod sim-compare [SCENARIOS ...] [--a FIELD=VALUE ...] [--b FIELD=VALUE ...]`: the same
closed loops under two sets of sim settings, side by side.

A change of the physics step, the contact model or the camera's timing changes what the robot
does a little; this says how much. Each scenario (default: every shipped one,
drake_model/scenarios/*.toml) runs `hexapod sim --json` once with settings A and once with B
(deploy/sim.toml plus each side's `--set` items), one run at a time, and the outcomes are
compared against stated tolerances (`Tolerances`): the same goal and collision outcome, no fall,
and the least clearance, the largest path error, the peak torque ratio, the time to the end and
the final position each within a bound. Prints a table (or with --json one JSON object: every
run's figures, each difference, and the verdict); writes it to --out as JSON. Exit code 0 when
every scenario agrees, 1 when one does not, 2 for a bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from shared.config import ConfigError

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS_DIR = ROOT / "drake_model" / "scenarios"


@dataclass(frozen=True)
class Tolerances:
    """How far B's outcome may be from A's and still count as the same behaviour."""

    clearance_m: float = 0.010          # least robot-obstacle distance
    path_error_mm: float = 2.0          # largest path error, every tick
    torque_ratio: float = 0.10          # peak |tau| / stall
    end_time_rel: float = 0.03          # simulated time to the run's end (goal + 1 s), relative
    final_position_m: float = 0.03      # final body position


def compare_runs(a: dict, b: dict, tol: Tolerances = Tolerances()) -> dict:
    """The differences of two `hexapod sim --json` results and whether they agree."""
    why = []
    for key in ("goal_reached", "fell"):
        if a[key] != b[key]:
            why.append(f"{key} {a[key]} -> {b[key]}")
    if (a["collisions"] > 0) != (b["collisions"] > 0):
        why.append(f"collisions {a['collisions']} -> {b['collisions']}")

    def diff(key: str, scale: float = 1.0) -> float | None:
        va, vb = a.get(key), b.get(key)
        if va is None or vb is None:
            return None if va is None and vb is None else math.inf
        return abs(float(vb) - float(va)) * scale

    d = {"clearance_m": diff("min_clearance_m"),
         "path_error_mm": diff("path_error_mm_max"),
         "torque_ratio": diff("max_torque_ratio"),
         "end_time_rel": diff("sim_time_s", 1.0 / max(float(a["sim_time_s"]), 1e-9)),
         "final_position_m": math.dist(a["final_pose"][:2], b["final_pose"][:2])}
    for key, value in d.items():
        if value is not None and value > getattr(tol, key):
            why.append(f"{key} differs by {value:.4g} (tolerance {getattr(tol, key):g})")
    return {"differences": d, "agree": not why, "why": why}


def _run(path: Path, overrides: list[str], controller: str) -> dict:
    from services.sim.config import load_sim_config
    from services.sim.runner import RunOptions, run_closed_loop

    cfg = load_sim_config(None, overrides)
    result = run_closed_loop(RunOptions(scenario_path=path, sim_config=cfg, controller=controller,
                                        progress_every_s=0.0), progress=lambda _m: None)
    # the largest path error, every tick: as scored, or as measured when the run is not scored
    # (a collision, a missed goal or a fall leave the scored figure null)
    if result.get("path_error_mm_max") is None:
        result["path_error_mm_max"] = result.get("path_error_mm_max_measured")
    return result


FIGURES = ("goal_reached", "collisions", "fell", "min_clearance_m", "path_error_mm_max",
           "max_torque_ratio", "sim_time_s", "final_pose", "realtime_factor", "time_s")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="hexapod sim-compare", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO.toml",
                   help="scenario files (default: every drake_model/scenarios/*.toml)")
    p.add_argument("--a", action="append", default=[], metavar="FIELD=VALUE",
                   help="one setting of A (a sim config --set item; repeat for more)")
    p.add_argument("--b", action="append", default=[], metavar="FIELD=VALUE",
                   help="one setting of B (a sim config --set item; repeat for more)")
    p.add_argument("--controller", default="pd", help="the simulated servos' controller (pd, pid, fuzzy_pid)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--out", metavar="FILE.json", default=None, help="also write the JSON here")
    args = p.parse_args(argv)
    from services.sim.config import load_sim_config

    files = [Path(s) for s in args.scenarios] or sorted(SCENARIOS_DIR.glob("*.toml"))
    try:
        for side in (args.a, args.b):
            load_sim_config(None, side)
        for f in files:
            if not f.is_file():
                raise ConfigError(f, "", "no such scenario file")
    except ConfigError as exc:
        print(f"hexapod sim-compare: {exc}", file=sys.stderr)
        return 2
    tol = Tolerances()
    rows = []
    for i, f in enumerate(files, 1):
        print(f"sim-compare: {i}/{len(files)} {f.name}: A ...", file=sys.stderr, flush=True)
        ra = _run(f, args.a, args.controller)
        print(f"sim-compare: {i}/{len(files)} {f.name}: B ...", file=sys.stderr, flush=True)
        rb = _run(f, args.b, args.controller)
        verdict = compare_runs(ra, rb, tol)
        rows.append({"scenario": f.name, "a": {k: ra.get(k) for k in FIGURES}, "b": {k: rb.get(k) for k in FIGURES},
                     **verdict})
        print(f"sim-compare: {f.name}: {'agree' if verdict['agree'] else 'DIFFER: ' + '; '.join(verdict['why'])}",
              file=sys.stderr, flush=True)
    doc = {"a": args.a, "b": args.b, "controller": args.controller, "tolerances": asdict(tol), "runs": rows,
           "agree": all(r["agree"] for r in rows)}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(doc, indent=1, default=float))
    if args.json:
        print(json.dumps(doc, default=float))
    else:
        print(table(doc))
    return 0 if doc["agree"] else 1


def table(doc: dict) -> str:
    """A Markdown table of a comparison: A -> B for each figure, and the verdict."""
    def f(v, fmt):
        return "-" if v is None else format(v, fmt)
    lines = ["| scenario | goal | collisions | clearance m | path error max mm | torque ratio | end s | rtf | verdict |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in doc["runs"]:
        a, b = r["a"], r["b"]
        lines.append(f"| {r['scenario']} | {a['goal_reached']} / {b['goal_reached']} | {a['collisions']} / "
                     f"{b['collisions']} | {f(a['min_clearance_m'], '.3f')} / {f(b['min_clearance_m'], '.3f')} | "
                     f"{f(a['path_error_mm_max'], '.2f')} / {f(b['path_error_mm_max'], '.2f')} | "
                     f"{a['max_torque_ratio']:.3f} / {b['max_torque_ratio']:.3f} | {a['sim_time_s']:.1f} / "
                     f"{b['sim_time_s']:.1f} | {a['realtime_factor']:.2f} / {b['realtime_factor']:.2f} | "
                     f"{'agree' if r['agree'] else 'differ: ' + '; '.join(r['why'])} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
