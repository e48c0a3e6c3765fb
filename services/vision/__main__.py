"""`hexapod vision`: the paper's obstacle detector (section III) as a service and two tools.

Service (`hexapod vision [options]`, or `python -m services.vision`; the keys it uses end
this help): frames (jpeg, png, bgr8, rgb8, mono8) older than max_frame_age_s or out of order
are dropped; every frame processed gives a `vision/obstacle` at the frame's stamp: obstacle,
area_px, bbox, centroid, bearing_rad (left +), distance_m (ground geometry), distance_area_m
(area proportion, null when not calibrated), distance_source (which one the planner uses:
"ground" by default), width_m, n_blobs; `vision/debug` carries every stage as a downscaled PNG
(gray, binary, mask, edges, filled) and the contours. It also reads `state/odometry` (latest): the
ego-motion with which blobs that keep their place in the image while the robot walks (its shadow,
a lens artefact) are dropped ([temporal]; without odometry nothing is dropped).
  With `--source SOURCE` (a camera index, /dev/videoN, stream URL, video file or folder of images)
  it reads frames itself instead of subscribing, e.g. on a laptop with a USB camera, and
  `--publish-frames` also puts those frames on camera/image for the dashboard; a file or folder
  source ends the service when it runs out (unless `--loop`).
  `--clock sim` works as well: processing is event driven and outputs carry the frame's stamp.

Tools:
  hexapod vision detect [--camera FILE] IMAGE... [--json]
      one JSON object per image, one per line: image, obstacle, area_px, bbox,
      centroid, bearing_rad, distance_m, distance_area_m (+ distance_source, width_m, base_cut,
      n_blobs, threshold). A bad image gives {"image", "obstacle": null, "error"} and exit code 1.
  hexapod vision calibrate IMAGE... --distances D... -o FILE
      fits the area-proportion model (area ~ k / d^2, or a table) to images of the obstacle at
      known distances; give the file to the service with --calibration or calibration_file.

Config: deploy/vision.toml (example), camera geometry deploy/camera.toml (`--camera` overrides).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from shared.config import ConfigError
from shared.procs import stop_on_signals

log = logging.getLogger("vision")

SUBCOMMANDS = ("detect", "calibrate")


# ------------------------------------------------------------------ parsers

def _pipeline_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--camera", metavar="CAMERA.toml", default=None,
                   help="camera file: width, height, hfov_deg, mount_height_m, tilt_deg "
                        "(default: the config's camera_file, else deploy/camera.toml)")
    p.add_argument("--config", metavar="VISION.toml", default=None,
                   help="vision config file (pipeline settings in its [pipeline] table; defaults without one)")
    p.add_argument("--set", metavar="FIELD=VALUE", action="append", default=[], dest="overrides",
                   help="override a config field, e.g. --set pipeline.erode_px=5 (repeatable)")


def detect_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hexapod vision detect",
        description="Find the obstacle in each image (gray, binarize, erode/dilate, Sobel, fill, areas) "
                    "and print where it is. Distances: from the camera's ground point (the floor below "
                    "the camera) to the obstacle's nearest base edge, from the tilted camera's geometry.")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (any format OpenCV reads)")
    _pipeline_arguments(p)
    p.add_argument("--calibration", metavar="FILE.toml", default=None,
                   help="area-proportion calibration (hexapod vision calibrate) for distance_area_m")
    p.add_argument("--corridor", metavar="HALF_WIDTH_M", type=float, default=None,
                   help="only obstacles whose base reaches |lateral| <= HALF_WIDTH_M (default: whole image)")
    p.add_argument("--select", choices=("nearest", "largest"), default=None,
                   help="which blob is the obstacle when several are found (default: nearest)")
    p.add_argument("--stages", metavar="DIR", default=None,
                   help="also write every stage's image (gray, binary, mask, edges, filled; robust method: "
                        "floor, the floor model) as PNGs into DIR")
    p.add_argument("--json", action="store_true", help="one JSON object per image, one per line")
    return p


def calibrate_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hexapod vision calibrate",
        description="Calibrate the paper's area-proportion distance: detect the obstacle in images taken "
                    "at known distances and fit area = k / d^2 (or keep the table).")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="images of the same obstacle, one per distance")
    p.add_argument("--distances", nargs="+", required=True, metavar="D",
                   help="distance (m) of each image, in the same order (space or comma separated)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.toml", help="calibration file to write")
    p.add_argument("--model", choices=("inverse_square", "table"), default="inverse_square",
                   help="area = k / d^2 (default) or the measured table, interpolated in log-log")
    _pipeline_arguments(p)
    p.add_argument("--json", action="store_true", help="print the fit as one JSON object")
    return p


def service_parser() -> argparse.ArgumentParser:
    from shared.camera import add_camera_argument
    from shared.service import common_arguments

    p = argparse.ArgumentParser(prog="hexapod vision", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    from services.vision.node import VisionNode

    common_arguments(p, config_help="vision config file (TOML; example deploy/vision.toml)", node=VisionNode, set_example="max_frame_age_s=0.5",
                     robot_unused="the vision reads the camera file (--camera), not the robot description")
    add_camera_argument(p)
    p.add_argument("--calibration", metavar="FILE.toml", default=None,
                   help="area-proportion calibration (default: the config's calibration_file, if any)")
    p.add_argument("--source", metavar="SOURCE", default=None,
                   help="read frames from a camera index, /dev/videoN, stream URL, video file or folder "
                        "instead of subscribing to camera/image")
    p.add_argument("--fps", type=float, default=0.0,
                   help="with --source: at most this many frames a second (default: as fast as they come)")
    p.add_argument("--loop", action="store_true", help="with --source FILE or FOLDER: replay it forever")
    p.add_argument("--publish-frames", action="store_true",
                   help="with --source: also publish the frames (JPEG) on camera/image for the dashboard")
    return p


# ------------------------------------------------------------------ shared set-up

def _setup(args, calibration: str | None = None):
    from services.vision.node import VisionConfig, load_setup
    from shared.service import load_config

    cfg = load_config(VisionConfig, args.config, args.overrides)
    camera, cal = load_setup(cfg, args.config, args.camera, calibration)
    return cfg, camera, cal


def _config_error(exc: Exception) -> int:
    print(f"error: {exc}", file=sys.stderr)
    return 2


# ------------------------------------------------------------------ detect

def detect_main(argv: list[str]) -> int:
    import dataclasses

    import cv2

    from services.vision.pipeline import FrameError, Pipeline
    from shared.frames import read_image

    args = detect_parser().parse_args(argv)
    try:
        cfg, camera, cal = _setup(args, args.calibration)
        pcfg = cfg.pipeline
        if args.corridor is not None:
            if args.corridor < 0:
                raise ConfigError("--corridor", "corridor_half_width_m", "must be >= 0")
            pcfg = dataclasses.replace(pcfg, corridor_half_width_m=float(args.corridor))
        if args.select:
            pcfg = dataclasses.replace(pcfg, select=args.select)
    except (ConfigError, ValueError) as exc:
        return _config_error(exc)
    pipe = Pipeline(camera, pcfg, cal)
    stages_dir = Path(args.stages) if args.stages else None
    if stages_dir:
        stages_dir.mkdir(parents=True, exist_ok=True)
    failed = 0
    for path in args.images:
        try:
            det = pipe.process(read_image(path), keep_stages=stages_dir is not None)
        except FrameError as exc:
            failed += 1
            msg = str(exc) if str(exc).startswith(str(path)) else f"{path}: {exc}"
            print(f"hexapod vision detect: {msg}", file=sys.stderr)
            if args.json:
                print(json.dumps({"image": path, "obstacle": None, "error": msg}), flush=True)
            continue
        out = det.to_json(path)
        out["distance_source"] = cfg.distance_source
        if stages_dir and det.stages is not None:
            stem = Path(path).stem
            for name in ("gray", "binary", "mask", "edges", "filled", "floor"):
                if getattr(det.stages, name) is not None:
                    cv2.imwrite(str(stages_dir / f"{stem}_{name}.png"), getattr(det.stages, name))
        if args.json:
            print(json.dumps(out), flush=True)
        elif out["obstacle"]:
            da = "" if out["distance_area_m"] is None else f", area method {out['distance_area_m']:.3f} m"
            print(f"{path}: obstacle at {out['distance_m']:.3f} m, bearing {out['bearing_rad']:+.3f} rad"
                  f"{da}; area {out['area_px']} px, bbox {out['bbox']}, {out['n_blobs']} blob(s)")
        else:
            print(f"{path}: no obstacle (threshold {out['threshold']})")
    return 1 if failed else 0


# ------------------------------------------------------------------ calibrate

def calibrate_main(argv: list[str]) -> int:
    from services.vision.calibration import fit, write_calibration
    from services.vision.pipeline import FrameError, Pipeline
    from shared.config import FieldError
    from shared.frames import read_image

    args = calibrate_parser().parse_args(argv)
    try:
        distances = [float(x) for d in args.distances for x in d.split(",") if x.strip()]
    except ValueError:
        print(f"error: --distances must be numbers (m), got {' '.join(args.distances)}", file=sys.stderr)
        return 2
    if len(distances) != len(args.images):
        print(f"error: {len(args.images)} images but {len(distances)} distances", file=sys.stderr)
        return 2
    try:
        cfg, camera, _ = _setup(args)
    except (ConfigError, ValueError) as exc:
        return _config_error(exc)
    pipe = Pipeline(camera, cfg.pipeline)
    areas = []
    for path in args.images:
        try:
            det = pipe.process(read_image(path))
        except FrameError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        if not det.obstacle:
            print(f"error: {path}: no obstacle found, cannot use it to calibrate", file=sys.stderr)
            return 1
        areas.append(float(det.blob.area_px))
    try:
        cal = fit(distances, areas, args.model, camera.width, camera.height)
    except FieldError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    write_calibration(args.output, cal, comment=f"from {len(areas)} images: {', '.join(args.images)}")
    fitted = [cal.distance(a) for a in areas]
    summary = {"output": args.output, "model": cal.model, "k_px_m2": cal.k_px_m2,
               "points": [{"image": i, "distance_m": d, "area_px": a, "fitted_m": round(f, 5)}
                          for i, d, a, f in zip(args.images, distances, areas, fitted)],
               "max_error_pct": round(max(abs(f - d) / d for f, d in zip(fitted, distances)) * 100.0, 3)}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"wrote {args.output}: {cal.model}, k = {cal.k_px_m2:.1f} px m^2, "
              f"largest error {summary['max_error_pct']:.2f} % over {len(areas)} images")
    return 0


# ------------------------------------------------------------------ the service

def _run_with_source(node, args, robot_id: str) -> int:
    """Frames from a local source instead of the bus; the same outputs on the bus."""
    import cv2

    from shared.bus import ZenohBus, ZenohOptions
    from shared.frames import SourceError, encode_frame, open_source
    from shared.keys import Keys
    from shared.service import NodeRunner

    try:
        source = open_source(args.source, loop=args.loop, width=node.model.width, height=node.model.height,
                             fps=args.fps)
    except SourceError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    keys = Keys(robot_id)
    node.inputs = {k: v for k, v in node.inputs.items() if k != "image"}   # frames come from the source
    bus = ZenohBus.open(ZenohOptions.from_args(args))
    runner = NodeRunner(node, bus, keys).start()
    stop = stop_on_signals()
    period = 1.0 / args.fps if args.fps > 0 else 0.0
    log.info("running as vision on %s, frames from %s", keys.root, args.source)
    next_t = time.monotonic()
    try:
        while not stop.is_set():
            frame = source.read()
            if frame is None:
                log.info("source %s ended", args.source)
                break
            if frame.error:
                node._bad_frame(ValueError(frame.error))
            else:
                gray = frame.image if frame.image.ndim == 2 else cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)
                runner.call("frame", node.process_image, gray, frame.stamp, frame.seq, now=time.time())
                if args.publish_frames:
                    runner.publish([("camera_image", encode_frame(frame.image, stamp=frame.stamp, seq=frame.seq))])
            if period:
                next_t += period
                stop.wait(max(0.0, next_t - time.monotonic()))
    finally:
        source.close()
        runner.close()
        bus.close()
    return 0


def service_main(argv: list[str]) -> int:
    from services.vision.node import VisionNode
    from shared.service import run_service, setup_logging

    args = service_parser().parse_args(argv)
    setup_logging(args.log_level, "vision")
    try:
        cfg, camera, cal = _setup(args, args.calibration)
    except (ConfigError, ValueError) as exc:
        return _config_error(exc)
    node = VisionNode(cfg, camera, cal)
    robot_id = args.robot_id or cfg.robot_id
    log.info("camera %dx%d hfov %.1f deg, mount %.3f m, tilt %.1f deg; distance_source %s",
             camera.width, camera.height, camera.hfov_deg, camera.mount_height_m, camera.tilt_deg,
             cfg.distance_source)
    if args.source:
        return _run_with_source(node, args, robot_id)
    return run_service(node, args, robot_id)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "detect":
        return detect_main(argv[1:])
    if argv and argv[0] == "calibrate":
        return calibrate_main(argv[1:])
    return service_main(argv)


if __name__ == "__main__":
    sys.exit(main())
