"""`hexapod record OUT.mcap`: record every key of one robot, with its exact payload and stamp.

Subscribes `hexapod/<robot_id>/**` and the services' liveliness, and writes an MCAP file: a
channel per key (message encoding `msgpack`, the payload as it was on the bus) with a JSON
Schema per message type, so a generic MCAP reader (the `mcap` CLI, Python's `mcap`, Foxglove)
lists every channel and its schema; `--json` adds a JSON mirror of every message (topic `/` +
key) that Foxglove plots and shows, camera frames in its image panel. Each message keeps its
stamp (MCAP publish_time) and its receive time (log_time). `hexapod replay` plays a file back.

Recording never slows the robot: the bus's callback only queues; past `--max-queue-mb` samples
are dropped and counted (the summary says how many, per key). A recording cut off by a crash or
SIGKILL is readable up to the last chunk (at most `--flush-s`, 1 s, lost); a full disk stops the
recorder (exit 1) with the file readable up to there. SIGINT / SIGTERM / --duration end it
cleanly; the last stdout line is a JSON summary (messages, bytes, drops, MB/s, messages/s, MB
per minute).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading

from shared.bus import ZenohBus, ZenohOptions
from shared.config import ConfigError
from shared.keys import DEFAULT_ROBOT_ID, Keys, check_robot_id
from shared.procs import stop_on_signals
from shared.service import config_error_exit, setup_logging

log = logging.getLogger("record")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hexapod record", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", metavar="OUT.mcap", help="the file to write (replaced if it exists)")
    p.add_argument("--robot-id", default=os.environ.get("HEXAPOD_ROBOT_ID") or DEFAULT_ROBOT_ID,
                   help=f"robot id (default: $HEXAPOD_ROBOT_ID, else '{DEFAULT_ROBOT_ID}')")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--exclude", metavar="TOPIC", action="append", default=[],
                   help="leave a topic out, e.g. --exclude camera/image (repeatable)")
    p.add_argument("--json", action="store_true", help="also write a JSON mirror of every message (for Foxglove)")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd", help="chunk compression")
    p.add_argument("--chunk-kib", type=int, default=512, help="close a chunk at this size (KiB, default 512)")
    p.add_argument("--flush-s", type=float, default=1.0,
                   help="close a chunk at least this often (s): the most a crash can lose (default 1)")
    p.add_argument("--fsync-s", type=float, default=5.0,
                   help="force the file to the disk this often (s; 0: leave it to the OS; default 5)")
    p.add_argument("--max-queue-mb", type=float, default=256.0,
                   help="samples waiting for the disk beyond this are dropped and counted (default 256)")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    ZenohOptions.add_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, "record")
    try:
        check_robot_id(args.robot_id)
    except ValueError as exc:
        print(f"hexapod record: {exc}", file=sys.stderr)
        return 2
    for name in ("chunk_kib", "flush_s", "max_queue_mb"):
        if getattr(args, name) <= 0:
            print(f"hexapod record: --{name.replace('_', '-')} must be > 0", file=sys.stderr)
            return 2
    from services.record.mcapfile import RecordingWriter
    from services.record.recorder import Recorder, SampleQueue

    # a file size limit (ulimit -f) must fail a write (EFBIG), not kill the process (SIGXFSZ)
    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    keys = Keys(args.robot_id)
    try:
        writer = RecordingWriter(args.out, robot_id=args.robot_id, chunk_bytes=args.chunk_kib * 1024,
                                 flush_s=args.flush_s, fsync_s=args.fsync_s, json_mirror=args.json,
                                 compression=args.compression)
    except OSError as exc:
        print(f"hexapod record: {args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    try:
        bus = ZenohBus.open(ZenohOptions.from_args(args))
    except ConfigError as exc:
        writer.close()
        return config_error_exit(exc)
    rec = Recorder(bus, keys, writer, queue=SampleQueue(max_bytes=int(args.max_queue_mb * 1e6)),
                   exclude=tuple(args.exclude))
    stop = stop_on_signals(lambda signum: log.info("signal %d: closing the recording", signum))
    if args.duration is not None:
        threading.Timer(args.duration, stop.set).start()
    rec.start()
    log.info("recording %s to %s", keys.all, args.out)
    worker = threading.Thread(target=rec.run, args=(stop,), name="record-writer")
    worker.start()
    while worker.is_alive():
        worker.join(0.2)
        if rec.error is not None:
            break
    stop.set()
    rec.stop()
    worker.join()
    writer.close()
    bus.close()
    summary = rec.summary()
    summary["complete"] = writer.failed is None
    if writer.failed is not None:
        print(f"hexapod record: {args.out}: {writer.failed.strerror or writer.failed}: stopped after "
              f"{summary['messages']} messages; readable up to there (hexapod replay --info {args.out})",
              file=sys.stderr)
    else:
        log.info("%s: %d messages, %.1f MB, %d dropped, in %.1f s", args.out, summary["messages"],
                 summary["file_bytes"] / 1e6, summary["dropped"], summary["duration_s"])
    print(json.dumps(summary), flush=True)
    return 1 if writer.failed is not None else 0


if __name__ == "__main__":
    sys.exit(main())
