"""Stage boxes: the colour / shape detector on world frames with known boxes, segmentation boxes, the static-object
filter of §4.5.4 on synthetic tracks, precision / recall by hand, OWL-ViT from a tiny random folder, the stage on
a tiny world, and a corrupt boxes table refused with a clear message."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.boxes.detect import (
    ColourShapeDetector,
    Detection,
    OwlViTDetector,
    box_iou,
    classify_shape,
    demo_category,
    precision_recall,
    segmentation_boxes,
    static_box,
)
from pipeline.boxes.params import BoxesConfig
from pipeline.boxes.stage import WORLD_CATEGORIES, run_boxes
from pipeline.data.boxes import read_boxes
from pipeline.data.videos import uniform_frames
from pipeline.data.world import boxes_from_masks, render, run_world, sample_video
from pipeline.data.world_params import WorldConfig
from pipeline.data.world_spec import CATEGORIES, shape_inside
from pipeline.errors import ArtifactError


def test_box_iou_and_precision_recall_by_hand():
    assert box_iou((0, 0, 2, 2), (1, 1, 3, 3)) == pytest.approx(1 / 7)
    truth = [[Detection("red circle", (0, 0, 10, 10), 1), Detection("blue star", (20, 20, 30, 30), 1)]]
    dets = [[Detection("red circle", (1, 1, 10, 10), 0.9),   # IoU 0.81: a true positive
             Detection("blue star", (25, 25, 35, 35), 0.8),  # IoU 25/175: a false positive, the star missed
             Detection("red circle", (0, 0, 10, 10), 0.5)]]  # a duplicate: false positive
    assert precision_recall(dets, truth) == {"precision": 1 / 3, "recall": 1 / 2, "true_positives": 1,
                                             "false_positives": 2, "false_negatives": 1}


def test_every_unit_shape_is_told_apart_when_rotated():
    v = (np.arange(48) + 0.5) / 48 * 2.4 - 1.2
    vx, vy = np.meshgrid(v, v)
    a = np.deg2rad(25)
    rx, ry = np.cos(a) * vx + np.sin(a) * vy, -np.sin(a) * vx + np.cos(a) * vy
    for c in CATEGORIES:
        got, iou = classify_shape(shape_inside(c, rx, ry))
        assert got == c and iou > 0.85


def test_the_detector_finds_the_world_objects_with_their_exact_boxes():
    cfg = WorldConfig(num_videos=12, num_frames=4)
    dets, truth = [], []
    for i in range(12):
        spec = sample_video(cfg, 0, i)
        frames, masks = render(spec, cfg.num_frames)
        boxes, visible = boxes_from_masks(masks, len(spec.objects))
        for t in range(cfg.num_frames):
            dets.append(ColourShapeDetector()(frames[t]))
            truth.append([Detection(o.name, tuple(boxes[t, k]), 1) for k, o in enumerate(spec.objects)
                          if visible[t, k]])
    pr = precision_recall(dets, truth)
    assert pr["precision"] >= 0.9 and pr["recall"] >= 0.9, pr


def test_segmentation_boxes_of_the_task_object_and_the_gripper():
    seg = np.zeros((16, 16), np.uint8)
    seg[2:5, 3:9] = 1
    seg[10:12, 10:16] = 2
    assert segmentation_boxes(seg, "door_link") == [Detection("door", (3, 2, 9, 5), 1.0),
                                                    Detection("gripper", (10, 10, 16, 12), 1.0)]
    assert [d.category for d in segmentation_boxes(seg, "drawer_link")] == ["drawer", "gripper"]
    assert demo_category("leverbody") == "lever" and demo_category("RoundNut") == "nut"
    assert demo_category("WindowHandle_link2") == "window handle"
    with pytest.raises(ArtifactError, match="no category name; add it to pipeline.boxes.detect.DEMO_OBJECTS"):
        segmentation_boxes(seg, "_42")


def test_the_static_object_filter_on_synthetic_tracks():
    jitter = [(10 + d, 10, 20 + d, 20) for d in (0, 2, 4, 2, 0)]  # centre within 2.4 px of its mean
    assert static_box(jitter) == pytest.approx((11.6, 10, 21.6, 20))
    moving = [(10 + 3 * t, 10, 20 + 3 * t, 20) for t in range(8)]  # 10.5 px from the mean at the ends
    assert static_box(moving) is None
    assert static_box([(1, 2, 3, 4)]) == (1, 2, 3, 4)  # seen on one sampled frame only: static
    assert static_box([]) is None
    assert uniform_frames(16, 8) == [0, 2, 4, 6, 9, 11, 13, 15] and uniform_frames(5, 8) == [0, 1, 2, 3, 4]


def _tiny_owlvit(folder):
    from tokenizers.pre_tokenizers import ByteLevel
    from transformers import (
        CLIPTokenizer,
        OwlViTConfig,
        OwlViTForObjectDetection,
        OwlViTImageProcessor,
        OwlViTProcessor,
    )

    chars = sorted(ByteLevel.alphabet())  # every byte's character: no word falls out of this vocabulary
    vocab = {t: i for i, t in enumerate(chars + [c + "</w>" for c in chars] + ["<|startoftext|>", "<|endoftext|>"])}
    (folder / "vocab.json").write_text(json.dumps(vocab))
    (folder / "merges.txt").write_text("#version: 0.2\n")
    tokenizer = CLIPTokenizer(str(folder / "vocab.json"), str(folder / "merges.txt"), model_max_length=24)
    images = OwlViTImageProcessor(size={"height": 32, "width": 32}, crop_size={"height": 32, "width": 32})
    OwlViTProcessor(image_processor=images, tokenizer=tokenizer).save_pretrained(folder)
    config = OwlViTConfig(
        text_config={"vocab_size": len(vocab), "hidden_size": 16, "intermediate_size": 32, "num_hidden_layers": 1,
                     "num_attention_heads": 2, "max_position_embeddings": 32,
                     "bos_token_id": vocab["<|startoftext|>"], "eos_token_id": vocab["<|endoftext|>"],
                     "pad_token_id": vocab["<|endoftext|>"]},
        vision_config={"hidden_size": 16, "intermediate_size": 32, "num_hidden_layers": 1, "num_attention_heads": 2,
                       "image_size": 32, "patch_size": 8}, projection_dim=16)
    OwlViTForObjectDetection(config).save_pretrained(folder)


def test_owlvit_from_a_tiny_random_folder_falls_back_to_lower_thresholds(tmp_path):
    import torch

    torch.manual_seed(0)
    _tiny_owlvit(tmp_path)
    detector = OwlViTDetector(tmp_path)
    frame = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    dets = detector(frame, ["red circle", "blue star"])
    # an untrained model scores every box near its logit sigmoid: each query keeps the boxes of the first
    # threshold any of its boxes reaches, all inside the frame
    assert dets and {d.category for d in dets} <= {"red circle", "blue star"}
    for d in dets:
        assert 0 <= d.box[0] <= d.box[2] <= 64 and 0 <= d.box[1] <= d.box[3] <= 48
    for q in {d.category for d in dets}:  # the first threshold the query's best box reaches, and no lower one
        scores = [d.score for d in dets if d.category == q]
        first = next(t for t in (0.5, 0.1, 0.05) if max(scores) >= t)
        assert min(scores) >= first
    with pytest.raises(ArtifactError, match="no OWL-ViT checkpoint"):
        OwlViTDetector(tmp_path / "missing")


@pytest.fixture(scope="module")
def tiny_boxes(tmp_path_factory):
    root = tmp_path_factory.mktemp("boxes")
    run_world(WorldConfig(num_videos=8, num_frames=8), 0, root / "world", root / "reports")
    metrics = run_boxes(BoxesConfig(frames=4, demos=False), root / "world", None, root / "boxes", root / "reports")
    return root, metrics


def test_the_stage_writes_boxes_absent_categories_and_static_objects(tiny_boxes):
    root, m = tiny_boxes
    rows, videos = read_boxes(root / "boxes")
    assert len(videos) == 8 and m["world"]["frames"] == 32 and m["world"]["recall"] >= 0.85
    for v in videos:
        assert len(v["frames"]) == 4 and set(v["present"]).isdisjoint(v["absent"])
        assert sorted(v["present"] + v["absent"]) == sorted(WORLD_CATEGORIES)
        assert set(v["static"]) <= set(v["present"]) and len(v["static_boxes"]) == len(v["static"])
    assert {r["frame"] for r in rows} <= {0, 2, 5, 7}
    assert "precision" in (root / "reports" / "boxes.md").read_text()


def test_a_corrupt_boxes_table_is_refused_with_a_clear_message(tiny_boxes, tmp_path):
    root, _ = tiny_boxes
    table = pq.read_table(root / "boxes" / "boxes.parquet")
    (tmp_path / "videos.parquet").write_bytes((root / "boxes" / "videos.parquet").read_bytes())
    x1 = table.column("x1").to_pylist()
    x1[0] = 1e6  # x1 past x2 and the frame
    pq.write_table(table.set_column(table.schema.get_field_index("x1"), "x1", pa.array(x1, pa.float32())),
                   tmp_path / "boxes.parquet")
    with pytest.raises(ArtifactError, match=r"boxes.parquet row 0 .*is not inside the 64×64 frame.*dvc repro boxes"):
        read_boxes(tmp_path)
    pq.write_table(table.drop(["score"]), tmp_path / "boxes.parquet")
    with pytest.raises(ArtifactError, match="score"):
        read_boxes(tmp_path)
