"""`hexapod replay IN.mcap`: republish a recording, at its own timing, faster, or in lockstep.

Publishes each recorded payload, byte for byte, on its key, in the order it was recorded:

  --rate R       at the recording's own timing (its receive times), R times faster (default 1;
                 0: as fast as the bus takes them);
  --clock sim    in lockstep with the services that answer, on the recording's simulated time:
                 after a `camera/image` it waits for vision's `vision/obstacle` of that frame,
                 after a `state/odometry` for the planner's `planner/cmd` of that stamp, after a
                 `sim/clock` for the gait's `gait/joints` of that time, after a `gait/joints` for
                 the dynamics check's verdict, each only while that service's liveliness token is
                 there. Run the services with `--clock sim` as clients of one router: a replayed
                 run then gives the same detections and commands as the original, whatever the load.

--only TOPIC,... picks keys (e.g. `--only camera/image`: vision and the planner run again on what
the robot saw); without it every recorded key is replayed except those that move the robot or
drive its clock (gait/joints, planner/cmd, teleop/cmd, safety/estop, sim/clock), which need
--only or --all. --robot-id NEW republishes under another robot id (away from a live robot);
--restamp shifts every stamp so that the first is now (services on the real clock drop old
stamps). `--info` lists the channels (a cut recording too: how far it reads); `--repair OUT`
rewrites a cut recording as a complete file that any MCAP reader opens.

The last stdout line is a JSON summary (published per key, waits, how the file ended).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from shared.keys import TOPICS, Keys, check_robot_id
from shared.messages import Message, MessageError, decode, encode, message_types
from shared.procs import stop_on_signals

log = logging.getLogger("replay")

# keys that move the robot or drive its clock: replayed only when named (--only) or with --all
GUARDED = ("gait/joints", "planner/cmd", "teleop/cmd", "safety/estop", "sim/clock")


@dataclass(frozen=True)
class Answer:
    """After a replayed `topic`, wait (lockstep) for `service`'s `answer` that `done(sent, got)`."""

    service: str
    answer: str
    done: Callable[[Message, Message], bool]
    what: str


ANSWERS: dict[str, Answer] = {
    "camera/image": Answer("vision", "vision/obstacle", lambda s, a: a.frame_seq >= s.seq, "vision/obstacle of frame"),
    "state/odometry": Answer("planner", "planner/cmd", lambda s, a: a.stamp >= s.stamp - 1e-9,
                             "planner/cmd answering odometry"),
    "sim/clock": Answer("gait", "gait/joints", lambda s, a: abs(a.stamp - s.stamp) < 1e-6, "gait/joints at"),
    "gait/joints": Answer("dynamics_check", "dynamics/verdict", lambda s, a: a.joints_seq >= s.seq,
                          "dynamics/verdict for gait/joints"),
}


class ReplayTimeout(RuntimeError):
    pass


@dataclass
class ReplayStats:
    published: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    waits: dict[str, int] = field(default_factory=dict)
    wait_s: float = 0.0
    wall_s: float = 0.0


class Lockstep:
    """The answers the replay waits for (transport callbacks only store the latest decoded one)."""

    def __init__(self, bus, keys: Keys, timeout_s: float, watch: tuple[str, ...] = ()):
        self.keys, self.timeout_s = keys, timeout_s
        self.cond = threading.Condition()
        self.latest: dict[str, Message] = {}
        self.alive: set[str] = set()
        self.handles = []
        types = message_types()
        for ans in {a.answer for a in ANSWERS.values()}:
            self.handles.append(bus.subscribe(keys.topic(ans), self._on(ans, types[ans])))
        for service in {a.service for a in ANSWERS.values()} | set(watch):
            self.handles.append(bus.watch_liveliness(keys.alive(service), self._on_alive(service)))

    def _on(self, topic: str, cls):
        def cb(_key: str, payload: bytes) -> None:
            try:
                msg = decode(payload, cls)
            except MessageError:
                return
            with self.cond:
                self.latest[topic] = msg
                self.cond.notify_all()
        return cb

    def _on_alive(self, service: str):
        def cb(_key: str, alive: bool) -> None:
            with self.cond:
                (self.alive.add if alive else self.alive.discard)(service)
                self.cond.notify_all()
        return cb

    def wait(self, topic: str, sent: Message, stats: ReplayStats) -> None:
        ans = ANSWERS.get(topic)
        if ans is None:
            return
        t0 = time.monotonic()
        with self.cond:
            if ans.service not in self.alive:
                return
            while True:
                got = self.latest.get(ans.answer)
                if got is not None and ans.done(sent, got):
                    break
                left = self.timeout_s - (time.monotonic() - t0)
                if left <= 0:
                    which = sent.stamp if topic == "state/odometry" else sent.seq
                    raise ReplayTimeout(f"replay: no {ans.what} {which} "
                                        f"from {ans.service} after {self.timeout_s:g} s")
                if ans.service not in self.alive:
                    return
                self.cond.wait(min(left, 0.1))
        stats.waits[ans.service] = stats.waits.get(ans.service, 0) + 1
        stats.wait_s += time.monotonic() - t0

    def close(self) -> None:
        for h in self.handles:
            try:
                h.close()
            except Exception as exc:  # noqa: BLE001 - the session may be closing already
                log.debug("closing: %s", exc)


def selected(topic: str, only: set[str] | None, all_keys: bool) -> bool:
    if only is not None:
        return topic in only
    return all_keys or topic not in GUARDED


def restamped(payload: bytes, cls, shift_s: float) -> bytes:
    msg = decode(payload, cls)
    msg.stamp = max(0.0, msg.stamp + shift_s)
    return encode(msg)


def replay(path: str, bus, *, robot_id: str | None = None, only: set[str] | None = None, all_keys: bool = False,
           rate: float = 1.0, lockstep: Lockstep | None = None, restamp: bool = False,
           stop: threading.Event | None = None, info=None) -> ReplayStats:
    """Publish the recording on `bus` (see the module docstring); returns what it did."""
    from services.record.mcapfile import read_recording

    stats = ReplayStats()
    types = message_types()
    t_wall0 = time.monotonic()
    t_log0: int | None = None
    shift: float | None = None
    for rec in read_recording(path, info):
        if stop is not None and stop.is_set():
            break
        ch = rec.channel
        parts = ch.topic.split("/", 2)
        if ch.encoding != "msgpack" or len(parts) < 3 or ch.mtype not in types:
            continue                                       # liveliness, JSON mirrors, raw payloads
        topic = parts[2]
        if topic not in TOPICS.values() or not selected(topic, only, all_keys):
            stats.skipped[topic] = stats.skipped.get(topic, 0) + 1
            continue
        key = ch.topic if robot_id is None else f"{parts[0]}/{robot_id}/{topic}"
        if t_log0 is None:
            t_log0 = rec.log_time_ns
        if lockstep is None and rate > 0:
            due = t_wall0 + (rec.log_time_ns - t_log0) / 1e9 / rate
            delay = due - time.monotonic()
            if delay > 0:
                if stop is not None:
                    if stop.wait(delay):
                        break
                else:
                    time.sleep(delay)
        payload = rec.data
        cls = types[ch.mtype]
        if restamp:
            if shift is None:
                shift = time.time() - rec.publish_time_ns / 1e9
            payload = restamped(payload, cls, shift)
        bus.put(key, payload)
        stats.published[topic] = stats.published.get(topic, 0) + 1
        if lockstep is not None and topic in ANSWERS:
            lockstep.wait(topic, decode(payload, cls), stats)
    stats.wall_s = time.monotonic() - t_wall0
    return stats


def build_parser() -> argparse.ArgumentParser:
    from shared.bus import ZenohOptions

    p = argparse.ArgumentParser(prog="hexapod replay", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", metavar="IN.mcap", help="a recording of `hexapod record`")
    p.add_argument("--rate", type=float, default=1.0, help="speed-up of the recording's timing (0: no pauses)")
    p.add_argument("--clock", choices=("real", "sim"), default="real",
                   help="sim: lockstep with the answering services on the recorded simulated time")
    p.add_argument("--only", metavar="TOPIC,...", default=None, help="replay only these topics, e.g. camera/image")
    p.add_argument("--all", action="store_true", help="replay every key, those that move the robot too")
    p.add_argument("--robot-id", default=None, help="republish under this robot id (default: the recorded one)")
    p.add_argument("--restamp", action="store_true", help="shift every stamp so that the first message's is now")
    p.add_argument("--answer-timeout", type=float, default=30.0, metavar="S",
                   help="--clock sim: fail when a service does not answer within S s (default 30)")
    p.add_argument("--wait-for", metavar="SERVICE,...", default=None,
                   help="--clock sim: wait until these services' liveliness tokens are there before starting")
    p.add_argument("--info", action="store_true", help="list the recording's channels and how it ends; publish nothing")
    p.add_argument("--repair", metavar="OUT.mcap", default=None,
                   help="write the readable part of a (cut) recording as a complete file; publish nothing")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    ZenohOptions.add_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level), stream=sys.stderr,
                        format="%(asctime)s replay %(levelname)s %(message)s")
    from services.record.mcapfile import ReadInfo, read_recording, repair

    if not os.path.isfile(args.input):
        print(f"hexapod replay: {args.input}: no such file", file=sys.stderr)
        return 2
    if args.info:
        info = ReadInfo(args.input)
        for _ in read_recording(args.input, info):
            pass
        print(json.dumps(info.summary()))
        return 0
    if args.repair:
        info = repair(args.input, args.repair)
        print(json.dumps({"file": args.repair, "from": args.input, "messages": info.messages,
                          "source_complete": info.complete, "source_cut_at": info.cut_at}))
        return 0
    only = None
    if args.only:
        only = {t.strip() for t in args.only.split(",") if t.strip()}
        unknown = sorted(only - set(TOPICS.values()))
        if unknown:
            print(f"hexapod replay: --only: unknown topic {unknown[0]!r} (known: {', '.join(sorted(TOPICS.values()))})",
                  file=sys.stderr)
            return 2
    if args.rate < 0:
        print("hexapod replay: --rate must be >= 0", file=sys.stderr)
        return 2
    if args.robot_id is not None:
        try:
            check_robot_id(args.robot_id)
        except ValueError as exc:
            print(f"hexapod replay: {exc}", file=sys.stderr)
            return 2
    from shared.bus import CONGESTION_ENV, ZenohBus, ZenohOptions
    from shared.config import ConfigError

    if args.clock == "sim":
        os.environ.setdefault(CONGESTION_ENV, "block")      # lockstep: every sample counts
    info = ReadInfo(args.input)
    robot = _recorded_robot(args.input)
    try:
        bus = ZenohBus.open(ZenohOptions.from_args(args))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    keys = Keys(args.robot_id or robot)
    stop = stop_on_signals()
    lock = None
    code = 0
    try:
        if args.clock == "sim":
            want = {s.strip() for s in (args.wait_for or "").split(",") if s.strip()}
            try:
                lock = Lockstep(bus, keys, args.answer_timeout, tuple(want))
            except KeyError as exc:
                print(f"hexapod replay: --wait-for: {exc.args[0]}", file=sys.stderr)
                return 2
            t0 = time.monotonic()
            while want - lock.alive and not stop.is_set():
                if time.monotonic() - t0 > args.answer_timeout:
                    raise ReplayTimeout(f"replay: no liveliness token of {', '.join(sorted(want - lock.alive))}")
                time.sleep(0.05)
            time.sleep(0.3)                                # their subscriptions reach the router
        else:
            time.sleep(0.5)                                # subscribers' interest reaches this session
        stats = replay(args.input, bus, robot_id=args.robot_id, only=only, all_keys=args.all, rate=args.rate,
                       lockstep=lock, restamp=args.restamp, stop=stop, info=info)
    except ReplayTimeout as exc:
        print(str(exc), file=sys.stderr)
        stats, code = ReplayStats(), 1
    finally:
        if lock is not None:
            lock.close()
        time.sleep(0.2)                                    # let the last samples leave
        bus.close()
    print(json.dumps({"file": args.input, "complete": info.complete, "cut_at": info.cut_at,
                      "published": stats.published, "skipped": stats.skipped, "waits": stats.waits,
                      "wait_s": round(stats.wait_s, 3), "wall_s": round(stats.wall_s, 3)}), flush=True)
    return code


def _recorded_robot(path: str) -> str:
    """The robot id the recording was made for (its metadata), else the first key's."""
    from services.record.mcapfile import ReadInfo, read_recording

    info = ReadInfo(path)
    for rec in read_recording(path, info):
        return info.metadata.get("hexapod", {}).get("robot_id") or rec.channel.topic.split("/")[1]
    return "hexapod"


if __name__ == "__main__":
    sys.exit(main())
