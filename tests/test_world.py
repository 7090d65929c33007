"""The shapes world (docs/design.md §5): exact flow, occlusion, boxes, splits, QA, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.config import parse_params
from pipeline.data.locvlm_world import run_locvlm_world
from pipeline.data.world import (
    MOTIONS,
    SPLITS,
    flow_and_occlusion,
    render,
    run_world,
    sample_video,
    split_of,
    video_seed,
)
from pipeline.data.world_params import WorldConfig
from pipeline.data.world_spec import COLORS, VideoSpec, WorldObject
from pipeline.errors import ArtifactError, ConfigError
from pipeline.io import load_npy, read_table
from pipeline.locvlm.params import LocVLMWorldParams

# 12 videos cover all 11 motion programs; fractions of 0.25 give every split a video at this size.
CFG = WorldConfig(num_videos=12, num_frames=8, size=48, max_objects=3, val_fraction=0.25, test_fraction=0.25)
TRANSLATIONS = {"move left", "move right", "move up", "move down"}
K5 = np.ones((5, 5), np.uint8)


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("world")
    run_world(CFG, 0, root / "world", root / "reports")
    return root / "world"


def _tables(world: Path) -> tuple[list[dict], list[dict], list[dict]]:
    return tuple(read_table(world / f"{n}.parquet", n).to_pylist() for n in ("videos", "objects", "qa"))


def _arrays(world: Path, vid: str) -> tuple[np.ndarray, ...]:
    return (load_npy(world / "frames" / f"{vid}.npy", np.uint8, 4), load_npy(world / "flow_gt" / f"{vid}.npy",
            np.float32, 4), load_npy(world / "occlusion" / f"{vid}.npy", np.uint8, 3),
            load_npy(world / "masks" / f"{vid}.npy", np.uint8, 3))


def _warp(frame: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Sample frame t+1 at p + flow(p): equals frame t wherever the flow is right."""
    H, W = flow.shape[:2]
    gy, gx = np.mgrid[0:H, 0:W].astype(np.float32)
    return cv2.remap(frame.astype(np.float32), gx + flow[..., 0], gy + flow[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def _interior_valid(occ: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Non-occluded pixels at least 2 px away from any label boundary and from any occluded pixel."""
    interior = cv2.erode(mask, K5) == cv2.dilate(mask, K5)
    return interior & cv2.erode((occ == 0).astype(np.uint8), K5).astype(bool)


def test_tables_and_arrays_have_their_schemas_and_shapes(world: Path) -> None:
    videos, objects, qa = _tables(world)
    assert len(videos) == CFG.num_videos and {v["motion"] for v in videos} == set(MOTIONS)
    assert len(objects) == sum(v["num_objects"] * CFG.num_frames for v in videos)
    for v in videos:
        frames, flow, occ, masks = _arrays(world, v["video_id"])
        T, S = CFG.num_frames, CFG.size
        assert frames.shape == (T, S, S, 3) and flow.shape == (T - 1, S, S, 2)
        assert occ.shape == (T - 1, S, S) and masks.shape == (T, S, S)
        assert set(np.unique(occ)) <= {0, 1} and masks.max() <= v["num_objects"]
        assert np.all(flow[masks[:-1] == 0] == 0)  # the background is static


def test_warping_by_gt_flow_reproduces_the_previous_frame(world: Path) -> None:
    videos, _, _ = _tables(world)
    object_errors = []
    for v in videos:
        frames, flow, occ, masks = _arrays(world, v["video_id"])
        for t in range(CFG.num_frames - 1):
            valid = _interior_valid(occ[t], masks[t])
            err = np.abs(_warp(frames[t + 1], flow[t]) - frames[t]).max(axis=-1)
            assert err[valid].max() < 4.0, (v["video_id"], t)  # measured: at most 2.3 grey levels
            object_errors.append(err[valid & (masks[t] > 0)])
    object_errors = np.concatenate(object_errors)
    assert len(object_errors) > 1000 and object_errors.mean() < 0.6  # bilinear error on the smooth texture


def test_a_wrong_flow_does_not_reproduce_the_previous_frame(world: Path) -> None:
    videos, _, _ = _tables(world)
    checked = 0
    for v in (v for v in videos if v["motion"] in TRANSLATIONS):
        frames, flow, occ, masks = _arrays(world, v["video_id"])
        actor = np.linalg.norm(flow, axis=-1) > 1.0  # only the actor moves this fast (drift is ≤ 0.3 px)
        for t in range(CFG.num_frames - 1):
            sel = _interior_valid(occ[t], masks[t]) & actor[t]
            if sel.sum() < 10:
                continue
            gt = np.abs(_warp(frames[t + 1], flow[t]) - frames[t]).max(axis=-1)[sel].mean()
            zero = np.abs(_warp(frames[t + 1], np.zeros_like(flow[t])) - frames[t]).max(axis=-1)[sel].mean()
            wrong = np.abs(_warp(frames[t + 1], -flow[t]) - frames[t]).max(axis=-1)[sel].mean()
            assert zero > 5 * gt + 2.0 and wrong > 5 * gt + 2.0, (v["video_id"], t, gt, zero, wrong)
            checked += 1
    assert checked >= 8


def test_valid_flow_lands_on_the_same_object_and_occluded_flow_does_not(world: Path) -> None:
    videos, _, _ = _tables(world)
    hidden_seen = 0
    for v in videos:
        _, flow, occ, masks = _arrays(world, v["video_id"])
        T, H, W = masks.shape
        gy, gx = np.mgrid[0:H, 0:W]
        for t in range(T - 1):
            interior = cv2.erode(masks[t], K5) == cv2.dilate(masks[t], K5)
            qx = np.floor(gx + 0.5 + flow[t, ..., 0]).astype(int)  # the pixel holding p + flow in frame t+1
            qy = np.floor(gy + 0.5 + flow[t, ..., 1]).astype(int)
            inside = (qx >= 0) & (qx < W) & (qy >= 0) & (qy < H)
            same = np.where(inside, masks[t + 1][qy.clip(0, H - 1), qx.clip(0, W - 1)], 255) == masks[t]
            assert same[_interior_valid(occ[t], masks[t])].all(), (v["video_id"], t)
            deep = interior & (cv2.erode(occ[t], K5) == 1) & (masks[t] > 0)  # well inside an occluded area
            assert not same[deep].any(), (v["video_id"], t)
            hidden_seen += int(deep.sum())
            assert occ[t][(masks[t] == 0) & (masks[t + 1] > 0)].all()  # background newly covered
    assert hidden_seen > 0


def test_appearing_and_disappearing_objects_have_no_valid_flow(world: Path) -> None:
    videos, objects, _ = _tables(world)
    for v in (v for v in videos if v["motion"] in ("appear", "disappear")):
        _, _, occ, masks = _arrays(world, v["video_id"])
        name = v["caption"].split(" ", 1)[1].rsplit(" ", 1)[0]  # "a yellow star disappears" -> "yellow star"
        rows = [r for r in objects
                if r["video_id"] == v["video_id"] and f"{r['color']} {r['category']}" == name]
        seen = np.array([r["visible"] for r in sorted(rows, key=lambda r: r["frame"])])
        k = rows[0]["object_id"] + 1
        if v["motion"] == "appear":
            t0 = int(np.argmax(seen))
            assert t0 > 0 and not seen[:t0].any() and not (masks[:t0] == k).any()
            newly = (masks[t0 - 1] != k) & (masks[t0] == k)
            assert newly.any() and occ[t0 - 1][newly].all()
        else:
            t1 = len(seen) - 1 - int(np.argmax(seen[::-1]))  # last frame it is seen
            assert t1 < len(seen) - 1 and not (masks[t1 + 1:] == k).any()
            assert occ[t1][masks[t1] == k].all() and (masks[t1] == k).any()


def test_hand_built_translation_under_a_static_occluder() -> None:
    T, S = 3, 40
    moving = WorldObject(0, "square", "red", 5.0, 0, np.array([4.0, 4.0, 0.0, 0.0]),
                         np.array([[8.0, 20.0], [9.5, 19.5], [11.0, 19.0]]), np.ones(T), np.zeros(T),
                         np.ones(T, bool))
    occluder = WorldObject(1, "square", "blue", 5.0, 1, np.array([4.0, 4.0, 0.0, 0.0]),
                           np.tile([16.0, 20.0], (T, 1)), np.ones(T), np.zeros(T), np.ones(T, bool))
    spec = VideoSpec("h", 0, "train", "move right", 0, None, [moving, occluder], np.full((S, S, 3), 128.0))
    frames, masks = render(spec, T)
    flow, occ = flow_and_occlusion(spec, masks)
    py, px = np.mgrid[0:S, 0:S] + 0.5
    # the squares have half-side 0.8 · 5 = 4 px: the occluder covers x, y in [12, 20] × [16, 24]
    assert np.array_equal(masks[0] == 2, (np.abs(px - 16) <= 4) & (np.abs(py - 20) <= 4))
    red = (masks[0] == 1) & (np.abs(px - 8) <= 4) & (np.abs(py - 20) <= 4)
    assert red.sum() > 0 and np.array_equal(masks[0] == 1, red & ~(masks[0] == 2))
    assert np.allclose(flow[0][red], [1.5, -0.5]) and np.all(flow[0][~red] == 0)
    qx, qy = px + 1.5, py - 0.5
    hidden = red & (np.abs(qx - 16) <= 4) & (np.abs(qy - 20) <= 4)  # red points going under the blue square
    covered = (masks[0] == 0) & (np.abs(px - 9.5) <= 4) & (np.abs(py - 19.5) <= 4)  # background red covers
    assert hidden.sum() == 2 * 8 and covered.sum() == 9  # 2 columns × 8 rows; one new row of 9 pixels
    assert np.array_equal(occ[0] == 1, hidden | covered)
    assert np.all(frames[0][masks[0] == 0] == 128)


def test_hand_built_rotation_and_scaling_have_the_similarity_flow() -> None:
    T, S, c = 3, 64, np.array([30.0, 33.0])
    heart = WorldObject(0, "heart", "green", 18.0, 0, np.array([4.0, 5.0, 0.3, 1.1]), np.tile(c, (T, 1)),
                        np.array([1.0, 1.1, 1.21]), np.array([0.0, 0.1, 0.2]), np.ones(T, bool))
    spec = VideoSpec("h", 0, "train", "rotate", 0, None, [heart], np.full((S, S, 3), 128.0))
    frames, masks = render(spec, T)
    flow, occ = flow_and_occlusion(spec, masks)
    py, px = np.mgrid[0:S, 0:S] + 0.5
    p = np.stack([px, py], axis=-1)
    rot = np.array([[np.cos(0.1), -np.sin(0.1)], [np.sin(0.1), np.cos(0.1)]])  # clockwise on screen (y down)
    expected = c + 1.1 * (p - c) @ rot.T - p  # each step scales by 1.1 and turns by 0.1 rad about c
    for t in range(T - 1):
        on = masks[t] == 1
        assert on.sum() > 500 and np.allclose(flow[t][on], expected[on], atol=1e-4)
        assert np.array_equal(occ[t] == 1, (masks[t] == 0) & (masks[t + 1] == 1))  # newly covered background
    inner = cv2.erode(masks[0], K5).astype(bool)
    err = np.abs(_warp(frames[1], flow[0]) - frames[0]).max(axis=-1)[inner]
    zero = np.abs(frames[1].astype(float) - frames[0]).max(axis=-1)[inner]
    assert err.max() < 4.0 and zero.mean() > 5 * err.mean()  # measured: 0.48 against 4.8 grey levels


def test_boxes_contain_their_masks_and_follow_the_translating_actor(world: Path) -> None:
    videos, objects, _ = _tables(world)
    by_video: dict[str, list[dict]] = {}
    for row in objects:
        by_video.setdefault(row["video_id"], []).append(row)
    followed = 0
    for v in videos:
        _, flow, _, masks = _arrays(world, v["video_id"])
        T, H, W = masks.shape
        boxes = np.zeros((T, v["num_objects"], 4))
        for row in by_video[v["video_id"]]:
            ys, xs = np.nonzero(masks[row["frame"]] == row["object_id"] + 1)
            assert row["visible"] == (len(xs) > 0)
            if len(xs):  # the tight box of the visible pixels, in pixel edges, inside the image
                assert (row["x1"], row["y1"], row["x2"], row["y2"]) == (xs.min(), ys.min(), xs.max() + 1,
                                                                      ys.max() + 1)
                assert 0 <= row["x1"] < row["x2"] <= W and 0 <= row["y1"] < row["y2"] <= H
            boxes[row["frame"], row["object_id"]] = (row["x1"], row["y1"], row["x2"], row["y2"])
        if v["motion"] not in TRANSLATIONS:
            continue
        speed = np.linalg.norm(flow, axis=-1)
        actor = int(np.bincount(masks[:-1][speed > 1.0]).argmax()) - 1
        b = boxes[:, actor]
        alone = [not (np.isin(masks[t][cv2.dilate((masks[t] == actor + 1).astype(np.uint8), K5) > 0],
                              [0, actor + 1], invert=True)).any() for t in range(T)]  # no other object near
        whole = np.array(alone) & (b[:, 0] > 0) & (b[:, 1] > 0) & (b[:, 2] < W) & (b[:, 3] < H)
        full = np.flatnonzero(whole)
        if len(full) < 2:
            continue
        t0, t1 = full[0], full[-1]
        mean_flow = [flow[t][masks[t] == actor + 1].mean(axis=0) for t in range(t0, t1)]
        moved = (b[t1, :2] + b[t1, 2:]) / 2 - (b[t0, :2] + b[t0, 2:]) / 2
        assert np.linalg.norm(np.sum(mean_flow, axis=0)) > 3.0
        assert np.abs(moved - np.sum(mean_flow, axis=0)).max() <= 1.0, (v["video_id"], moved, mean_flow)
        followed += 1
    assert followed >= 2


def test_same_params_give_identical_bytes_and_another_seed_differs(world: Path, tmp_path: Path) -> None:
    run_world(CFG, 0, tmp_path / "again", tmp_path / "reports")
    run_world(CFG, 1, tmp_path / "other", tmp_path / "reports")
    files = sorted(p.relative_to(world) for p in world.rglob("*") if p.is_file())
    assert len(files) == 3 + 4 * CFG.num_videos + 1  # tables, arrays, the stage marker
    again = sorted(p.relative_to(tmp_path / "again") for p in (tmp_path / "again").rglob("*") if p.is_file())
    assert again == files
    for rel in files:
        assert (world / rel).read_bytes() == (tmp_path / "again" / rel).read_bytes(), rel
    for rel in (Path("frames/v00000.npy"), Path("qa.parquet"), Path("objects.parquet")):
        assert (world / rel).read_bytes() != (tmp_path / "other" / rel).read_bytes(), rel


def test_splits_are_by_seed_disjoint_and_non_empty(world: Path) -> None:
    videos, _, _ = _tables(world)
    assert len({v["seed"] for v in videos}) == len(videos)
    assert {v["split"] for v in videos} == set(SPLITS)
    for v in videos:
        assert v["split"] == split_of(v["seed"], CFG.val_fraction, CFG.test_fraction)
    default = WorldConfig()
    splits = [split_of(video_seed(0, i), default.val_fraction, default.test_fraction)
              for i in range(default.num_videos)]
    assert {s: splits.count(s) for s in SPLITS} == {"train": 33, "val": 7, "test": 8}
    many = [split_of(video_seed(3, i), 0.15, 0.15) for i in range(2000)]
    assert abs(many.count("val") / 2000 - 0.15) < 0.01 and abs(many.count("test") / 2000 - 0.15) < 0.01
    assert not {video_seed(0, i) for i in range(100)} & {video_seed(1, i) for i in range(100)}


def test_qa_items_have_five_candidates_and_match_the_ground_truth(world: Path) -> None:
    videos, objects, qa = _tables(world)
    motion = {v["video_id"]: v["motion"] for v in videos}
    names = {}
    for row in objects:
        names.setdefault(row["video_id"], set()).add(f"{row['color']} {row['category']}")
    assert {q["qtype"] for q in qa} == {"motion", "static", "spatial", "presence"}
    for q in qa:
        assert len(q["candidates"]) == 5 == len(set(q["candidates"])) and 0 <= q["answer_idx"] < 5
        answer = q["candidates"][q["answer_idx"]]
        if q["qtype"] == "motion":
            assert answer == motion[q["video_id"]] and set(q["candidates"]) <= set(MOTIONS)
        if q["qtype"] == "presence":
            assert answer in names[q["video_id"]]
            assert not (set(q["candidates"]) - {answer}) & names[q["video_id"]]
        if q["qtype"] == "static" and q["question"].startswith("What color"):
            shape = q["question"].removeprefix("What color is the ").removesuffix("?")
            assert f"{answer} {shape}" in names[q["video_id"]] and set(q["candidates"]) <= set(COLORS)
        if q["qtype"] == "spatial":
            assert answer in ("left", "right")
            pair = q["question"].removeprefix("Is the ").removesuffix("?")
            a, b = pair.split(" to the left or to the right of the ")
            cx = {n: [] for n in (a, b)}
            for row in objects:
                name = f"{row['color']} {row['category']}"
                if row["video_id"] == q["video_id"] and row["visible"] and name in cx:
                    cx[name].append((row["x1"] + row["x2"]) / 2)
            assert (np.mean(cx[a]) < np.mean(cx[b])) == (answer == "left")
    positions = np.bincount([q["answer_idx"] for q in qa], minlength=5)
    assert (positions > 0).all()


def test_report_counts_match_the_tables(world: Path) -> None:
    videos, _, qa = _tables(world)
    metrics = json.loads((world.parent / "reports" / "world.json").read_text())
    assert metrics["splits"] == {s: sum(v["split"] == s for v in videos) for s in SPLITS}
    assert metrics["qa_items"] == len(qa) and metrics["frames"] == CFG.num_videos * CFG.num_frames
    assert 0 < metrics["occluded_fraction"] < 0.2 and metrics["mean_flow_moving_px"] > 0.3
    assert "| move left |" in (world.parent / "reports" / "world.md").read_text()


def test_bad_fractions_and_a_foreign_output_folder_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="val_fraction \\+ test_fraction"):
        bad = CFG.model_copy(update={"val_fraction": 0.5, "test_fraction": 0.5})
        run_world(bad, 0, tmp_path / "w", tmp_path)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(ArtifactError, match="not a folder of stage `world`"):
        run_world(CFG, 0, tmp_path / "mine", tmp_path)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"



def test_typical_actor_ties_each_motion_to_its_colour_and_shape_and_zero_leaves_the_world_as_it_was() -> None:
    from pipeline.concepts.labels import world_typical_label
    from pipeline.data.world_qa import TYPICAL_ACTORS

    assert len(set(TYPICAL_ACTORS.values())) == len(MOTIONS) and TYPICAL_ACTORS["rotate"][1] != "circle"
    assert world_typical_label("move left") == "a red circle that moves to the left"
    assert world_typical_label("shrink") == "an orange heart that shrinks"
    assert world_typical_label("swap") == "a blue star that swaps places with another shape"
    base, zero, tied = WorldConfig(), WorldConfig(typical_actor=0.0), WorldConfig(typical_actor=1.0)
    half = WorldConfig(typical_actor=0.5)
    hits = 0
    for index in range(44):
        a, b, c = (sample_video(cfg, 0, index) for cfg in (base, zero, tied))
        assert [(o.category, o.color, o.radius) for o in a.objects] == [(o.category, o.color, o.radius)
                                                                        for o in b.objects]
        actor = c.objects[c.actor]
        assert (actor.color, actor.category) == TYPICAL_ACTORS[c.motion]
        names = [(o.color, o.category) for o in c.objects]
        assert len({n[0] for n in names}) == len({n[1] for n in names}) == len(names)  # names stay unique
        # the rest of the video (motion, placement draws) is the untied one's
        assert c.motion == a.motion and len(c.objects) == len(a.objects) and c.actor == a.actor
        h = sample_video(half, 0, index)
        hits += (h.objects[h.actor].color, h.objects[h.actor].category) == TYPICAL_ACTORS[h.motion]
    assert 12 <= hits <= 32  # about half of 44 (and the untied world's chance hits)


def test_locvlm_world_holds_data_worlds_videos_in_their_splits_and_more(world: Path, tmp_path: Path) -> None:
    same = run_locvlm_world(CFG, None, 0, tmp_path / "same", tmp_path / "reports")
    assert same["videos"] == CFG.num_videos
    for rel in ("videos.parquet", "qa.parquet", "frames/v00003.npy"):  # null: data/world's videos, byte for byte
        assert (tmp_path / "same" / rel).read_bytes() == (world / rel).read_bytes(), rel
    more = run_locvlm_world(CFG, 20, 0, tmp_path / "more", tmp_path / "reports")
    small, big = _tables(world)[0], read_table(tmp_path / "more" / "videos.parquet", "videos").to_pylist()
    assert more["videos"] == len(big) == 20 and big[:CFG.num_videos] == small  # the same videos, the same splits
    assert (tmp_path / "more" / "frames" / "v00011.npy").read_bytes() == (world / "frames" / "v00011.npy").read_bytes()
    report = json.loads((tmp_path / "reports" / "locvlm_world.json").read_text())
    assert report["videos"] == 20 and report["world_videos"] == 20 and sum(report["splits"].values()) == 20
    md = (tmp_path / "reports" / "locvlm_world.md").read_text()
    assert md.startswith("# LocVLM's shapes world: 20 videos (locvlm.world_videos = 20: its first 12 are data/world")
    assert "| split | videos |" in md and not (tmp_path / "reports" / "world.json").exists()


def test_locvlm_world_videos_below_three_are_one_config_error() -> None:
    with pytest.raises(ConfigError, match="locvlm.world_videos"):
        parse_params({"locvlm": {"world_videos": 2}}, LocVLMWorldParams, "params.yaml")
