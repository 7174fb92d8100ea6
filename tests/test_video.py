"""The walk video: frames rendered by MuJoCo (EGL when headless) and written as GIF."""

from __future__ import annotations

import numpy as np
import pytest

from reflex_mjx import constants, sim, video


def _record(n=30, dt=0.02):
    t = np.arange(n) * dt
    qpos = np.zeros((n, constants.NQ))
    qpos[:, 0] = 1.3 * t
    qpos[:, 2] = 0.98
    qpos[:, 3] = 1.0
    qpos[:, constants.QPOS_HINGE0 + 2] = 0.3 * np.sin(2 * np.pi * t)  # left knee swings
    z = np.zeros
    return sim.Record(t=t, qpos=qpos, qvel=z((n, constants.NV)), com=z((n, 3)),
                      grf=z((n, 2, 4)), stim=z((n, 2, 9)), act=z((n, 2, 9)),
                      force=z((n, 2, 9)), power=z(n), alive=np.ones(n))


def test_frame_indices():
    t = np.arange(0.0, 1.0, 0.002)
    idx = video.frame_indices(t, fps=25)
    assert idx.size == 25
    np.testing.assert_allclose(t[idx], np.arange(25) / 25, atol=0.002)


def test_renders_side_and_front_frames(tmp_path):
    try:
        frames = video.render_frames(_record(3).qpos, height=48, width=64)
    except Exception as e:  # no OpenGL on this machine
        pytest.skip(f"no headless OpenGL: {e}")
    assert frames.shape == (3, 48, 128, 3) and frames.dtype == np.uint8
    assert frames.std() > 1.0  # not a blank image
    assert not np.array_equal(frames[:, :, :64], frames[:, :, 64:])  # two views
    path = video.write(tmp_path / "walk.gif", frames, fps=10)
    from PIL import Image

    with Image.open(path) as im:
        assert im.n_frames == 3


def test_bad_format_is_refused(tmp_path):
    with pytest.raises(video.VideoError, match="format"):
        video.write_video(tmp_path / "walk.avi", _record())


def test_terrain_is_drawn_in_place_of_the_floor():
    from reflex_mjx import contact

    q = _record(1).qpos
    try:
        level = video.render_frames(q, height=96, width=128)
    except Exception as e:  # no OpenGL on this machine
        pytest.skip(f"no headless OpenGL: {e}")
    flat = video.render_frames(q, height=96, width=128, terrain=contact.terrain_row())
    step = video.render_frames(q, height=96, width=128,
                               terrain=contact.terrain_row(step_x=0.5, step_h=0.25))
    assert flat.std() > 1.0
    assert not np.array_equal(flat, level)  # the floor is replaced
    # a 25 cm step up half a metre ahead shows in the side view
    assert np.abs(step[:, :, :128].astype(int) - flat[:, :, :128]).sum() > 1000
