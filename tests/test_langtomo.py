"""LangToMo: System 2's UNet, its normalisation and deterministic DDIM sampling, the training batches, the pixel
policies, and stages langtomo + eval_metaworld on tiny real demos (the expert through the harness included)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import diffusers  # noqa: F401  (before mujoco and cv2, docs/design.md §3)
import numpy as np
import pandas as pd
import pytest
import torch

from pipeline.data import metaworld as mw
from pipeline.data.demos import run_demos
from pipeline.data.demos_params import DemosConfig
from pipeline.errors import ArtifactError, ConfigError
from pipeline.flow.demo_flow import read_episodes, run_demo_flows
from pipeline.io import MARKER
from pipeline.langtomo.data import (
    DemoVideos,
    action_samples,
    chunk_samples,
    motion_samples,
    policy_batch_fn,
    system2_batch_fn,
)
from pipeline.langtomo.eval_params import EvalMetaWorldConfig
from pipeline.langtomo.evaluate import jobs_for, run_eval_metaworld, start_seed
from pipeline.langtomo.modeling_policy import ActionRegressor
from pipeline.langtomo.modeling_system2 import System2
from pipeline.langtomo.params import LangToMoConfig, System2Config
from pipeline.langtomo.policies import restore_state, save_state
from pipeline.langtomo.stage import run_langtomo, system2_claim, system2_config, system2_outcomes
from pipeline.report.claims import VERDICTS, recompute

TINY_UNET = {"resolution": 16, "block_out_channels": [16, 32], "layers_per_block": 1, "attention_head_dim": 8,
             "attention_levels": 2, "norm_num_groups": 8}


def tiny_system2(prediction: str = "epsilon", **kw) -> System2:
    torch.manual_seed(0)
    cfg = System2Config.model_validate({"unet": TINY_UNET, "ddim_steps": 3, **kw})
    return System2(system2_config(cfg, prediction, 384))


def test_unet_maps_seven_channels_to_two():
    model = tiny_system2()
    out = model(torch.randn(2, 2, 16, 16), torch.tensor([3, 500]), torch.randn(2, 5, 16, 16), torch.randn(2, 1, 384))
    assert out.shape == (2, 2, 16, 16)
    assert model.unet.config.in_channels == 7 and model.unet.config.out_channels == 2
    # cross-attention in the down and up blocks, not only in the mid block
    assert all("CrossAttn" in t for t in model.unet.config.down_block_types + model.unet.config.up_block_types)


def test_flow_normalisation_round_trip_and_scale():
    model = tiny_system2()
    flow = torch.zeros(1, 2, 32, 32)
    flow[:, 0] = 32.0  # W pixels of a 32² frame = 16 UNet pixels = 1 unit
    unit = model.to_unit(flow, 32 / 16)
    assert unit.shape == (1, 2, 16, 16) and torch.allclose(unit[:, 0], torch.ones(1, 16, 16))
    assert torch.allclose(model.from_unit(unit, 32), flow)


def test_the_frame_through_cross_attention_instead_of_input_channels(tmp_path):
    model = tiny_system2(image_conditioning="cross_attention", image_patch=4)  # Table 6.4 "CA instead of concat"
    assert model.unet.config.in_channels == 4
    image, text = torch.rand(2, 3, 32, 32), torch.randn(2, 384)
    cond, tokens = model.condition(image, torch.zeros(2, 2, 16, 16), text)
    assert cond.shape == (2, 2, 16, 16) and tokens.shape == (2, 1 + 16, 384)  # the text, then (16 / 4)² patches
    with torch.no_grad():
        model.image_positions.normal_()  # so a lost weight would show
    a = model.predict(image, None, text, torch.Generator().manual_seed(1))
    model.save_pretrained(tmp_path / "ca")
    assert torch.equal(System2.from_pretrained(tmp_path / "ca").predict(image, None, text,
                                                                        torch.Generator().manual_seed(1)), a)
    other = image.clone()
    other[:, :, :8] = 1 - other[:, :, :8]
    assert not torch.equal(model.predict(other, None, text, torch.Generator().manual_seed(1)), a)  # it sees it


def test_the_clip_param_sets_the_schedulers_clip_range_and_survives_a_save(tmp_path):
    wide, off = tiny_system2(clip=8.0), tiny_system2(clip=0.0)
    assert wide.sample_scheduler.config.clip_sample and wide.sample_scheduler.config.clip_sample_range == 8.0
    assert not off.train_scheduler.config.clip_sample
    wide.save_pretrained(tmp_path / "s2")
    assert System2.from_pretrained(tmp_path / "s2").sample_scheduler.config.clip_sample_range == 8.0


def test_ddim_sampling_is_deterministic_with_a_fixed_seed(tmp_path):
    model = tiny_system2()
    image, text = torch.rand(2, 3, 32, 32), torch.randn(2, 384)
    a = model.predict(image, None, text, torch.Generator().manual_seed(7))
    b = model.predict(image, None, text, torch.Generator().manual_seed(7))
    c = model.predict(image, None, text, torch.Generator().manual_seed(8))
    assert a.shape == (2, 2, 32, 32) and torch.equal(a, b) and not torch.equal(a, c)
    model.save_pretrained(tmp_path / "s2")
    again = System2.from_pretrained(tmp_path / "s2")
    assert torch.equal(again.predict(image, None, text, torch.Generator().manual_seed(7)), a)


def test_losses_of_every_target_and_switched_off_conditions():
    batch = {"image": torch.rand(2, 3, 16, 16), "target": torch.randn(2, 2, 16, 16) * 0.1,
             "prev": torch.randn(2, 2, 16, 16), "text": torch.randn(2, 384), "noise": torch.randn(2, 2, 16, 16),
             "timesteps": torch.tensor([10, 900])}
    for prediction in ("epsilon", "sample", "regress"):
        loss = tiny_system2(prediction).loss(batch)
        assert loss.ndim == 0 and torch.isfinite(loss)
    off = tiny_system2(use_image=False, use_language=False, use_prev_flow=False)
    cond, text = off.condition(batch["image"], batch["prev"], batch["text"])
    assert torch.count_nonzero(cond) == 0 and torch.count_nonzero(text) == 0



def test_the_epe_loss_is_the_mean_end_point_error():
    model = tiny_system2("regress", loss="epe")
    want = torch.zeros(1, 2, 2, 2)
    want[0, :, 0, 0] = torch.tensor([3.0, 4.0])  # one pixel 5 units off, three exact: mean EPE 1.25
    assert abs(float(model.error(torch.zeros_like(want), want)) - 1.25) < 1e-3
    assert abs(float(tiny_system2("regress").error(torch.zeros_like(want), want)) - 25 / 8) < 1e-6  # MSE


def test_a_residual_system2_forecasts_the_last_motion_plus_its_output(tmp_path):
    """system2.residual: a UNet whose output is zero forecasts exactly the last motion (the reversed previous flow,
    at the frames' resolution), and its training target is the motion minus the last motion."""
    for prediction in ("regress", "sample"):
        model = tiny_system2(prediction, residual=True)
        torch.nn.init.zeros_(model.unet.conv_out.weight)
        torch.nn.init.zeros_(model.unet.conv_out.bias)
        image, text = torch.rand(2, 3, 32, 32), torch.randn(2, 384)
        prev = torch.randn(2, 2, 32, 32)
        forecast = model.predict(image, prev, text, torch.Generator().manual_seed(0))
        assert torch.allclose(forecast, -prev, atol=1e-6)
        model.save_pretrained(tmp_path / prediction)
        assert System2.from_pretrained(tmp_path / prediction).config["residual"] is True
    batch = {"image": torch.rand(2, 3, 16, 16), "target": torch.randn(2, 2, 16, 16), "prev": torch.randn(2, 2, 16, 16),
             "text": torch.randn(2, 384), "noise": torch.randn(2, 2, 16, 16), "timesteps": torch.tensor([0, 0])}
    expected = torch.nn.functional.mse_loss(torch.zeros(2, 2, 16, 16), batch["target"] + batch["prev"])
    regress = tiny_system2("regress", residual=True)
    torch.nn.init.zeros_(regress.unet.conv_out.weight)
    torch.nn.init.zeros_(regress.unet.conv_out.bias)
    assert torch.allclose(regress.loss(batch), expected)
    whole = tiny_system2("regress")  # the thesis's System 2: the target is the whole motion
    torch.nn.init.zeros_(whole.unet.conv_out.weight)
    torch.nn.init.zeros_(whole.unet.conv_out.bias)
    assert torch.allclose(whole.loss(batch), (batch["target"] ** 2).mean())

def synthetic_videos(n: int = 20, size: int = 32, k: int = 4) -> DemoVideos:
    """One video whose every flow is a constant (2, 1) px, still (zero) flow at frames 5 and 6."""
    flow = np.zeros((n + 1 - k, 2, size, size, 2), np.float16)
    flow[:, 0] = (2.0, 1.0)
    flow[k:, 1] = (-2.0, -1.0)
    flow[5:7, 0] = 0
    rgb = np.random.default_rng(0).integers(0, 255, (n + 1, size, size, 3), dtype=np.uint8)
    actions = np.tile(np.linspace(-1, 1, 4, dtype=np.float32), (n, 1))
    return DemoVideos([{"episode_id": "e", "instruction": "x"}], [rgb], [flow], [actions],
                      np.ones((1, 384), np.float32), k)


def test_motion_samples_drop_still_pairs_and_add_zero_motion_ends():
    videos = synthetic_videos()
    cfg = System2Config(end_frames=2)
    frames = [i for _, i in motion_samples(videos, cfg)]
    assert 5 not in frames and 6 not in frames
    assert frames[-2:] == [19, 20]  # the last two frames, past the last flow row (17), with zero targets


def test_system2_batches_keep_the_flow_consistent_with_the_crop():
    videos = synthetic_videos()
    model = tiny_system2()
    cfg = System2Config.model_validate({"unet": TINY_UNET, "crop_scale": (0.5, 0.5), "prev_corrupt": 0.0,
                                        "end_frames": 0})
    batch = system2_batch_fn(videos, motion_samples(videos, cfg), model, cfg, 4)(0, torch.Generator().manual_seed(0))
    assert batch["image"].shape == (4, 3, 16, 16) and batch["timesteps"].shape == (4,)
    # a 16-px crop of the 32² frame resized to 16²: vectors keep their pixel length; 16 px = 1 unit
    assert torch.allclose(batch["target"][:, 0], torch.full((4, 16, 16), 2 / 16), atol=1e-3)
    assert torch.allclose(batch["target"][:, 1], torch.full((4, 16, 16), 1 / 16), atol=1e-3)
    again = system2_batch_fn(videos, motion_samples(videos, cfg), model, cfg, 4)(0, torch.Generator().manual_seed(0))
    assert all(torch.equal(batch[key], again[key]) for key in batch)


def test_policy_batches_and_the_action_regressor(tmp_path):
    videos = synthetic_videos()
    samples = action_samples(videos, 3)
    assert len(samples) == 20 * 3 - 3  # j < 3 with i + j < 20 actions
    cfg = LangToMoConfig().system1.model_copy(update={"train": LangToMoConfig().system1.train.model_copy(
        update={"batch_size": 5})})
    batch = policy_batch_fn(videos, samples, "ltm_s", cfg)(0, torch.Generator().manual_seed(0))
    assert batch["x"].shape == (5, 8, 32, 32) and batch["action"].shape == (5, 4)
    model = ActionRegressor({"in_chans": 8, "image_size": 32, "text_dim": 0, "patch_size": 8, "width": 24,
                             "layers": 1, "heads": 2})
    out = model(batch["x"])
    assert out.shape == (5, 4) and out.abs().max() <= 1
    model.save_pretrained(tmp_path / "p")
    assert torch.equal(ActionRegressor.from_pretrained(tmp_path / "p")(batch["x"]), out.detach())
    # the multi-action decoder: a_i … a_{i+2} from [x_i, x_i, ŷ], only where all three were recorded
    chunks = chunk_samples(videos, 3)
    assert len(chunks) == 20 - 2 and all(j == 0 for _, _, j in chunks)
    batch = policy_batch_fn(videos, chunks, "same_freq", cfg, 3)(0, torch.Generator().manual_seed(0))
    e, i, _ = chunks[int(torch.randint(0, len(chunks), (5,), generator=torch.Generator().manual_seed(0))[0])]
    assert batch["action"].shape == (5, 12) and torch.equal(batch["x"][0, :3], batch["x"][0, 3:6])
    assert torch.equal(batch["action"][0], torch.from_numpy(videos.actions[e][i:i + 3].reshape(-1)))
    decoder = ActionRegressor({"in_chans": 8, "image_size": 32, "text_dim": 0, "patch_size": 8, "width": 24,
                               "layers": 1, "heads": 2, "actions": 3})
    assert decoder(batch["x"]).shape == (5, 12)


def test_a_saved_simulator_state_restores_exactly():
    menv = mw.make_env("door-open-v3", "corner", 1000, 32)
    obs = menv.reset()
    expert = mw.expert("door-open-v3")
    state = save_state(menv)
    after = [menv.step(np.clip(expert.get_action(obs.copy()), -1, 1))[0] for _ in range(5)]
    restore_state(menv, state)
    again = [menv.step(np.clip(expert.get_action(obs.copy()), -1, 1))[0] for _ in range(5)]
    assert np.allclose(np.stack(after), np.stack(again))
    assert start_seed("door-open-v3", "corner", 1000) == start_seed("door-open-v3", "corner", 1000)
    assert start_seed("door-open-v3", "corner", 1000) != start_seed("door-open-v3", "corner", 1001)


def test_unknown_task_camera_or_policy_is_rejected_with_the_allowed_names(tmp_path):
    with pytest.raises(ValueError, match="unknown policy ltm_x; allowed: expert"):
        EvalMetaWorldConfig(policies=["ltm_x"])
    for cfg, match in ((EvalMetaWorldConfig(tasks=["door-opne-v3"]), "eval_metaworld.tasks: unknown MetaWorld task"),
                       (EvalMetaWorldConfig(cameras=["corner9"]), "eval_metaworld.cameras: unknown MetaWorld camera")):
        with pytest.raises(ConfigError, match=match):
            run_eval_metaworld(cfg, ["door-open-v3"], [1000], 32, 10, "exact", tmp_path, tmp_path, tmp_path)
    assert not (tmp_path / "metaworld.json").exists()


def test_evaluation_batches_mix_the_tasks_and_put_the_bounds_last():
    cfg = EvalMetaWorldConfig(policies=["expert", "bc_scratch", "random", "ltm_s"], seeds=2, workers=2)
    tasks = ["door-open-v3", "handle-press-v3", "button-press-topdown-v3"]
    batches = jobs_for(cfg, tasks, [1000, 1001])
    assert [b[0].policy for b in batches] == ["bc_scratch", "bc_scratch", "ltm_s", "ltm_s", "expert", "expert",
                                              "random", "random"]
    assert all(len({j.policy for j in b}) == 1 and len(b) == 3 for b in batches)
    assert [(j.task, j.seed) for j in batches[0]] == [("door-open-v3", 1000), ("handle-press-v3", 1000),
                                                     ("button-press-topdown-v3", 1000)]
    jobs = [(j.policy, j.task, j.seed) for b in batches for j in b]
    assert len(jobs) == len(set(jobs)) == 4 * 3 * 2
    sized = jobs_for(cfg.model_copy(update={"batch_episodes": 4}), tasks, [1000, 1001])
    assert [len(b) for b in sized] == [3, 3] * 4  # ceil(6 / 4) = 2 batches a policy


def test_the_expert_succeeds_through_the_evaluation_harness(tmp_path):
    cfg = EvalMetaWorldConfig(policies=["expert", "random"], seeds=1, max_steps=150)
    m = run_eval_metaworld(cfg, ["handle-press-v3", "button-press-topdown-v3"], [1000], 64, 10, "exact",
                           tmp_path / "models", tmp_path / "flow", tmp_path / "reports")
    assert m["policies"]["expert"]["overall"] == 1.0 and m["policies"]["expert"]["episodes"] == 2
    assert m["protocol"]["same_starts"] and m["protocol"]["seeds"] == [1000]
    saved = json.loads((tmp_path / "reports" / "metaworld.json").read_text())
    assert set(saved["policies"]) == {"expert", "random"}
    assert "Published (thesis Table 6.1" in (tmp_path / "reports" / "metaworld.md").read_text()
    assert (tmp_path / "reports" / "plots" / "metaworld" / MARKER).read_text() == "eval_metaworld\n"
    other = tmp_path / "other" / "plots" / "metaworld"  # a folder the stage did not make is never replaced
    other.mkdir(parents=True)
    (other / "mine.mp4").write_bytes(b"keep")
    with pytest.raises(ArtifactError, match="metaworld: .*marker"):
        run_eval_metaworld(cfg, ["handle-press-v3"], [1000], 64, 10, "exact", tmp_path / "models", tmp_path / "flow",
                           tmp_path / "other")
    assert sorted(p.name for p in other.iterdir()) == ["mine.mp4"]
    assert not (tmp_path / "other" / "metaworld.json").exists()


@pytest.fixture(scope="module")
def tiny_stages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """demos (2 tasks + 1 pre-training task) → exact demo flows → langtomo → eval_metaworld, all tiny."""
    tmp = tmp_path_factory.mktemp("langtomo")
    demos = DemosConfig(tasks=["handle-press-v3", "button-press-topdown-v3"], cameras=["corner"],
                        train_seeds={"start": 0, "stop": 1}, val_seeds={"start": 100, "stop": 101},
                        test_seeds={"start": 200, "stop": 201}, resolution=32, workers=2,
                        pretrain={"tasks": ["reach-v3"], "cameras": ["corner2"]})
    run_demos(demos, tmp / "demos", tmp / "reports")
    episodes = read_episodes(tmp / "demos")  # val: the closed loop's selection split
    run_demo_flows(episodes, tmp / "demos", tmp / "flow", 4, None)
    train = {"steps": 3, "batch_size": 4, "checkpoint_every": 2, "log_every": 1}
    cfg = LangToMoConfig.model_validate({
        "system2": {"unet": TINY_UNET, "ddim_steps": 2, "pretrain": train, "finetune": train, "eval_pairs": 4,
                    "prediction": "sample", "extra_targets": ["epsilon", "regress"], "other_residual": True},
        "system1": {"vit": {"width": 24, "layers": 1, "heads": 2}, "train": train, "also_fit_other": True},
        "bc": {"vit": {"width": 24, "layers": 1, "heads": 2}, "train": train}, "sys1_steps": 5, "demo_counts": [1],
        "same_freq": True})
    metrics = run_langtomo(cfg, demos, 0, tmp / "demos", tmp / "flow", tmp / "models", tmp / "reports",
                           tmp / "ckpt", device="cpu")
    return {"tmp": tmp, "metrics": metrics, "cfg": cfg, "demos": demos}


def test_langtomo_stage_trains_both_phases_and_reports_epe(tiny_stages):
    m, tmp = tiny_stages["metrics"], tiny_stages["tmp"]
    assert set(m["epe"]) == {"predicted", "zero_flow", "last_flow"} and m["k"] == 4
    assert set(m["training"]["system2_epsilon"]) == {"pretrain", "finetune"}
    assert m["data"]["pretrain_videos"] == 1 and m["data"]["finetune_videos"] == 2
    for name in ("system2", "system2_pretrain", "system2_epsilon", "system2_regress", "system1", "bc_scratch",
                 "system1_n1", "bc_scratch_n1", "system1_same_freq"):
        assert (tmp / "models" / name).is_dir()
    # langtomo.system2.prediction picks the policies' model; the extra targets are reported beside it
    assert json.loads((tmp / "models" / "system2" / "system2.json").read_text())["prediction"] == "sample"
    assert m["epe"]["predicted"] == m["epe_by_target"]["sample"]["predicted"]
    assert m["training"]["system1_n1"]["demos"] == 2  # one per task
    md = (tmp / "reports" / "langtomo.md").read_text()
    assert "End-point error on held-out seeds" in md
    # both EPE tables name their pooling: the mean over pairs (calls), as the claim's items are pairs
    assert "EPE in pixels of the frames, mean over pairs," in md and "(EPE px, mean over pairs: a call's" in md
    # against the exact flow: valid pixels, and moving ones (the claim's, paired over the pairs that have them)
    e = m["epe_by_target"]["sample"]
    assert set(e["valid"]) == set(e["moving"]) == {"predicted", "zero_flow", "last_flow"}
    assert e["moving"]["zero_flow"] > e["valid"]["zero_flow"] > 0  # zero flow errs most where things move
    assert "per_pair_moving" not in e and 0 < e["moving_pairs"] <= e["pairs"]
    (claim,) = m["claims"]
    assert claim["id"] == "system2_vs_last_flow" and set(claim["trivial"]["candidates"]) == {"zero_flow", "last_flow"}
    assert claim["better"] == "lower" and claim["split"].startswith("test") and claim["interval_over"] == "episodes"
    assert claim["verdict"] in VERDICTS and claim["seeds"] == 1
    # the claim is the closed loop's: System 2 rolled on its own forecasts over the test demos, val beside it
    loop = m["closed_loop"]
    assert set(loop) == {"val", "test"} and m["period"] == 5 and m["system1_flow_source"] == "exact"
    assert (tmp / "models" / "system1_fit_forecast").is_dir()  # the forecast fit, row ltm_s_fit_forecast
    # System 1 read on the val demos fed their flow and none; BC-Scratch beside it
    err = m["val_action_mse"]
    assert set(err) == {"system1", "system1_fit_forecast", "bc_scratch"}
    assert all(v > 0 for e in err.values() for v in e.values()) and set(err["bc_scratch"]) == {"frame"}
    assert "fed zero flow" in (tmp / "reports" / "langtomo.md").read_text()
    assert claim["n"] == loop["test"]["moving_calls"] > 0
    assert claim["trivial"]["candidates"]["zero_flow"] == pytest.approx(loop["test"]["moving"]["zero_flow"])
    assert claim["treatment"] == pytest.approx(loop["test"]["moving"]["predicted"])
    assert claim["control"] == pytest.approx(loop["test"]["moving"]["last_flow"])
    # the independent unit is the test episode: its calls are nested in it
    assert claim["clusters"] == m["data"]["held_out_videos"] == 2
    assert loop["test"]["calls"] == sum(len(c) for c in [range(0, len(f), 5) for f in _flow_rows(tmp, "test")])
    assert loop["test"]["magnitude_ratio"] > 0 and "per_call_moving" not in loop["test"]
    assert "Closed loop" in (tmp / "reports" / "langtomo.md").read_text()
    # every target rolled the same loop; choose_on_val off: the policies' target stays system2.prediction
    by = m["closed_loop_by_target"]
    twins = {"sample_residual", "epsilon_residual", "regress_residual"}  # system2.other_residual: residual true
    assert set(by) == {"sample", "epsilon", "regress"} | twins and m["choose_on_val"] is False
    assert json.loads((tmp / "models" / "system2_regress_residual" / "system2.json").read_text())["residual"]
    assert set(m["epe_by_target"]) == {"sample", "pretrain_only", "epsilon", "regress"} | twins
    assert by["sample"]["test"]["moving"] == loop["test"]["moving"] and m["default_target"] == "sample"
    assert by["regress"]["val"]["calls"] == loop["val"]["calls"]


def _flow_rows(tmp: Path, split: str) -> list[np.ndarray]:
    return [np.load(tmp / "flow" / f"{e['episode_id']}.npy") for e in read_episodes(tmp / "demos")
            if e["split"] == split and e["task"] in ("handle-press-v3", "button-press-topdown-v3")]


def test_the_langtomo_outcome_table_is_written_and_recomputes_its_claim(tiny_stages):
    table = pd.read_parquet(tiny_stages["tmp"] / "reports" / "outcomes" / "langtomo.parquet")
    assert list(table.columns) == ["claim", "arm", "seed", "item", "cluster", "stratum", "value"]
    assert set(table["arm"]) == {"treatment", "control", "zero_flow", "last_flow"}
    assert set(table[table["arm"] == "treatment"]["seed"]) == {0}  # System 2's training seed
    assert set(table[table["arm"] != "treatment"]["seed"]) == {-1}
    assert all(item.startswith(cluster + "/") for item, cluster in zip(table["item"], table["cluster"], strict=True))
    for claim in tiny_stages["metrics"]["claims"]:
        again = recompute(claim, table)
        assert {k: again[k] for k in ("diff", "ci95", "ci95_trivial", "verdict")} == \
            {k: claim[k] for k in ("diff", "ci95", "ci95_trivial", "verdict")}


def _loop(calls: list[tuple[str, int, float, float, float]]) -> dict:
    return {"per_call_moving": [{"episode": e, "call": c, "predicted": p, "zero_flow": z, "last_flow": last}
                                for e, c, p, z, last in calls]}


def test_system2_claim_pairs_calls_within_episodes_and_favours_the_lower():
    # four episodes of three calls, System 2 below the last motion by 0.2 + 0.05 e + 0.01 c px: mean 0.285
    calls = [(f"e{e}", c, 0.1 + 0.01 * c, 0.9, 0.3 + 0.05 * e + 0.02 * c) for e in range(4) for c in range(3)]
    table = system2_outcomes(_loop(calls), seed=7)
    assert set(table["cluster"]) == {"e0", "e1", "e2", "e3"} and "e2/1" in set(table["item"])
    assert set(table[table["arm"] == "treatment"]["seed"]) == {7}
    c = system2_claim(table)
    assert c["diff"] == pytest.approx(0.285) and c["interval_over"] == "episodes" and c["n"] == 12
    assert c["clusters"] == 4 and c["trivial"]["name"] == "last_flow"  # the better of zero and last motion
    assert 0 < c["ci95"][0] < 0.285 < c["ci95"][1] and c["ci95_trivial"][0] > 0 and c["verdict"] == "reproduces"
    # worse than the last motion (lower is better): reversed
    worse = system2_claim(system2_outcomes(_loop([(e, c, last + 0.3 + 0.05 * int(e[1:]), z, last)
                                                  for e, c, _, z, last in calls]), seed=7))
    assert worse["diff"] < 0 and worse["ci95"][1] < 0 and worse["verdict"] == "reversed"


def test_system2_claim_without_moving_calls_is_not_measured():
    c = system2_claim(system2_outcomes(_loop([]), seed=0))
    assert c["verdict"] == "not_measured" and "no call had moving pixels" in c["note"]


def test_every_policy_row_runs_closed_loop_on_identical_starts(tiny_stages):
    tmp = tiny_stages["tmp"]
    cfg = EvalMetaWorldConfig(policies=["bc_scratch", "ltm_s", "ltm_h", "ltm_s_oracle", "ltm_h_zero_flow",
                                        "ltm_s_last_flow", "bc_scratch_n1", "ltm_s_n1", "ltm_h_object",
                                        "ltm_s_fit_forecast", "ltm_s_zero_shot", "ltm_s_same_freq",
                                        "ltm_s_same_freq_zero_flow", "random"],
                              seeds=1, max_steps=12, videos=1)
    m = run_eval_metaworld(cfg, ["handle-press-v3"], [1000], 32, 5, "exact", tmp / "models", tmp / "flow",
                           tmp / "eval", k=4)
    assert m["protocol"]["same_starts"] and all(p["episodes"] == 1 for p in m["policies"].values())
    # the stage's outcome table: one episode a row (one start), from which every claim of its report recomputes
    table = pd.read_parquet(tmp / "eval" / "outcomes" / "eval_metaworld.parquet")
    assert list(table.columns) == ["claim", "arm", "seed", "item", "cluster", "stratum", "value"]
    assert set(table["item"]) == {"handle-press-v3/corner/1000"} and set(table["cluster"]) == {"handle-press-v3/1000"}
    claims = json.loads((tmp / "eval" / "eval_metaworld.json").read_text())["claims"]
    assert [c["id"] for c in claims] == ["ltm_s_vs_bc_scratch", "ltm_s_vs_zero_flow", "ltm_h_vs_zero_flow"]
    for c in claims:  # ltm_s_zero_flow did not run; one start gives no interval width: never a verdict by chance
        assert c["verdict"] == "not_measured" and c["trivial"]["candidates"].keys() == {"random_policy"}
        again = recompute(c, table)
        assert {k: again[k] for k in ("diff", "ci95", "ci95_trivial", "verdict")} == \
            {k: c[k] for k in ("diff", "ci95", "ci95_trivial", "verdict")}
    videos = sorted(p.name for p in (tmp / "eval" / "plots" / "metaworld").iterdir())
    assert any(v.startswith("ltm_s__") and v.endswith(".mp4") for v in videos)
    assert "success_vs_demos.png" in videos  # the _n<N> rows ran


def test_a_row_whose_model_was_not_trained_is_refused_before_any_episode(tiny_stages, tmp_path):
    cfg = EvalMetaWorldConfig(policies=["expert", "ltm_s_n3"], seeds=1)
    with pytest.raises(ConfigError, match="ltm_s_n3 needs .*system1_n3.*add 3 to langtomo.demo_counts"):
        run_eval_metaworld(cfg, ["handle-press-v3"], [1000], 32, 5, "exact", tiny_stages["tmp"] / "models",
                           tmp_path, tmp_path / "reports")
    shutil.copytree(tiny_stages["tmp"] / "models" / "system1", tmp_path / "models" / "system1")
    zero_shot = EvalMetaWorldConfig(policies=["ltm_s_zero_shot"], seeds=1)  # a run that never pre-trained
    with pytest.raises(ConfigError, match="ltm_s_zero_shot needs .*system2_pretrain.*demos.pretrain videos"):
        run_eval_metaworld(zero_shot, ["handle-press-v3"], [1000], 32, 5, "exact", tmp_path / "models",
                           tmp_path, tmp_path / "reports")
    assert not (tmp_path / "reports").exists()


def test_the_report_compares_ltm_s_with_bc_scratch_at_each_n_and_against_zero_flow():
    from pipeline.langtomo.metaworld_report import forecast_rows, metaworld_markdown, scarce_label_rows

    def row(overall, tasks, cams):
        return {"overall": overall, "episodes": 4, "tasks": tasks, "cameras": cams, "mean_steps": 100.0}

    tasks = ["door-open-v3", "hammer-v3"]
    m = {"protocol": {"tasks": tasks, "cameras": ["corner", "corner2"], "seeds": [1000], "max_steps": 500,
                      "same_starts": True},
         "policies": {"ltm_s_n3": row(0.5, {"door-open-v3": 1.0, "hammer-v3": 0.0}, {"corner": 1.0, "corner2": 0.0}),
                      "bc_scratch_n3": row(0.25, {"door-open-v3": 0.5, "hammer-v3": 0.0},
                                           {"corner": 0.5, "corner2": 0.0}),
                      "ltm_s_n3_zero_flow": row(0.0, {"door-open-v3": 0.0, "hammer-v3": 0.0},
                                                {"corner": 0.0, "corner2": 0.0})}}
    assert scarce_label_rows(m) == [[3, "corner", 100.0, 50.0, 50.0], [3, "corner2", 0.0, 0.0, 0.0]]
    assert forecast_rows(m) == [["ltm_s_n3", 50.0, 0.0, "", "door-open"]]
    text = metaworld_markdown(m)
    assert "## Scarce labels" in text and "## Does System 2's forecast matter?" in text


def _episodes(policy: str, seeds: list[int], success) -> list[dict]:
    return [{"policy": policy, "task": t, "camera": c, "seed": s, "success": success(t, c, s)}
            for t in ("door-open-v3", "hammer-v3") for c in ("corner", "corner2") for s in seeds]


def test_metaworld_claims_pair_by_start_cluster_cameras_and_stratify_by_task():
    from pipeline.langtomo.metaworld_report import metaworld_claims, metaworld_outcomes

    seeds = [1000, 1001, 1002]
    episodes = (_episodes("ltm_s", seeds, lambda t, c, s: s != 1002 or t == "hammer-v3")
                + _episodes("bc_scratch", seeds, lambda t, c, s: s == 1000 and c == "corner")
                + _episodes("ltm_s_zero_flow", seeds[:2], lambda t, c, s: s == 1001)  # a row with fewer seeds
                + _episodes("random", seeds, lambda t, c, s: False))
    m = {"protocol": {"seeds": seeds}, "episodes": episodes,
         "policies": {p: {} for p in ("ltm_s", "bc_scratch", "ltm_s_zero_flow", "random")}}
    table = metaworld_outcomes(m)
    one = table[(table["claim"] == "ltm_s_vs_bc_scratch") & (table["arm"] == "treatment")]
    assert "hammer-v3/corner2/1001" in set(one["item"]) and len(one) == 12
    assert set(one["cluster"]) == {f"{t}/{s}" for t in ("door-open-v3", "hammer-v3") for s in seeds}
    assert set(one["stratum"]) == {"door-open-v3", "hammer-v3"}
    assert set(table[table["arm"] == "random_policy"]["seed"]) == {-1} and set(one["seed"]) == {0}
    claims = {c["id"]: c for c in metaworld_claims(m, table)}
    bc, zero, ltm_h = claims["ltm_s_vs_bc_scratch"], claims["ltm_s_vs_zero_flow"], claims["ltm_h_vs_zero_flow"]
    # 12 episodes in 6 starts (cameras nested), 3 starts a task: stratified by task
    assert bc["n"] == 12 and bc["clusters"] == 6 and bc["stratified"] and bc["interval_over"] == "starts (task, seed)"
    assert bc["thesis_gap"] == pytest.approx(0.374) and bc["interval_seeds"] == "independent"
    assert bc["diff"] == pytest.approx(10 / 12 - 2 / 12) and bc["trivial"]["candidates"] == {"random_policy": 0.0}
    # the zero-flow row ran 2 seeds: the claim is scored on the starts every arm ran, and says so
    assert zero["n"] == 8 and zero["interval_seeds"] == "joint" and "8 episodes every arm ran" in zero["note"]
    assert zero["diff"] == pytest.approx(1 / 2)
    assert ltm_h["verdict"] == "not_measured" and "ltm_h" in ltm_h["note"]  # its rows did not run
    for c in claims.values():
        assert {k: recompute(c, table)[k] for k in ("diff", "ci95", "ci95_trivial", "verdict")} == \
            {k: c[k] for k in ("diff", "ci95", "ci95_trivial", "verdict")}


def test_same_starts_compares_each_episode_s_initial_simulator_state():
    from pipeline.langtomo.eval_params import EvalMetaWorldConfig
    from pipeline.langtomo.evaluate import start_state, summarise

    def state(seed):
        menv = mw.make_env("door-open-v3", "corner", seed, 32)
        return start_state(menv, menv.reset())

    assert state(1000) == state(1000) != state(1001)  # a digest of the start itself, not of the job's key
    cfg = EvalMetaWorldConfig(policies=["expert", "random"], seeds=1)
    rows = [{"policy": p, "task": "door-open-v3", "camera": "corner", "seed": 1000, "start": state(1000),
             "success": True, "steps": 10} for p in ("expert", "random")]
    assert summarise(cfg, ["door-open-v3"], [1000], rows)["protocol"]["same_starts"] is True
    rows[1]["start"] = state(1001)  # same (task, camera, seed) key, another simulator state: caught
    assert summarise(cfg, ["door-open-v3"], [1000], rows)["protocol"]["same_starts"] is False
