"""The sim camera's own process (services.sim.camera_process): its frames are the frames a
renderer in this process makes of the same positions, exposure and noise included, and a
process that dies or cannot build its world is named in the error, not waited on forever."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from services.sim.camera_process import CameraProcess, CameraProcessError, RenderScene, _Renderer
from services.sim.config import SimConfig
from services.sim.robot import SimRobot
from shared.camera import default_camera
from shared.robot import default_robot
from shared.scenario import Goal, Obstacle, RobotStart, Scenario, Variation

pytest.importorskip("pydrake")


def _scenario(**variation) -> Scenario:
    return Scenario(name="camera process", duration_s=1.0, robot=RobotStart(), goal=Goal(position=(3.0, 0.0)),
                    obstacles=(Obstacle(center=(0.9, 0.1), size=(0.25, 0.25, 0.25)),),
                    variation=Variation(**variation))


def _camera_process(contact_approximation: str = "lagged") -> CameraProcess:
    return CameraProcess(RenderScene(scenario=_scenario(), robot=default_robot(), camera_file=default_camera(),
                                     time_step_s=0.004, contact_approximation=contact_approximation))


@pytest.mark.parametrize("renderer", ["vtk", "drake"])
def test_frames_are_those_of_a_renderer_in_this_process_noise_included(renderer):
    scn = _scenario(camera_exposure=0.8, camera_noise_sigma=4.0, seed=7)
    sim = SimRobot(scn, SimConfig(camera_renderer=renderer))
    try:
        here = _Renderer(RenderScene(scenario=scn, robot=sim.robot, camera_file=sim.camera_file,
                                     time_step_s=sim.cfg.time_step_s,
                                     contact_approximation=sim.cfg.contact_approximation, renderer=renderer))
        assert (here.vtk_camera is not None) == (renderer == "vtk")
        frames, expected = [], []
        for _frame in range(2):
            sim.set_targets(sim.q_target, np.zeros(18))
            for _ in range(10):
                sim.advance()                     # the robot settles and the frame changes
            q = sim.plant.GetPositions(sim.pctx).copy()
            sim.capture()
            sim.advance()                         # the physics goes on while the frame renders
            frames.append(sim.frame())
            expected.append(here.render(q))
        assert frames[0].shape == (480, 640, 3) and frames[0].dtype == np.uint8
        for got, want in zip(frames, expected):
            np.testing.assert_array_equal(got, want)
        assert not np.array_equal(frames[0], frames[1])          # noise differs frame to frame
        assert sim.render_time_s > 0.0
    finally:
        sim.close()


def test_a_camera_process_that_died_is_named_in_the_error():
    sim = SimRobot(_scenario(), SimConfig())
    try:
        sim._camera._proc.kill()
        sim._camera._proc.wait(10.0)
        with pytest.raises(CameraProcessError, match="exited"):
            sim.capture()                 # the frame's positions cannot be sent ...
            sim.frame()                   # ... or, had they been buffered, its frame never comes
    finally:
        sim.close()


def test_a_world_the_camera_process_cannot_build_sends_its_traceback():
    cam = _camera_process(contact_approximation="no such approximation")
    try:
        with pytest.raises(CameraProcessError, match="contact_approximation must be"):
            cam.wait_ready()
    finally:
        cam.close()


def test_the_camera_process_ends_when_the_sim_end_of_its_socket_closes():
    cam = _camera_process()
    try:
        cam.wait_ready()
        # its own session: a signal to the sim's process group (Ctrl-C, `hexapod up` stopping
        # it) does not take the camera away from a sim that is still stopping
        assert os.getsid(cam._proc.pid) != os.getsid(0)
        os.kill(cam._proc.pid, signal.SIGINT)       # a Ctrl-C that reached it anyway: ignored
        assert cam._proc.poll() is None
        cam._conn.close()             # what the sim's process ending does to it
        assert cam._proc.wait(30.0) == 0
    finally:
        if cam._proc.poll() is None:
            cam._proc.kill()


def test_closing_with_a_frame_in_progress_lets_the_process_return_by_itself():
    """A run can end between a capture and its delivery: the frame's bytes then fill the socket
    and the process is blocked sending them. close() must not leave it to the kill."""
    sim = SimRobot(_scenario(), SimConfig())
    cam = sim._camera
    sim.capture()
    sim.close()
    assert cam.returncode == 0


def test_closing_while_it_builds_its_world_stops_it_at_once():
    """Interrupted while building (a sweep's run past its limit): the process reads nothing
    until its world is built, so close() terminates it rather than wait out its timeout."""
    cam = _camera_process()
    cam.close(timeout_s=60.0)
    # terminated (-SIGTERM); left to build, it would have returned 0 by itself when it found
    # the socket closed, after its whole build
    assert cam.returncode == -signal.SIGTERM
