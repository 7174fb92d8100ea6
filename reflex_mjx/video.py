"""A video of a recorded walk from the side and the front, by MuJoCo's renderer.

Each frame puts a side view (camera on the walker's left, looking right) next to
a front view (camera ahead of the walker, looking back), both tracking the
trunk. Frames come from the recorded ``qpos`` (MuJoCo C forward kinematics of the
shipped MJCF). Headless machines render through EGL (``MUJOCO_GL=egl``; taken
here when there is no display and MUJOCO_GL is unset).

Formats: ``.gif`` (Pillow, which matplotlib installs) and ``.mp4`` (needs
``imageio`` with ``imageio-ffmpeg``; a clear error says so when missing).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

FPS = 25
VIEWS = (("side", 90.0, -8.0), ("front", 180.0, -8.0))  # name, azimuth, elevation [deg]
CAMERA_DISTANCE = 3.2  # [m]
TERRAIN_THICK = 0.01  # half thickness of the drawn terrain pieces [m]
TERRAIN_RGBA = (0.55, 0.6, 0.65, 1.0)
TERRAIN_VIEW = 4.0  # terrain drawn this far before and behind the trunk [m]


class VideoError(ValueError):
    """Bad video request (format, empty record); the message is one line."""


def frame_indices(t: np.ndarray, fps: float = FPS) -> np.ndarray:
    """Record sample indices nearest to frame times at ``fps`` over ``t``."""
    t = np.asarray(t, float)
    if t.size == 0:
        return np.zeros(0, int)
    times = np.arange(t[0], t[-1] + 1e-9, 1.0 / fps)
    return np.clip(np.searchsorted(t, times), 0, t.size - 1)


def _headless_gl() -> None:
    """Use EGL when there is no display and MUJOCO_GL was not set before mujoco was
    imported (MuJoCo picks its OpenGL platform at import time)."""
    if "DISPLAY" in os.environ or os.environ.get("MUJOCO_GL"):
        return
    from mujoco.rendering.classic import gl_context

    try:
        from mujoco.egl import GLContext
    except (ImportError, OSError) as e:
        raise VideoError(f"no display and no EGL for headless rendering ({e}); set "
                         "MUJOCO_GL=egl or osmesa before starting") from e
    gl_context.GLContext = GLContext
    os.environ["MUJOCO_GL"] = "egl"


def _add_terrain(scene, profile, x0: float, x1: float) -> None:
    """Append the pieces of a terrain ``profile`` ((xs, zs), the exact profile along
    the walking line) that reach into [x0, x1] to a MuJoCo scene as thin boxes
    whose top faces are the profile."""
    import mujoco

    xs, zs = profile
    for xa, xb, za, zb in zip(xs[:-1], xs[1:], zs[:-1], zs[1:], strict=True):
        if xb < x0 or xa > x1:
            continue
        if scene.ngeom >= scene.maxgeom:
            return
        th = math.atan2(zb - za, xb - xa)
        c, s = math.cos(th), math.sin(th)
        half = 0.5 * math.hypot(xb - xa, zb - za)
        # local x along the piece, z its outward normal; centre half a thickness below
        pos = np.array([0.5 * (xa + xb) + s * TERRAIN_THICK, 0.0,
                        0.5 * (za + zb) - c * TERRAIN_THICK])
        mat = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_BOX,
                            np.array([half, 1.5, TERRAIN_THICK]), pos, mat.ravel(),
                            np.array(TERRAIN_RGBA, np.float32))
        scene.ngeom += 1


def render_frames(qpos: np.ndarray, height: int = 360, width: int = 480,
                  terrain=None) -> np.ndarray:
    """(n, height, 2 width, 3) uint8 frames: side and front view of each qpos.

    ``terrain``: a terrain row (:data:`reflex_mjx.contact.TERRAIN_FIELDS`) drawn in
    place of the model's level floor; None = the floor."""
    _headless_gl()
    import mujoco

    from reflex_mjx import model

    m = model.load_mj_model()
    q = np.asarray(qpos, float).reshape(-1, m.nq)
    profile = None
    if terrain is not None and q.shape[0]:
        from reflex_mjx import contact

        m.geom_rgba[m.geom_type == mujoco.mjtGeom.mjGEOM_PLANE, 3] = 0.0
        # the profile under the whole walk at once (0.2 m pieces between corners)
        x0, x1 = float(q[:, 0].min()) - TERRAIN_VIEW, float(q[:, 0].max()) + TERRAIN_VIEW
        profile = contact.terrain_profile(terrain, x0, x1,
                                          n=max(2, math.ceil((x1 - x0) / 0.2) + 1))
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
    m.vis.global_.offheight = max(m.vis.global_.offheight, height)
    d = mujoco.MjData(m)
    trunk = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "trunk")
    cams = []
    for _, az, el in VIEWS:
        c = mujoco.MjvCamera()
        c.type = mujoco.mjtCamera.mjCAMERA_FREE
        c.azimuth, c.elevation, c.distance = az, el, CAMERA_DISTANCE
        cams.append(c)
    out = np.empty((q.shape[0], height, width * len(cams), 3), np.uint8)
    with mujoco.Renderer(m, height, width) as r:
        for k in range(q.shape[0]):
            d.qpos[:] = q[k]
            mujoco.mj_forward(m, d)
            look = d.xpos[trunk].copy()
            look[2] = 0.9
            for j, c in enumerate(cams):
                c.lookat[:] = look
                r.update_scene(d, camera=c)
                if profile is not None:
                    _add_terrain(r.scene, profile, look[0] - TERRAIN_VIEW,
                                 look[0] + TERRAIN_VIEW)
                out[k, :, j * width:(j + 1) * width] = r.render()
    return out


def write(path, frames: np.ndarray, fps: float = FPS) -> Path:
    """Write frames (n, h, w, 3) uint8 as .gif or .mp4."""
    path = Path(path)
    ext = path.suffix.lower()
    if frames.shape[0] == 0:
        raise VideoError("no frames to write (empty record)")
    path.parent.mkdir(parents=True, exist_ok=True)
    if ext == ".gif":
        from PIL import Image

        imgs = [Image.fromarray(f) for f in frames]
        imgs[0].save(path, save_all=True, append_images=imgs[1:],
                     duration=int(round(1000 / fps)), loop=0)
    elif ext == ".mp4":
        try:
            import imageio.v2 as imageio
        except ImportError as e:
            raise VideoError("writing .mp4 needs imageio and imageio-ffmpeg "
                             "(pip install imageio imageio-ffmpeg); .gif needs nothing "
                             "more") from e
        imageio.mimwrite(path, list(frames), fps=fps, macro_block_size=1)
    else:
        raise VideoError(f"unknown video format {ext!r} (use .gif or .mp4)")
    return path


def write_video(path, record, fps: float = FPS, height: int = 360, width: int = 480,
                max_seconds: float | None = None, terrain=None) -> Path:
    """Render a recorded walk (alive part; the last ``max_seconds`` when given) on
    the terrain row ``terrain`` (None = the model's level floor)."""
    from reflex_mjx import gait

    ext = Path(path).suffix.lower()
    if ext not in (".gif", ".mp4"):
        raise VideoError(f"unknown video format {ext!r} (use .gif or .mp4)")
    r = gait.alive_record(record)
    t = r["t"]
    idx = frame_indices(t, fps)
    if max_seconds is not None and idx.size:
        idx = idx[t[idx] >= t[idx[-1]] - max_seconds]
    return write(path, render_frames(r["qpos"][idx], height, width, terrain), fps)
