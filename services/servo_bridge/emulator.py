"""`hexapod maestro-emulator`: a Pololu Mini Maestro on a pseudo-terminal, for running without hardware.

It opens a pty, prints its path as the first stdout line (`maestro-emulator: pty /dev/pts/5`)
and behaves like the device on the other end of a serial line:

- parses the compact and the Pololu protocol byte by byte, as the device does: a byte with bit 7
  set starts a command, bytes with bit 7 clear are data. A command byte in the middle of a packet,
  a data byte with no command, an unknown command, a channel or count out of range are protocol
  errors (error bit 4); in CRC mode a wrong CRC byte is a CRC error (bit 3) and the packet is
  ignored. Pololu-protocol packets for another device number are skipped.
- keeps each channel's target and position; positions move toward targets under the speed and
  acceleration limits (Set Speed, Set Acceleration) at every servo period (default 20 ms). Any
  error sends every channel home, as the device does (home: off unless `--home-us`).
- answers Get Position (2 bytes, low first), Get Moving State (1 byte), Get Errors (2 bytes; reading
  clears them) and Get Script Status.
- `--baud N` emulates the wire: it takes bytes no faster than N baud allows (10 bits a byte), so
  a sender that writes faster sees its bytes back up in the pty.
- `--log FILE` writes one JSON line per target command applied; `--state-file FILE` holds a JSON
  snapshot (targets, positions, error register, counters), rewritten every `--state-period-ms`
  and at exit; at SIGTERM/SIGINT the same snapshot is printed as the last stdout line.
- `--link PATH` makes PATH a symlink to the pty (a stable name: a restarted emulator replaces it).
- faults, for `hexapod doctor` and the bridge's tests: `--errors BITS` starts with these error
  bits set (as if the device had seen them since power-up); `--uart-baud N` is the device's fixed
  UART rate: while the line (the pty's termios speed, as the sender set it) is at another rate,
  every byte is line noise (serial signal error, bit 0) and nothing is parsed; `--mute` parses
  and executes but never answers (a broken TX wire, or the command port of a Maestro whose
  serial mode does not listen on it).

This parser is written from the user's guide on its own: it shares no code with the bridge's
encoder (`services.servo_bridge.maestro`), so each checks the other. In tests it runs in a thread:
`MaestroPty(MaestroDevice(...), baud=9600).start()`.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import select
import sys
import termios
import threading
import time
import tty
from dataclasses import dataclass, field
from typing import Callable

from shared.procs import stop_on_signals, wait_until

# error register bits (user's guide, "Errors")
ERR_SIGNAL, ERR_OVERRUN, ERR_RX_FULL, ERR_CRC, ERR_PROTOCOL, ERR_TIMEOUT = 0, 1, 2, 3, 4, 5
ERROR_NAMES = {0: "serial_signal", 1: "serial_overrun", 2: "serial_rx_buffer_full", 3: "serial_crc",
               4: "serial_protocol", 5: "serial_timeout", 6: "script_stack", 7: "script_call_stack",
               8: "script_program_counter"}

# command byte -> (name, data bytes; None = Set Multiple Targets, whose length follows from its count)
COMMANDS: dict[int, tuple[str, int | None]] = {
    0x84: ("set_target", 3),
    0x87: ("set_speed", 3),
    0x89: ("set_acceleration", 3),
    0x8A: ("set_pwm", 4),
    0x90: ("get_position", 1),
    0x93: ("get_moving_state", 0),
    0x9F: ("set_multiple_targets", None),
    0xA1: ("get_errors", 0),
    0xA2: ("go_home", 0),
    0xA4: ("stop_script", 0),
    0xA7: ("restart_script", 1),
    0xA8: ("restart_script_with_parameter", 3),
    0xAE: ("get_script_status", 0),
}
MINI_SSC = 0xFF
POLOLU = 0xAA


def _crc7(data) -> int:
    """CRC-7 as the user's guide describes it: polynomial 0x91, bits taken LSB first."""
    reg = 0
    for byte in data:
        for bit in range(8):
            fb = (reg ^ (byte >> bit)) & 1
            reg >>= 1
            if fb:
                reg ^= 0x48          # 0x91 >> 1: the polynomial's bits past the one just consumed
    return reg & 0x7F


@dataclass
class Channel:
    target_q: int = 0             # quarter-us; 0 = no pulses
    position_q: float = 0.0
    speed: int = 0                # (0.25 us) / (10 ms); 0 = unlimited
    acceleration: int = 0         # (0.25 us) / (10 ms) / (80 ms); 0 = unlimited
    velocity: float = 0.0         # quarter-us per 10 ms, for the acceleration ramp
    min_q: int = 64 * 4
    max_q: int = 4080 * 4
    home_q: int = 0


@dataclass
class Counters:
    bytes_rx: int = 0
    packets: collections.Counter = field(default_factory=collections.Counter)
    protocol_errors: int = 0
    crc_errors: int = 0
    timeouts: int = 0
    other_device_packets: int = 0
    replies: int = 0
    reply_bytes: int = 0
    targets_applied: int = 0


class MaestroDevice:
    """The device model: `feed(bytes, t)` parses and executes, returns the reply bytes."""

    def __init__(self, channels: int = 24, device_number: int = 12, crc: bool = False,
                 period_s: float = 0.020, serial_timeout_s: float = 0.0, home_us: float = 0.0,
                 min_us: float = 64.0, max_us: float = 4080.0,
                 on_apply: Callable[[float, str, int, list[int], list[int]], None] | None = None):
        self.n_channels = channels
        self.device_number = device_number
        self.crc = crc
        self.period_s = period_s
        self.serial_timeout_s = serial_timeout_s
        self.on_apply = on_apply
        self.channels = [Channel(min_q=round(min_us * 4), max_q=round(max_us * 4), home_q=round(home_us * 4))
                         for _ in range(channels)]
        self.errors = 0
        self.error_counts: collections.Counter = collections.Counter()
        self.counters = Counters()
        self.lock = threading.RLock()
        self._next_update: float | None = None
        self._last_valid_t: float | None = None
        self._reset_packet()

    # ---------------------------------------------------------------- parser
    def _reset_packet(self) -> None:
        self._stage = "idle"          # idle, discard, device, command, data, crc
        self._raw = bytearray()       # every byte of the packet so far (for the CRC)
        self._cmd = 0
        self._data = bytearray()
        self._need: int | None = 0
        self._ours = True

    def _error(self, bit: int, t: float) -> None:
        self.errors |= 1 << bit
        self.error_counts[ERROR_NAMES.get(bit, f"bit_{bit}")] += 1
        if bit == ERR_PROTOCOL:
            self.counters.protocol_errors += 1
        elif bit == ERR_CRC:
            self.counters.crc_errors += 1
        self._all_home(t, "error")

    def inject_error(self, bit: int, t: float | None = None) -> None:
        """Raise an error bit as if the device had detected it (tests)."""
        with self.lock:
            self._error(bit, time.monotonic() if t is None else t)

    def feed(self, data: bytes, t: float | None = None, byte_s: float = 0.0) -> bytes:
        """Parse and execute `data`; returns the replies.

        Byte k (from 0) is taken as received at `t + (k + 1) * byte_s` (monotonic s): with
        `byte_s` = 10 / baud that is when its stop bit ends on the wire; 0 = all at `t`.
        """
        t = time.monotonic() if t is None else t
        out = bytearray()
        with self.lock:
            self.advance(t)
            for k, b in enumerate(data):
                tb = t + (k + 1) * byte_s
                if self._next_update is not None and tb >= self._next_update:
                    self.advance(tb)
                self.counters.bytes_rx += 1
                self._byte(b, tb, out)
        if out:
            self.counters.replies += 1
            self.counters.reply_bytes += len(out)
        return bytes(out)

    def _byte(self, b: int, t: float, out: bytearray) -> None:
        if b & 0x80:                                   # a command byte
            if self._stage not in ("idle", "discard"):
                self._error(ERR_PROTOCOL, t)           # a packet interrupted by another
            self._reset_packet()
            self._raw.append(b)
            if b == POLOLU:
                self._stage = "device"
                return
            self._start_command(b, t, out)
            return
        # a data byte
        if self._stage == "idle":
            self._error(ERR_PROTOCOL, t)               # data with no command
            self._stage = "discard"
            return
        if self._stage == "discard":
            return
        self._raw.append(b)
        if self._stage == "device":
            self._ours = b == self.device_number
            self._stage = "command"
            return
        if self._stage == "command":
            self._start_command(b | 0x80, t, out)
            return
        if self._stage == "crc":
            expect = _crc7(self._raw[:-1])
            if b != expect:
                self._error(ERR_CRC, t)
                self._reset_packet()
                self._stage = "idle"
                return
            self._complete(t, out)
            return
        # stage "data"
        self._data.append(b)
        if self._need is None and len(self._data) == 2:     # Set Multiple Targets: count, first channel
            self._need = 2 + 2 * self._data[0]
        if self._need is not None and len(self._data) >= self._need:
            self._finish(t, out)

    def _start_command(self, cmd: int, t: float, out: bytearray) -> None:
        self._cmd = cmd
        self._data = bytearray()
        if cmd == MINI_SSC and len(self._raw) == 1:
            self._need = 2
        elif cmd in COMMANDS:
            self._need = COMMANDS[cmd][1]
        else:
            self._error(ERR_PROTOCOL, t)               # unknown command
            self._stage = "discard"
            return
        self._stage = "data"
        if self._need == 0:
            self._finish(t, out)

    def _finish(self, t: float, out: bytearray) -> None:
        if self.crc and self._cmd != MINI_SSC:
            self._stage = "crc"
            return
        self._complete(t, out)

    def _complete(self, t: float, out: bytearray) -> None:
        cmd, data, ours = self._cmd, bytes(self._data), self._ours
        self._reset_packet()
        if not ours:
            self.counters.other_device_packets += 1
            return
        name = "mini_ssc" if cmd == MINI_SSC else COMMANDS[cmd][0]
        if self._execute(name, data, t, out):
            self.counters.packets[name] += 1
            self._last_valid_t = t
        else:
            self._error(ERR_PROTOCOL, t)               # nonsensical packet (channel, count)

    # ---------------------------------------------------------------- commands
    def _execute(self, name: str, d: bytes, t: float, out: bytearray) -> bool:
        n = self.n_channels
        if name == "set_target":
            if d[0] >= n:
                return False
            self._apply(t, name, d[0], [d[1] | d[2] << 7])
        elif name == "set_multiple_targets":
            count, first = d[0], d[1]
            if count == 0 or first + count > n:
                return False
            self._apply(t, name, first, [d[2 + 2 * i] | d[3 + 2 * i] << 7 for i in range(count)])
        elif name == "mini_ssc":
            if d[0] >= n or d[1] > 254:
                return False
            neutral_q, range_q = 6000, 1905            # the device's default neutral and range
            self._apply(t, name, d[0], [round(neutral_q + (d[1] - 127) * range_q / 127)])
        elif name == "set_speed":
            if d[0] >= n:
                return False
            self.channels[d[0]].speed = d[1] | d[2] << 7
        elif name == "set_acceleration":
            if d[0] >= n:
                return False
            self.channels[d[0]].acceleration = min(255, d[1] | d[2] << 7)
        elif name == "set_pwm":
            pass
        elif name == "get_position":
            if d[0] >= n:
                return False
            p = int(round(self.channels[d[0]].position_q))
            out += bytes((p & 0xFF, p >> 8 & 0xFF))
        elif name == "get_moving_state":
            out.append(1 if self.moving() else 0)
        elif name == "get_errors":
            e = self.errors
            self.errors = 0
            out += bytes((e & 0xFF, e >> 8 & 0xFF))
        elif name == "go_home":
            self._all_home(t, "go_home")
        elif name == "get_script_status":
            out.append(1)                              # no script running
        return True

    def _apply(self, t: float, name: str, first: int, targets: list[int]) -> None:
        applied = []
        for i, q in enumerate(targets):
            ch = self.channels[first + i]
            if q != 0:
                q = min(max(q, ch.min_q), ch.max_q)
            self._set_target(ch, q)
            applied.append(q)
        self.counters.targets_applied += len(targets)
        if self.on_apply is not None:
            self.on_apply(t, name, first, targets, applied)

    @staticmethod
    def _set_target(ch: Channel, q: int) -> None:
        ch.target_q = q
        if q == 0:
            ch.position_q, ch.velocity = 0.0, 0.0
        elif ch.position_q == 0 or (ch.speed == 0 and ch.acceleration == 0):
            ch.position_q, ch.velocity = float(q), 0.0

    def _all_home(self, t: float, why: str) -> None:
        for ch in self.channels:
            self._set_target(ch, ch.home_q)
        if self.on_apply is not None:
            self.on_apply(t, why, 0, [c.home_q for c in self.channels], [c.target_q for c in self.channels])

    # ---------------------------------------------------------------- motion
    def moving(self) -> bool:
        return any(ch.target_q != 0 and round(ch.position_q) != ch.target_q for ch in self.channels)

    def advance(self, t: float) -> None:
        """Run the servo updates (every `period_s`) up to time `t`; check the serial timeout."""
        with self.lock:
            if self._next_update is None:
                self._next_update = t + self.period_s
            steps = 0
            while self._next_update <= t and steps < 1000:
                for ch in self.channels:
                    self._step(ch)
                self._next_update += self.period_s
                steps += 1
            if self._next_update <= t:                 # far behind (suspended): skip ahead
                self._next_update = t + self.period_s
            if self.serial_timeout_s > 0:
                last = self._last_valid_t if self._last_valid_t is not None else None
                if last is not None and t - last > self.serial_timeout_s:
                    self.counters.timeouts += 1
                    self._error(ERR_TIMEOUT, t)
                    self._last_valid_t = t

    def _step(self, ch: Channel) -> None:
        if ch.target_q == 0 or ch.position_q == ch.target_q:
            ch.velocity = 0.0
            return
        dist = ch.target_q - ch.position_q
        units_10ms = self.period_s / 0.010
        if ch.acceleration == 0:
            if ch.speed == 0:
                ch.position_q = float(ch.target_q)
                return
            v = float(ch.speed)
        else:
            a = ch.acceleration * self.period_s / 0.080      # velocity gained per update (q / 10 ms)
            v = ch.velocity + a
            if ch.speed:
                v = min(v, float(ch.speed))
            v_stop = math.sqrt(2.0 * a * abs(dist) / units_10ms)   # fastest that still stops on target
            v = max(min(v, v_stop), a)
        ch.velocity = v
        step = v * units_10ms
        if step >= abs(dist):
            ch.position_q, ch.velocity = float(ch.target_q), 0.0
        else:
            ch.position_q += math.copysign(step, dist)

    # ---------------------------------------------------------------- state
    def snapshot(self) -> dict:
        with self.lock:
            c = self.counters
            return {
                "targets_q": [ch.target_q for ch in self.channels],
                "positions_q": [int(round(ch.position_q)) for ch in self.channels],
                "speeds": [ch.speed for ch in self.channels],
                "accelerations": [ch.acceleration for ch in self.channels],
                "moving": self.moving(),
                "errors": self.errors,
                "error_counts": dict(self.error_counts),
                "bytes_rx": c.bytes_rx,
                "packets": dict(c.packets),
                "protocol_errors": c.protocol_errors,
                "crc_errors": c.crc_errors,
                "timeouts": c.timeouts,
                "other_device_packets": c.other_device_packets,
                "replies": c.replies,
                "reply_bytes": c.reply_bytes,
                "targets_applied": c.targets_applied,
                "partial_packet": self._stage not in ("idle", "discard"),
            }


class MaestroPty:
    """Serves a MaestroDevice on a pty, optionally at an emulated baud rate, in a thread."""

    def __init__(self, device: MaestroDevice, *, baud: int | None = None, link: str | None = None,
                 state_file: str | None = None, state_period_s: float = 0.2, uart_baud: int | None = None,
                 mute: bool = False):
        self.device = device
        self.baud = baud
        self.uart_baud = uart_baud
        self.mute = mute
        self.noise_bytes = 0                # bytes taken as line noise (the line's rate is not uart_baud)
        self.link = link
        self.state_file = state_file
        self.state_period_s = state_period_s
        self.master_fd: int | None = None
        self.slave_fd: int | None = None
        self.path = ""
        self.max_backlog_s = 0.0           # how far behind the wire model fell the furthest (s)
        self.wire_busy_s = 0.0             # total time the emulated wire carried bytes
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.started_t = 0.0

    def open(self) -> str:
        self.master_fd, self.slave_fd = os.openpty()
        tty.setraw(self.slave_fd)          # no echo, no line editing, no CR/LF mapping
        tty.setraw(self.master_fd)
        self.path = os.ttyname(self.slave_fd)
        if self.link:
            tmp = f"{self.link}.tmp{os.getpid()}"
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            os.symlink(self.path, tmp)
            os.replace(tmp, self.link)
        return self.path

    def start(self) -> "MaestroPty":
        if self.master_fd is None:
            self.open()
        self._thread = threading.Thread(target=self.serve, name="maestro-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.write_state()
        for fd in (self.master_fd, self.slave_fd):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master_fd = self.slave_fd = None

    def line_matches(self) -> bool:
        """Whether the sender's line rate (the pty's termios speed) is the device's fixed UART rate."""
        if self.uart_baud is None or self.master_fd is None:
            return True
        try:
            speed = termios.tcgetattr(self.master_fd)[4]
        except termios.error:
            return True
        return speed == getattr(termios, f"B{self.uart_baud}", None)

    def _feed(self, data: bytes, t: float, byte_s: float = 0.0) -> bytes:
        if not self.line_matches():
            self.noise_bytes += len(data)
            self.device.inject_error(ERR_SIGNAL, t)      # framing errors: the byte is not parsed
            return b""
        out = self.device.feed(data, t, byte_s)
        return b"" if self.mute else out

    def snapshot(self) -> dict:
        snap = self.device.snapshot()
        snap.update({"pty": self.path, "baud": self.baud, "uart_baud": self.uart_baud, "mute": self.mute,
                     "noise_bytes": self.noise_bytes, "max_backlog_s": round(self.max_backlog_s, 6),
                     "wire_busy_s": round(self.wire_busy_s, 6), "uptime_s": round(time.monotonic() - self.started_t, 3)})
        return snap

    def write_state(self) -> None:
        if not self.state_file:
            return
        tmp = f"{self.state_file}.tmp"
        with open(tmp, "w") as fh:
            json.dump(self.snapshot(), fh)
        os.replace(tmp, self.state_file)

    def serve(self) -> None:
        fd = self.master_fd
        assert fd is not None
        self.started_t = time.monotonic()
        byte_s = 10.0 / self.baud if self.baud else 0.0
        chunk_s = max(byte_s, 0.001)                       # do not wake more than once a ms
        t_wire = time.monotonic()                          # when the wire finished its last byte
        backlog = False
        next_state = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if self.state_file and now >= next_state:
                self.write_state()
                next_state = now + self.state_period_s
            if not backlog:
                timeout = min(0.02, self.device.period_s)
                try:
                    ready, _, _ = select.select([fd], [], [], timeout)
                except (OSError, ValueError):
                    return
                now = time.monotonic()
                if not ready:
                    self.device.advance(now)
                    continue
                if self.baud:
                    t_wire = max(t_wire, now)              # the wire was idle: the bytes start now
            if not self.baud:
                data = self._read(fd, 4096)
                if data is None:
                    return
                if data:
                    self._reply(fd, self._feed(data, now))
                backlog = False
                continue
            n = int((now - t_wire) / byte_s)
            if n <= 0:
                time.sleep(max(0.0, t_wire + chunk_s - now))
                backlog = True
                continue
            data = self._read(fd, min(n, 4096))
            if data is None:
                return
            self.max_backlog_s = max(self.max_backlog_s, now - t_wire - len(data) * byte_s)
            self._reply(fd, self._feed(data, t_wire, byte_s))
            t_wire += len(data) * byte_s
            self.wire_busy_s += len(data) * byte_s
            try:
                backlog = bool(select.select([fd], [], [], 0)[0])
            except (OSError, ValueError):
                return

    @staticmethod
    def _read(fd: int, n: int) -> bytes | None:
        try:
            return os.read(fd, n)
        except BlockingIOError:
            return b""
        except OSError:
            return None

    @staticmethod
    def _reply(fd: int, data: bytes) -> None:
        if data:
            try:
                os.write(fd, data)
            except OSError:
                pass


# ------------------------------------------------------------------ command line

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hexapod maestro-emulator", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--baud", type=int, default=None,
                   help="emulate the wire at this baud rate (10 bits a byte); default: take bytes as fast as they come")
    p.add_argument("--device", type=int, default=12, help="device number for the Pololu protocol (default 12)")
    p.add_argument("--crc", action="store_true", help="CRC mode: every packet must end with its CRC-7 byte")
    p.add_argument("--channels", type=int, default=24, help="number of channels (default 24: Mini Maestro 24)")
    p.add_argument("--period-ms", type=float, default=20.0, help="servo period: positions update this often (default 20)")
    p.add_argument("--serial-timeout-ms", type=float, default=0.0,
                   help="raise the serial timeout error after this long without a valid command (default 0: off)")
    p.add_argument("--home-us", type=float, default=0.0, help="home pulse of every channel, us (default 0: off)")
    p.add_argument("--min-us", type=float, default=64.0, help="channel minimum: targets below are clamped (default 64)")
    p.add_argument("--max-us", type=float, default=4080.0, help="channel maximum: targets above are clamped (default 4080)")
    p.add_argument("--link", metavar="PATH", default=None,
                   help="make PATH a symlink to the pty (replaced by a restarted emulator)")
    p.add_argument("--log", metavar="FILE", default=None,
                   help="write one JSON line per target command applied (t, cmd, first, targets_q, applied_q)")
    p.add_argument("--state-file", metavar="FILE", default=None,
                   help="JSON snapshot of targets, positions, errors and counters, rewritten periodically and at exit")
    p.add_argument("--state-period-ms", type=float, default=200.0, help="how often to rewrite --state-file (default 200)")
    f = p.add_argument_group("faults")
    f.add_argument("--errors", type=lambda v: int(v, 0), default=0, metavar="BITS",
                   help="start with these error bits set, e.g. 0x10 (serial protocol), 0x40 (script stack)")
    f.add_argument("--uart-baud", type=int, default=None, metavar="N",
                   help="the device's fixed UART rate: a line set to another rate is noise (serial signal error)")
    f.add_argument("--mute", action="store_true", help="never answer (broken TX wire, a port not listened on)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.baud is not None and args.baud <= 0:
        print("error: --baud must be > 0", file=sys.stderr)
        return 2
    if not 1 <= args.channels <= 24:
        print("error: --channels must be 1..24", file=sys.stderr)
        return 2
    if not 0 <= args.device <= 127:
        print("error: --device must be 0..127", file=sys.stderr)
        return 2
    if args.period_ms <= 0:
        print("error: --period-ms must be > 0", file=sys.stderr)
        return 2
    if not 0 <= args.errors <= 0xFFFF:
        print("error: --errors must be 0..0xFFFF", file=sys.stderr)
        return 2
    if args.uart_baud is not None and getattr(termios, f"B{args.uart_baud}", None) is None:
        print(f"error: --uart-baud {args.uart_baud} is not a rate this system's serial lines support", file=sys.stderr)
        return 2
    log_fh = open(args.log, "w", buffering=1 << 16) if args.log else None

    def on_apply(t, cmd, first, targets, applied):
        if log_fh is not None:
            log_fh.write(json.dumps({"t": round(t, 6), "cmd": cmd, "first": first,
                                     "targets_q": targets, "applied_q": applied}) + "\n")

    device = MaestroDevice(channels=args.channels, device_number=args.device, crc=args.crc,
                           period_s=args.period_ms / 1000.0, serial_timeout_s=args.serial_timeout_ms / 1000.0,
                           home_us=args.home_us, min_us=args.min_us, max_us=args.max_us, on_apply=on_apply)
    device.errors = args.errors
    server = MaestroPty(device, baud=args.baud, link=args.link, state_file=args.state_file,
                        state_period_s=args.state_period_ms / 1000.0, uart_baud=args.uart_baud, mute=args.mute)
    path = server.open()
    print(f"maestro-emulator: pty {path}", flush=True)
    if args.link:
        print(f"maestro-emulator: link {args.link} -> {path}", flush=True)
    stop = stop_on_signals()
    server.start()
    try:
        wait_until(stop)
    finally:
        server.stop()
        if log_fh is not None:
            log_fh.close()
        print(json.dumps(server.snapshot()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
