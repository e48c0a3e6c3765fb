"""The robot's camera in Drake: an RgbdSensor rendered by RenderEngineVtk, headless on the CPU.

`add_camera(builder, world, camera)` adds a VTK renderer to the world's SceneGraph (once)
and an RgbdSensor fixed to the body at the camera mount, wired to the scene graph's query port.
`camera` is the camera file (`shared.camera.CameraFile`, deploy/camera.toml by default): the
sensor's intrinsics are `shared.camera.CameraModel`'s, the very pinhole model vision inverts,
and its pose on the body is `shared.camera.camera_pose_in_body` (X_BC). A point (X, Y, Z) in the
camera frame (x right, y down, z forward) lands at u = cx + f X / Z, v = cy + f Y / Z.

`color_image(sensor, diagram_context)` renders and returns the frame as an (H, W, 3) uint8
array (RGB; `bgr=True` for OpenCV order). `python -m drake_model.camera --bench` times a
640 x 480 frame, and drake_model.vtk_camera's frame of the same scene beside it (the closed
loop's camera: the same pipeline drawn by VTK, its FXAA pass on the CPU).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from shared.camera import CameraFile, CameraModel, camera_pose_in_body, default_camera

RENDERER_NAME = "hexapod_vtk"
NEAR_M, FAR_M = 0.01, 30.0
# Lights: the sun straight down (the floor renders close to its scenario colour) and a weaker
# headlight along the optical axis (box sides keep their colour instead of going black).
SUN_INTENSITY = 0.8
HEADLIGHT_INTENSITY = 0.35
# `light = "lamp"`: a point lamp above the course, off to the left of the line
LAMP_HEIGHT_M, LAMP_SIDE_M, LAMP_INTENSITY = 1.8, 0.8, 0.75
LAMP_ATTENUATION = (0.6, 0.0, 0.1)             # constant, linear, quadratic (distance in m)
FILL_INTENSITY = 0.3                           # ... with a dim light straight down (the room's)
# `light = "low_sun"`: the sun low behind the start, casting shadows
SUN_ELEVATION_DEG, SUN_AZIMUTH_OFF_DEG, LOW_SUN_INTENSITY = 40.0, 20.0, 0.85
SHADOW_MAP_PX = 1024


def renderer_params(scenario):
    """RenderEngineVtkParams for a scenario's `[floor] light` (shared.scenario):
      overhead  the sun straight down and the headlight;
      lamp      a point lamp LAMP_HEIGHT_M above the course's middle, LAMP_SIDE_M to the left of
                the start -> goal line, its light falling off with distance, a dim light straight
                down and the headlight;
      low_sun   the sun SUN_ELEVATION_DEG high behind the start (SUN_AZIMUTH_OFF_DEG off the
                line), casting shadows (VTK shadow maps), and the headlight."""
    from pydrake.geometry import LightParameter, RenderEngineVtkParams

    light = scenario.floor.light if scenario is not None else "overhead"
    head = LightParameter(type="directional", frame="camera", direction=[0.0, 0.0, 1.0], intensity=HEADLIGHT_INTENSITY)
    if light == "overhead":
        sun = LightParameter(type="directional", frame="world", direction=[0.0, 0.0, -1.0], intensity=SUN_INTENSITY)
        return RenderEngineVtkParams(lights=[sun, head])
    (sx, sy), (gx, gy) = scenario.start_xy, scenario.goal.position
    heading = math.atan2(gy - sy, gx - sx) if (gx, gy) != (sx, sy) else scenario.start_yaw
    if light == "lamp":
        mx, my = 0.5 * (sx + gx), 0.5 * (sy + gy)
        pos = [mx - LAMP_SIDE_M * math.sin(heading), my + LAMP_SIDE_M * math.cos(heading), LAMP_HEIGHT_M]
        lamp = LightParameter(type="point", frame="world", position=pos, intensity=LAMP_INTENSITY,
                              attenuation_values=list(LAMP_ATTENUATION))
        fill = LightParameter(type="directional", frame="world", direction=[0.0, 0.0, -1.0], intensity=FILL_INTENSITY)
        return RenderEngineVtkParams(lights=[lamp, fill, head])
    az = heading + math.radians(SUN_AZIMUTH_OFF_DEG)            # the sun behind: its light goes along +az
    el = math.radians(SUN_ELEVATION_DEG)
    d = [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el)]
    sun = LightParameter(type="directional", frame="world", direction=d, intensity=LOW_SUN_INTENSITY)
    return RenderEngineVtkParams(lights=[sun, head], cast_shadows=True, shadow_map_size=SHADOW_MAP_PX)


def add_camera(builder, world, camera: CameraFile | None = None, *, renderer_name: str = RENDERER_NAME):
    """Add the robot's camera (RgbdSensor) to `builder`; returns the sensor system.

    The world must come from `drake_model.world.build_world` with the same builder.
    """
    from pydrake.geometry import (ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera, MakeRenderEngineVtk,
                                  RenderCameraCore)
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.systems.sensors import CameraInfo, RgbdSensor

    cfg = default_camera() if camera is None else camera
    scene_graph, plant = world.scene_graph, world.plant
    if not scene_graph.HasRenderer(renderer_name):
        scene_graph.AddRenderer(renderer_name, MakeRenderEngineVtk(renderer_params(world.scenario)))
    m = CameraModel(cfg)
    info = CameraInfo(m.width, m.height, m.f, m.f, m.cx, m.cy)
    core = RenderCameraCore(renderer_name, info, ClippingRange(NEAR_M, FAR_M), RigidTransform())
    color = ColorRenderCamera(core, False)
    depth = DepthRenderCamera(core, DepthRange(NEAR_M + 1e-3, FAR_M - 1e-3))
    R_BC, p_BC = camera_pose_in_body(cfg, world.robot_model)
    body = plant.GetBodyByName("body", world.robot)
    sensor = RgbdSensor(plant.GetBodyFrameIdOrThrow(body.index()), RigidTransform(RotationMatrix(R_BC), p_BC),
                        color, depth)
    sensor.set_name("hexapod_camera")
    builder.AddSystem(sensor)
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor


def color_image(sensor, diagram_context, *, bgr: bool = False) -> np.ndarray:
    """Render the sensor's colour image now: (H, W, 3) uint8, RGB (or BGR)."""
    import cv2

    ctx = sensor.GetMyContextFromRoot(diagram_context)
    rgba = sensor.color_image_output_port().Eval(ctx).data     # (H, W, 4) uint8
    # OpenCV's conversion: a tenth of the time of numpy's strided copy (2-3 ms a 640 x 480 frame)
    return cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGR if bgr else cv2.COLOR_RGBA2RGB)


def bench_render(frames: int = 20, camera: CameraFile | None = None) -> dict:
    """Median render time of one frame (robot standing before a box): RenderEngineVtk's, and
    drake_model.vtk_camera's (the closed loop's; None without the vtk package), side by side."""
    from pydrake.systems.framework import DiagramBuilder

    from drake_model.world import build_world, set_robot_pose
    from shared.scenario import Goal, Obstacle, RobotStart, Scenario

    scn = Scenario(name="render bench", duration_s=1.0, robot=RobotStart(), goal=Goal(position=(3.0, 0.0)),
                   obstacles=(Obstacle(center=(1.0, 0.0), size=(0.25, 0.25, 0.25)),))
    builder = DiagramBuilder()
    world = build_world(builder, scn)
    sensor = add_camera(builder, world, camera)
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pctx = world.plant.GetMyMutableContextFromRoot(ctx)
    set_robot_pose(world.plant, pctx, instance=world.robot)
    try:
        from drake_model.vtk_camera import VtkCamera
        vtk_camera = VtkCamera(world, ctx, camera)
    except (ImportError, RuntimeError):
        vtk_camera = None
    renders = {"render_ms_median": lambda: color_image(sensor, ctx)}
    if vtk_camera is not None:
        renders["vtk_camera_render_ms_median"] = vtk_camera.render
    out: dict = {"vtk_camera_render_ms_median": None}
    for key, render in renders.items():
        render()                   # the first frame builds the VTK pipeline
        times = []
        for k in range(frames):
            set_robot_pose(world.plant, pctx, (0.001 * (k + 1), 0.0, 0.0), instance=world.robot)
            t0 = time.perf_counter()
            render()
            times.append(time.perf_counter() - t0)
        out[key] = 1e3 * float(np.median(times))
    return {**out, "frames": frames}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m drake_model.camera",
                                description="Render the sim camera: time it (--bench) or save a frame (--save FILE.png).")
    p.add_argument("--bench", action="store_true",
                   help="median render time of a 640 x 480 frame, RenderEngineVtk's and VtkCamera's")
    p.add_argument("--save", metavar="FILE.png", help="save one frame of the robot before a box (needs OpenCV)")
    args = p.parse_args(argv)
    if args.bench:
        print(bench_render())
    if args.save:
        import cv2
        from pydrake.systems.framework import DiagramBuilder

        from drake_model.world import build_world, set_robot_pose
        from shared.scenario import Goal, Obstacle, RobotStart, Scenario
        scn = Scenario(name="frame", duration_s=1.0, robot=RobotStart(), goal=Goal(position=(3.0, 0.0)),
                       obstacles=(Obstacle(center=(1.0, 0.0), size=(0.25, 0.25, 0.25)),))
        builder = DiagramBuilder()
        world = build_world(builder, scn)
        sensor = add_camera(builder, world)
        diagram = builder.Build()
        ctx = diagram.CreateDefaultContext()
        set_robot_pose(world.plant, world.plant.GetMyMutableContextFromRoot(ctx), instance=world.robot)
        cv2.imwrite(args.save, color_image(sensor, ctx, bgr=True))
        print(f"wrote {args.save}")
    if not (args.bench or args.save):
        p.print_help()
    return 0


if __name__ == "__main__":
    sys.exit(main())
