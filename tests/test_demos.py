"""The `demos` stage: MetaWorld construction, rendering, camera matrices, the stage's tables and arrays."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.data import metaworld as mw
from pipeline.data.demos import episode_id, run_demos
from pipeline.data.demos_params import DemosConfig
from pipeline.errors import ConfigError, LangvideoError
from pipeline.io import load_npy, read_table

RES = 48


@pytest.fixture(autouse=True)
def _free_gl_context():
    yield
    mw.close_renderer()


def _tiny(**kw) -> DemosConfig:
    # handle-press succeeds at step ~40, button-press-topdown only at ~70: with 50 steps one of each
    base = dict(tasks=["button-press-topdown-v3", "handle-press-v3"], cameras=["corner"],
                train_seeds={"start": 0, "stop": 1}, resolution=32, max_steps=50, steps_after_success=2,
                workers=2)
    return DemosConfig(**{**base, **kw})


# --- names ----------------------------------------------------------------------------------------

def test_camera_list_is_the_models_camera_list():
    for task in ("door-open-v3", "assembly-v3", "coffee-push-v3"):
        m = mw.make_env(task, "corner", 0, 32).model
        assert sorted(m.camera(i).name for i in range(m.ncam)) == sorted(mw.CAMERAS)
    assert {"corner", "corner2", "corner3"} <= set(mw.CAMERAS)
    assert set(mw.OBJECT_NAMES) == set(mw.TASKS) == set(mw.INSTRUCTIONS) and len(mw.TASKS) == 50


@pytest.mark.parametrize("field, bad, allowed", [("tasks", "door-open-v9", "door-open-v3"),
                                                  ("cameras", "corner9", "corner3")])
def test_unknown_task_or_camera_rejected_before_any_output(tmp_path, field, bad, allowed):
    cfg = _tiny(**{field: [bad]})
    with pytest.raises(ConfigError) as err:
        run_demos(cfg, tmp_path / "demos", tmp_path / "reports")
    msg = str(err.value)
    assert "\n" not in msg and f"'{bad}'" in msg and allowed in msg and f"demos.{field}" in msg
    assert list(tmp_path.iterdir()) == []


def test_cli_unknown_camera_exits_2_with_one_error_line(tmp_path, root):
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["demos"]["cameras"] = ["corner", "cornerX"]
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    args = ["demos", "--params", str(tmp_path / "params.yaml"), "--out", str(tmp_path / "demos"),
            "--reports", str(tmp_path / "reports")]
    proc = subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=root, capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "'cornerX'" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml"]


# --- construction and seeding ---------------------------------------------------------------------

def test_same_seed_same_positions_other_seed_differs():
    a = mw.make_env("basketball-v3", "corner", 3, 32)
    np.random.seed(12345)  # the global RNG must play no part
    b = mw.make_env("basketball-v3", "corner", 3, 32)
    c = mw.make_env("basketball-v3", "corner", 4, 32)
    oa, ob, oc = a.reset(), b.reset(), c.reset()
    assert np.array_equal(oa, ob)
    ball, goal = slice(4, 7), slice(36, 39)  # object position and goal of the goal-observable obs
    assert np.linalg.norm(oa[ball] - oc[ball]) > 1e-3 and np.linalg.norm(oa[goal] - oc[goal]) > 1e-3
    assert np.allclose(oa[ball], a.data.body("bsktball").xpos, atol=1e-6)
    assert np.array_equal(a.reset(), oa)  # positions stay frozen across resets


def test_envs_of_a_task_get_their_own_copy_of_the_compiled_model():
    import mujoco

    a, b = mw.make_env("door-open-v3", "corner", 0, 32), mw.make_env("door-open-v3", "corner", 1, 32)
    assert a.model is not b.model and type(a.env).__name__ == "SawyerDoorEnvV3"
    fresh = mujoco.MjModel.from_xml_path(a.env.fullpath)
    for field in ("geom_size", "geom_rgba", "body_mass", "mesh_vert", "tex_data"):
        assert np.array_equal(getattr(b.model, field), getattr(fresh, field)), field
    door = a.model.body("door").id
    assert not np.array_equal(a.model.body_pos[door], b.model.body_pos[door])  # each seed placed its own door


# --- rendering ------------------------------------------------------------------------------------

def _mask_centroid_row(seg: np.ndarray, sid: int) -> float:
    return float(np.nonzero(seg == sid)[0].mean())


def test_first_frame_has_object_and_gripper_with_metric_depth():
    for task in ("basketball-v3", "door-open-v3"):
        menv = mw.make_env(task, "corner", 0, RES)
        menv.reset()
        rgb, depth, seg = mw.render(menv)
        assert rgb.shape == (RES, RES, 3) and rgb.dtype == np.uint8
        assert depth.shape == (RES, RES) and depth.dtype == np.float32
        assert seg.shape == (RES, RES) and seg.dtype == np.uint8 and set(np.unique(seg)) == {0, 1, 2}
        for sid in (mw.SEG_OBJECT, mw.SEG_GRIPPER):
            d = depth[seg == sid]
            assert d.size >= 2 and d.min() > 0.3 and d.max() < 3.0


def test_one_renderer_serves_every_env_of_a_task_with_identical_frames():
    # renderer_for keys by (task, resolution): env b is drawn by the renderer made from env a's model
    a, b = mw.make_env("door-open-v3", "corner", 0, RES), mw.make_env("door-open-v3", "corner", 1, RES)
    a.reset(), b.reset()
    for _ in range(5):
        b.step(np.array([0.5, -0.5, 0.3, 1.0]))
    assert mw.renderer_for(a) is mw.renderer_for(b)
    shared = mw.render_with_geoms(b)
    own = mw.make_renderer(b.model, RES)
    try:
        rgb, depth, geom = mw.render_frame(own, b.data, "corner")
    finally:
        own.close()
    assert np.array_equal(shared[0], rgb) and np.array_equal(shared[1], depth) and np.array_equal(shared[3], geom)
    assert np.array_equal(mw.render_rgb(b), rgb)
    assert not np.array_equal(mw.render_rgb(a), rgb)  # a's own door and arm, not b's


def test_flipped_frames_are_avdc_upright():
    menv = mw.make_env("handle-press-v3", "corner", 0, RES)
    menv.reset()
    flipped, raw = mw.render(menv), mw.render(menv, flip=False)
    for f, r in zip(flipped, raw, strict=True):
        assert np.array_equal(f, np.flipud(r))
    row_before = _mask_centroid_row(flipped[2], mw.SEG_GRIPPER)
    for _ in range(15):
        menv.step(np.array([0, 0, 1, 0], np.float32))  # raise the hand
    row_after = _mask_centroid_row(mw.render(menv)[2], mw.SEG_GRIPPER)
    assert row_after < row_before - 1  # world up is image up in the flipped frame


def test_camera_matrices_lift_object_pixels_onto_the_ball():
    menv = mw.make_env("basketball-v3", "corner", 0, RES)
    menv.reset()
    _, depth, seg = mw.render(menv)
    K, cam_to_world = mw.camera_matrices(menv)
    f = 0.5 * RES / np.tan(np.deg2rad(45.0) / 2)  # MetaWorld's corner camera has fovy 45°
    assert np.allclose(K, [[f, 0, 23.5], [0, f, 23.5], [0, 0, 1]])
    centre = menv.data.body("bsktball").xpos.copy()
    radius = float(menv.model.geom("objGeom").size[0])
    v, u = np.nonzero(seg == mw.SEG_OBJECT)
    pts = mw.pixel_to_world(np.stack([u, v], 1), depth[v, u], K, cam_to_world)
    assert np.all(np.linalg.norm(pts - centre, axis=1) < radius + 0.01)  # visible points lie on the sphere
    (uc, vc), zc = (x[0] for x in mw.world_to_pixel(centre[None], K, cam_to_world))
    assert seg[round(vc), round(uc)] == mw.SEG_OBJECT and 0.3 < zc < 3.0
    uv_back, _ = mw.world_to_pixel(pts, K, cam_to_world)
    assert np.allclose(uv_back, np.stack([u, v], 1), atol=1e-6)


def menv_geoms(task: str) -> int:
    return mw.make_env(task, "corner", 0, 32).model.ngeom


# --- the stage ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    """The tiny stage twice with the same params but a different number of workers."""
    base = tmp_path_factory.mktemp("demos")
    cfg = _tiny()
    metrics = run_demos(cfg, base / "a" / "demos", base / "a" / "reports")
    run_demos(cfg.model_copy(update={"workers": 1}), base / "b" / "demos", base / "b" / "reports")
    return cfg, base, metrics


def test_tiny_run_tables_and_arrays(tiny_runs):
    cfg, base, metrics = tiny_runs
    out = base / "a" / "demos"
    episodes = read_table(out / "episodes.parquet", "episodes").to_pylist()
    steps = [s for s in read_table(out / "steps.parquet", "steps").to_pylist()
             if s["episode_id"] == episode_id("handle-press-v3", "corner", 0)]
    # the failed button-press-topdown episodes are counted but not written; one kept episode per split
    kept = [episode_id("handle-press-v3", "corner", s) for s in (0, 100, 200)]
    assert [e["episode_id"] for e in episodes] == kept and [e["split"] for e in episodes] == ["train", "val", "test"]
    assert sorted(p.name for p in (out / "episodes").iterdir()) == kept
    ep = episodes[0]
    n = ep["num_steps"]
    assert ep["success"] and n == ep["first_success_step"] + 1 + cfg.steps_after_success
    assert ep["instruction"] == "press the handle down" and ep["object_name"] == "handle_link"
    assert [s["step"] for s in steps] == list(range(n))
    assert [s["success"] for s in steps].index(True) == ep["first_success_step"]
    folder = out / "episodes" / ep["episode_id"]
    shapes = {"rgb": ((n + 1, 32, 32, 3), "uint8"), "depth": ((n + 1, 32, 32), "float32"),
              "seg": ((n + 1, 32, 32), "uint8"), "geom": ((n + 1, 32, 32), "int16"),
              "poses": ((n + 1, menv_geoms("handle-press-v3"), 3, 4), "float64"), "cameras": ((n + 1, 4, 4), "float64")}
    for name, (shape, dtype) in shapes.items():
        assert load_npy(folder / f"{name}.npy", dtype=dtype).shape == shape
    seg0 = load_npy(folder / "seg.npy")[0]
    assert (seg0 == 1).any() and (seg0 == 2).any()
    geom0 = load_npy(folder / "geom.npy")[0]  # the geom-id segmentation maps onto the three classes
    menv0 = mw.make_env("handle-press-v3", "corner", 0, 32)
    assert np.array_equal(np.where(geom0 >= 0, menv0.seg_lut[np.clip(geom0, 0, None)], 0), seg0)
    cam = json.loads((folder / "camera.json").read_text())
    menv = mw.make_env("handle-press-v3", "corner", 0, 32)
    obs = menv.reset()
    K, cam_to_world = mw.camera_matrices(menv)
    assert cam["camera"] == "corner" and cam["resolution"] == 32
    assert np.allclose(cam["K"], K) and np.allclose(cam["cam_to_world"], cam_to_world)
    # obs is the observation before the action: replaying the stored actions reproduces every row
    for s in steps:
        assert np.array_equal(np.asarray(s["obs"], np.float32), obs.astype(np.float32))
        obs, reward, success, _ = menv.step(np.asarray(s["action"], np.float32))
        assert np.float32(reward) == np.float32(s["reward"]) and success == s["success"]
    assert metrics["episodes_attempted"] == 6 and metrics["episodes_kept"] == 3
    assert metrics["episodes_kept_by_split"] == {"train": 1, "val": 1, "test": 1, "pretrain": 0}
    assert metrics["success_rate"] == {"button-press-topdown-v3": 0.0, "handle-press-v3": 1.0}
    assert metrics["success_overall"] == 0.5
    assert np.array_equal(load_npy(folder / "cameras.npy")[0], cam_to_world)
    assert json.loads((base / "a" / "reports" / "timings" / "demos.json").read_text())["render_fps"] > 0
    report = json.loads((base / "a" / "reports" / "demos.json").read_text())
    assert report["cameras"] == ["corner"] and report["resolution"] == 32
    assert "| handle-press-v3 |" in (base / "a" / "reports" / "demos.md").read_text()


def test_tiny_run_is_byte_identical_across_runs(tiny_runs):
    _, base, _ = tiny_runs
    a, b = base / "a" / "demos", base / "b" / "demos"
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    # 2 tables + 3 episodes × (6 arrays + camera.json) + marker
    assert len(files) == 24 and files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for rel in files:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    assert not any(p.name.endswith(".partial") for p in Path(base / "a").iterdir())


def test_keep_failed_writes_the_truncated_episode(tmp_path):
    cfg = _tiny(tasks=["button-press-topdown-v3"], keep_failed=True, max_steps=10)
    run_demos(cfg, tmp_path / "demos", tmp_path / "reports")
    ep, *held_out = read_table(tmp_path / "demos" / "episodes.parquet", "episodes").to_pylist()
    assert [e["split"] for e in held_out] == ["val", "test"]
    assert not ep["success"] and ep["first_success_step"] == -1 and ep["num_steps"] == 10
    assert load_npy(tmp_path / "demos" / "episodes" / ep["episode_id"] / "rgb.npy").shape[0] == 11


# --- bad input ------------------------------------------------------------------------------------

@pytest.mark.parametrize("field, value, message", [
    ("tasks", [], "tasks.*at least 1 item"), ("cameras", [], "cameras.*at least 1 item"),
    ("tasks", ["door-open-v3", "hammer-v3", "door-open-v3"], "door-open-v3 more than once"),
    ("cameras", ["corner", "corner"], "corner more than once")])
def test_empty_or_repeated_tasks_and_cameras_are_one_line_errors(tmp_path, root, field, value, message):
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["demos"][field] = value
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    args = ["demos", "--params", str(tmp_path / "params.yaml"), "--out", str(tmp_path / "demos")]
    proc = subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=root, capture_output=True, text=True)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and f"demos.{field}" in lines[0]
    assert re.search(message, lines[0]), lines[0]
    assert not (tmp_path / "demos").exists()


def test_every_demo_failing_is_an_error_with_no_output(tmp_path):
    cfg = _tiny(tasks=["button-press-topdown-v3"], max_steps=10)  # the expert needs ~70 steps
    with pytest.raises(LangvideoError, match="the expert failed every training episode.*keep_failed"):
        run_demos(cfg, tmp_path / "demos", tmp_path / "reports")
    assert list(tmp_path.iterdir()) == []


def test_pretrain_videos_must_be_other_tasks_named_once():
    with pytest.raises(ValueError, match="pretrain.tasks handle-press-v3 are also in tasks"):
        _tiny(pretrain={"tasks": ["handle-press-v3"]})
    with pytest.raises(ValueError, match="pretrain.cameras lists corner more than once"):
        _tiny(pretrain={"tasks": ["reach-v3"], "cameras": ["corner", "corner"]})
    with pytest.raises(ConfigError, match="demos.pretrain.tasks: unknown MetaWorld task 'reach-v9'"):
        from pipeline.data.demos import episode_specs

        episode_specs(_tiny(pretrain={"tasks": ["reach-v9"]}))
