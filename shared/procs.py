"""Child processes that never outlive their parent's intent: one process group each.

`Children` starts each service as its own process in its own session (process group), with its
output going to a log file, to the parent's stderr line by line with a `[name]` prefix, or
inherited, and stops them all: SIGTERM to every group, a grace period, then SIGKILL to whatever
is left, so a service's own children (if it has any) go too and nothing is orphaned. On Linux
every child also gets SIGTERM if its parent dies without cleaning up (PR_SET_PDEATHSIG), so even
a SIGKILLed launcher leaves no service behind. `poll()` names the first child that exited on
its own and how. `signal_group(pid, sig)` is the one place a process group is signalled (the
bench and the tests' fixtures use it too). Used by `hexapod up`, `hexapod sim --json` and the
bench; no Zenoh here.
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

ROOT = Path(__file__).resolve().parents[1]


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def port_open(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


def describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with code {code}"


_PR_SET_PDEATHSIG = 1
# resolved once here: the preexec hook runs between fork and exec, where loading a library
# could deadlock on a lock another thread held at the fork
try:
    _PRCTL = ctypes.CDLL(None).prctl if sys.platform.startswith("linux") else None
except (OSError, AttributeError):
    _PRCTL = None
_SIGTERM = int(signal.SIGTERM)


@contextlib.contextmanager
def signals_deferred(signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """Hold these signals' handlers back for the block's length: a signal that arrives inside is
    remembered, and once the block is done its handler runs (or, for the default action, the
    signal is sent again). Only the main thread sets handlers; elsewhere this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    # a handler not set from Python (getsignal gives None) cannot be put back: left alone
    old = {sig: signal.signal(sig, lambda signum, _frame: got.append(signum))
           for sig in signals if signal.getsignal(sig) is not None}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        for signum in dict.fromkeys(got):     # each signal once, in the order they came
            handler = old[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)


def stop_on_signals(on_signal: Callable[[int], None] | None = None) -> threading.Event:
    """An Event that SIGINT and SIGTERM set (call from the main thread): a command's whole
    shutdown path. `on_signal(signum)` runs first, in the main thread (a log line, say). Wait
    on the event with `wait_until`, not with an untimed `Event.wait()`."""
    stop = threading.Event()

    def handler(signum, _frame) -> None:
        if on_signal is not None:
            on_signal(signum)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
    return stop


def wait_until(stop: threading.Event, poll_s: float = 0.5) -> None:
    """Block until `stop` is set (by a signal handler), waking every `poll_s` seconds.

    A process-directed signal may be handed by the kernel to any thread that does not block
    it: to a Zenoh or reader thread, the C-level handler only marks it pending, and Python
    runs the handler in the main thread when that thread next runs. An untimed wait there
    would never return (a router orphaned in a sweep waited so until killed by hand); the
    slices bound the delay to `poll_s`."""
    while not stop.wait(poll_s):
        pass


def die_with_parent() -> Callable[[], None]:
    """A preexec_fn (make it just before the Popen it is for): SIGTERM this child when its
    parent dies (Linux; strictly, when the thread that started it ends, so start it from a
    thread that waits for it); a no-op elsewhere. A parent that died between the fork and the
    hook would never send the signal: the child then ends there, before its program starts
    (its parent's pid is taken when the hook is made, so a reaper that adopted it is no parent)."""
    parent = os.getpid()

    def hook() -> None:
        if _PRCTL is not None:
            _PRCTL(_PR_SET_PDEATHSIG, _SIGTERM, 0, 0, 0)
            if os.getppid() != parent:
                os._exit(1)
    return hook


@dataclass
class Child:
    name: str
    argv: list[str]
    proc: subprocess.Popen
    log_path: Path | None = None
    started: float = field(default_factory=time.monotonic)
    lines: collections.deque = field(default_factory=lambda: collections.deque(maxlen=40))
    reader: threading.Thread | None = None

    def tail(self, n_chars: int = 2000) -> str:
        """The end of the child's output (its log file, or the lines seen when prefixed)."""
        if self.log_path is not None and self.log_path.exists():
            data = self.log_path.read_bytes()[-n_chars:]
            return data.decode("utf-8", "replace")
        return "".join(self.lines)[-n_chars:]


class Children:
    """A set of child processes started and stopped together."""

    def __init__(self, log_dir: Path | None = None):
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.children: list[Child] = []
        self._files: list[typing.IO[bytes]] = []

    def start(self, name: str, argv: list[str], *, env: dict | None = None, cwd: Path | None = None,
              stdout=None, prefix_to=None) -> Child:
        """Start `argv` as child `name` in a new session.

        Output: to `<log_dir>/<name>.log` when the set has a log folder; else, with `prefix_to`
        (a text stream, e.g. sys.stderr), line by line as `[name] line`; else inherited."""
        full_env = dict(os.environ, PYTHONUNBUFFERED="1")
        full_env.setdefault("PYTHONPATH", str(ROOT))
        if env:
            full_env.update(env)
        log_path = None
        piped = False
        out: Any
        err: Any
        if stdout is None and self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log_path = self.log_dir / f"{name}.log"
            fh = open(log_path, "wb")
            self._files.append(fh)
            out, err = fh, subprocess.STDOUT
        elif stdout is None and prefix_to is not None:
            out, err, piped = subprocess.PIPE, subprocess.STDOUT, True
        else:
            out, err = stdout, None
        proc = subprocess.Popen(argv, cwd=cwd or ROOT, env=full_env, stdout=out, stderr=err,
                                stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=die_with_parent())
        child = Child(name, list(argv), proc, log_path)
        if piped:
            child.reader = threading.Thread(target=_relay, args=(child, prefix_to), daemon=True,
                                            name=f"relay-{name}")
            child.reader.start()
        self.children.append(child)
        return child

    def python(self, name: str, module: str, args: list[str], **kw) -> Child:
        return self.start(name, [sys.executable, "-m", module, *args], **kw)

    def poll(self) -> tuple[Child, int] | None:
        """The first child that has exited, with its exit code; None while all run."""
        for c in self.children:
            code = c.proc.poll()
            if code is not None:
                return c, code
        return None

    def alive(self) -> list[Child]:
        return [c for c in self.children if c.proc.poll() is None]

    def stop(self, grace_s: float = 10.0) -> dict[str, int | None]:
        """SIGTERM every child's process group, wait up to grace_s, SIGKILL the rest.

        Returns name -> exit code (None if it could not be reaped). A SIGINT or SIGTERM that
        arrives meanwhile (a sweep's limit reached as a run ends) waits until the stop is done,
        then goes to its handler: a handler that raises would otherwise end the stop half way,
        leaving the children it had not waited for to outlive their parent."""
        with signals_deferred():
            return self._stop(grace_s)

    def _stop(self, grace_s: float) -> dict[str, int | None]:
        for c in reversed(self.children):
            if c.proc.poll() is None:
                signal_group(c.proc.pid, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for c in self.children:
            try:
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for c in self.children:
            # the group may hold grandchildren even when the leader is gone
            signal_group(c.proc.pid, signal.SIGKILL)
            try:
                c.proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                pass
        for fh in self._files:
            fh.close()
        self._files.clear()
        for c in self.children:
            if c.reader is not None:
                c.reader.join(timeout=2.0)
        return {c.name: c.proc.poll() for c in self.children}


def _relay(child: Child, stream) -> None:
    """Copy a child's output to `stream`, each line prefixed with its name; keep the last lines."""
    pipe = child.proc.stdout
    assert pipe is not None                  # started with stdout=PIPE
    for raw in iter(pipe.readline, b""):
        line = raw.decode("utf-8", "replace")
        child.lines.append(line)
        try:
            stream.write(f"[{child.name}] {line}")
            stream.flush()
        except (ValueError, OSError):        # the stream closed under us at shutdown
            pass
    pipe.close()


def signal_group(pgid: int, sig: int = signal.SIGKILL) -> None:
    """Send `sig` to process group `pgid` (a child started in its own session: its pid); a group
    that is already gone is no error."""
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def wait_port(port: int, child: Child, timeout_s: float = 15.0) -> None:
    """Wait until something listens on `port`; raise RuntimeError if `child` dies first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if port_open(port):
            return
        code = child.proc.poll()
        if code is not None:
            raise RuntimeError(f"{child.name} {describe_exit(code)} before listening on port {port}:\n{child.tail()}")
        time.sleep(0.05)
    raise RuntimeError(f"{child.name} is not listening on port {port} after {timeout_s:g} s")


# A process tree's own mark: set in the environment of a tree's root, inherited by every process
# below it, whatever session it starts and whoever adopts it when its parent dies. `hexapod sweep`
# marks each run so that nothing of a run outlives it (its services are their own sessions, and
# a sim that died unawares leaves them to their parent-death signal).
RUN_TAG_ENV = "HEXAPOD_RUN_TAG"


def tagged(tag: str, env_name: str = RUN_TAG_ENV) -> list[int]:
    """The pids of the live processes whose environment holds `env_name=tag`, this one excepted
    (Linux, from /proc; an empty list where there is no /proc). Zombies have no environment
    left and are not counted; processes of other users are not readable and are not counted."""
    needle = f"{env_name}={tag}".encode()
    me = os.getpid()
    found = []
    try:
        entries = os.listdir("/proc")
    except OSError:
        return []
    for name in entries:
        if not name.isdigit() or int(name) == me:
            continue
        try:
            with open(f"/proc/{name}/environ", "rb") as f:
                environ = f.read()
        except OSError:                      # gone meanwhile, or another user's
            continue
        if needle in environ.split(b"\0"):
            found.append(int(name))
    return found


def stop_tagged(tag: str, grace_s: float = 10.0, env_name: str = RUN_TAG_ENV) -> list[int]:
    """Stop every process tagged `tag` (see `tagged`): SIGTERM, up to `grace_s` for them to go,
    then SIGKILL and up to 2 s more. Returns the pids that were found alive at first (empty
    when the tree had already stopped itself, as it should)."""
    first = left = tagged(tag, env_name)
    for sig, wait_s in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 2.0)):
        for pid in left:
            _signal_pid(pid, sig)
        deadline = time.monotonic() + wait_s
        while left and time.monotonic() < deadline:
            time.sleep(0.05)
            left = tagged(tag, env_name)
    return first


def _signal_pid(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except (ProcessLookupError, PermissionError):
        pass
