"""The sim camera's colour frame drawn by VTK directly: RenderEngineVtk's pipeline, with its
anti-aliasing pass done on the CPU.

Drake's RenderEngineVtk (pydrake 1.51) ends every colour render with VTK's FXAA pass, and has
no setting to change it. On a CPU renderer (Mesa's llvmpipe) that pass costs more than drawing
the frame: it runs its whole shader for every pixel. `VtkCamera` draws the same scene with the
`vtk` package (the library RenderEngineVtk is built on), with the same render passes, lights,
materials and projection, and then applies FXAA with drake_model.fxaa, which only searches the
pixels along edges:

- the scene: every geometry of the world's SceneGraph with the perception role, as
  RenderEngineVtk makes it: boxes, cylinders (50 facets, capped) and spheres (50 x 50) with
  their ("phong", "diffuse") colour; a mesh (OBJ) with its ("phong", "diffuse_map") texture
  (PNG, interpolated, modulated by the diffuse colour); the clear colour of
  `RenderEngineVtkParams.default_clear_color`;
- the lights: `RenderEngineVtkParams.lights` (drake_model.camera.renderer_params), each made as
  RenderEngineVtk makes it (directional or positional with attenuation; a "camera" light in
  VTK's camera frame, a "world" light a scene light), and no others;
- the passes: lights, opaque, translucent, inside a camera pass; with `cast_shadows`, the
  same inside VTK's shadow-map pass (baker resolution `shadow_map_size`, exponential constant
  80), drawn in a square window with the image in its corner as RenderEngineVtk does (VTK's
  shadows are wrong in a window that is not square);
- the camera: the pinhole model's intrinsics as Drake's projection matrix
  (RenderCameraCore::CalcProjectionMatrix), the clipping range of drake_model.camera, posed at
  X_WC = X_WB X_BC of the camera file (x right, y down, z forward);
- anti-aliasing (`fxaa`): "cpu" (drake_model.fxaa on the window's pixels), "vtk" (VTK's own FXAA
  pass: RenderEngineVtk's frame to the bit, and as slow), "auto" (the default: per frame the
  cheaper of the two, by the number of edge pixels of the frame before, `AUTO_CPU_MAX_CANDIDATES`)
  or "off".

tests/sim/test_vtk_camera.py compares the frames with RenderEngineVtk's (an RgbdSensor,
drake_model.camera): with "vtk" they are the same to the bit, with "cpu" the same within a grey
level or two but for a few pixels. `hexapod sim --set camera_renderer=drake` renders with
RenderEngineVtk itself.
"""

from __future__ import annotations

import numpy as np

from drake_model.fxaa import candidates as fxaa_candidates
from drake_model.fxaa import fxaa as cpu_fxaa
from shared.camera import CameraFile, CameraModel, camera_pose_in_body, default_camera

FXAA_MODES = ("auto", "cpu", "vtk", "off")     # see the module docstring
# "auto": a frame whose last frame had more FXAA candidate pixels than this (a textured floor's
# grout and seams: tens of thousands) gets VTK's pass, cheaper than the CPU's then (about 2 us
# of CPU a candidate against a fixed 19 ms a frame here); the rest the CPU's
AUTO_CPU_MAX_CANDIDATES = 6000
CYLINDER_FACETS = 50          # RenderEngineVtk's vtkCylinderSource resolution
SPHERE_FACETS = 50            # ... and vtkTexturedSphereSource's theta and phi resolution
SHADOW_EXPONENTIAL_CONSTANT = 80.0


def projection_matrix(width: int, height: int, fx: float, fy: float, cx: float, cy: float,
                      near_m: float, far_m: float) -> np.ndarray:
    """OpenGL's projection of the pinhole camera (Drake's RenderCameraCore::CalcProjectionMatrix):
    camera frame (VTK's: x right, y up, looking along -z) -> clip coordinates."""
    d = far_m - near_m
    T = np.zeros((4, 4))
    T[0, 0] = 2.0 * fx / width
    T[0, 2] = (width - 2.0 * cx) / width
    T[1, 1] = 2.0 * fy / height
    T[1, 2] = -(height - 2.0 * cy) / height
    T[2, 2] = -(far_m + near_m) / d
    T[2, 3] = -2.0 * far_m * near_m / d
    T[3, 2] = -1.0
    return T


def _vtk_matrix(T: np.ndarray):
    import vtk
    m = vtk.vtkMatrix4x4()
    m.DeepCopy(np.asarray(T, dtype=float).ravel())     # row-major, as vtkMatrix4x4 stores it
    return m


# A box's six faces as RenderEngineVtk makes them: face axis (index, sign) and its frame's x and y
# axes, each (index, sign). The quads' corners go (-1, -1), (1, -1), (1, 1), (-1, 1) in (Fx, Fy).
_BOX_FACES = (((0, 1), (1, 1), (2, 1)), ((0, -1), (1, -1), (2, 1)), ((1, 1), (0, -1), (2, 1)),
              ((1, -1), (0, 1), (2, 1)), ((2, 1), (0, 1), (1, 1)), ((2, -1), (0, 1), (1, -1)))


def box_polydata(size: tuple[float, float, float]):
    """A box of `size` (x, y, z, m) about its origin as RenderEngineVtk draws one: 24 points in
    double precision, a quad a face with its normal and texture coordinates 0..1. (The same
    points give the same pixels along an edge that passes close to a pixel's centre.)"""
    import vtk
    points = vtk.vtkPoints()
    points.SetDataTypeToDouble()
    normals = vtk.vtkFloatArray()
    normals.SetNumberOfComponents(3)
    normals.SetName("Normals")
    uvs = vtk.vtkFloatArray()
    uvs.SetNumberOfComponents(2)
    uvs.SetName("TCoords")
    polys = vtk.vtkCellArray()
    half = 0.5 * np.asarray(size, dtype=float)
    for (z, sz), (x, sx), (y, sy) in _BOX_FACES:
        Fz, Fx, Fy = np.zeros(3), np.zeros(3), np.zeros(3)
        Fz[z], Fx[x], Fy[y] = sz, sx, sy
        first = points.GetNumberOfPoints()
        for u, v in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            p = half[z] * Fz + (u * half[x]) * Fx + (v * half[y]) * Fy
            points.InsertNextPoint(*p)
            normals.InsertNextTuple3(*Fz)
            uvs.InsertNextTuple2((u + 1) * 0.5, (v + 1) * 0.5)
        polys.InsertNextCell(4, [first, first + 1, first + 2, first + 3])
    data = vtk.vtkPolyData()
    data.SetPoints(points)
    data.GetPointData().SetNormals(normals)
    data.GetPointData().SetTCoords(uvs)
    data.SetPolys(polys)
    return data


def _light(param):
    """A vtkLight from a pydrake LightParameter, as RenderEngineVtk makes it."""
    import vtk
    light = vtk.vtkLight()
    light.SetColor(*np.asarray(param.color.rgba, dtype=float)[:3])
    light.SetIntensity(float(param.intensity))
    if param.type == "directional":
        light.SetPositional(False)
    else:
        light.SetPositional(True)
        light.SetAttenuationValues(*[float(a) for a in param.attenuation_values])
        light.SetConeAngle(90.0 if param.type == "point" else float(param.cone_angle))
    p = np.asarray(param.position, dtype=float)
    d = np.asarray(param.direction, dtype=float)
    d = d / np.linalg.norm(d)
    if param.frame == "camera":
        # Drake's camera frame C (x right, y down, looking along +z) -> VTK's camera light frame
        # (y up, looking along -z, the camera at z = 1)
        p_D = np.array([p[0], -p[1], 1.0 - p[2]])
        light.SetPosition(*p_D)
        light.SetFocalPoint(*(p_D + np.array([d[0], -d[1], -d[2]])))
        light.SetLightTypeToCameraLight()
    else:
        light.SetPosition(*p)
        light.SetFocalPoint(*(p + d))
        light.SetLightTypeToSceneLight()
    return light


class VtkCamera:
    """The robot's camera over a Drake world, drawn by VTK (see the module docstring).

    `world`: drake_model.world.World (its diagram built); `diagram_context`: the diagram's
    context whose plant positions the frame shows. `render()` returns (H, W, 3) uint8, RGB, or
    BGR with `bgr=True`.
    """

    def __init__(self, world, diagram_context, camera: CameraFile | None = None, *, params=None,
                 fxaa: str = "auto"):
        try:
            import vtk
        except ImportError as exc:
            raise RuntimeError("the sim camera's renderer needs the vtk package (pip install -e '.[full]'), "
                               "or render with Drake's RenderEngineVtk: --set camera_renderer=drake") from exc
        from pydrake.geometry import Role

        from drake_model.camera import FAR_M, NEAR_M, renderer_params
        from pydrake.math import RigidTransform, RotationMatrix

        self.world = world
        cfg = default_camera() if camera is None else camera
        params = renderer_params(world.scenario) if params is None else params
        m = CameraModel(cfg)
        self.width, self.height = int(m.width), int(m.height)
        self.shadows = bool(params.cast_shadows)
        # with shadows, a square window with the image in its corner, as RenderEngineVtk draws
        # it: the image is the window's first `height` rows from the bottom and its first
        # `width` columns, the principal point moved down by the padding of a wide image
        side = max(self.width, self.height)
        self.win_w, self.win_h = (side, side) if self.shadows else (self.width, self.height)
        pad_y = self.win_h - self.height
        self.projection = projection_matrix(self.win_w, self.win_h, m.f, m.f, m.cx, m.cy + pad_y, NEAR_M, FAR_M)

        R_BC, p_BC = camera_pose_in_body(cfg, world.robot_model)
        self.X_BC = RigidTransform(RotationMatrix(R_BC), p_BC)
        self.body = world.plant.GetBodyByName("body", world.robot)
        self.pctx = world.plant.GetMyContextFromRoot(diagram_context)
        self.sg_ctx = world.scene_graph.GetMyContextFromRoot(diagram_context)

        ren = vtk.vtkOpenGLRenderer()
        c = np.asarray(params.default_clear_color, dtype=float)
        ren.SetBackground(*c[:3])
        ren.SetBackgroundAlpha(1.0)
        ren.SetUseDepthPeeling(1)
        ren.RemoveAllLights()
        ren.AutomaticLightCreationOff()
        for lp in params.lights:
            ren.AddLight(_light(lp))
        seq = vtk.vtkSequencePass()
        passes = vtk.vtkRenderPassCollection()
        passes.AddItem(vtk.vtkLightsPass())
        passes.AddItem(vtk.vtkOpaquePass())
        passes.AddItem(vtk.vtkTranslucentPass())
        seq.SetPasses(passes)
        if self.shadows:
            shadows = vtk.vtkShadowMapPass()
            baker = shadows.GetShadowMapBakerPass()
            baker.SetExponentialConstant(SHADOW_EXPONENTIAL_CONSTANT)
            baker.SetResolution(int(params.shadow_map_size))
            shadows.SetOpaqueSequence(seq)
            outer = vtk.vtkSequencePass()
            outer_passes = vtk.vtkRenderPassCollection()
            outer_passes.AddItem(baker)
            outer_passes.AddItem(shadows)
            outer.SetPasses(outer_passes)
            seq = outer
        camera_pass = vtk.vtkCameraPass()
        camera_pass.SetDelegatePass(seq)
        self._camera_pass = camera_pass
        self._fxaa_pass = vtk.vtkOpenGLFXAAPass()      # VTK's own (RenderEngineVtk's), for fxaa = "vtk"
        self._fxaa_pass.SetDelegatePass(camera_pass)

        cam = ren.GetActiveCamera()
        cam.UseExplicitProjectionTransformMatrixOn()
        cam.SetExplicitProjectionTransformMatrix(_vtk_matrix(self.projection))
        self.camera = cam
        self.renderer = ren
        self._X_WC = vtk.vtkTransform()
        self.set_fxaa(fxaa)

        win = vtk.vtkEGLRenderWindow() if hasattr(vtk, "vtkEGLRenderWindow") else vtk.vtkRenderWindow()
        win.SetMultiSamples(0)
        win.SetOffScreenRendering(1)
        win.SetSize(self.win_w, self.win_h)
        win.AddRenderer(ren)
        self.window = win
        grab = vtk.vtkWindowToImageFilter()
        grab.SetInput(win)
        grab.SetScale(1)
        grab.ShouldRerenderOff()
        grab.ReadFrontBufferOff()
        grab.SetInputBufferTypeToRGBA()
        self.grab = grab

        inspector = world.scene_graph.model_inspector()
        world_frame = world.scene_graph.world_frame_id()
        self.moving: list[tuple[object, object]] = []       # (geometry id, vtkActor) on a moving frame
        query = world.scene_graph.get_query_output_port().Eval(self.sg_ctx)
        for gid in inspector.GetAllGeometryIds(Role.kPerception):
            actor = self._actor(inspector.GetShape(gid), inspector.GetPerceptionProperties(gid))
            actor.SetUserMatrix(_vtk_matrix(query.GetPoseInWorld(gid).GetAsMatrix4()))
            ren.AddActor(actor)
            if inspector.GetFrameId(gid) != world_frame:
                self.moving.append((gid, actor))

    def set_fxaa(self, mode: str) -> None:
        """The anti-aliasing of the frames from now on: "cpu", "vtk" or "off" (module docstring)."""
        if mode not in FXAA_MODES:
            raise ValueError(f"VtkCamera: fxaa must be one of {list(FXAA_MODES)}, not {mode!r}")
        self.fxaa = mode
        self._pass_fxaa(mode == "vtk")

    def _pass_fxaa(self, on: bool) -> None:
        self._vtk_fxaa = on
        self.renderer.SetPass(self._fxaa_pass if on else self._camera_pass)

    def _actor(self, shape, props):
        """The colour actor of one shape, as RenderEngineVtk makes it (ValueError: a shape this
        camera does not draw)."""
        import vtk
        from pydrake.geometry import Box, Cylinder, HalfSpace, Mesh, Rgba, Sphere

        if isinstance(shape, Box):
            src = vtk.vtkTrivialProducer()
            src.SetOutput(box_polydata((shape.width(), shape.depth(), shape.height())))
        elif isinstance(shape, Cylinder):
            cyl = vtk.vtkCylinderSource()
            cyl.SetHeight(shape.length())
            cyl.SetRadius(shape.radius())
            cyl.SetResolution(CYLINDER_FACETS)
            cyl.CappingOn()
            turn = vtk.vtkTransform()
            turn.RotateX(90.0)                       # VTK's cylinder runs along y, Drake's along z
            src = vtk.vtkTransformFilter()
            src.SetInputConnection(cyl.GetOutputPort())
            src.SetTransform(turn)
        elif isinstance(shape, Sphere):
            src = vtk.vtkTexturedSphereSource()
            src.SetRadius(shape.radius())
            src.SetThetaResolution(SPHERE_FACETS)
            src.SetPhiResolution(SPHERE_FACETS)
        elif isinstance(shape, HalfSpace):
            src = vtk.vtkPlaneSource()
            half = 50.0                               # RenderEngineVtk's 100 m terrain square
            src.SetOrigin(-half, -half, 0.0)
            src.SetPoint1(-half, half, 0.0)
            src.SetPoint2(half, -half, 0.0)
            src.SetNormal(0.0, 0.0, 1.0)
        elif isinstance(shape, Mesh) and shape.extension() == ".obj" and shape.source().is_path():
            src = vtk.vtkOBJReader()
            src.SetFileName(str(shape.source().path()))
            if tuple(shape.scale3()) != (1.0, 1.0, 1.0):
                scale = vtk.vtkTransform()
                scale.Scale(*shape.scale3())
                scaled = vtk.vtkTransformFilter()
                scaled.SetInputConnection(src.GetOutputPort())
                scaled.SetTransform(scale)
                src = scaled
        else:
            raise ValueError(f"VtkCamera draws boxes, cylinders, spheres, half-spaces and OBJ meshes, not "
                             f"{type(shape).__name__} {shape}: render with --set camera_renderer=drake")
        mapper = vtk.vtkOpenGLPolyDataMapper()
        mapper.SetInputConnection(src.GetOutputPort())
        actor = vtk.vtkActor()
        actor.SetMapper(mapper)
        diffuse = props.GetPropertyOrDefault("phong", "diffuse", Rgba(0.9, 0.45, 0.1, 1.0))
        if props.HasProperty("phong", "diffuse_map"):
            reader = vtk.vtkPNGReader()
            reader.SetFileName(str(props.GetProperty("phong", "diffuse_map")))
            cast = vtk.vtkImageCast()
            cast.SetOutputScalarType(vtk.VTK_UNSIGNED_CHAR)
            cast.SetInputConnection(reader.GetOutputPort())
            cast.Update()
            texture = vtk.vtkOpenGLTexture()
            texture.SetInputConnection(cast.GetOutputPort())
            texture.SetRepeat(False)
            texture.InterpolateOn()
            actor.SetTexture(texture)
        actor.GetProperty().SetColor(diffuse.r(), diffuse.g(), diffuse.b())
        actor.GetProperty().SetOpacity(diffuse.a())
        return actor

    def render(self, *, bgr: bool = False) -> np.ndarray:
        """The frame of the context's positions now: (H, W, 3) uint8."""
        import cv2
        from vtk.util.numpy_support import vtk_to_numpy

        query = self.world.scene_graph.get_query_output_port().Eval(self.sg_ctx)
        for gid, actor in self.moving:
            actor.GetUserMatrix().DeepCopy(query.GetPoseInWorld(gid).GetAsMatrix4().ravel())
            actor.Modified()
        X_WC = self.world.plant.EvalBodyPoseInWorld(self.pctx, self.body) @ self.X_BC
        # as RenderEngineVtk poses it (the same arithmetic, so the same pixels along an edge that
        # passes close to a pixel's centre): at the origin looking along +z with y down, then X_WC
        cam = self.camera
        cam.SetPosition(0.0, 0.0, 0.0)
        cam.SetFocalPoint(0.0, 0.0, 1.0)
        cam.SetViewUp(0.0, -1.0, 0.0)
        self._X_WC.SetMatrix(X_WC.GetAsMatrix4().ravel())
        cam.ApplyTransform(self._X_WC)
        self.window.Render()
        self.grab.Modified()
        self.grab.Update()
        rgba = vtk_to_numpy(self.grab.GetOutput().GetPointData().GetScalars()).reshape(self.win_h, self.win_w, 4)
        rgb = cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGR if bgr else cv2.COLOR_RGBA2RGB)
        if self.fxaa in ("cpu", "auto"):
            mask = fxaa_candidates(rgb, bgr=bgr)
            if not self._vtk_fxaa:
                rgb = cpu_fxaa(rgb, bgr=bgr, mask=mask)     # on the whole window, as the pass would be
            if self.fxaa == "auto":             # the next frame's, by this one's edge pixels
                self._pass_fxaa(cv2.countNonZero(mask) > AUTO_CPU_MAX_CANDIDATES)
        return np.ascontiguousarray(rgb[self.height - 1::-1, :self.width])    # OpenGL's rows run bottom-up
