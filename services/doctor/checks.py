"""The checks of `hexapod doctor`: each looks at one part of a setup and says pass, warn or fail,
why, and what to do. They read files, devices and the network, and change nothing (the Maestro
check sends Get Errors only: it moves no servo).

Robot side: no Drake, no Rerun; OpenCV and cryptography only inside the checks that use them,
and only when installed (a clear warn when not).
"""

from __future__ import annotations

import grp
import importlib.metadata
import json
import os
import platform
import pwd
import re
import shutil
import stat
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from shared.bus import DEPLOY_DIR, ZenohOptions, tls_dir
from shared.config import ConfigError

PASS, WARN, FAIL = "pass", "warn", "fail"
ROOT = DEPLOY_DIR.parent
UDEV_RULE = DEPLOY_DIR / "udev" / "99-pololu-maestro.rules"
UDEV_DIRS = ("/etc/udev/rules.d", "/lib/udev/rules.d", "/usr/lib/udev/rules.d")
UART_NAMES = re.compile(r"^/dev/(ttyS\d+|ttyAMA\d+|ttyTHS\d+|ttymxc\d+|serial\d+|ttyO\d+)$")
MAESTRO_BAUD_RANGE = (300, 200_000)         # the Maestro's UART (user's guide: 300 - 200000 baud)


@dataclass
class Result:
    name: str
    status: str
    summary: str
    why: str = ""
    fix: str = ""
    details: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Setup:
    """What to check (from the command line; defaults are the shipped files)."""

    side: str = "robot"
    robot: str | None = None                   # robot description; None: the packaged shared/robot.toml
    servo_config: str | None = None            # servo bridge config (port, baud, device, crc, calibration)
    port: str | None = None                    # overrides the servo config's
    baud: int | None = None
    calibration: str | None = None
    camera_source: str | None = None           # V4L2 index, /dev/videoN, or a video file
    camera_file: str | None = None             # the camera description (deploy/camera.toml)
    router_config: str | None = None           # the robot's router config (robot side)
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    robot_id: str = "hexapod"
    udev_dirs: tuple[str, ...] = UDEV_DIRS
    timeout_s: float = 3.0
    cmd_future_s: float = 0.1                  # the gait's tolerance for a clock ahead (deploy/gait.toml)


# ------------------------------------------------------------------ files

def check_robot_description(s: Setup) -> Result:
    from shared.robot import load_robot
    try:
        robot = load_robot(s.robot)
    except ConfigError as exc:
        return Result("robot description", FAIL, f"{exc.file}: cannot be used", why=str(exc),
                      fix=f"fix field '{exc.field}' in {exc.file} (shared/robot.toml is the shipped one)")
    servos = ", ".join(f"{k} {getattr(robot.joints, f'{k}_servo')}" for k in ("coxa", "femur", "tibia"))
    return Result("robot description", PASS, f"{robot.source}: 6 legs, 18 joints ({servos}), stance "
                  f"{1000 * robot.stance.body_height_m:.0f} mm high", details={"file": str(robot.source)})


def _servo_config(s: Setup):
    from services.servo_bridge.bridge import ServoBridgeConfig
    from shared.config import load_toml_dataclass

    path = s.servo_config or (str(DEPLOY_DIR / "servo_bridge.toml") if (DEPLOY_DIR / "servo_bridge.toml").exists()
                              else None)
    cfg = load_toml_dataclass(ServoBridgeConfig, path) if path else ServoBridgeConfig()
    changes = {}
    if s.port is not None:
        changes["port"] = s.port
    if s.baud is not None:
        changes["baud"] = s.baud
    if s.calibration is not None:
        changes["calibration"] = s.calibration
    if changes:
        import dataclasses
        cfg = dataclasses.replace(cfg, **changes)
    return cfg, path or "<defaults>"


def check_calibration(s: Setup) -> Result:
    from services.servo_bridge.calibration import load_calibration
    from shared.robot import load_robot
    try:
        cfg, src = _servo_config(s)
        robot = load_robot(s.robot)
        cal = load_calibration(cfg.calibration or None, robot)
    except ConfigError as exc:
        return Result("calibration", FAIL, f"{exc.file}: cannot be used", why=str(exc),
                      fix=f"fix field '{exc.field}' in {exc.file}; `hexapod servo-bridge calibrate --help` finds "
                          "each joint's values")
    if not cfg.calibration:
        return Result("calibration", WARN, "no calibration file: every servo at its nominal neutral and direction",
                      why=f"{src} has calibration = \"\": the built-in values from the robot description are used; "
                          "real servos are off by a few degrees and horns are mounted either way",
                      fix="calibrate each joint (`hexapod servo-bridge calibrate --help`), write the values to a "
                          "file like deploy/calibration.example.toml and set calibration = \"FILE\" in "
                          "deploy/servo_bridge.toml")
    return Result("calibration", PASS, f"{cfg.calibration}: {len(cal.channels)} channels",
                  details={"file": cfg.calibration})


# ------------------------------------------------------------------ serial port

def _user() -> tuple[str, set[str]]:
    uid = os.geteuid()
    try:
        name = pwd.getpwuid(uid).pw_name
    except KeyError:
        name = str(uid)
    groups = set()
    for gid in os.getgroups() + [os.getegid()]:
        try:
            groups.add(grp.getgrgid(gid).gr_name)
        except KeyError:
            groups.add(str(gid))
    return name, groups


def _holders(path: str) -> list[str]:
    """Other processes that have `path` open ("pid (command)"). For a pseudo-terminal, a process
    that also holds its master side (/dev/ptmx) is the device's end (an emulator), not a writer."""
    real = os.path.realpath(path)
    pty = real.startswith("/dev/pts/")
    out = []
    me = os.getpid()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == me:
            continue
        try:
            links = set()
            for fd in (d / "fd").iterdir():
                try:
                    links.add(os.readlink(fd))
                except OSError:
                    continue
        except OSError:
            continue
        if real in links and not (pty and "/dev/ptmx" in links):
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            out.append(f"{d.name} ({cmd[:80]})")
    return out


def check_serial_port(s: Setup) -> Result:
    try:
        cfg, src = _servo_config(s)
    except ConfigError as exc:
        return Result("serial port", FAIL, f"{exc.file}: cannot be used", why=str(exc), fix=f"fix field '{exc.field}'")
    port = cfg.port
    name = "serial port"
    if cfg.dry_run:
        return Result(name, WARN, f"{src} has dry_run = true: the servo bridge opens no port",
                      fix="set dry_run = false in the servo bridge config to drive the servos")
    if "://" in port:
        return Result(name, PASS, f"{port}: a pyserial URL, not a device", details={"port": port})
    p = Path(port)
    if not p.exists():
        hint = ", ".join(sorted(str(x) for x in Path("/dev").glob("ttyACM*"))) or "none"
        link = " (a broken link)" if p.is_symlink() else ""
        return Result(name, FAIL, f"{port}: no such device{link}",
                      why=f"the servo bridge's port ({src}) does not exist; USB serial ports here: {hint}",
                      fix="plug the Maestro in (USB) and install the udev rule for /dev/maestro (see the udev "
                          "check), or give the board's UART (the `port` field of "
                          "deploy/servo_bridge.toml, or --port /dev/ttyS1)", details={"port": port})
    real = os.path.realpath(port)
    try:
        st = os.stat(real)
    except PermissionError:
        user, _groups = _user()
        return Result(name, FAIL, f"{port}: permission denied for {user} (cannot even look at it)",
                      why=f"a folder on the way to {real} is closed to {user}",
                      fix="use the device's own path (/dev/...) or open the folders to the user",
                      details={"port": port})
    if not stat.S_ISCHR(st.st_mode):
        return Result(name, FAIL, f"{port}: not a character device", why=f"{real} is not a serial device",
                      fix="point port at the Maestro's serial device", details={"port": port, "device": real})
    try:
        group = grp.getgrgid(st.st_gid).gr_name
    except KeyError:
        group = str(st.st_gid)
    user, groups = _user()
    mode = stat.filemode(st.st_mode)
    details = {"port": port, "device": real, "mode": mode, "group": group, "user": user}
    if not os.access(real, os.R_OK | os.W_OK):
        in_group = group in groups
        fix = (f"add {user} to the group {group}: sudo usermod -aG {group} {user}, then log out and in"
               if not in_group else f"let the group {group} read and write it (the udev rule sets MODE=\"0660\")")
        return Result(name, FAIL, f"{port}: permission denied for {user}",
                      why=f"{real} is {mode} owned by group {group}; {user} is "
                          f"{'in' if in_group else 'not in'} it", fix=fix, details=details)
    holders = _holders(real)
    if holders:
        details["open_by"] = holders
        return Result(name, WARN, f"{port}: in use by {holders[0]}",
                      why="another process has the port open: two writers garble each other's packets",
                      fix="stop the other program (a running `hexapod servo-bridge`, a serial monitor) before "
                          "checking or driving the Maestro", details=details)
    if group == "dialout" or os.geteuid() == 0 or group in groups:
        return Result(name, PASS, f"{port} -> {real}: {mode} group {group}, readable and writable by {user}",
                      details=details)
    return Result(name, PASS, f"{port}: readable and writable by {user}", details=details)


def check_udev_rule(s: Setup) -> Result:
    name = "udev rule"
    try:
        cfg, _src = _servo_config(s)
        port = cfg.port
    except ConfigError:
        port = ""
    if UART_NAMES.match(port or ""):
        return Result(name, PASS, f"{port} is a UART: no udev rule needed", details={"port": port})
    shipped = UDEV_RULE.read_text() if UDEV_RULE.exists() else ""
    found = []
    for d in s.udev_dirs:
        dp = Path(d)
        if not dp.is_dir():
            continue
        for f in sorted(dp.glob("*.rules")):
            try:
                text = f.read_text(errors="replace")
            except OSError:
                continue
            if "1ffb" in text.lower():
                found.append((f, text))
    install = (f"sudo cp {UDEV_RULE.relative_to(ROOT)} /etc/udev/rules.d/ && sudo udevadm control --reload "
               "&& sudo udevadm trigger (then unplug and plug the Maestro)")
    if not found:
        return Result(name, WARN, "no udev rule for the Maestro (USB vendor 1ffb) is installed",
                      why="without it the Maestro is /dev/ttyACM0 or ACM1 (whichever enumerates first), "
                          "owned by root:dialout, and /dev/maestro does not exist",
                      fix=install, details={"searched": list(s.udev_dirs)})
    same = [str(f) for f, text in found if text == shipped]
    if same:
        return Result(name, PASS, f"{same[0]} (as shipped): /dev/maestro is the command port",
                      details={"files": [str(f) for f, _ in found]})
    return Result(name, WARN, f"{found[0][0]} names the Maestro but differs from the shipped rule",
                  why="a different rule may give another name, group or mode", fix=install,
                  details={"files": [str(f) for f, _ in found]})


# ------------------------------------------------------------------ the Maestro

def _get_errors(ser, device: int | None, crc: bool, timeout_s: float) -> int | None:
    from services.servo_bridge import maestro as M

    pkt = M.packet(M.GET_ERRORS, (), device=device, crc=crc)
    ser.reset_input_buffer()
    ser.write(pkt)
    ser.flush()
    ser.timeout = timeout_s
    reply = ser.read(M.GET_ERRORS_REPLY_LEN)
    if len(reply) != M.GET_ERRORS_REPLY_LEN:
        return None
    return reply[0] | reply[1] << 8


_BIT_ADVICE = {
    "serial_signal": (FAIL, "a byte's stop bit was not where the baud rate put it: the Maestro's serial rate is not "
                            "this one, or the line is noisy",
                      "set the Maestro's serial mode to 'UART, fixed baud rate' at {baud} (or 'USB Dual Port' over "
                      "USB) in the Maestro Control Center, or baud = its rate in deploy/servo_bridge.toml"),
    "serial_overrun": (WARN, "the Maestro's UART lost bytes (hardware overrun)",
                       "use a lower baud rate, or USB Dual Port mode"),
    "serial_rx_buffer_full": (WARN, "the Maestro's receive buffer overflowed: bytes came faster than it takes them",
                              "lower the baud rate; the servo bridge paces by its baud setting: keep it equal to the "
                              "Maestro's"),
    "serial_crc": (FAIL, "a packet's CRC byte did not match: CRC is on in the Maestro and off here, or the line "
                         "corrupts bytes", "make crc in deploy/servo_bridge.toml match the Maestro's 'Enable CRC'"),
    "serial_protocol": (WARN, "the Maestro saw a malformed packet (another program on the port, a reset in the middle "
                              "of a packet, a wrong device number)",
                        "run the doctor again; if the bit comes back, make sure only the servo bridge writes to the "
                        "port and its device / crc settings match the Maestro's"),
    "serial_timeout": (WARN, "the Maestro's serial timeout fired: it got no command for its timeout period and sent "
                             "the servos home (the safe behaviour when the link dies)",
                       "normal after the bridge stopped; if it fires while walking, raise the Maestro's serial "
                       "timeout above 0.5 s or check the link"),
    "script_stack": (FAIL, "a script on the Maestro over/underflowed its stack", "stop and erase the Maestro's script "
                     "(Maestro Control Center, Script tab): the servo bridge uses none"),
    "script_call_stack": (FAIL, "a script on the Maestro over/underflowed its call stack",
                          "stop and erase the Maestro's script: the servo bridge uses none"),
    "script_program_counter": (FAIL, "a script on the Maestro jumped out of its program",
                               "stop and erase the Maestro's script: the servo bridge uses none"),
}


def frame_ms(baud: int, channels: int = 18, device: int | None = None, crc: bool = False) -> float:
    """How long one Set Multiple Targets frame of `channels` targets takes on the wire (ms)."""
    n = 3 + 2 * channels + (1 if device is not None else 0) + (1 if crc else 0)
    return 1000.0 * n * 10 / baud


def check_maestro(s: Setup) -> Result:
    from services.servo_bridge.maestro import ERROR_BITS
    name = "maestro"
    try:
        cfg, src = _servo_config(s)
    except ConfigError as exc:
        return Result(name, FAIL, f"{exc.file}: cannot be used", why=str(exc), fix=f"fix field '{exc.field}'")
    if cfg.dry_run:
        return Result(name, WARN, "dry run: no port to ask", fix="set dry_run = false")
    import serial
    timeout = max(0.05, min(s.timeout_s, cfg.reply_timeout_ms / 1000.0))
    details: dict[str, Any] = {"port": cfg.port, "baud": cfg.baud, "device": cfg.device, "crc": cfg.crc}
    try:
        ser = serial.serial_for_url(cfg.port, baudrate=cfg.baud, timeout=timeout, write_timeout=timeout)
    except (serial.SerialException, OSError, ValueError) as exc:
        return Result(name, FAIL, f"cannot open {cfg.port}", why=str(exc)[:200],
                      fix="see the serial port check above", details=details)
    try:
        first = _get_errors(ser, cfg.device, cfg.crc, timeout)
        if first is None:
            return _no_answer(ser, cfg, timeout, details)
        time.sleep(0.05)
        now = _get_errors(ser, cfg.device, cfg.crc, timeout)
    finally:
        ser.close()
    details.update(error_bits=first, error_bits_now=now)
    names = [ERROR_BITS.get(b, f"bit_{b}") for b in range(16) if first >> b & 1]
    names_now = [ERROR_BITS.get(b, f"bit_{b}") for b in range(16) if (now or 0) >> b & 1]
    details.update(errors=names, errors_now=names_now)
    lo, hi = MAESTRO_BAUD_RANGE
    usb = "ttyACM" in os.path.realpath(cfg.port) or cfg.port in ("/dev/maestro", "/dev/maestro-ttl")
    budget = frame_ms(cfg.baud, device=cfg.device, crc=cfg.crc)
    details["frame_ms"] = round(budget, 1)
    baud_note = ""
    if not usb and not lo <= cfg.baud <= hi:
        return Result(name, FAIL, f"baud {cfg.baud} is outside the Maestro's {lo}..{hi}",
                      fix="pick a rate the Maestro supports (9600, 57600, 115200) in both places", details=details)
    if not usb and budget > 20.0:
        baud_note = (f"; at {cfg.baud} baud an 18-servo frame takes {budget:.0f} ms, so the servos get "
                     f"{int(1000 / budget)} of the gait's 50 frames a second (the bridge sends the newest)")
    if first == 0:
        status = WARN if baud_note else PASS
        return Result(name, status, f"answers Get Errors at {cfg.baud} baud: no error bits{baud_note}",
                      fix="for every gait frame: 'UART, fixed baud rate' 57600 or 115200 in the Maestro and baud = "
                          "the same in deploy/servo_bridge.toml" if baud_note else "", details=details)
    def level(bit: str) -> str:
        lvl = _BIT_ADVICE.get(bit, (WARN,))[0]
        # a serial error that reading cleared (and our probe did not raise again) is history: noise at
        # power-up, an earlier program; a script error is never harmless
        return WARN if bit.startswith("serial_") and bit not in names_now else lvl

    worst = FAIL if any(level(n) == FAIL for n in names) else WARN
    main = next(n for n in names if level(n) == worst)
    _lvl, why, fix = _BIT_ADVICE.get(main, (WARN, f"error bit {main}", "see the Maestro's user's guide, 'Errors'"))
    still = " (still set after clearing)" if names_now else " (cleared by reading: it happened earlier)"
    return Result(name, worst, f"answers, with error bits {', '.join(names)}{still}{baud_note}",
                  why=why, fix=fix.format(baud=cfg.baud), details=details)


COMMON_BAUDS = (9600, 19200, 38400, 57600, 115200, 200000)


def _no_answer(ser, cfg, timeout: float, details: dict) -> Result:
    name = "maestro"
    for rate in COMMON_BAUDS:               # a Maestro at a fixed baud rate of its own answers only at that one
        if rate == cfg.baud:
            continue
        try:
            ser.baudrate = rate
        except (ValueError, OSError):
            continue
        if _get_errors(ser, cfg.device, cfg.crc, timeout) is not None:
            details["answers_at_baud"] = rate
            return Result(name, FAIL, f"answers at {rate} baud, not at {cfg.baud}",
                          why="the Maestro's serial mode is 'UART, fixed baud rate' at another rate than the servo "
                              "bridge's baud setting: every byte at the wrong rate is noise to it (its serial signal "
                              "error bit is set now)",
                          fix=f"set baud = {rate} in deploy/servo_bridge.toml (the servo bridge paces frames by it), "
                              f"or set the Maestro's fixed baud rate to {cfg.baud} in the Maestro Control Center",
                          details=details)
    ser.baudrate = cfg.baud
    if _get_errors(ser, cfg.device, not cfg.crc, timeout) is not None:
        on = "on" if not cfg.crc else "off"
        return Result(name, FAIL, f"answers only with CRC {'on' if not cfg.crc else 'off'}",
                      why=f"the Maestro's 'Enable CRC' is {on}, the servo bridge's crc = {str(cfg.crc).lower()}",
                      fix=f"set crc = {str(not cfg.crc).lower()} in deploy/servo_bridge.toml, or change 'Enable CRC' "
                          "in the Maestro Control Center (Serial Settings)", details=details)
    if cfg.device is not None and _get_errors(ser, None, cfg.crc, timeout) is not None:
        return Result(name, FAIL, f"answers the compact protocol but not device number {cfg.device}",
                      why="the Pololu protocol addresses a device number; the Maestro's is another",
                      fix="set device to the Maestro's number (Serial Settings, 'Device Number', 12 by default) "
                          "or device = None for the compact protocol", details=details)
    return Result(name, FAIL, f"no answer to Get Errors on {cfg.port} at {cfg.baud} baud",
                  why="nothing came back: the Maestro is not powered or not there, its serial mode does not listen "
                      "on this port, the baud rate differs, or TX and RX are not crossed",
                  fix="check: the Maestro's green LED is on; serial mode 'USB Dual Port' (USB command port) or "
                      f"'UART, fixed baud rate' at {cfg.baud} (board UART: its TX to the Maestro's RX, RX to TX, "
                      "common ground); the Maestro Control Center shows no error", details=details)


# ------------------------------------------------------------------ camera

def check_camera(s: Setup) -> Result:
    name = "camera"
    from shared.camera import DEFAULT_CAMERA_FILE, load_camera_file
    try:
        cam = load_camera_file(s.camera_file or DEFAULT_CAMERA_FILE)
    except ConfigError as exc:
        return Result(name, FAIL, f"{exc.file}: cannot be used", why=str(exc), fix=f"fix field '{exc.field}'")
    want = (cam.width, cam.height)
    source = s.camera_source if s.camera_source is not None else "0"
    device = f"/dev/video{source}" if source.isdigit() else source
    details: dict[str, Any] = {"source": source, "camera_file": str(s.camera_file or DEFAULT_CAMERA_FILE),
                               "expected": list(want)}
    if device.startswith("/dev/") and not os.path.exists(device):
        return Result(name, FAIL, f"{device}: no such device",
                      why="no camera at the configured source", fix="plug the camera in (`ls /dev/video*`), or give "
                      "--camera-source N|/dev/videoN", details=details)
    try:
        import cv2
    except ImportError:
        return Result(name, WARN, f"OpenCV is not installed: cannot open {device}",
                      why="the camera publisher captures with OpenCV; this check needs it too",
                      fix="pip install 'hexapod-stack[camera]' on the robot (or leave the camera to the laptop)",
                      details=details)
    cap = cv2.VideoCapture(int(source) if source.isdigit() else source)
    try:
        if not cap.isOpened():
            return Result(name, FAIL, f"{device}: OpenCV cannot open it",
                          why="busy (another program has it), not a capture device, or no permission",
                          fix="close other programs using it; add the user to the 'video' group", details=details)
        frames, t0, shape = 0, time.monotonic(), None
        while frames < 30 and time.monotonic() - t0 < s.timeout_s:
            ok, img = cap.read()
            if not ok:
                break
            frames += 1
            shape = img.shape
        elapsed = time.monotonic() - t0
        reported = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    finally:
        cap.release()
    if frames == 0 or shape is None:
        return Result(name, FAIL, f"{device}: opens but gives no frame", why="the driver returned nothing",
                      fix="try another USB port or --camera-source; check `v4l2-ctl --list-formats-ext`",
                      details=details)
    got = (shape[1], shape[0])
    measured = frames / elapsed if elapsed > 0 else 0.0
    details.update(resolution=list(got), frames=frames, fps_reported=round(reported, 2),
                   fps_measured=round(measured, 1))
    if got != want:
        return Result(name, WARN, f"{device}: {got[0]}x{got[1]}, the camera file says {want[0]}x{want[1]}",
                      why="vision's distances use the camera file's intrinsics: at another size they are off",
                      fix="set the camera to the file's size (the publisher asks for it; some cameras refuse), or "
                          "calibrate the camera at this size and update deploy/camera.toml", details=details)
    rate = reported or measured
    if rate and rate < 10.0:
        return Result(name, WARN, f"{device}: {got[0]}x{got[1]} at {rate:.0f} fps: below 10 fps",
                      why="the planner looks at every frame; below 10 fps obstacles are seen late",
                      fix="better light (auto exposure lengthens frames), fourcc MJPG, or a lower resolution",
                      details=details)
    return Result(name, PASS, f"{device}: opens, {got[0]}x{got[1]}, {rate:.0f} fps", details=details)


# ------------------------------------------------------------------ Zenoh router

def _cert_notes(paths: list[Path]) -> tuple[list[str], list[str]]:
    """(problems, notes) of PEM certificates: expiry and names (needs cryptography)."""
    try:
        from cryptography import x509
    except ImportError:
        return [], ["certificate dates not checked (the cryptography package is not installed)"]
    import datetime
    problems, notes = [], []
    now = datetime.datetime.now(datetime.timezone.utc)
    for p in paths:
        try:
            cert = x509.load_pem_x509_certificate(p.read_bytes())
        except (ValueError, OSError) as exc:
            problems.append(f"{p}: not a PEM certificate ({exc})")
            continue
        cn = ", ".join(a.value for a in cert.subject.get_attributes_for_oid(x509.NameOID.COMMON_NAME))
        end = cert.not_valid_after_utc
        if end < now:
            problems.append(f"{p.name} ({cn}) expired on {end:%Y-%m-%d}")
        elif cert.not_valid_before_utc > now:
            problems.append(f"{p.name} ({cn}) is valid only from {cert.not_valid_before_utc:%Y-%m-%d}: check the clock")
        else:
            notes.append(f"{p.name} ({cn}) valid until {end:%Y-%m-%d}")
    return problems, notes


def check_router_config(s: Setup) -> Result:
    """The robot's router config: access control on, default deny, TLS files there and valid."""
    from shared.bus import zenoh_config
    name = "router config"
    path = Path(s.router_config or DEPLOY_DIR / "zenoh" / "robot-router.json5")
    try:
        conf = zenoh_config(ZenohOptions(config_file=str(path), tls_dir=s.zenoh.tls_dir))
    except ConfigError as exc:
        return Result(name, FAIL, f"{path.name}: cannot be used", why=str(exc),
                      fix="make the TLS files with `hexapod certs --robot-host <robot IP>` and copy robot/ to the "
                          "robot's TLS folder (--tls-dir)" if "TLS" in str(exc) or "tls" in str(exc) else
                          f"fix {path}")
    get = lambda key: json.loads(conf.get_json(key) or "null")  # noqa: E731
    acl = get("access_control") or {}
    listen = get("listen/endpoints") or []
    listen = listen if isinstance(listen, list) else [e for v in listen.values() for e in v]
    details: dict[str, Any] = {"file": str(path), "listen": listen, "acl": bool(acl.get("enabled")),
                               "default": acl.get("default_permission")}
    if not acl.get("enabled") or acl.get("default_permission") != "deny":
        return Result(name, FAIL if any(not e.startswith("tcp/127.") for e in listen) else WARN,
                      f"{path.name}: no access control (enabled {acl.get('enabled')}, default "
                      f"{acl.get('default_permission')})",
                      why="anyone who reaches the router may publish gait/joints and drive the servos",
                      fix="use deploy/zenoh/robot-router.json5 (access control on, default deny)", details=details)
    tls = [e for e in listen if e.startswith(("tls/", "quic/"))]
    open_tcp = [e for e in listen if e.startswith("tcp/") and not e.startswith("tcp/127.")]
    if open_tcp:
        return Result(name, WARN, f"{path.name}: a plain TCP listener on the network: {', '.join(open_tcp)}",
                      why="a plain TCP link has no certificate: the access control gives it no rights, and its "
                          "traffic is readable on the network", fix="listen on tcp/127.0.0.1 and tls/ only",
                      details=details)
    files = [Path(get(f"transport/link/tls/{k}")) for k in ("root_ca_certificate", "listen_certificate")
             if get(f"transport/link/tls/{k}")]
    problems, notes = _cert_notes(files) if tls else ([], [])
    details.update(tls_dir=str(tls_dir(s.zenoh)), certificates=notes + problems)
    mtls = bool(get("transport/link/tls/enable_mtls"))
    if problems:
        return Result(name, FAIL, f"{path.name}: {problems[0]}", why="TLS refuses an expired or not-yet-valid "
                      "certificate: the laptop cannot connect", fix="make new ones: `hexapod certs --robot-host ...`",
                      details=details)
    if tls and not mtls:
        return Result(name, WARN, f"{path.name}: TLS without client certificates", why="the access control knows "
                      "the laptop by its certificate: without mTLS it has no subject", fix="enable_mtls: true",
                      details=details)
    extra = f"; {notes[0]}" if notes else ""
    return Result(name, PASS, f"{path.name}: access control on (default deny), "
                  f"{'mutual TLS on ' + ', '.join(tls) if tls else 'loopback only'}{extra}", details=details)


def check_router(s: Setup) -> Result:
    """Reach the router the services use, list the services that are up, compare clocks."""
    name = "router"
    from shared.bus import flatten_endpoints, zenoh_config
    opts = s.zenoh
    if opts.config_file is None:
        default = {"robot": "robot-service.json5", "laptop": "laptop.json5"}[s.side]
        opts = ZenohOptions(config_file=str(DEPLOY_DIR / "zenoh" / default), mode=opts.mode, connect=opts.connect,
                            listen=opts.listen, tls_dir=opts.tls_dir)
    try:
        conf = zenoh_config(opts)
    except ConfigError as exc:
        return Result(name, FAIL, "the services' Zenoh config cannot be used", why=str(exc),
                      fix="make the TLS files with `hexapod certs` (laptop: laptop/ in --tls-dir)" if "tls" in
                      str(exc).lower() else "fix the config")
    endpoints = flatten_endpoints(json.loads(conf.get_json("connect/endpoints") or "[]"))
    mode = json.loads(conf.get_json("mode"))
    details: dict[str, Any] = {"config": opts.config_file, "mode": mode, "connect": endpoints}
    if mode == "client":
        conf.insert_json5("connect/timeout_ms", json.dumps(int(s.timeout_s * 1000)))
        conf.insert_json5("connect/exit_on_failure", "true")
    import zenoh
    try:
        session = zenoh.open(conf)
    except Exception as exc:  # noqa: BLE001 - zenoh raises ZError for an unreachable router
        return Result(name, FAIL, f"no router at {', '.join(endpoints) or '?'}",
                      why=str(exc).split(" at /")[0][:200],
                      fix="start it (robot: `hexapod up --set-name robot`, or `hexapod router --zenoh-config "
                          "deploy/zenoh/robot-router.json5`); laptop: check the address, the network, and that the "
                          "certificates match (`hexapod certs`)", details=details)
    try:
        from shared.keys import Keys
        keys = Keys(s.robot_id)
        alive = []
        for reply in session.liveliness().get(keys.alive_all, timeout=s.timeout_s):
            try:
                alive.append(str(reply.ok.key_expr).rsplit("/", 1)[1])
            except Exception:  # noqa: BLE001 - an error reply names no service
                continue
        details["services_up"] = sorted(set(alive))
        offset = _clock_offset(session, keys, min(2.0, s.timeout_s))
        details["robot_clock_offset_s"] = offset
    finally:
        session.close()
    up = ", ".join(details["services_up"]) or "none"
    return Result(name, PASS, f"reached {', '.join(endpoints)} ({mode}); services up: {up}", details=details)


def _clock_offset(session, keys, seconds: float) -> float | None:
    """How far the gait's stamps are ahead of this clock (s; the smallest of gait/joints' latencies,
    negated): None without gait/joints."""
    from shared.messages import GaitJoints, decode
    best: list[float] = []

    def on(sample) -> None:
        try:
            j = decode(sample.payload.to_bytes(), GaitJoints)
        except Exception:  # noqa: BLE001 - a bad payload tells nothing about clocks
            return
        best.append(time.time() - j.stamp)

    sub = session.declare_subscriber(keys.gait_joints, on)
    time.sleep(seconds)
    sub.undeclare()
    return round(-min(best), 4) if best else None


def check_clock(s: Setup, robot_offset_s: float | None = None) -> Result:
    name = "clock"
    details: dict[str, Any] = {}
    synced, source = None, ""
    if shutil.which("chronyc"):
        r = subprocess.run(["chronyc", "tracking"], capture_output=True, text=True, timeout=5)
        m = re.search(r"System time\s*:\s*([\d.]+) seconds (slow|fast)", r.stdout)
        leap = re.search(r"Leap status\s*:\s*(.+)", r.stdout)
        if r.returncode == 0 and m:
            off = float(m.group(1)) * (1 if m.group(2) == "fast" else -1)
            details["chrony_offset_s"] = off
            synced = leap is not None and "Normal" in leap.group(1)
            status = leap.group(1).strip() if leap else "?"
            source = f"chrony: {abs(off) * 1000:.1f} ms {m.group(2)}, leap status {status}"
    if synced is None and shutil.which("timedatectl"):
        r = subprocess.run(["timedatectl", "show", "-p", "NTPSynchronized", "--value"], capture_output=True,
                           text=True, timeout=5)
        if r.returncode == 0 and r.stdout.strip() in ("yes", "no"):
            synced = r.stdout.strip() == "yes"
            source = f"timedatectl: NTPSynchronized={r.stdout.strip()}"
    details["sync"] = source or "unknown"
    if robot_offset_s is not None:
        details["robot_clock_offset_s"] = robot_offset_s
        if abs(robot_offset_s) > s.cmd_future_s:
            ahead = "ahead of" if robot_offset_s > 0 else "behind"
            return Result(name, FAIL, f"the gait's clock is {abs(robot_offset_s):.3f} s {ahead} this one",
                          why=f"the gait takes commands stamped within {s.cmd_future_s:g} s ahead and 0.2 s behind "
                              "its clock: this machine's commands are refused (stale or future)",
                          fix="sync both clocks: `sudo apt install chrony` on both, the robot using the laptop "
                              "(or the same NTP server)", details=details)
    if synced is None:
        seen = (f"; the gait's clock is {robot_offset_s * 1000:+.1f} ms from this one (with the network's delay)"
                if robot_offset_s is not None else "")
        return Result(name, WARN, f"cannot tell whether this clock is synchronised (no chrony, no timedatectl){seen}",
                      why="robot and laptop stamp messages with their wall clocks; the gait drops commands whose "
                          "stamps are off by more than 0.1 s", fix="install chrony (`sudo apt install chrony`)",
                      details=details)
    if not synced:
        return Result(name, WARN, f"not synchronised ({source})", why="the gait drops commands whose stamps are off "
                      "by more than 0.1 s from its clock", fix="sudo apt install chrony; check `chronyc sources`",
                      details=details)
    extra = f"; the gait's clock is {robot_offset_s * 1000:+.1f} ms from this one" if robot_offset_s is not None else ""
    return Result(name, PASS, f"synchronised ({source}){extra}", details=details)


# ------------------------------------------------------------------ versions

OPTIONAL_USES = {"drake": "sim", "vtk": "sim camera", "opencv-python-headless": "camera, vision", "rerun-sdk": "dashboard",
                 "cryptography": "certs", "mcap": "record, replay", "evdev": "gamepad"}


_PIN = re.compile(r"^\s*([A-Za-z0-9_.\-]+)(\[[^\]]*\])?\s*==\s*([^\s;]+)\s*"
                  r"(;\s*extra\s*==\s*['\"]([^'\"]+)['\"])?")      # name[extras]==version ; extra == "x"


def _pins() -> dict[str, tuple[str, str]]:
    """package -> (pinned version, extra or "") from the installed hexapod-stack's metadata."""
    out: dict[str, tuple[str, str]] = {}
    try:
        reqs = importlib.metadata.requires("hexapod-stack") or []
    except importlib.metadata.PackageNotFoundError:
        return out
    for r in reqs:
        m = _PIN.match(r)
        if m:
            name = m.group(1).lower()
            extra = m.group(5) or ""
            if name not in out or not extra:
                out[name] = (m.group(3), extra)
    return out


def check_versions(s: Setup) -> Result:
    name = "versions"
    pins = _pins()
    details: dict[str, Any] = {"python": platform.python_version(), "platform": platform.platform(), "packages": {}}
    if sys.version_info < (3, 11):
        return Result(name, FAIL, f"Python {platform.python_version()}: 3.11 or newer needed",
                      fix="install Python 3.11+ (Debian 12 has it)", details=details)
    if not pins:
        return Result(name, WARN, "hexapod-stack is not installed as a package: versions not compared",
                      fix="pip install -e . (or `make venv`)", details=details)
    wrong, missing = [], []
    for pkg, (want, extra) in sorted(pins.items()):
        try:
            have = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            have = None
        details["packages"][pkg] = {"installed": have, "pinned": want, "extra": extra}
        if have is None and not extra:
            missing.append(pkg)
        elif have is not None and have != want:
            wrong.append(f"{pkg} {have} (pinned {want})")
    opt = [f"{p}" for p, (_w, e) in pins.items() if e and details["packages"][p]["installed"]]
    if missing:
        return Result(name, FAIL, f"missing: {', '.join(missing)}", why="the robot-side services need them",
                      fix="pip install -e . (or `make venv`)", details=details)
    if wrong:
        return Result(name, WARN, f"not the pinned versions: {'; '.join(wrong)}",
                      why="the stack is tested with the pinned versions (their APIs change between releases)",
                      fix="pip install -e '.[EXTRAS]' in a fresh venv (`make venv`)", details=details)
    zenoh_v = details["packages"].get("eclipse-zenoh", {}).get("installed")
    return Result(name, PASS, f"Python {platform.python_version()}, zenoh {zenoh_v}, pinned versions"
                  + (f"; extras: {', '.join(sorted(opt))}" if opt else "; no optional extras"), details=details)


CHECKS = {
    "description": check_robot_description,
    "calibration": check_calibration,
    "serial": check_serial_port,
    "udev": check_udev_rule,
    "maestro": check_maestro,
    "camera": check_camera,
    "router-config": check_router_config,
    "router": check_router,
    "clock": check_clock,
    "versions": check_versions,
}
SIDES = {
    "robot": ("description", "calibration", "serial", "udev", "maestro", "camera", "router-config", "router",
              "clock", "versions"),
    "laptop": ("description", "router", "clock", "versions"),
}
