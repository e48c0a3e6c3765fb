"""The sim camera's renderer, in a process of its own.

Rendering a 640 x 480 frame with RenderEngineVtk takes tens of milliseconds on the CPU, and
pydrake holds Python's lock for the whole of it: a render on a thread of the sim's process
stops the physics loop (its Python between plant steps) until the frame is done. A process of
its own renders while the physics steps on, on the other core.

`CameraProcess(scene)` starts the process (`python -m services.sim.camera_process --fd N`, a
fresh interpreter: nothing of the parent's threads or Drake state is copied, and the caller's
main module is not imported again), talking over a socket pair (multiprocessing's Connection:
the scene and each q pickled, each frame's bytes read into one buffer). It builds its world
while the caller goes on (`wait_ready()` waits for it): the same `drake_model.world.build_world`
of the same scenario, robot and camera file as the physics world (`RenderScene`), with the
camera: `drake_model.vtk_camera.VtkCamera` (RenderEngineVtk's pipeline drawn by VTK, its FXAA
pass on the CPU; the default) or, with `renderer = "drake"`, `drake_model.camera.add_camera` (an RgbdSensor and
RenderEngineVtk). It keeps no dynamics of its
own: `submit(q)` sends the physics plant's positions (the whole plant's q, the same layout in
both worlds), the process sets them, renders and applies the scenario's camera exposure and
noise (`camera_effects`, its generator seeded with the scenario's variation seed, one draw per
frame in order); `result()` waits for that frame. One frame at a time.

A process that dies, or fails to build its world, makes the next call raise `CameraProcessError`
with its exit code or the traceback it sent. The process never outlives the sim: `close()` stops
it, and when the sim's process ends in any way its end of the socket closes and the camera
process returns (at its next read, or when it finds it cannot send a frame). It runs in a
session of its own and ignores SIGINT: a Ctrl-C in the terminal, or `hexapod up` stopping the
sim's process group, reaches the sim alone, which then still has its camera while it stops.
"""

from __future__ import annotations

import argparse
import signal
import socket
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from shared.camera import CameraFile
from shared.robot import Robot
from shared.scenario import Scenario

START_TIMEOUT_S = 120.0          # building the render world (importing pydrake, the first frame)
FRAME_TIMEOUT_S = 60.0           # one frame
POLL_S = 0.5                     # how often a wait checks that the process is still alive


ROOT = Path(__file__).resolve().parents[2]


class CameraProcessError(RuntimeError):
    """The camera process died, or failed to build its world or render a frame."""


@dataclass(frozen=True)
class RenderScene:
    """What the render world is built from: the physics world's own arguments (the renderer
    needs the same geometry; masses and friction do not change a frame but are kept the same)."""

    scenario: Scenario
    robot: Robot
    camera_file: CameraFile
    time_step_s: float
    contact_approximation: str
    mu_foot_floor: float | None = None
    renderer: str = "vtk"              # SimConfig.camera_renderer: "vtk" (drake_model.vtk_camera) or "drake"


def camera_effects(img: np.ndarray, exposure: float, noise_sigma: float, rng: np.random.Generator) -> np.ndarray:
    """A frame (uint8) with its brightness times `exposure` and Gaussian noise of `noise_sigma`
    grey levels, clipped to 0..255."""
    out = img.astype(np.float32) * np.float32(exposure)
    if noise_sigma > 0.0:
        out += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(noise_sigma)
    return np.rint(np.clip(out, 0.0, 255.0, out=out), out=out).astype(np.uint8)


class _Renderer:
    """The render world (in the camera process)."""

    def __init__(self, scene: RenderScene):
        from pydrake.systems.framework import DiagramBuilder

        from drake_model.camera import add_camera
        from drake_model.world import build_world

        builder = DiagramBuilder()
        world = build_world(builder, scene.scenario, scene.robot, time_step=scene.time_step_s,
                            contact_approximation=scene.contact_approximation, camera=scene.camera_file,
                            mu_foot_floor=scene.mu_foot_floor)
        self.sensor = add_camera(builder, world, scene.camera_file) if scene.renderer == "drake" else None
        self.diagram = builder.Build()
        self.plant = world.plant
        self.ctx = self.diagram.CreateDefaultContext()
        self.pctx = self.plant.GetMyMutableContextFromRoot(self.ctx)
        self.vtk_camera = None
        if self.sensor is None:
            from drake_model.vtk_camera import VtkCamera
            self.vtk_camera = VtkCamera(world, self.ctx, scene.camera_file)
        var = scene.scenario.variation
        self.exposure, self.noise_sigma = var.camera_exposure, var.camera_noise_sigma
        self.rng = np.random.default_rng(var.seed)

    def render(self, q: np.ndarray, *, effects: bool = True) -> np.ndarray:
        """The frame of positions `q`; with `effects`, the exposure and the next noise draw."""
        from drake_model.camera import color_image

        self.plant.SetPositions(self.pctx, q)
        if self.vtk_camera is not None:
            img = self.vtk_camera.render(bgr=True)
        else:
            img = color_image(self.sensor, self.ctx, bgr=True)
        if effects and (self.exposure != 1.0 or self.noise_sigma > 0.0):
            img = camera_effects(img, self.exposure, self.noise_sigma, self.rng)
        return np.ascontiguousarray(img)


def _tell(conn: Connection, what: tuple) -> bool:
    """Send `what` to the sim; False when the sim is gone (stopped while this process was
    building or rendering: its end of the socket closed), which ends this process quietly."""
    try:
        conn.send(what)
    except OSError:
        return False
    return True


def _serve(conn: Connection) -> None:
    """The camera process: take the RenderScene, build, say "ready" with the frame's shape, then
    render every q received until None (or the connection closes). Each frame goes back as
    ("frame", seconds) then its bytes."""
    try:
        scene = conn.recv()
        renderer = _Renderer(scene)
        # the first render builds VTK's pipeline; it draws no noise, so frame 1 gets the first draw
        shape = renderer.render(renderer.plant.GetPositions(renderer.pctx), effects=False).shape
    except BaseException:  # noqa: BLE001 - anything that stops the build is reported to the parent
        _tell(conn, ("error", traceback.format_exc()))
        return
    if not _tell(conn, ("ready", shape)):
        return
    while True:
        try:
            q = conn.recv()
        except EOFError:
            return
        if q is None:
            return
        try:
            t0 = time.perf_counter()
            img = renderer.render(q)
        except BaseException:  # noqa: BLE001 - reported to the parent, which raises it
            _tell(conn, ("error", traceback.format_exc()))
            return
        try:
            conn.send(("frame", time.perf_counter() - t0))
            conn.send_bytes(memoryview(img).cast("B"))
        except OSError:               # the sim is gone (its end of the socket closed)
            return


class CameraProcess:
    """See the module docstring."""

    def __init__(self, scene: RenderScene, *, start_timeout_s: float = START_TIMEOUT_S):
        ours, theirs = socket.socketpair()
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", "services.sim.camera_process", "--fd",
                                           str(theirs.fileno())], pass_fds=(theirs.fileno(),), cwd=ROOT,
                                          stdin=subprocess.DEVNULL, start_new_session=True)
        finally:
            theirs.close()
        self._conn = Connection(ours.detach())
        self._conn.send(scene)
        self._pending = False
        self._start_timeout_s = start_timeout_s
        self.render_time_s = 0.0          # spent rendering in the camera process
        self.shape: tuple[int, ...] | None = None
        self._buf = bytearray()
        self.returncode: int | None = None

    def wait_ready(self) -> None:
        """Wait until the process has built its world and rendered a first frame (submit() waits
        for this itself)."""
        if self.shape is None:
            _kind, value = self._receive("building its world", self._start_timeout_s)
            self.shape = tuple(value)
            self._buf = bytearray(int(np.prod(self.shape)))

    def _receive(self, what: str, timeout_s: float):
        t0 = time.monotonic()
        while not self._conn.poll(POLL_S):
            if self._proc.poll() is not None:
                raise CameraProcessError(f"the sim camera process exited (code {self._proc.returncode}) while {what}")
            if time.monotonic() - t0 > timeout_s:
                raise CameraProcessError(f"the sim camera process sent nothing for {timeout_s:.0f} s while {what}")
        try:
            kind, value = self._conn.recv()
        except EOFError:
            raise CameraProcessError(f"the sim camera process closed its connection while {what} "
                                     f"(exit code {self._proc.wait(5.0)})") from None
        if kind == "error":
            raise CameraProcessError(f"the sim camera process failed while {what}:\n{value}")
        return kind, value

    def submit(self, q: np.ndarray) -> None:
        """Render the frame of the plant positions `q` (the process works while this returns)."""
        if self._pending:
            raise RuntimeError("CameraProcess.submit: the previous frame was not taken with result()")
        self.wait_ready()
        try:
            self._conn.send(np.asarray(q, dtype=float))
        except OSError as exc:
            raise CameraProcessError(f"the sim camera process exited (code {self._proc.wait(5.0)}) "
                                     f"before taking a frame ({exc})") from None
        self._pending = True

    def result(self, timeout_s: float = FRAME_TIMEOUT_S) -> np.ndarray:
        """The frame of the last submit(): (H, W, 3) uint8, BGR (waits for it)."""
        if not self._pending:
            raise RuntimeError("CameraProcess.result: no frame submitted")
        self._pending = False
        _kind, seconds = self._receive("rendering a frame", timeout_s)
        self._conn.recv_bytes_into(self._buf)
        self.render_time_s += float(seconds)
        return np.frombuffer(self._buf, dtype=np.uint8).reshape(self.shape).copy()

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop the process; a frame in progress is dropped. `returncode` is its exit code
        afterwards (0: it returned by itself; negative: killed, after `timeout_s`, or at once
        while it was still building its world: it reads nothing until it is built, and has
        nothing to keep)."""
        if self._proc is None:
            return
        if self.shape is None and self._proc.poll() is None:
            self._proc.terminate()
        try:
            if self._proc.poll() is None and not self._pending:
                self._conn.send(None)
        except OSError:
            pass
        # A frame in progress may be blocked sending (its bytes fill the socket's buffer): closing
        # this end makes that send fail, and the process returns.
        self._conn.close()
        try:
            self.returncode = self._proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self.returncode = self._proc.wait(timeout_s)
        self._proc = None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m services.sim.camera_process",
                                description="The sim camera's renderer (started by the sim, not by hand): "
                                            "renders the frames of the positions it is sent on --fd.")
    p.add_argument("--fd", type=int, required=True, help="the socket to the sim (inherited)")
    args = p.parse_args(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # the sim stops it (see the module docstring)
    _serve(Connection(args.fd))
    return 0


if __name__ == "__main__":
    sys.exit(main())
