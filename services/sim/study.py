"""`hexapod control-study`: the joint controllers side by side on the Drake robot (laptop side).

The three laws of the simulated servos (services/sim/robot.py, shared/control.py) run on the
same robot, reference and stall clamp:

* `pd`: the hobby servo's own loop, tau = clip(Kp e - Kd qd, +-stall), Kp = stall / 2 deg,
  Kd = stall / no-load speed (what the sim models by default);
* `pid`: eq. 38, tau = kP e + kI e_I + kD e_D, kP = the servo's Kp, kI and kD from the search;
* `fuzzy_pid`: eq. 39-46 as corrected in shared/control.py (partition-of-unity memberships,
  product inference over 27 rules, certainty-equivalence torque), its rule centres adapting by
  the normalised gradient law with leakage written down there.

Cases (every one a fresh Drake world: floor only, 2 ms step, the sim's servo model):

* steps: one joint of leg 1 (coxa, femur, tibia) stepped while the leg is in the air (the
  other five stand; leg 1's foot lifted 40 mm first) and while it stands under the body's
  weight. The step's target is rate-limited to the servo's no-load speed, as the sim's
  reference always is. Rise (10-90 %), overshoot, 2 % settling time are measured on the joint
  angle against the step; IAE against the (rate-limited) reference, i.e. what the loop adds to
  the slew the servo cannot avoid; peak |tau| / stall and the share of the plant steps at the
  stall clamp on the stepped joint.
* walking: the gait (shared.gait, in-process) walks tripod, ripple and wave at the planner's
  0.06 m/s (the gait limits a slower gait's speed itself); RMS and largest tracking error of all
  18 joints against their reference after the first second, peak |tau| / stall and the share of
  plant steps with any joint at stall.
* robustness: the tripod walk and the stance femur step again with +0.5 kg on the body, the
  link masses +-20 %, the servo supply at 4.8 V (stall torque and speed of the datasheet), foot
  friction 0.5 and 1.0 (foot-floor static coefficient); the controllers keep the gains tuned on
  the nominal robot.
* tuning (`tune`): a grid search, rerunnable and deterministic, over pid's (kI / kP, kD / kP)
  and then fuzzy_pid's (boost, adaptation rate) on the nominal robot (cases: `SearchSpace`);
  cost J (seconds, lower is better, `cost`):
      J = sum over tuning steps of IAE / |step|  +  0.1 s/deg * RMS walking error (deg)
          + 2 s * share of plant steps at stall (mean over the tuning cases)
          + 0.5 s * max(0, walking peak |tau| / stall - 0.8) / 0.2
  i.e. tracking error (the two error terms weigh about the same at the shipped gains), with
  saturation penalised: time at the clamp heavily, a walking peak above 80 % of stall (the
  margin the closed loop's torque acceptance needs) progressively. (A step's first
  milliseconds always reach the clamp: the rate-limited reference starts at the servo's full
  speed, so its peak alone tells the gains apart no better than the time at stall does.)

Output in `--out DIR`: study.json (every figure, the search's grid, the gains), study.md (the
tables) and PNG plots (steps.png, tracking.png, fuzzy_gains.png, tuning.png) when matplotlib is
installed (`pip install -e '.[study]'`). `--quick`: a short subset (femur steps, 2.5 s tripod walks, two
robustness cases, a 2 x 2 search on 2 s walks) for the test suite.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared.robot import JOINT_KINDS, N_JOINTS, Robot, default_robot, joint_index, vary_robot

CONTROLLERS = ("pd", "pid", "fuzzy_pid")
STUDY_TIME_STEP_S = 0.002     # the plant step of every case: finer than a closed run's, one law update per step
STALL_FRACTION = 0.999          # |tau| at or above this share of stall counts as "at stall"
STEP_AIR_RAD = {"coxa": 0.3, "femur": 0.3, "tibia": 0.3}       # leg in the air (foot 40 mm up)
STEP_STANCE_RAD = {"coxa": 0.05, "femur": -0.1, "tibia": 0.05}  # foot on the floor, under load
LIMIT_MARGIN_RAD = math.radians(2.0)                           # a step's target stays this far inside the limits
WALK_SPEED_MPS = 0.06
SETTLE_BAND = 0.02


# ------------------------------------------------------------------ the robot variants

@dataclass(frozen=True)
class Plant:
    """A variant of the robot the controllers run on (their gains stay the nominal ones)."""

    name: str = "nominal"
    payload_kg: float = 0.0             # added to the body
    link_scale: float = 1.0             # every link's mass times this (the body's unchanged)
    supply_V: float = 6.0
    mu_foot_floor: float | None = None  # None: the model's 0.9

    def robot(self, base: Robot | None = None) -> Robot:
        return vary_robot(default_robot() if base is None else base, link_mass_scale=self.link_scale,
                          payload_kg=self.payload_kg, supply_voltage_V=self.supply_V)


NOMINAL = Plant()
ROBUSTNESS = (Plant("payload +0.5 kg", payload_kg=0.5), Plant("links +20 %", link_scale=1.2),
              Plant("links -20 %", link_scale=0.8), Plant("supply 4.8 V", supply_V=4.8),
              Plant("friction 0.5", mu_foot_floor=0.5), Plant("friction 1.0", mu_foot_floor=1.0))
ROBUSTNESS_QUICK = (ROBUSTNESS[0], ROBUSTNESS[3])


# ------------------------------------------------------------------ gains

@dataclass(frozen=True)
class Gains:
    """The tunable part of the servo config (services.sim.config.ServoConfig fields)."""

    pid_ki_ratio: float = 2.0
    pid_kd_ratio: float = 0.012
    fuzzy_boost: float = 0.5
    fuzzy_gamma: float = 10.0           # the same normalised rate for kP, kI and kD (1/s)

    def servo(self, controller: str):
        from services.sim.config import ServoConfig
        return dataclasses.replace(ServoConfig(), controller=controller, pid_ki_ratio=self.pid_ki_ratio,
                                   pid_kd_ratio=self.pid_kd_ratio, fuzzy_boost=self.fuzzy_boost,
                                   fuzzy_gamma=(self.fuzzy_gamma,) * 3)


def default_gains() -> Gains:
    """The gains the sim ships (ServoConfig's defaults)."""
    from services.sim.config import ServoConfig
    sc = ServoConfig()
    return Gains(sc.pid_ki_ratio, sc.pid_kd_ratio, sc.fuzzy_boost, float(sc.fuzzy_gamma[0]))


# ------------------------------------------------------------------ running a case

class Trace:
    """What every 2 ms plant step leaves: time, angle, reference, torque / stall of one joint
    (or all), the fuzzy gains of that joint, and whether any joint was at stall."""

    def __init__(self, joint: int | None):
        self.joint = joint
        self.t, self.q, self.q_ref, self.ratio, self.gains = [], [], [], [], []
        self.any_stall, self.err = [], []

    def __call__(self, sim, tau_applied) -> None:
        x = sim.plant.GetPositions(sim.pctx)[sim.qi]
        ratio = np.abs(tau_applied) / sim.stall
        self.t.append(sim.t)
        self.any_stall.append(bool(np.any(ratio >= STALL_FRACTION)))
        self.err.append(sim.q_ref - x)
        j = self.joint
        if j is not None:
            self.q.append(x[j])
            self.q_ref.append(sim.q_ref[j])
            self.ratio.append(ratio[j])
            if sim.fuzzy is not None:
                self.gains.append(sim.fuzzy.gains[j].copy())
        else:
            self.ratio.append(float(ratio.max()))

    def arrays(self) -> dict:
        return {k: np.asarray(getattr(self, k)) for k in ("t", "q", "q_ref", "ratio", "gains", "any_stall", "err")}


def _sim(controller: str, gains: Gains, plant: Plant):
    from services.sim.config import SimConfig
    from services.sim.robot import SimRobot
    from shared.scenario import Goal, RobotStart, Scenario

    scn = Scenario(name="control study", duration_s=60.0, robot=RobotStart(), goal=Goal(position=(3.0, 0.0)))
    return SimRobot(scn, SimConfig(camera=False, time_step_s=STUDY_TIME_STEP_S, servo=gains.servo(controller)), robot=plant.robot(),
                    render=False, mu_foot_floor=plant.mu_foot_floor)


def _hold(sim, q, seconds: float) -> None:
    for _ in range(int(round(seconds / sim.cfg.control_period_s))):
        sim.set_targets(q, np.zeros(N_JOINTS))
        sim.advance()


def step_metrics(t: np.ndarray, q: np.ndarray, q_ref: np.ndarray, ratio: np.ndarray, q0: float, q1: float) -> dict:
    """Rise (10-90 %), overshoot (% of the step), 2 % settling time (None: not within the
    window), IAE against the reference (rad s), peak |tau| / stall, share of steps at stall."""
    step = q1 - q0
    y = (q - q0) / step                                   # 0 before, 1 at the target
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    t0 = t[0] - dt[0]

    def first(mask):
        i = np.flatnonzero(mask)
        return float(t[i[0]] - t0) if len(i) else None

    t10, t90 = first(y >= 0.1), first(y >= 0.9)
    outside = np.flatnonzero(np.abs(y - 1.0) > SETTLE_BAND)
    if len(outside) == 0:
        settle = 0.0
    elif outside[-1] == len(y) - 1:
        settle = None
    else:
        settle = float(t[outside[-1] + 1] - t0)
    return {"rise_s": None if t10 is None or t90 is None else t90 - t10,
            "overshoot_pct": float(max(0.0, 100.0 * (y.max() - 1.0))),
            "settling_s": settle,
            "iae_rad_s": float(np.sum(np.abs(q_ref - q) * dt)),
            "peak_tau_ratio": float(ratio.max()),
            "stall_fraction": float(np.mean(ratio >= STALL_FRACTION)),
            "final_error_rad": float(q1 - q[-1])}


def run_step(controller: str, gains: Gains, kind: str, stance: bool, plant: Plant = NOMINAL,
             window_s: float = 0.5, keep_trace: bool = False) -> dict:
    """A step of leg 1's `kind` joint, the leg in the air (foot 40 mm up) or in stance."""
    from drake_model.world import standing_q
    from shared.kinematics import body_ik

    sim = _sim(controller, gains, plant)
    r = sim.robot
    q = standing_q(r)
    _hold(sim, q, 0.4)
    if not stance:
        feet = r.neutral_feet_B.copy()
        feet[0, 2] += 0.04
        q = body_ik(feet, r)
        _hold(sim, q, 0.4)
    j = joint_index(1, kind)
    q1 = q.copy()
    q1[j] += (STEP_STANCE_RAD if stance else STEP_AIR_RAD)[kind]
    q1[j] = min(max(q1[j], r.joint_lower_rad[j] + LIMIT_MARGIN_RAD), r.joint_upper_rad[j] - LIMIT_MARGIN_RAD)
    x0 = float(sim.joint_state()[0][j])
    trace = Trace(j)
    sim.on_step = trace
    _hold(sim, q1, window_s)
    a = trace.arrays()
    out = step_metrics(a["t"], a["q"], a["q_ref"], a["ratio"], x0, float(q1[j]))
    out.update(controller=controller, joint=kind, leg="stance" if stance else "air", plant=plant.name,
               step_rad=float(q1[j] - q[j]), fell=sim.meas.fell)
    if keep_trace:
        out["_trace"] = {"t": a["t"] - a["t"][0], "q": a["q"] - x0, "target": float(q1[j] - x0), "gains": a["gains"]}
    return out


def run_walk(controller: str, gains: Gains, gait_name: str, seconds: float, plant: Plant = NOMINAL,
             keep_trace: bool = False) -> dict:
    """The gait walks forward at WALK_SPEED_MPS (ramped in over 1 s) for `seconds`."""
    from shared.gait import Command, Gait

    sim = _sim(controller, gains, plant)
    gait = Gait(gait=gait_name)          # the gait plans for the nominal robot, whatever the plant
    j = joint_index(1, "femur")
    trace = Trace(j)
    sim.on_step = trace
    n = int(round(seconds / sim.cfg.control_period_s))
    ramp = int(round(1.0 / sim.cfg.control_period_s))
    for k in range(n):
        cmd = Command(WALK_SPEED_MPS * min(1.0, k / ramp), 0.0, 0.0, gait=gait_name)
        out = gait.step(cmd) if k else gait.last
        sim.set_targets(out.q, out.qd)
        sim.advance()
    a = trace.arrays()
    after = a["t"] >= 1.0
    err = a["err"][after]
    res = {"controller": controller, "gait": gait_name, "plant": plant.name, "seconds": seconds,
           "rms_error_deg": float(np.degrees(np.sqrt(np.mean(err ** 2)))),
           "max_error_deg": float(np.degrees(np.max(np.abs(err)))),
           "peak_tau_ratio": sim.meas.max_torque_ratio,
           "stall_fraction": float(np.mean(a["any_stall"])),
           "walked_m": float(sim.truth()["pose"][0]), "fell": sim.meas.fell}
    if len(a["gains"]):
        sc = sim.cfg.servo
        nominal = np.array([sim.kp[j], sc.pid_ki_ratio * sim.kp[j], sc.pid_kd_ratio * sim.kp[j]])
        ratio = a["gains"] / nominal
        res["fuzzy_gain_ratio_min"] = [float(v) for v in ratio.min(axis=0)]    # leg 1 femur's kP, kI, kD
        res["fuzzy_gain_ratio_max"] = [float(v) for v in ratio.max(axis=0)]    # over the nominal PID's
    if keep_trace:
        res["_trace"] = {"t": a["t"], "err_deg": np.degrees(np.sqrt(np.mean(a["err"] ** 2, axis=1))),
                         "gains": a["gains"]}
    return res


# ------------------------------------------------------------------ tuning

def cost_terms(steps: list[dict], walk: dict) -> dict:
    """The search's cost J (s) and its terms, see the module docstring (a fall adds 10 s)."""
    iae = sum(s["iae_rad_s"] / abs(s["step_rad"]) for s in steps)
    stall = (sum(s["stall_fraction"] for s in steps) + walk["stall_fraction"]) / (len(steps) + 1)
    terms = {"iae_s": iae, "walk_s": 0.1 * walk["rms_error_deg"], "stall_s": 2.0 * stall,
             "peak_s": 0.5 * max(0.0, walk["peak_tau_ratio"] - 0.8) / 0.2,
             "fall_s": 10.0 if walk["fell"] or any(s["fell"] for s in steps) else 0.0}
    terms = {k: float(v) for k, v in terms.items()}
    terms["cost_s"] = float(sum(terms.values()))
    return terms


def cost(steps: list[dict], walk: dict) -> float:
    return cost_terms(steps, walk)["cost_s"]


@dataclass(frozen=True)
class SearchSpace:
    """The grid, and the tuning cases: a step of each of `kinds` with the leg in the air, the
    femur step in stance (the stance coxa and tibia steps drag the foot against friction: no
    gain moves them, see the study) and a tripod walk of `walk_s`."""

    ki_ratio: tuple[float, ...] = (0.0, 1.0, 2.0, 4.0)
    kd_ratio: tuple[float, ...] = (0.0015, 0.003, 0.006, 0.012)
    boost: tuple[float, ...] = (0.0, 0.5, 1.0)
    gamma: tuple[float, ...] = (0.0, 5.0, 20.0)
    kinds: tuple[str, ...] = JOINT_KINDS
    walk_s: float = 3.0


QUICK_SPACE = SearchSpace(ki_ratio=(0.0, 2.0), kd_ratio=(0.003, 0.012), boost=(0.5,), gamma=(0.0, 5.0),
                          kinds=("femur",), walk_s=2.0)


def _evaluate(controller: str, g: Gains, space: SearchSpace) -> dict:
    steps = [run_step(controller, g, k, False, window_s=0.3) for k in space.kinds]
    steps.append(run_step(controller, g, "femur", True, window_s=0.3))
    walk = run_walk(controller, g, "tripod", space.walk_s)
    return cost_terms(steps, walk)


def tune(space: SearchSpace, progress=None) -> dict:
    """Grid search: pid over (kI/kP, kD/kP); then fuzzy_pid over (boost, Gamma) with pid's best
    kI, kD as its nominal gains. Returns the grids of J and the best gains."""
    say = progress or (lambda _msg: None)
    pid_grid = []
    for ki in space.ki_ratio:
        for kd in space.kd_ratio:
            g = Gains(pid_ki_ratio=ki, pid_kd_ratio=kd)
            terms = _evaluate("pid", g, space)
            pid_grid.append({"ki_ratio": ki, "kd_ratio": kd, **terms})
            say(f"tune pid ki/kp={ki:g} kd/kp={kd:g}: " + _terms_text(terms))
    best_pid = min(pid_grid, key=lambda r: r["cost_s"])
    fz_grid = []
    for boost in space.boost:
        for gamma in space.gamma:
            g = Gains(best_pid["ki_ratio"], best_pid["kd_ratio"], fuzzy_boost=boost, fuzzy_gamma=gamma)
            terms = _evaluate("fuzzy_pid", g, space)
            fz_grid.append({"boost": boost, "gamma_per_s": gamma, **terms})
            say(f"tune fuzzy_pid boost={boost:g} Gamma={gamma:g}/s: " + _terms_text(terms))
    # the study's fuzzy_pid is the adaptive one the paper proposes: the best with Gamma > 0 (the
    # grid's Gamma = 0 rows, fuzzy scheduling alone, are reported beside it)
    adaptive = [r for r in fz_grid if r["gamma_per_s"] > 0] or fz_grid
    best_fz = min(adaptive, key=lambda r: r["cost_s"])
    pd_terms = _evaluate("pd", Gains(), space)
    pd_cost = pd_terms["cost_s"]
    gains = Gains(best_pid["ki_ratio"], best_pid["kd_ratio"], best_fz["boost"], best_fz["gamma_per_s"])
    return {"space": dataclasses.asdict(space), "pid": pid_grid, "fuzzy_pid": fz_grid, "pd_cost_s": pd_cost,
            "pd": pd_terms, "best": dataclasses.asdict(gains), "best_pid_cost_s": best_pid["cost_s"],
            "best_fuzzy_pid_cost_s": best_fz["cost_s"],
            "best_fuzzy_pid_any_cost_s": min(r["cost_s"] for r in fz_grid)}


def _terms_text(t: dict) -> str:
    return (f"J={t['cost_s']:.4f} s (IAE {t['iae_s']:.4f} + walk {t['walk_s']:.4f} + stall {t['stall_s']:.4f} "
            f"+ peak {t['peak_s']:.4f})")


# ------------------------------------------------------------------ the study

@dataclass
class StudyOptions:
    quick: bool = False
    out: Path = Path("out/control-study")
    tune: bool = True                   # False: use the shipped gains
    plots: bool = True


def run_study(opts: StudyOptions, progress=None) -> dict:
    say = progress or (lambda _msg: None)
    t_start = time.monotonic()
    space = QUICK_SPACE if opts.quick else SearchSpace()
    result: dict = {"quick": opts.quick}
    if opts.tune:
        result["tuning"] = tune(space, say)
        gains = Gains(**result["tuning"]["best"])
    else:
        gains = default_gains()
    result["gains"] = dataclasses.asdict(gains)
    kinds = ("femur",) if opts.quick else JOINT_KINDS
    gaits = ("tripod",) if opts.quick else ("tripod", "ripple", "wave")
    walk_s = 2.5 if opts.quick else 8.0
    plants = ROBUSTNESS_QUICK if opts.quick else ROBUSTNESS
    steps, walks, robust = [], [], []
    traces: dict = {"steps": {}, "walk": {}}
    for c in CONTROLLERS:
        for kind in kinds:
            for stance in (False, True):
                s = run_step(c, gains, kind, stance, keep_trace=True)
                traces["steps"][(c, kind, s["leg"])] = s.pop("_trace")
                steps.append(s)
                say(f"step {c} {kind} {s['leg']}: rise {s['rise_s']} overshoot {s['overshoot_pct']:.1f} %")
        for g in gaits:
            w = run_walk(c, gains, g, walk_s, keep_trace=(g == "tripod"))
            if "_trace" in w:
                traces["walk"][c] = w.pop("_trace")
            walks.append(w)
            say(f"walk {c} {g}: rms {w['rms_error_deg']:.3f} deg, peak tau/stall {w['peak_tau_ratio']:.2f}")
        for p in plants:
            w = run_walk(c, gains, "tripod", walk_s, plant=p)
            s = run_step(c, gains, "femur", True, plant=p)
            robust.append({"controller": c, "plant": p.name, "walk": w, "step": s})
            say(f"robust {c} {p.name}: rms {w['rms_error_deg']:.3f} deg, peak {w['peak_tau_ratio']:.2f}")
    result.update(steps=steps, walks=walks, robustness=robust, conclusions=conclusions(steps, walks, robust))
    result["wall_s"] = round(time.monotonic() - t_start, 1)
    opts.out.mkdir(parents=True, exist_ok=True)
    (opts.out / "study.json").write_text(json.dumps(result, indent=1, default=_json_default) + "\n")
    (opts.out / "study.md").write_text(markdown(result))
    result["plots"] = write_plots(result, traces, opts.out) if opts.plots else []
    return result


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(type(o).__name__)


def _mean(rows, key):
    vals = [r[key] for r in rows if r[key] is not None]
    return float(np.mean(vals)) if vals else None


def conclusions(steps: list[dict], walks: list[dict], robust: list[dict]) -> dict:
    """The figures the README's verdict rests on, per controller: mean step IAE in the air and
    in stance, how many stance steps settle within 2 %, mean walking RMS error, the worst peak
    |tau| / stall and stall share anywhere (nominal and robustness cases)."""
    out = {}
    for c in CONTROLLERS:
        st = [s for s in steps if s["controller"] == c]
        air = [s for s in st if s["leg"] == "air"]
        stance = [s for s in st if s["leg"] == "stance"]
        wk = [w for w in walks if w["controller"] == c]
        rb = [r for r in robust if r["controller"] == c]
        every = st + wk + [r["walk"] for r in rb] + [r["step"] for r in rb]
        out[c] = {"iae_air_rad_s": _mean(air, "iae_rad_s"), "iae_stance_rad_s": _mean(stance, "iae_rad_s"),
                  "overshoot_air_pct": _mean(air, "overshoot_pct"),
                  "stance_settled": sum(s["settling_s"] is not None for s in stance), "stance_steps": len(stance),
                  "walk_rms_deg": _mean(wk, "rms_error_deg"),
                  "robust_walk_rms_deg": _mean([r["walk"] for r in rb], "rms_error_deg"),
                  "peak_tau_ratio": max(r["peak_tau_ratio"] for r in every),
                  "stall_fraction_max": max(r["stall_fraction"] for r in every),
                  "fell": any(r.get("fell", False) for r in every)}
    return out


# ------------------------------------------------------------------ reports

def _f(v, fmt="{:.3f}", none="—"):
    return none if v is None else fmt.format(v)


def markdown(res: dict) -> str:
    g = res["gains"]
    lines = [f"# Joint controllers on the Drake robot ({'quick' if res['quick'] else 'full'} study)", "",
             f"Gains: kP = stall / 2 deg (the servo's), kI = {g['pid_ki_ratio']:g} kP, kD = {g['pid_kd_ratio']:g} kP; "
             f"fuzzy boost {g['fuzzy_boost']:g}, adaptation Gamma = {g['fuzzy_gamma']:g} /s.", "",
             "## Steps (leg 1; target rate-limited to the servo's speed)", "",
             "| controller | joint | leg | step (rad) | rise (ms) | overshoot (%) | 2 % settling (ms) | IAE (mrad s) "
             "| peak tau/stall | time at stall |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for s in res["steps"]:
        lines.append(f"| {s['controller']} | {s['joint']} | {s['leg']} | {s['step_rad']:+.2f} | "
                     f"{_f(s['rise_s'] and 1e3 * s['rise_s'], '{:.0f}')} | {s['overshoot_pct']:.1f} | "
                     f"{_f(s['settling_s'] and 1e3 * s['settling_s'], '{:.0f}', 'not within 500')} | "
                     f"{1e3 * s['iae_rad_s']:.2f} | {s['peak_tau_ratio']:.2f} | {100 * s['stall_fraction']:.1f} % |")
    lines += ["", "## Walking (0.06 m/s commanded; error of all 18 joints against their reference)", "",
              "| controller | gait | RMS error (deg) | max error (deg) | peak tau/stall | time at stall | walked (m) |",
              "|---|---|---|---|---|---|---|"]
    for w in res["walks"]:
        lines.append(f"| {w['controller']} | {w['gait']} | {w['rms_error_deg']:.3f} | {w['max_error_deg']:.2f} | "
                     f"{w['peak_tau_ratio']:.2f} | {100 * w['stall_fraction']:.1f} % | {w['walked_m']:.3f} |")
    lines += ["", "## Robustness (tripod walk; stance femur step -0.1 rad; nominal gains)", "",
              "| controller | robot | walk RMS (deg) | walk peak tau/stall | walk time at stall | step IAE (mrad s) "
              "| step overshoot (%) | step 2 % settling (ms) | fell |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in res["robustness"]:
        w, s = r["walk"], r["step"]
        lines.append(f"| {r['controller']} | {r['plant']} | {w['rms_error_deg']:.3f} | {w['peak_tau_ratio']:.2f} | "
                     f"{100 * w['stall_fraction']:.1f} % | {1e3 * s['iae_rad_s']:.2f} | {s['overshoot_pct']:.1f} | "
                     f"{_f(s['settling_s'] and 1e3 * s['settling_s'], '{:.0f}', 'not within 500')} | "
                     f"{'yes' if w['fell'] or s['fell'] else 'no'} |")
    if "tuning" in res:
        t = res["tuning"]
        lines += ["", "## Tuning (grid search, cost J in s, lower is better)", "",
                  f"pd (the servo, nothing to tune): J = {t['pd_cost_s']:.4f} s; best pid J = "
                  f"{t['best_pid_cost_s']:.4f} s; best adaptive fuzzy_pid (Gamma > 0) J = "
                  f"{t['best_fuzzy_pid_cost_s']:.4f} s (best of its grid, Gamma = 0 included: "
                  f"{t['best_fuzzy_pid_any_cost_s']:.4f} s).", "",
                  "| pid kI/kP \\ kD/kP | " + " | ".join(f"{kd:g}" for kd in t["space"]["kd_ratio"]) + " |",
                  "|---|" + "---|" * len(t["space"]["kd_ratio"])]
        for ki in t["space"]["ki_ratio"]:
            row = [r["cost_s"] for r in t["pid"] if r["ki_ratio"] == ki]
            lines.append(f"| {ki:g} | " + " | ".join(f"{v:.4f}" for v in row) + " |")
        lines += ["", "| fuzzy_pid boost \\ Gamma (1/s) | " + " | ".join(f"{g_:g}" for g_ in t["space"]["gamma"]) + " |",
                  "|---|" + "---|" * len(t["space"]["gamma"])]
        for b in t["space"]["boost"]:
            row = [r["cost_s"] for r in t["fuzzy_pid"] if r["boost"] == b]
            lines.append(f"| {b:g} | " + " | ".join(f"{v:.4f}" for v in row) + " |")
    lines += ["", "## Summary per controller", "",
              "| controller | step IAE air (mrad s) | step IAE stance (mrad s) | overshoot air (%) | stance steps settled "
              "| walk RMS (deg) | robust walk RMS (deg) | worst peak tau/stall | worst time at stall |",
              "|---|---|---|---|---|---|---|---|---|"]
    for c, v in res["conclusions"].items():
        lines.append(f"| {c} | {1e3 * v['iae_air_rad_s']:.2f} | {1e3 * v['iae_stance_rad_s']:.2f} | "
                     f"{v['overshoot_air_pct']:.1f} | {v['stance_settled']} / {v['stance_steps']} | "
                     f"{v['walk_rms_deg']:.3f} | {v['robust_walk_rms_deg']:.3f} | {v['peak_tau_ratio']:.2f} | "
                     f"{100 * v['stall_fraction_max']:.1f} % |")
    lines += ["", f"Wall time {res['wall_s']} s.", ""]
    return "\n".join(lines)


def write_plots(res: dict, traces: dict, out: Path) -> list[str]:
    """PNG plots with matplotlib (the optional `study` extra); none, and a note, without it."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ModuleNotFoundError:
        print("control-study: matplotlib is not installed (pip install -e '.[study]'): no PNG plots", file=sys.stderr)
        return []
    colours = {"pd": "tab:blue", "pid": "tab:orange", "fuzzy_pid": "tab:green"}
    written = []
    keys = sorted({(k, leg) for (_c, k, leg) in traces["steps"]}, key=lambda x: (JOINT_KINDS.index(x[0]), x[1]))
    fig, axes = plt.subplots(len(keys), 1, figsize=(7, 2.4 * len(keys)), squeeze=False)
    for ax, (kind, leg) in zip(axes[:, 0], keys):
        for c in CONTROLLERS:
            tr = traces["steps"].get((c, kind, leg))
            if tr is not None:
                ax.plot(1e3 * tr["t"], tr["q"] / tr["target"], color=colours[c], label=c)
        ax.axhline(1.0, color="k", lw=0.5)
        ax.axhspan(1 - SETTLE_BAND, 1 + SETTLE_BAND, color="0.9")
        ax.set_title(f"{kind} step, leg {leg}", fontsize=9)
        ax.set_ylabel("angle / step")
        ax.set_xlim(0, 300)
    axes[-1, 0].set_xlabel("time (ms)")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "steps.png", dpi=110)
    plt.close(fig)
    written.append("steps.png")

    fig, ax = plt.subplots(figsize=(7, 3))
    for c, tr in traces["walk"].items():
        ax.plot(tr["t"], tr["err_deg"], color=colours[c], lw=0.6, label=c)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("RMS joint error (deg)")
    ax.set_title("tracking error while walking (tripod, 0.06 m/s), all 18 joints", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "tracking.png", dpi=110)
    plt.close(fig)
    written.append("tracking.png")

    tr = traces["walk"].get("fuzzy_pid")
    st = traces["steps"].get(("fuzzy_pid", "femur", "air"))
    if tr is not None and len(tr["gains"]):
        fig, axes = plt.subplots(3, 2, figsize=(9, 6), sharex="col")
        for col, (t, gns, title) in enumerate(((st["t"] if st else None, st["gains"] if st else None,
                                                "femur step, leg in the air"),
                                               (tr["t"], tr["gains"], "leg 1 femur while walking (tripod)"))):
            if t is None or gns is None or not len(gns):
                continue
            nominal = gns[0] if col == 0 else None
            for row, name in enumerate(("kP (N m/rad)", "kI (N m/(rad s))", "kD (N m s/rad)")):
                ax = axes[row, col]
                ax.plot(1e3 * t if col == 0 else t, gns[:, row], color=colours["fuzzy_pid"], lw=0.7)
                if nominal is not None:
                    ax.axhline(nominal[row], color="k", lw=0.5)
                ax.set_ylabel(name, fontsize=8)
            axes[0, col].set_title(title, fontsize=9)
            axes[2, col].set_xlabel("time (ms)" if col == 0 else "time (s)")
        fig.tight_layout()
        fig.savefig(out / "fuzzy_gains.png", dpi=110)
        plt.close(fig)
        written.append("fuzzy_gains.png")

    if "tuning" in res:
        t = res["tuning"]
        ki, kd = t["space"]["ki_ratio"], t["space"]["kd_ratio"]
        grid = np.array([[next(r["cost_s"] for r in t["pid"] if r["ki_ratio"] == a and r["kd_ratio"] == b)
                          for b in kd] for a in ki])
        fig, ax = plt.subplots(figsize=(5, 4))
        im = ax.imshow(grid, origin="lower", cmap="viridis")
        ax.set_xticks(range(len(kd)), [f"{v:g}" for v in kd])
        ax.set_yticks(range(len(ki)), [f"{v:g}" for v in ki])
        ax.set_xlabel("kD / kP (s)")
        ax.set_ylabel("kI / kP (1/s)")
        ax.set_title(f"pid search: cost J (s); pd: {t['pd_cost_s']:.3f} s", fontsize=9)
        fig.colorbar(im, ax=ax)
        fig.tight_layout()
        fig.savefig(out / "tuning.png", dpi=110)
        plt.close(fig)
        written.append("tuning.png")
    return written


# ------------------------------------------------------------------ command line

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hexapod control-study", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="a short subset (the test suite's)")
    p.add_argument("--out", default="out/control-study", metavar="DIR", help="output folder (default out/control-study)")
    p.add_argument("--no-tune", action="store_true", help="skip the search: use the shipped gains (deploy/sim.toml's defaults)")
    p.add_argument("--no-plots", action="store_true", help="JSON and Markdown only")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        import pydrake  # noqa: F401
    except ModuleNotFoundError:
        print("hexapod control-study: needs Drake (pip install -e '.[full]')", file=sys.stderr)
        return 3
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"hexapod control-study: --out {out}: exists and is not a folder", file=sys.stderr)
        return 2
    progress = None if args.quiet else (lambda m: print(f"control-study: {m}", file=sys.stderr, flush=True))
    res = run_study(StudyOptions(quick=args.quick, out=out, tune=not args.no_tune, plots=not args.no_plots), progress)
    print(json.dumps({"out": str(out), "wall_s": res["wall_s"], "gains": res["gains"],
                      "conclusions": res["conclusions"], "plots": res["plots"]}, default=_json_default))
    return 0


if __name__ == "__main__":
    sys.exit(main())
