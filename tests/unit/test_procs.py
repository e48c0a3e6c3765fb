"""shared.procs.die_with_parent: a child started with it ends when its parent does, including a
parent that died before the child could ask for the signal; wait_until: a process whose
SIGTERM lands on a thread other than its main one still stops; stop_on_signals; and
stop_tagged: the processes of a marked tree found and stopped after their root is gone."""

from __future__ import annotations

import ctypes
import os
import platform
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from shared.procs import free_port, stop_tagged, tagged
from tests.conftest import ROOT

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="PR_SET_PDEATHSIG and tgkill are Linux's; elsewhere the hook does nothing")
SYS_TGKILL = {"x86_64": 234, "aarch64": 131}.get(platform.machine(), 234)   # the syscall's number


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@linux_only
def test_a_child_gets_sigterm_when_its_parent_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", textwrap.dedent("""
        import subprocess, sys, time
        from shared.procs import die_with_parent
        child = subprocess.Popen(["sleep", "60"], preexec_fn=die_with_parent())
        print(child.pid, flush=True)
        time.sleep(60)
        """)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        assert _alive(child)
        parent.kill()
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(child), "the child outlived its killed parent"
    finally:
        parent.kill()
        parent.stdout.close()


@linux_only
def test_a_child_whose_parent_is_not_the_one_that_made_the_hook_ends_before_its_program():
    """The hook is made in one process and runs in the child of another: as if the parent had
    died between the fork and the hook (the child's parent is then a reaper). The child ends
    there, exit code 1, instead of starting its program with no parent-death signal; a hook made
    by the child's real parent lets the program run."""
    r = subprocess.run([sys.executable, "-c", textwrap.dedent("""
        import os, subprocess
        from shared.procs import die_with_parent
        made_here = die_with_parent()
        codes = []
        for own in (False, True):
            pid = os.fork()
            if pid == 0:
                hook = die_with_parent() if own else made_here
                os._exit(subprocess.Popen(["sleep", "0" if own else "30"], preexec_fn=hook).wait())
            codes.append(os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]))
        print(*codes)
        """)], cwd=ROOT, capture_output=True, text=True, timeout=20)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["1", "0"]


def _threads(pid: int) -> list[int]:
    return sorted(int(t) for t in os.listdir(f"/proc/{pid}/task"))


@linux_only
@pytest.mark.parametrize("what", ["router", "emulator"])
def test_a_sigterm_the_kernel_gives_to_another_thread_still_stops_the_process(what):
    """A process-directed signal may land on any thread that does not block it (here sent to a
    Zenoh or pty thread on purpose, with tgkill): the main thread still runs the handler and the
    process stops cleanly (shared.procs.wait_until), where an untimed wait stayed asleep."""
    if what == "router":
        argv = ["-m", "services.router", "--listen", f"tcp/127.0.0.1:{free_port()}"]
        ready = "listening on"
    else:
        argv = ["-m", "services.servo_bridge.emulator"]
        ready = "maestro-emulator: pty"
    proc = subprocess.Popen([sys.executable, *argv], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        line = proc.stdout.readline()
        assert ready in line, line
        deadline = time.monotonic() + 20.0
        while len(_threads(proc.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        other = next(t for t in _threads(proc.pid) if t != proc.pid)
        libc = ctypes.CDLL(None, use_errno=True)
        assert libc.syscall(SYS_TGKILL, proc.pid, other, signal.SIGTERM) == 0, ctypes.get_errno()
        assert proc.wait(timeout=30) == 0
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_stop_on_signals_runs_the_callback_then_sets_the_event(sig):
    """stop_on_signals: either signal runs the callback with its number, in the main thread,
    before the event is set, and the wait then ends."""
    code = textwrap.dedent("""
        import threading
        from shared.procs import stop_on_signals, wait_until
        seen = []
        stop = stop_on_signals(lambda signum: seen.append((signum, threading.current_thread().name, stop.is_set())))
        print("ready", flush=True)
        wait_until(stop, poll_s=0.1)
        print("stopped", seen, flush=True)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0
        assert out.strip() == f"stopped [({int(sig)}, 'MainThread', False)]"
    finally:
        proc.kill()
        proc.wait()


@linux_only
def test_stop_tagged_finds_a_tree_s_processes_wherever_they_went_and_stops_them():
    """A marked root starts two grandchildren in sessions of their own and exits: they are
    adopted by whoever reaps orphans, out of the root's group and tree. The tag finds them;
    the one that ignores SIGTERM is killed after the grace; an unmarked process is untouched."""
    tag = f"test{os.getpid()}-{time.monotonic_ns()}"
    root = subprocess.run([sys.executable, "-c", textwrap.dedent("""
        import signal, subprocess, sys
        quiet = dict(stdin=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        polite = subprocess.Popen(["sleep", "60"], stdout=subprocess.DEVNULL, **quiet)
        stubborn = subprocess.Popen([sys.executable, "-c",
            "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print(flush=True); time.sleep(60)"],
            stdout=subprocess.PIPE, text=True, **quiet)
        stubborn.stdout.readline()              # its SIGTERM is ignored from here on
        print(polite.pid, stubborn.pid, flush=True)
        """)], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT), HEXAPOD_RUN_TAG=tag),
        capture_output=True, text=True, timeout=60)
    polite, stubborn = map(int, root.stdout.split())
    other = subprocess.Popen(["sleep", "60"])       # not marked
    try:
        assert _alive(polite) and _alive(stubborn)
        assert sorted(tagged(tag)) == sorted([polite, stubborn])
        assert sorted(stop_tagged(tag, grace_s=1.0)) == sorted([polite, stubborn])
        assert not _alive(polite) and not _alive(stubborn) and tagged(tag) == []
        assert other.poll() is None
        assert stop_tagged(tag) == []                   # nothing left: nothing to say
    finally:
        other.kill()
        other.wait()
        for pid in (polite, stubborn):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_a_signal_during_children_stop_waits_until_every_child_is_stopped(tmp_path):
    """A SIGTERM whose handler raises (the sim's), arriving while Children.stop waits for a
    child that takes a while to exit: the stop still waits for it, then the handler runs."""
    script = textwrap.dedent("""
        import os, signal, sys, threading, time
        from shared.procs import Children
        def on_signal(signum, _frame):
            raise KeyboardInterrupt
        signal.signal(signal.SIGTERM, on_signal)
        ch = Children()
        slow = ch.start("slow", [sys.executable, "-c",
            "import signal, time\\n"
            "signal.signal(signal.SIGTERM, lambda *a: (time.sleep(1.5), exit(0)))\\n"
            "print('ready', flush=True)\\n"
            "time.sleep(60)"], prefix_to=sys.stderr)
        deadline = time.monotonic() + 60.0
        while "ready\\n" not in slow.lines and time.monotonic() < deadline:
            time.sleep(0.05)                          # its handler is set once it says so
        threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGTERM)).start()
        try:
            ch.stop()
        except KeyboardInterrupt:
            print("raised", slow.proc.poll(), flush=True)
        else:
            print("not raised", slow.proc.poll(), flush=True)
        """)
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                       capture_output=True, text=True, timeout=60)
    # raised after the stop: the child had exited (code 0, its own handler's) by then
    assert r.stdout.split() == ["raised", "0"], (r.stdout, r.stderr[-2000:])
