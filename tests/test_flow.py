"""Flow stage: loss, exact augmentation, metrics, DIS on a known translation, the RAFT variant, demo
flow layout, the user-video tool and the whole stage on a tiny shapes world."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.data.demos import run_demos
from pipeline.data.demos_params import DemosConfig
from pipeline.data.world import run_world
from pipeline.data.world_params import WorldConfig
from pipeline.errors import ArtifactError
from pipeline.flow.augment import flip_transpose, paste_object, photometric, shift_second
from pipeline.flow.baselines import DIS_PRESETS, ClassicalFlow
from pipeline.flow.configuration_flow import RAFTConfig
from pipeline.flow.demo_flow import episode_flow, exact_episode_flow, read_episodes, run_demo_flows
from pipeline.flow.exact import EpisodeGeometry
from pipeline.flow.loss import sequence_loss
from pipeline.flow.metrics import POOLINGS, FlowScore, pair_epe, pair_mean
from pipeline.flow.modeling_flow import RAFTFlow
from pipeline.flow.params import FlowConfig, FlowDemosConfig, FlowModelConfig
from pipeline.flow.stage import flow_loss_fn, run_flow
from pipeline.flow.video import run_video
from pipeline.flow.viz import flow_to_rgb
from pipeline.io import load_npy, read_table, write_table
from pipeline.train import fit
from pipeline.train.params import TrainConfig

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]


def texture(size: int, seed: int = 0, sigma: float = 1.5) -> np.ndarray:
    """A smooth random RGB texture, uint8 (size, size, 3)."""
    noise = np.random.default_rng(seed).uniform(0, 255, (size, size, 3)).astype(np.float32)
    tex = cv2.GaussianBlur(noise, (0, 0), sigma)
    return ((tex - tex.min()) / (tex.max() - tex.min()) * 255).astype(np.uint8)


def translate(image: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """image content moved by (dx, dy): pixel (x, y) of `image` lands at (x + dx, y + dy)."""
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(image, m, image.shape[1::-1], flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


# ------------------------------------------------------------------------------------------- loss, metrics

def test_sequence_loss_matches_hand_computation() -> None:
    gt = torch.zeros(1, 2, 1, 2)
    gt[0, :, 0, 0] = torch.tensor([1.0, 2.0])
    p1, p2 = torch.zeros(1, 2, 1, 2), gt.clone()
    p2[0, 0, 0, 1] = 4.0  # an error of 4 px, but on an invalid pixel
    valid = torch.tensor([[[1.0, 0.0]]])
    # update 1 (weight γ^1): |1| + |2| = 3 on the one valid pixel; update 2 (weight γ^0): 0 on the valid pixel
    assert sequence_loss([p1, p2], gt, valid, gamma=0.5).item() == pytest.approx(0.5 * 3.0 + 1.0 * 0.0)
    valid_all = torch.ones(1, 1, 2)
    assert sequence_loss([p1, p2], gt, valid_all, gamma=0.5).item() == pytest.approx(0.5 * 3 / 2 + 4 / 2)


def test_flow_score_by_hand() -> None:
    gt = np.zeros((1, 2, 3, 2))
    gt[0, 0, 0] = [10.0, 0.0]   # moving 10 px right
    gt[0, 0, 1] = [0.3, 0.4]    # |f| = 0.5: not above the 0.5 px threshold, so static
    pred = gt.copy()
    pred[0, 0, 0] = [6.0, 3.0]  # EPE 5: > 1 px and > 5 % of 10 -> outlier
    pred[0, 1, 1] = [0.0, 1.0]  # static EPE 1: not > 1 px, so not an outlier
    pred[0, 1, 2] = [0.0, 1.5]  # static EPE 1.5: > 1 px and > 5 % of 0 -> outlier
    pred[0, 1, 0] = [9.0, 9.0]  # occluded: ignored
    valid = np.array([[[1, 1, 1], [0, 1, 1]]])
    s = FlowScore()
    s.add(pred, gt, valid)
    assert s.result() == pytest.approx({"epe": 7.5 / 5, "epe_moving": 5.0, "epe_static": 2.5 / 4,
                                        "outliers": 2 / 5, "moving_share": 1 / 5})


def test_epe_poolings_by_hand_on_pairs_of_different_sizes_and_moving_counts() -> None:
    """Pair 1 (1×2 px, both valid): EPE 5 on the moving pixel, 1 on the static one. Pair 2 (2×2, one invalid):
    1 and 3 on two moving pixels, 0 on a static one. Pair 3 (1×1): 2 on a static pixel, nothing moving.
    pixel_weighted: every valid pixel once, EPE (5+1+1+3+0+2)/6 = 2, moving (5+1+3)/3 = 3; pair_mean: each pair's
    own means (3, 4/3, 2 and 5, 2, none), EPE (3 + 4/3 + 2)/3 = 19/9, moving (5 + 2)/2 = 3.5 (pair 3 left out)."""
    s = FlowScore()
    gt1 = np.array([[[10.0, 0.0], [0.0, 0.0]]])
    s.add(np.array([[[7.0, 4.0], [0.0, 1.0]]]), gt1, np.ones((1, 2), bool))
    gt2 = np.array([[[2.0, 0.0], [2.0, 0.0]], [[0.0, 0.0], [9.0, 9.0]]])
    s.add(np.array([[[2.0, 1.0], [2.0, 3.0]], [[0.0, 0.0], [0.0, 0.0]]]), gt2, np.array([[1, 1], [1, 0]]))
    s.add(np.array([[[0.0, 2.0]]]), np.zeros((1, 1, 2)), np.ones((1, 1), bool))
    assert s.pairs["epe"] == pytest.approx([3.0, 4 / 3, 2.0])
    assert s.pairs["epe_moving"][:2] == pytest.approx([5.0, 2.0]) and np.isnan(s.pairs["epe_moving"][2])
    assert s.result("pixel_weighted") == pytest.approx({"epe": 2.0, "epe_moving": 3.0, "epe_static": 3 / 3,
                                                        "outliers": 3 / 6, "moving_share": 3 / 6})
    assert s.result("pair_mean") == pytest.approx({"epe": 19 / 9, "epe_moving": 3.5})
    assert s.result() == s.result("pixel_weighted")  # the flow stage's
    # pair_epe on a stack: one value per pair, the same as added one by one
    stack = pair_epe(np.zeros((2, 1, 2, 2)), np.stack([gt1, gt1 * 0]), np.ones((2, 1, 2)))
    assert stack["epe"] == pytest.approx([5.0, 0.0]) and stack["epe_moving"][0] == 10.0
    assert np.isnan(stack["epe_moving"][1])
    assert pair_mean([np.nan, np.nan]) is None and set(POOLINGS) == {"pair_mean", "pixel_weighted"}
    with pytest.raises(ValueError, match="unknown EPE pooling 'median'"):
        s.result("median")  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------- augmentation

def _integer_pair(dx: int, dy: int) -> tuple[torch.Tensor, ...]:
    """x_t textured, x_{t+1} = x_t moved by whole pixels (dx, dy) in its middle: exact flow there."""
    img1 = torch.from_numpy(texture(32, seed=1)).permute(2, 0, 1).float()
    img2 = torch.roll(img1, shifts=(dy, dx), dims=(1, 2))
    flow = torch.tensor([float(dx), float(dy)]).view(2, 1, 1).repeat(1, 32, 32)
    valid = torch.zeros(32, 32)
    valid[6:-6, 6:-6] = 1
    return img1, img2, flow, valid, valid.clone()


def _warp_error(img1: torch.Tensor, img2: torch.Tensor, flow: torch.Tensor, valid: torch.Tensor) -> float:
    """max |x_t(p) − x_{t+1}(p + f(p))| over valid pixels, for integer flows."""
    h, w = valid.shape
    ys, xs = torch.nonzero(valid > 0, as_tuple=True)
    tx, ty = xs + flow[0, ys, xs].round().long(), ys + flow[1, ys, xs].round().long()
    assert ((tx >= 0) & (tx < w) & (ty >= 0) & (ty < h)).all()
    return float((img1[:, ys, xs] - img2[:, ty, tx]).abs().max())


@pytest.mark.parametrize("hflip,vflip,transpose", [(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)])
def test_dihedral_augmentation_keeps_flow_exact(hflip: int, vflip: int, transpose: int) -> None:
    img1, img2, flow, valid, mask = _integer_pair(2, -1)
    assert _warp_error(img1, img2, flow, valid) == 0
    out = flip_transpose(img1, img2, flow, valid, mask, bool(hflip), bool(vflip), bool(transpose))
    a, b, f, v, _ = out
    assert _warp_error(a, b, f, v) == 0
    expect = np.array([2.0 * (-1) ** hflip, -1.0 * (-1) ** vflip])[::-1 if transpose else 1]
    assert f[:, 16, 16].tolist() == expect.tolist()


def test_shift_of_second_frame_keeps_flow_exact() -> None:
    img1, img2, flow, valid, _ = _integer_pair(1, 2)
    b, f, v = shift_second(img2, flow, valid, sx=-3, sy=5)
    assert f[:, 0, 0].tolist() == [-2.0, 7.0]
    assert 0 < v.sum() < valid.sum()  # pixels now moving out of the frame became invalid
    assert _warp_error(img1, b, f, v) == 0


def test_pasted_moving_object_keeps_flow_exact() -> None:
    img1, img2, flow, valid, mask = _integer_pair(1, 0)
    valid = torch.ones_like(valid)
    valid[:, -1] = 0  # the last column moves out of the frame
    patch = torch.full((3, 6, 6), 255.0)
    patch[:, 2:4, 2:4] = 0.0  # a square with a dark centre
    patch_mask = torch.ones(6, 6, dtype=torch.bool)
    a, b, f, v, m = paste_object(img1, img2, flow, valid, mask, patch, patch_mask, top=10, left=10,
                                 dx=3, dy=-2)
    assert f[:, 12, 12].tolist() == [3.0, -2.0] and m[12, 12] == 1 and v[12, 12] == 1
    assert v[9, 13] == 0  # background whose target (14, 9) the object covers at t+1: occluded
    assert v[20, 20] == 1 and f[:, 20, 20].tolist() == [1.0, 0.0]  # untouched background
    assert _warp_error(a, b, f, v) == 0


def test_symmetric_photometric_jitter_treats_both_frames_alike() -> None:
    img = torch.from_numpy(texture(16)).permute(2, 0, 1).float()
    results = [photometric(img, img.clone(), torch.Generator().manual_seed(s)) for s in range(20)]
    same = [torch.equal(a, b) for a, b in results]
    assert any(same) and not all(same)  # symmetric jitter (p 0.8) is one draw; asymmetric (p 0.2) two
    assert not torch.equal(results[same.index(True)][0], img)  # and it did change the colours
    assert all(0 <= a.min() and a.max() <= 255 for a, _ in results)


# ------------------------------------------------------------------------------------------- baselines, viz

@pytest.mark.parametrize("name", list(DIS_PRESETS))
def test_dis_recovers_a_textured_translation_within_0_2_px(name: str) -> None:
    tex = texture(64)
    dx, dy = 1.5, -0.75
    flow = ClassicalFlow(name)(tex[None], translate(tex, dx, dy)[None])[0]
    assert flow.shape == (64, 64, 2) and flow.dtype == np.float32
    err = np.linalg.norm(flow[8:-8, 8:-8] - [dx, dy], axis=-1)  # away from the reflected border
    assert err.mean() < 0.2


def test_colour_wheel_encodes_direction_and_speed() -> None:
    flow = np.zeros((1, 4, 2), np.float32)
    flow[0, 1] = [1, 0]    # right: red
    flow[0, 2] = [-2, 0]   # left, twice as fast: cyan at full brightness
    flow[0, 3] = [0, 0.5]  # down, a quarter of the scale
    rgb = flow_to_rgb(flow, max_magnitude=2.0)
    assert rgb[0, 0].tolist() == [0, 0, 0]
    assert rgb[0, 1].tolist() == [127, 0, 0]
    assert rgb[0, 2].tolist() == [0, 255, 255]
    assert rgb[0, 3, 1] == 63 and rgb[0, 3, 2] == 0


# ------------------------------------------------------------------------------------------- the RAFT variant

def test_raft_variant_runs_at_64_px_where_torchvision_raft_small_cannot(tmp_path: Path) -> None:
    from torchvision.models.optical_flow import raft_small

    x = torch.zeros(1, 3, 64, 64)
    with pytest.raises(ValueError, match="too small"):
        raft_small(weights=None)(x, x, num_flow_updates=1)  # 4 correlation levels need 128 px
    torch.manual_seed(0)
    model = RAFTFlow(RAFTConfig(corr_levels=3, num_updates=3)).eval()
    a = np.stack([texture(64, 1), texture(64, 2)])
    b = np.stack([translate(a[0], 1, 0), translate(a[1], 0, 1)])
    with torch.no_grad():
        preds = model(torch.from_numpy(a).permute(0, 3, 1, 2), torch.from_numpy(b).permute(0, 3, 1, 2))
    assert len(preds) == 3 and preds[-1].shape == (2, 2, 64, 64)
    model.save_pretrained(tmp_path / "m")
    assert json.loads((tmp_path / "m" / "config.json").read_text())["corr_levels"] == 3
    again = RAFTFlow.from_pretrained(tmp_path / "m")
    np.testing.assert_array_equal(again.predict(a, b), model.predict(a, b))
    # odd sizes are padded to the model's grid and cropped back
    assert model.predict(a[:, :50, :60], b[:, :50, :60]).shape == (2, 50, 60, 2)


def test_upscaled_raft_small_with_four_levels_runs_at_64_px() -> None:
    torch.manual_seed(0)
    model = RAFTFlow(RAFTConfig(corr_levels=4, upscale=2, num_updates=2)).eval()
    assert model.config.min_size == 64 and model.config.multiple == 4
    a = texture(64, 7)[None]
    b = translate(a[0], 2, 0)[None]
    with torch.no_grad():
        preds = model(torch.from_numpy(a).permute(0, 3, 1, 2), torch.from_numpy(b).permute(0, 3, 1, 2))
    assert len(preds) == 2 and preds[-1].shape == (1, 2, 64, 64)
    assert model.predict(a[:, :60, :60], b[:, :60, :60]).shape == (1, 60, 60, 2)  # multiples of 4 suffice


def test_paper_preset_raft_large_four_levels_builds_at_128_px() -> None:
    torch.manual_seed(0)
    model = RAFTFlow(RAFTConfig(preset="large", corr_levels=4, corr_radius=4, num_updates=1)).eval()
    assert model.raft.mask_predictor is not None  # raft_large upsamples convexly
    assert sum(p.numel() for p in model.parameters()) > 5_000_000
    frames = np.zeros((1, 128, 128, 3), np.uint8)
    assert model.predict(frames, frames).shape == (1, 128, 128, 2)


def test_untrained_model_predicts_exactly_zero_flow() -> None:
    torch.manual_seed(0)
    model = RAFTFlow(RAFTConfig(convex_upsample=True))  # the flow head's last conv starts at zero
    a, b = texture(64, 5)[None], texture(64, 6)[None]
    assert not model.predict(a, a).any() and not model.predict(a, b).any()


def test_pretrained_folder_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(ArtifactError, match=r"config.json: file not found"):
        RAFTFlow.from_pretrained(tmp_path)
    RAFTFlow(RAFTConfig(convex_upsample=True)).save_pretrained(tmp_path)
    cfg = json.loads((tmp_path / "config.json").read_text())
    (tmp_path / "config.json").write_text(json.dumps({**cfg, "convex_upsample": False}))
    with pytest.raises(ArtifactError, match=r"model.safetensors: weights do not fit config.json"):
        RAFTFlow.from_pretrained(tmp_path)


# ------------------------------------------------------------------------------------------- demo flows

def test_episode_flow_layout_forward_and_relative_backward() -> None:
    base = texture(96, seed=3)
    n, k = 7, 2
    rgb = np.stack([base[8:72, 8 + t:72 + t] for t in range(n)])  # a pan: content moves 1 px left a frame
    out = episode_flow(rgb, k, ClassicalFlow("dis_medium"))
    assert out.shape == (n - k, 2, 64, 64, 2) and out.dtype == np.float16
    mid = out[:, :, 12:-12, 12:-12].astype(np.float32).mean(axis=(2, 3))  # (rows, 2, 2)
    np.testing.assert_allclose(mid[:, 0], [[-k, 0]] * (n - k), atol=0.2)  # x_i -> x_{i+k}: k px left
    np.testing.assert_allclose(mid[k:, 1], [[k, 0]] * (n - 2 * k), atol=0.2)  # x_i -> x_{i-k}: k px right
    assert not out[:k, 1].any()  # no previous frame: zeros


# ------------------------------------------------------------------------------------------- user videos

def _write_video(path: Path, frames: list[np.ndarray], fourcc: str = "mp4v") -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 10, frames[0].shape[1::-1])
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()


def test_user_video_flow_writes_flow_pictures_and_videos(tmp_path: Path) -> None:
    base = texture(96, seed=4, sigma=2.5)
    video = tmp_path / "pan.mp4"
    _write_video(video, [base[16:80, 16 + t:80 + t] for t in range(5)])
    summary = run_video(video, tmp_path / "out", estimator="dis_medium", offset=1)
    flow = np.load(tmp_path / "out" / "flow.npy")
    assert flow.shape == (4, 64, 64, 2) and flow.dtype == np.float16
    assert abs(float(flow[:, 16:-16, 16:-16, 0].mean()) + 1) < 0.3  # the pan: 1 px left a frame
    assert summary["pairs"] == 4
    for name in ("color/0000.png", "arrows/0003.png", "wheel.png", "flow_color.mp4", "flow_arrows.mp4"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    cap = cv2.VideoCapture(str(tmp_path / "out" / "flow_arrows.mp4"))
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 4
    cap.release()


def test_corrupt_video_fails_with_one_line_naming_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\x00\x00\x00\x18ftypmp42 this is not a video" * 10)
    args = ["flow", str(bad), "--out", str(tmp_path / "out"), "--estimator", "dis_fast"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert lines[-1].startswith("error: ") and str(bad) in lines[-1]
    assert not (tmp_path / "out").exists()  # no partial outputs
    missing = CliRunner().invoke(app, ["flow", str(tmp_path / "absent.mp4"), "--out", str(tmp_path / "o")])
    assert missing.exit_code == 2 and "absent.mp4: video file not found" in missing.output


# ------------------------------------------------------------------------------------------- the stage

@pytest.fixture(scope="module")
def stage(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("flow_stage")
    world = WorldConfig(num_videos=12, num_frames=6, size=64, max_objects=2, val_fraction=0.1,
                        test_fraction=0.2)
    run_world(world, 0, root / "world", root / "reports")
    # one real MetaWorld task (success at ~40 steps), one episode per split: exact flow needs real geometry
    demos = DemosConfig(tasks=["handle-press-v3"], train_seeds={"start": 0, "stop": 1}, resolution=64,
                        max_steps=60, steps_after_success=2)
    run_demos(demos, root / "demos", root / "reports")
    episodes = [e["episode_id"] for e in read_table(root / "demos" / "episodes.parquet", "episodes").to_pylist()
                if e["split"] in ("train", "pretrain", "val", "test")]  # every split LangToMo reads
    # no pans: 40 steps are too few for the pan phase and the plain phase after it both (the fixture's
    # 300-step model, pans included, gives ~0.02 px on identical frames)
    cfg = FlowConfig(model=FlowModelConfig(convex_upsample=True), max_shift=0, eval_pairs=6, runs=2,
                     train=TrainConfig(steps=40, batch_size=4, checkpoint_every=20, log_every=10),
                     eval_bf16=True, demos=FlowDemosConfig(offset=2, estimator="raft", bf16=False))
    metrics = run_flow(cfg, 0, root / "world", root / "demos", root / "models" / "flow", root / "flow",
                       root / "reports", root / "ckpt")
    return {"root": root, "metrics": metrics, "episodes": episodes, "cfg": cfg}


METHOD_NAMES = {"raft", "raft_bf16", "zero", "dis_ultrafast", "dis_fast", "dis_medium", "farneback"}


def test_stage_report_scores_every_method_on_every_benchmark_and_split(stage: dict) -> None:
    root = stage["root"]
    report = json.loads((root / "reports" / "flow.json").read_text())
    assert set(report["benchmarks"]) == {"val", "test"}
    for split in ("val", "test"):
        assert set(report["benchmarks"][split]) == {"shapes", "chairs", "metaworld_k1", "metaworld_k2"}
        for bench, methods in report["benchmarks"][split].items():
            assert set(methods) == METHOD_NAMES and 0 < report["pairs"][split][bench] <= 6
            for m in methods.values():
                assert set(m) == {"epe", "epe_moving", "epe_static", "outliers", "moving_share"}
                assert m["epe"] >= 0 and 0 <= m["outliers"] <= 1
            assert methods["zero"]["epe_static"] < methods["zero"]["epe_moving"]
    chairs = report["benchmarks"]["test"]["chairs"]
    assert chairs["zero"]["moving_share"] > 0.5 and chairs["dis_fast"]["epe"] < chairs["zero"]["epe"]
    timings = json.loads((root / "reports" / "timings" / "flow.json").read_text())
    assert set(timings["fps"]) == METHOD_NAMES and min(timings["fps"].values()) > 0
    assert [r["seed"] for r in report["raft_runs"]] == [0, 1] and sum(r["kept"] for r in report["raft_runs"]) == 1
    kept = next(r for r in report["raft_runs"] if r["kept"])
    assert kept["val_score"] == min(r["val_score"] for r in report["raft_runs"])  # selection reads val only
    assert kept["test_epe"]["chairs"] == chairs["raft"]["epe"]
    md = (root / "reports" / "flow.md").read_text()
    assert "| raft |" in md and "| zero |" in md and "## Test: metaworld_k2" in md
    assert "EPE in px over non-occluded pixels, pixel-weighted;" in md  # the pooling it prints, named
    assert len(list((root / "reports" / "plots" / "flow").glob("compare_chairs_*.png"))) == 2
    assert (root / "reports" / "train" / "flow").is_dir()


def test_stage_ranking_names_auto_and_the_demos_estimator_from_val_scores(stage: dict) -> None:
    root = stage["root"]
    ranking = json.loads((root / "models" / "flow" / "ranking.json").read_text())
    report = json.loads((root / "reports" / "flow.json").read_text())
    assert ranking == report["ranking"] and ranking["split"] == "val"
    candidates = {"raft", "dis_ultrafast", "dis_fast", "dis_medium", "farneback"}
    assert ranking["auto"] == min(candidates, key=lambda m: ranking["scores"][m])
    assert ranking["demos"] == min(candidates, key=lambda m: ranking["demos_scores"][m])
    assert ranking["scores"]["zero"] == pytest.approx(1.0)
    assert report["demos"]["estimator"] == "raft" and report["demos"]["chosen_by"] == "raft"


def test_selection_reads_the_val_split_only_poisoned_test_ground_truth_changes_no_choice(
        stage: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    import dataclasses

    import pipeline.flow.stage as flow_stage

    root, build = stage["root"], flow_stage.build_benchmarks
    cfg = stage["cfg"].model_copy(update={"runs": 2, "eval_pairs": 2, "eval_bf16": False,
                                          "train": TrainConfig(steps=2, batch_size=2, checkpoint_every=2)})

    def poisoned(cfg, world_dir, demos_dir, episodes, split):  # noqa: ANN001, ANN202
        out = build(cfg, world_dir, demos_dir, episodes, split)
        if split != "test":
            return out
        rng = np.random.default_rng(0)  # the test split's ground truth replaced by noise of 5 px
        return {b: dataclasses.replace(p, flow=(5 * rng.standard_normal(p.flow.shape)).astype(np.float32))
                for b, p in out.items()}

    chosen = []
    for name in ("clean", "poisoned"):
        if name == "poisoned":
            monkeypatch.setattr(flow_stage, "build_benchmarks", poisoned)
        out = root / f"selection_{name}"
        m = run_flow(cfg, 0, root / "world", root / "demos", out / "model", out / "flow", out / "reports", out / "ckpt")
        chosen.append((m["ranking"], [r["kept"] for r in m["raft_runs"]], [r["val_score"] for r in m["raft_runs"]]))
    assert m["benchmarks"]["test"]["chairs"]["zero"]["epe"] > 4  # the poison reached the test scores
    assert chosen[0] == chosen[1]  # the kept run and the ranking did not move


def test_stage_reports_the_precision_it_ran_and_scores_no_bf16_row_when_bf16_is_off(stage: dict) -> None:
    root = stage["root"]
    report = json.loads((root / "reports" / "flow.json").read_text())
    assert report["precision"] == {"eval_bf16": True, "demos_bf16": False}  # forced on and off: any CPU kind
    timings = json.loads((root / "reports" / "timings" / "flow.json").read_text())
    assert timings["precision"]["bf16"]["eval"] == {"set": True, "ran": True}
    text = (root / "reports" / "flow.md").read_text()
    assert "the `raft_bf16` row is the kept model under bf16" in text and "demo flows by `raft` in fp32" in text
    off = root / "bf16_off"
    cfg = stage["cfg"].model_copy(update={"runs": 1, "eval_bf16": False, "eval_pairs": 2,
                                          "train": TrainConfig(steps=2, batch_size=2, checkpoint_every=2)})
    metrics = run_flow(cfg, 0, root / "world", root / "demos", off / "model", off / "flow", off / "reports",
                       off / "ckpt")
    assert metrics["precision"]["eval_bf16"] is False
    for split in ("val", "test"):
        for methods in metrics["benchmarks"][split].values():
            assert set(methods) == METHOD_NAMES - {"raft_bf16"}
    assert "raft_bf16" not in metrics["ranking"]["scores"]
    assert "no `raft_bf16` row: bf16 was off" in (off / "reports" / "flow.md").read_text()


def test_stage_demo_flows_have_declared_shape_dtype_and_index(stage: dict) -> None:
    root, k = stage["root"], stage["cfg"].demos.offset
    index = read_table(root / "flow" / "flow_index.parquet", "flow_index").to_pylist()
    assert {r["episode_id"] for r in index} == set(stage["episodes"])  # train, pretrain and test episodes
    for eid in stage["episodes"]:
        n = len(np.load(root / "demos" / "episodes" / eid / "rgb.npy", mmap_mode="r"))
        flow = load_npy(root / "flow" / f"{eid}.npy")
        assert flow.shape == (n - k, 2, 64, 64, 2) and flow.dtype == np.float16
        rows = [r for r in index if r["episode_id"] == eid]
        assert [r["frame"] for r in rows] == list(range(n - k)) == [r["row"] for r in rows]
        assert [r["has_backward"] for r in rows] == [i >= k for i in range(n - k)]
        assert {r["file"] for r in rows} == {f"{eid}.npy"} and {r["offset"] for r in rows} == {k}
        assert not flow[:k, 1].any()


def test_exact_demo_flow_warps_the_next_frame_onto_the_current_one(stage: dict) -> None:
    """The simulator's flow of a real episode explains the rendered motion far better than no motion."""
    root, k = stage["root"], 4
    eid = stage["episodes"][0]
    folder = root / "demos" / "episodes" / eid
    rgb = load_npy(folder / "rgb.npy", np.uint8, 4).astype(np.float32)
    flows = exact_episode_flow(EpisodeGeometry.load(folder), k)
    assert flows.shape == (len(rgb) - k, 2, 64, 64, 2) and not flows[:k, 1].any()
    yy, xx = np.mgrid[0:64, 0:64].astype(np.float32)
    warp_err, still_err = [], []
    for i in range(0, len(rgb) - k, 3):
        f = flows[i, 0].astype(np.float32)
        moved = np.linalg.norm(f, axis=-1) > 1.0
        if moved.sum() < 5:
            continue
        warped = cv2.remap(rgb[i + k], xx + f[..., 0], yy + f[..., 1], cv2.INTER_LINEAR)
        warp_err.append(np.abs(warped - rgb[i]).mean(-1)[moved].mean())
        still_err.append(np.abs(rgb[i + k] - rgb[i]).mean(-1)[moved].mean())
    assert len(warp_err) >= 3 and np.mean(warp_err) < 0.6 * np.mean(still_err)


def test_exact_switch_writes_the_simulator_flow_in_the_demo_flow_layout(stage: dict, tmp_path: Path) -> None:
    """flow.demos.estimator: exact (estimate=None) gives LangToMo the exact targets in the same files."""
    root, k = stage["root"], stage["cfg"].demos.offset
    episodes = [e for e in read_episodes(root / "demos") if e["split"] == "train"]
    summary = run_demo_flows(episodes, root / "demos", tmp_path / "exact", k, None)
    assert summary == {"episodes": 1, "rows": episodes[0]["num_steps"] + 1 - k, "offset": k}
    eid = episodes[0]["episode_id"]
    exact = load_npy(tmp_path / "exact" / f"{eid}.npy")
    geometry = EpisodeGeometry.load(root / "demos" / "episodes" / eid)
    assert exact.shape == load_npy(root / "flow" / f"{eid}.npy").shape
    np.testing.assert_array_equal(exact[5, 0], geometry.flow(5, 5 + k)[0].astype(np.float16))
    np.testing.assert_array_equal(exact[5, 1], geometry.flow(5, 5 - k)[0].astype(np.float16))


def test_stage_trained_model_sees_no_motion_between_identical_frames(stage: dict) -> None:
    model = RAFTFlow.from_pretrained(stage["root"] / "models" / "flow")
    frames = np.stack([np.load(p)[0] for p in sorted((stage["root"] / "world" / "frames").glob("*.npy"))[:4]])
    flow = model.predict(frames, frames)
    assert np.linalg.norm(flow, axis=-1).mean() < 0.1
    assert model.raft.update_block.flow_head.conv2.weight.abs().sum() > 0  # trained: no longer the zero head


def test_flow_video_auto_uses_the_ranking_and_names_it(stage: dict, tmp_path: Path) -> None:
    model_dir = stage["root"] / "models" / "flow"
    ranking = json.loads((model_dir / "ranking.json").read_text())
    video = tmp_path / "v.mp4"
    _write_video(video, [texture(64, t) for t in range(3)])
    result = CliRunner().invoke(app, ["flow", str(video), "--out", str(tmp_path / "out"), "--model", str(model_dir)])
    assert result.exit_code == 0, result.output
    assert f"estimator {ranking['auto']}, ranked best by {model_dir / 'ranking.json'}" in result.output
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["estimator"] == ranking["auto"] and summary["requested"] == "auto"
    missing = CliRunner().invoke(app, ["flow", str(video), "--out", str(tmp_path / "o2"), "--model",
                                       str(tmp_path / "nowhere")])
    assert missing.exit_code == 2 and "no estimator ranking" in missing.output


# ------------------------------------------------------------------------------------------- training learns

def _translation_batch(step: int, g: torch.Generator) -> dict[str, torch.Tensor]:
    """Four textures, each moved right by 2–4 whole pixels (exact flow (dx, 0) everywhere)."""
    rng = np.random.default_rng(int(torch.randint(0, 2**31, (1,), generator=g)))
    a, b, f = [], [], []
    for _ in range(4):
        big = texture(80, int(rng.integers(2**31)))
        dx = int(rng.integers(2, 5))
        a.append(big[8:72, 8:72])
        b.append(big[8:72, 8 - dx:72 - dx])  # b(x + dx) = a(x)
        f.append(np.broadcast_to(np.float32([dx, 0]), (64, 64, 2)))
    as_tensor = lambda x: torch.from_numpy(np.stack(x)).permute(0, 3, 1, 2).float()  # noqa: E731
    return {"image1": as_tensor(a), "image2": as_tensor(b), "flow": as_tensor(f), "valid": torch.ones(4, 64, 64)}


def test_a_few_dozen_steps_learn_the_sign_and_axis_of_a_translation(tmp_path: Path) -> None:
    """The untrained model predicts exactly zero flow, so only a model that learned can pass."""
    torch.manual_seed(0)
    model = RAFTFlow(RAFTConfig(num_updates=4))
    a = texture(80, 123)[8:72, 8:72][None]
    b = texture(80, 123)[8:72, 5:69][None]  # moved right by 3 px
    assert not model.predict(a, b).any()
    cfg = TrainConfig(steps=30, batch_size=4, lr=4e-4, checkpoint_every=100, log_every=10)
    result = fit(model, _translation_batch, flow_loss_fn(0.8), cfg, seed=0, ckpt_dir=tmp_path / "ckpt",
                 device="cpu")
    flow = result.model.predict(a, b)[0, 8:-8, 8:-8].mean(axis=(0, 1))
    # what the steps teach: the sign and the axis (x, rightwards; y a small share of it) and a magnitude within a
    # factor of 2 of the true 3 px; the 30 steps end elsewhere on each CPU kind (4.97 px on AMX, 5.11 under AVX2)
    assert 1.5 < flow[0] < 6.0 and abs(flow[1]) < 0.2 * flow[0], flow


# ------------------------------------------------------------------------------------------- bad input

def test_config_json_that_disagrees_with_the_weights_or_is_out_of_range_is_one_clear_error(tmp_path: Path) -> None:
    model_dir = tmp_path / "m"
    RAFTFlow(RAFTConfig(num_updates=2)).save_pretrained(model_dir)
    cfg = json.loads((model_dir / "config.json").read_text())
    cases = {"corr_radius": (4, r"weights do not fit config.json.*shapes \['raft.update_block"),  # size mismatch
             "num_updates": (0, r"config.json: .*'num_updates'.*greater than or equal to 1"),
             "upscale": (3, r"config.json: .*'upscale'"),
             "preset": ("huge", r"config.json: .*'preset'")}
    video = tmp_path / "v.mp4"
    _write_video(video, [texture(64, t) for t in range(3)])
    for key, (value, message) in cases.items():
        (model_dir / "config.json").write_text(json.dumps({**cfg, key: value}))
        with pytest.raises(ArtifactError, match=message):
            RAFTFlow.from_pretrained(model_dir)
        result = CliRunner().invoke(app, ["flow", str(video), "--out", str(tmp_path / "out"), "--model",
                                          str(model_dir), "--estimator", "raft"])
        lines = result.output.strip().splitlines()
        assert result.exit_code == 2 and lines[-1].startswith("error: ") and "Traceback" not in result.output
        assert not (tmp_path / "out").exists()


def test_video_that_stops_decoding_part_way_is_refused(tmp_path: Path) -> None:
    whole = tmp_path / "whole.avi"
    writer = cv2.VideoWriter(str(whole), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 64))
    for t in range(20):
        writer.write(texture(64, t))
    writer.release()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])  # a download that stopped half-way
    result = CliRunner().invoke(app, ["flow", str(cut), "--out", str(tmp_path / "out"), "--estimator", "dis_fast"])
    assert result.exit_code == 2
    assert "cut.avi: decoding stopped after" in result.output and "of the 20 frames" in result.output
    assert not (tmp_path / "out").exists()
    assert run_video(whole, tmp_path / "ok", estimator="dis_fast")["frames"] == 20  # the whole file reads


def test_a_rerun_into_the_same_out_folder_leaves_no_stale_files(tmp_path: Path) -> None:
    long, short = tmp_path / "long.mp4", tmp_path / "short.mp4"
    _write_video(long, [texture(64, t) for t in range(8)])
    _write_video(short, [texture(64, t) for t in range(4)])
    run_video(long, tmp_path / "out", estimator="dis_fast")
    assert len(list((tmp_path / "out" / "color").glob("*.png"))) == 7
    run_video(short, tmp_path / "out", estimator="dis_fast")
    assert len(list((tmp_path / "out" / "color").glob("*.png"))) == 3
    assert len(list((tmp_path / "out" / "arrows").glob("*.png"))) == 3


def test_flow_video_out_refuses_a_folder_it_did_not_make_and_leaves_it_untouched(tmp_path: Path) -> None:
    clips = tmp_path / "clips"
    clips.mkdir()
    (clips / "holiday.mp4").write_bytes(b"precious")
    clip = tmp_path / "clip.mp4"
    _write_video(clip, [texture(64, t) for t in range(3)])
    result = CliRunner().invoke(app, ["flow", str(clip), "--out", str(clips), "--estimator", "dis_fast"])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1 and lines[0].startswith(f"error: {clips}: not empty")
    assert sorted(p.name for p in clips.iterdir()) == ["holiday.mp4"]
    assert (clips / "holiday.mp4").read_bytes() == b"precious"


def test_demos_without_episodes_are_refused_before_training(tmp_path: Path) -> None:
    write_table(tmp_path / "demos" / "episodes.parquet", [], "episodes")
    with pytest.raises(ArtifactError, match="episodes.parquet: no episodes"):
        read_episodes(tmp_path / "demos")


# ------------------------------------------------------------------------------------------- the default a user gets

def test_fixture_auto_estimator_recovers_a_textured_translation_and_rotation(tmp_path: Path) -> None:
    """`langvideo flow VIDEO` with the fixture's own ranking (the committed reports/flow.json) on 128² videos."""
    ranking = json.loads((ROOT / "reports" / "flow.json").read_text())["ranking"]
    model_dir = tmp_path / "model"  # the ranking the fixture run saved beside its weights
    model_dir.mkdir()
    (model_dir / "ranking.json").write_text(json.dumps(ranking))
    if ranking["auto"] == "raft":  # then the weights are needed too: those of `make repro`
        model_dir = ROOT / "models" / "flow"
    big = texture(200, seed=11, sigma=2.0)
    shifted = [translate(big, 2 * t, t)[36:164, 36:164] for t in range(4)]
    centre = (99.5, 99.5)
    turned = [cv2.warpAffine(big, cv2.getRotationMatrix2D(centre, -1.5 * t, 1.0), (200, 200),
                             flags=cv2.INTER_LINEAR)[36:164, 36:164] for t in range(4)]
    for name, frames in (("shift", shifted), ("turn", turned)):
        _write_video(tmp_path / f"{name}.avi", frames, fourcc="MJPG")
        summary = run_video(tmp_path / f"{name}.avi", tmp_path / name, model_dir=model_dir)
        assert summary["estimator"] == ranking["auto"]
    flow = np.load(tmp_path / "shift" / "flow.npy").astype(np.float32)[:, 16:-16, 16:-16]
    assert np.abs(flow.reshape(-1, 2).mean(0) - [2, 1]).max() < 0.2
    flow = np.load(tmp_path / "turn" / "flow.npy").astype(np.float32)
    v, u = np.mgrid[0:128, 0:128].astype(np.float64)
    t = np.deg2rad(1.5)  # a clockwise turn on screen (image y points down): (x, y) -> R (x, y)
    x, y = u - 63.5, v - 63.5
    expected = np.stack([x * np.cos(t) - y * np.sin(t) - x, x * np.sin(t) + y * np.cos(t) - y], -1)
    epe = np.linalg.norm(flow - expected, axis=-1)[:, 16:-16, 16:-16]
    assert epe.mean() < 0.3, epe.mean()
