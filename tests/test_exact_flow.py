"""Exact MetaWorld-style flow from simulator geometry: a MuJoCo scene with one body moved by a known rigid
motion gives the analytic image flow; static geoms give zero flow; a part moving behind another is occluded."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from pipeline.data import metaworld as mw
from pipeline.flow.exact import exact_flow

RES, HEIGHT, FOVY = 96, 1.0, 45.0
TOP = 0.05  # the box's top face: z = 2·half-height, so its depth from the camera is HEIGHT − TOP
# a camera 1 m above the floor looking straight down; a free box on the floor; a static roof slab
SCENE = f"""
<mujoco>
  <worldbody>
    <camera name="down" pos="0 0 {HEIGHT}" fovy="{FOVY}"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.3 0.6 0.3 1"/>
    <geom name="roof" type="box" pos="0.1 0 0.5" size="0.06 0.3 0.005" rgba="0.8 0.2 0.2 1"/>
    <body name="box" mocap="true" pos="0 0 {TOP / 2}">
      <geom name="box" type="box" size="0.1 0.07 {TOP / 2}" rgba="0.2 0.3 0.9 1"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def scene():
    model = mujoco.MjModel.from_xml_string(SCENE)
    data = mujoco.MjData(model)
    renderer = mw.make_renderer(model, RES)
    yield model, data, renderer
    renderer.close()


def _snapshot(model, data, renderer, pos, yaw_deg):
    data.mocap_pos[0] = pos
    half = np.deg2rad(yaw_deg) / 2
    data.mocap_quat[0] = [np.cos(half), 0, 0, np.sin(half)]  # rotation about the world z axis
    mujoco.mj_forward(model, data)
    _, depth, geom = mw.render_frame(renderer, data, "down")
    K, cam = mw.camera_frame(model, data, "down", RES)
    return depth, geom, mw.geom_poses(data), cam, K


def _flow(scene, pose1, pose2):
    model, data, renderer = scene
    d1, g1, p1, c1, K = _snapshot(model, data, renderer, *pose1)
    d2, _, p2, c2, _ = _snapshot(model, data, renderer, *pose2)
    flow, valid = exact_flow(d1, g1, p1, c1, d2, p2, c2, K)
    return flow, valid, d1, g1, model


def _focal() -> float:
    return 0.5 * RES / np.tan(np.deg2rad(FOVY) / 2)


def test_translated_body_gives_f_times_shift_over_depth_and_static_geoms_zero(scene):
    shift = np.array([0.03, -0.02])
    flow, valid, depth, geom, model = _flow(scene, ((0, 0, TOP / 2), 0), ((*shift, TOP / 2), 0))
    top = (geom == model.geom("box").id) & np.isclose(depth, HEIGHT - TOP, atol=1e-3)
    assert top.sum() > 200
    # looking down -z from above: image u follows world x, and v (down in the flipped frame) world y
    expected = _focal() * shift / (HEIGHT - TOP)
    assert np.allclose(flow[top], expected, atol=1e-3)
    static = (geom == model.geom("floor").id) | (geom == model.geom("roof").id)
    assert static.sum() > 1000 and np.array_equal(flow[static], np.zeros_like(flow[static]))


def test_rotated_body_gives_the_image_rotation_about_its_centre(scene):
    theta = 12.0
    flow, valid, depth, geom, model = _flow(scene, ((0, 0, TOP / 2), 0), ((0, 0, TOP / 2), theta))
    top = (geom == model.geom("box").id) & np.isclose(depth, HEIGHT - TOP, atol=1e-3)
    v, u = np.nonzero(top)
    c = (RES - 1) / 2  # the box centre sits on the optical axis
    t = np.deg2rad(theta)
    rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    p = np.stack([u - c, v - c], 1)
    expected = p @ rot.T - p
    assert np.abs(expected).max() > 2  # a motion the check can see
    assert np.allclose(flow[v, u], expected, atol=1e-3)


def test_part_moving_behind_another_is_marked_occluded(scene):
    flow, valid, depth, geom, model = _flow(scene, ((0, 0, TOP / 2), 0), ((0.15, 0, TOP / 2), 0))
    model_, data, renderer = scene
    _, geom2, *_ = _snapshot(model_, data, renderer, (0.15, 0, TOP / 2), 0)
    box = geom == model.geom("box").id
    v, u = np.nonzero(box)
    tu, tv = np.round(u + flow[v, u, 0]).astype(int), np.round(v + flow[v, u, 1]).astype(int)
    lands_under_roof = geom2[tv, tu] == model.geom("roof").id
    assert lands_under_roof.sum() > 50 and (~lands_under_roof).sum() > 50
    # away from the roof's edges the mask must be exact: hidden where the roof covers the target
    roof = geom2 == model.geom("roof").id
    inner = np.array([roof[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2].all() or
                      not roof[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2].any() for y, x in zip(tv, tu, strict=True)])
    assert not valid[v, u][lands_under_roof & inner].any()
    assert valid[v, u][~lands_under_roof & inner].all()
