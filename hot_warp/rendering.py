"""Offscreen pictures of rollouts: the simulated hand and object, the reference as a translucent ghost, a fixed camera.

The scene is a MuJoCo model made from world 0 of a Newton model's visible shapes (capsules, boxes, spheres,
cylinders, meshes), twice: an opaque copy posed by the simulation (geom group 0) and a green translucent copy posed
by the reference (group 1), as mocap bodies, on a checker floor. MuJoCo's renderer draws it into an offscreen
framebuffer through EGL, which needs no display: on a CPU machine Mesa's software EGL (llvmpipe), on an NVIDIA
machine the driver's EGL. ``MUJOCO_GL`` picks another backend (``osmesa``, or ``glfw`` with a display).
:func:`write_video` writes mp4 (imageio-ffmpeg) or gif (Pillow). Install: ``pip install -e '.[render]'``.

Usage::

    scene = SceneRenderer(env.model, env.bodies_per_world, width=640, height=480)
    scene.frame(traj.ref_body_q, traj.body_q)                  # fix the camera on the clip's object
    rgb = scene.render(traj.body_q[t], traj.ref_body_q[t], text=frame_text(traj, t))
"""

from __future__ import annotations

import math
import os

import mujoco
import newton
import numpy as np
from newton.solvers import SolverMuJoCo

from .assets.library import hand_usd_path, object_usd_path
from .progress import progress

SIM_HAND_RGBA = (0.93, 0.72, 0.58, 1.0)
"""Simulated hand: skin [RGBA]."""
SIM_OBJECT_RGBA = (0.20, 0.45, 0.90, 1.0)
"""Simulated object: blue."""
GHOST_RGBA = (0.10, 0.90, 0.25, 0.30)
"""Reference hand and object: translucent green."""
GHOST_INFLATE = 0.0015
"""How much larger the ghost's shapes are [m], so that it shows where it coincides with the simulation."""
SIM_GROUP, GHOST_GROUP = 0, 1
"""MuJoCo geom groups of the two copies (``render(..., groups=...)`` draws a subset)."""


def _gl_backend() -> str:
    """The OpenGL context backend: ``MUJOCO_GL`` if set, else EGL (headless; a display is never needed)."""
    return os.environ.get("MUJOCO_GL", "").strip().lower() or "egl"


def _gl_context(width: int, height: int):
    """An offscreen OpenGL context of the backend :func:`_gl_backend` names, made explicitly (not by
    ``mujoco.Renderer``, whose backend is fixed when ``mujoco`` is first imported)."""
    backend = _gl_backend()
    if backend == "egl":
        from mujoco.egl import GLContext  # noqa: PLC0415  (the MUJOCO_GL backend is chosen at run time)
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext  # noqa: PLC0415  (the MUJOCO_GL backend is chosen at run time)
    elif backend in ("glfw", "glx", "1", "on", "true", "enable", "enabled"):
        from mujoco.glfw import GLContext  # noqa: PLC0415  (the MUJOCO_GL backend is chosen at run time)
    else:
        raise ValueError(f"MUJOCO_GL={backend}: expected egl, osmesa or glfw")
    try:
        return GLContext(width, height)
    except Exception as e:  # EGL/OSMesa missing or no device: say what to install
        raise RuntimeError(f"cannot open an offscreen OpenGL context with MUJOCO_GL={backend} ({type(e).__name__}: {e}); "
                           "on Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri (or MUJOCO_GL=osmesa with libosmesa6)") from e


def scene_model(hand: str, obj: str, device: str = "cpu"):
    """A one-world Newton model of ``hand`` and ``obj`` as the env builds them (for kinematic playback without an env);
    returns ``(model, bodies_per_world, coords_per_world)``."""
    world = newton.ModelBuilder()
    SolverMuJoCo.register_custom_attributes(world)
    world.add_usd(hand_usd_path(hand), enable_self_collisions=False)
    world.add_usd(object_usd_path(obj))
    model = world.finalize(device=device)
    return model, world.body_count, world.joint_coord_count


def _wxyz(q) -> list[float]:
    return [float(q[3]), float(q[0]), float(q[1]), float(q[2])]


class SceneRenderer:
    """Offscreen renderer of world 0 of a Newton model, with a ghost copy for the reference.

    Args:
        model: the Newton model (e.g. ``env.model``); the shapes of bodies ``0 .. bodies_per_world - 1`` with the
            VISIBLE flag are drawn (body ``bodies_per_world - 1`` is the object).
        bodies_per_world: bodies of one world (hand bodies, then the object).
        width, height: image size [px].
        ghost: add the reference copy.
    """

    def __init__(self, model, bodies_per_world: int, width: int = 640, height: int = 480, ghost: bool = True):
        self.width, self.height = int(width), int(height)
        self.bodies = int(bodies_per_world)
        spec = mujoco.MjSpec()
        spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
        spec.visual.global_.offwidth = self.width
        spec.visual.global_.offheight = self.height
        spec.visual.quality.shadowsize = 2048
        spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
        spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
        tex = spec.add_texture(name="checker", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                               rgb1=[0.82, 0.82, 0.80], rgb2=[0.70, 0.70, 0.68], width=256, height=256)
        spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                         rgb1=[0.95, 0.96, 0.98], rgb2=[0.62, 0.70, 0.80], width=256, height=1536)
        mat = spec.add_material(name="floor", texrepeat=[20, 20])
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], material="floor", group=2, contype=0, conaffinity=0)
        spec.worldbody.add_light(pos=[0.3, -0.3, 1.5], dir=[-0.2, 0.2, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=1,
                                 diffuse=[0.6, 0.6, 0.6], specular=[0.1, 0.1, 0.1])

        shape_body = model.shape_body.numpy()
        shape_type = model.shape_type.numpy()
        shape_scale = model.shape_scale.numpy()
        shape_x = model.shape_transform.numpy()
        shape_flags = model.shape_flags.numpy()
        visible = int(newton.ShapeFlags.VISIBLE)
        geo = newton.GeoType
        mesh_names: dict[str, str] = {}
        layers = [("sim", SIM_GROUP)] + ([("ref", GHOST_GROUP)] if ghost else [])
        self._mocap = {}
        for layer, group in layers:
            ids = []
            for b in range(self.bodies):
                body = spec.worldbody.add_body(name=f"{layer}_{b}", mocap=True, mass=1.0, inertia=[1e-3, 1e-3, 1e-3], explicitinertial=True)
                ids.append(body)
                rgba = GHOST_RGBA if layer == "ref" else (SIM_OBJECT_RGBA if b == self.bodies - 1 else SIM_HAND_RGBA)
                # the ghost is a little larger, so that where it coincides with the simulation it is seen, not z-fought
                grow = GHOST_INFLATE if layer == "ref" else 0.0
                for s in np.flatnonzero((shape_body == b) & ((shape_flags & visible) != 0)):
                    kind, sc, x = int(shape_type[s]), shape_scale[s].astype(np.float64), shape_x[s]
                    g = dict(pos=[float(v) for v in x[:3]], quat=_wxyz(x[3:]), rgba=list(rgba), group=group, contype=0, conaffinity=0)
                    if kind in (int(geo.BOX), int(geo.ELLIPSOID)):
                        t = mujoco.mjtGeom.mjGEOM_BOX if kind == int(geo.BOX) else mujoco.mjtGeom.mjGEOM_ELLIPSOID
                        body.add_geom(type=t, size=list(sc + grow), **g)
                    elif kind in (int(geo.CAPSULE), int(geo.CYLINDER)):
                        t = mujoco.mjtGeom.mjGEOM_CAPSULE if kind == int(geo.CAPSULE) else mujoco.mjtGeom.mjGEOM_CYLINDER
                        body.add_geom(type=t, size=[sc[0] + grow, sc[1] + (grow if kind == int(geo.CYLINDER) else 0.0), 0.0], **g)
                    elif kind == int(geo.SPHERE):
                        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[sc[0] + grow, 0.0, 0.0], **g)
                    elif kind in (int(geo.MESH), int(geo.CONVEX_MESH)):
                        name = f"mesh_{s}_{layer}"
                        if name not in mesh_names:
                            src = model.shape_source[s]
                            v = np.asarray(src.vertices, dtype=np.float64) * sc
                            if grow:  # about the mesh's centre, by the inflation over its half-size
                                c = 0.5 * (v.min(axis=0) + v.max(axis=0))
                                v = c + (v - c) * (1.0 + grow / max(0.5 * float(np.min(v.max(axis=0) - v.min(axis=0))), 1e-3))
                            m = spec.add_mesh(name=name, uservert=v.reshape(-1).tolist(), userface=np.asarray(src.indices, dtype=np.int64).reshape(-1).tolist())
                            m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
                            mesh_names[name] = name
                        body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, **g)
                    else:
                        raise ValueError(f"SceneRenderer: shape {s} of body {b} is a {geo(kind).name}, which is not drawn "
                                         "(box, capsule, sphere, cylinder, ellipsoid, mesh)")
            self._mocap[layer] = ids
        self.mj_model = spec.compile()
        self.mj_data = mujoco.MjData(self.mj_model)
        self._mocap_id = {layer: np.array([self.mj_model.body(f"{layer}_{b}").mocapid[0] for b in range(self.bodies)]) for layer, _ in layers}
        self._gl = _gl_context(self.width, self.height)
        self._gl.make_current()
        scale = 150 if self.height >= 360 else 100
        self._con = mujoco.MjrContext(self.mj_model, mujoco.mjtFontScale(scale))
        self._line = int(round(0.16 * scale)) + 1
        """Height of one overlay text line [px] (MuJoCo's normal font: about 16 px at scale 100)."""
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._scene = mujoco.MjvScene(self.mj_model, maxgeom=4 * self.mj_model.ngeom + 100)
        self._opt = mujoco.MjvOption()
        self._pert = mujoco.MjvPerturb()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.lookat[:] = [0.0, 0.0, 0.1]
        self.camera.distance = 0.6
        self.camera.azimuth = 135.0
        self.camera.elevation = -20.0
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._mujoco = mujoco

    def frame(self, *trajectories, azimuth: float | None = None, elevation: float = -30.0, margin: float = 0.05) -> None:
        """Fix the camera for whole clips: ``trajectories`` are [T, B, 7] body poses (the object is the last body, the
        wrist the first). The view holds every body origin of every frame plus ``margin`` [m] (the shapes' reach past
        their origins) and looks from the side, across the mean line from the object to the wrist, unless ``azimuth``
        [deg] is given."""
        pts = np.concatenate([t[:, :, :3].reshape(-1, 3) for t in trajectories])
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre = 0.5 * (lo + hi)
        radius = 0.5 * float(np.max(hi - lo)) + margin
        fovy = math.radians(float(self.mj_model.vis.global_.fovy))
        if azimuth is None:
            d = np.concatenate([t[:, 0, :3] - t[:, -1, :3] for t in trajectories]).mean(axis=0)
            azimuth = math.degrees(math.atan2(d[1], d[0])) - 90.0  # side-on to the hand's approach
        self.camera.lookat[:] = centre
        self.camera.distance = max(radius / math.tan(0.5 * fovy), 0.25)
        self.camera.azimuth = float(azimuth)
        self.camera.elevation = float(elevation)

    def _pose(self, layer: str, body_q) -> None:
        q = np.asarray(body_q, dtype=np.float64)
        ids = self._mocap_id[layer]
        self.mj_data.mocap_pos[ids] = q[:, :3]
        self.mj_data.mocap_quat[ids] = q[:, [6, 3, 4, 5]]

    def render(self, body_q, ghost_body_q=None, text: str | None = None, groups=(SIM_GROUP, GHOST_GROUP, 2)) -> np.ndarray:
        """[H, W, 3] uint8 picture of the simulated bodies ``body_q`` [B, 7] and, if given, the ghost at
        ``ghost_body_q`` [B, 7]. ``text`` (lines) is printed in a dark band across the top, above the scene, so it
        hides nothing; ``groups`` picks what is drawn (``SIM_GROUP``, ``GHOST_GROUP``, 2 = the floor)."""
        mujoco = self._mujoco
        self._pose("sim", body_q)
        shown = set(groups)
        if ghost_body_q is not None and "ref" in self._mocap_id:
            self._pose("ref", ghost_body_q)
        else:
            shown.discard(GHOST_GROUP)
        for g in range(6):
            self._opt.geomgroup[g] = int(g in shown)
        mujoco.mj_kinematics(self.mj_model, self.mj_data)
        self._gl.make_current()
        mujoco.mjv_updateScene(self.mj_model, self.mj_data, self._opt, self._pert, self.camera, mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        if text is None:
            mujoco.mjr_render(self._rect, self._scene, self._con)
        else:
            band = min(self.height // 3, (text.count("\n") + 1) * self._line + 8)
            mujoco.mjr_render(mujoco.MjrRect(0, 0, self.width, self.height - band), self._scene, self._con)
            top = mujoco.MjrRect(0, self.height - band, self.width, band)
            mujoco.mjr_rectangle(top, 0.12, 0.12, 0.14, 1.0)
            mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, mujoco.mjtGridPos.mjGRID_TOPLEFT, top, text, "", self._con)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self._rect, self._con)
        return np.flipud(rgb).copy()

    def close(self) -> None:
        """Free the OpenGL context (also done at garbage collection)."""
        if getattr(self, "_con", None) is not None:
            self._con.free()
            self._con = None
        if getattr(self, "_gl", None) is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def frame_text(traj, t: int, label: str | None = None) -> str:
    """The two-line caption of frame ``t`` of a :class:`~hot_warp.playback.Trajectory`: method, skill and frame; whether
    the frame succeeds by the eval's rule and its E_op / E_h."""
    who = label or {"hot": "HOT", "open_loop": "Open-Loop", "reference": "Reference"}[traj.method]
    head = f"{who}  {traj.skill.capitalize()}  frame {t + 1}/{traj.num_frames}"
    if traj.method == "reference":
        return head
    e = traj.errors[t]
    state = "success" if traj.success[t] else ("failed" if traj.failed_at is not None and t >= traj.failed_at else "off")
    return f"{head}\n{state}  E_op {100 * e[0]:.1f} cm  E_h {100 * e[2]:.1f} cm"


def write_video(frames, path: str, fps: float) -> None:
    """Write ``frames`` ([H, W, 3] uint8 each) to ``path``: ``.mp4`` (H.264 through imageio-ffmpeg, yuv420p so every
    player shows it) or ``.gif`` (Pillow, an adaptive palette, looping). The file appears only once complete."""
    frames = [np.asarray(f, dtype=np.uint8) for f in frames]
    if not frames:
        raise ValueError(f"{path}: no frames to write")
    ext = os.path.splitext(path)[1].lower()
    tmp = f"{path}.tmp{ext}"
    try:
        if ext == ".mp4":
            import imageio.v2 as imageio  # noqa: PLC0415  (imageio: optional, the render extra)

            h, w = frames[0].shape[:2]
            if h % 2 or w % 2:  # yuv420p needs even sizes
                frames = [f[: h - h % 2, : w - w % 2] for f in frames]
            with imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=7, pixelformat="yuv420p",
                                    macro_block_size=1, ffmpeg_log_level="error") as writer:
                for f in frames:
                    writer.append_data(f)
        elif ext == ".gif":
            from PIL import Image  # noqa: PLC0415  (Pillow: optional, the render extra)

            images = [Image.fromarray(f).quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE) for f in frames]
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=round(1000.0 / fps), loop=0, optimize=True)
        else:
            raise ValueError(f"{path}: expected a .mp4 or .gif path")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def render_video(trajectories, model, bodies_per_world: int, out: str, width: int = 640, height: int = 480, stride: int = 1,
                 ghost: bool = True, azimuth: float | None = None) -> tuple[int, int, int]:
    """Render :class:`~hot_warp.playback.Trajectory` s (one, or several side by side, of the same clip) to ``out``;
    return (frames, width, height) of the video."""
    n = min(t.num_frames for t in trajectories)
    with SceneRenderer(model, bodies_per_world, width, height, ghost=ghost) as scene:
        scene.frame(*[t.ref_body_q for t in trajectories], *[t.body_q for t in trajectories], azimuth=azimuth)
        frames = []
        for t in progress(range(0, n, stride), desc="render", unit="frame"):
            pics = [scene.render(tr.body_q[t], tr.ref_body_q[t] if ghost and tr.method != "reference" else None, frame_text(tr, t))
                    for tr in trajectories]
            frames.append(np.concatenate(pics, axis=1))
    write_video(frames, out, trajectories[0].fps / stride)
    return len(frames), frames[0].shape[1], frames[0].shape[0]
