"""LangToMo's loop as §6.2.2 runs it: the first call from noise, later calls on the last forecast; the closed-loop
EPE; System 1 fitted on the forecasts (eq 6.3); the call period k; the rows' seeds (issue: LangToMo's closed loop)."""

from __future__ import annotations

import diffusers  # noqa: F401  (before mujoco and cv2, docs/design.md §3)
import numpy as np
import pytest
import torch
from pydantic import ValidationError

from pipeline.langtomo.closed_loop import closed_loop_epe, roll, summarise, with_forecasts
from pipeline.langtomo.data import DemoVideos, motion_samples, system2_batch_fn
from pipeline.langtomo.eval_params import EvalMetaWorldConfig, parse_policy
from pipeline.langtomo.evaluate import jobs_for, model_folders
from pipeline.langtomo.evaluate import summarise as summarise_eval
from pipeline.langtomo.modeling_system2 import System2
from pipeline.langtomo.params import LangToMoConfig, System2Config
from pipeline.langtomo.stage import choose_target, system2_candidates, system2_config

UNET = {"resolution": 16, "block_out_channels": [16, 32], "layers_per_block": 1, "attention_head_dim": 8,
        "attention_levels": 1, "norm_num_groups": 8}


def system2(**kw) -> System2:
    torch.manual_seed(0)
    return System2(system2_config(System2Config.model_validate({"unet": UNET, "ddim_steps": 2, **kw}), "sample", 8))


def videos(n: int = 20, size: int = 16, k: int = 4, episodes: int = 2) -> DemoVideos:
    """`episodes` videos of n + 1 random frames, forward flow (1, 0.5) px, previous flow (−1, −0.5) from frame k."""
    flow = np.zeros((n + 1 - k, 2, size, size, 2), np.float16)
    flow[:, 0] = (1.0, 0.5)
    flow[k:, 1] = (-1.0, -0.5)
    rng = np.random.default_rng(0)
    rgb = [rng.integers(0, 255, (n + 1, size, size, 3), dtype=np.uint8) for _ in range(episodes)]
    return DemoVideos([{"episode_id": f"e{i}", "instruction": "x"} for i in range(episodes)], rgb,
                      [flow.copy() for _ in range(episodes)], [np.zeros((n, 4), np.float32)] * episodes,
                      np.ones((episodes, 8), np.float32), k)


def record_prevs(model: System2) -> list[torch.Tensor]:
    """Wraps model.condition to keep the previous motion (UNet units) of every call."""
    seen: list[torch.Tensor] = []
    condition = model.condition

    def spy(images, prev_unit, text):
        seen.append(prev_unit.clone())
        return condition(images, prev_unit, text)

    model.condition = spy
    return seen


@pytest.mark.parametrize("residual", [False, True])
def test_the_first_call_gets_noise_and_later_calls_the_last_forecast(residual):
    model = system2(residual=residual)
    assert model.first_prev == "noise"
    seen = record_prevs(model)
    v = videos(episodes=1)
    out = roll(model, v, period=4, seed=0)
    assert sorted(out) == [(0, i) for i in (0, 4, 8, 12, 16)] and len(seen) == 5
    first = seen[0]
    assert 0.7 < float(first.std()) < 1.3 and abs(float(first.mean())) < 0.3  # unit Gaussian noise
    for call, prev in enumerate(seen[1:], start=1):  # the forecast of the call before, reversed
        expected = model.to_unit(-torch.from_numpy(out[(0, 4 * (call - 1))]).permute(2, 0, 1)[None], 1.0)
        assert torch.allclose(prev, expected, atol=1e-5)
    # the roll is reproducible, and a chain's noise does not depend on what else shares its batch
    two = roll(system2(residual=residual), videos(episodes=2), period=4, seed=0)
    assert np.allclose(two[(0, 8)], out[(0, 8)], atol=1e-4)  # batched matmuls round differently


def test_first_prev_zero_starts_from_no_motion_and_a_residual_first_call_has_no_base():
    model = system2(first_prev="zero", residual=True)
    seen = record_prevs(model)
    torch.nn.init.zeros_(model.unet.conv_out.weight)
    torch.nn.init.zeros_(model.unet.conv_out.bias)
    out = model.predict(torch.rand(1, 3, 16, 16), None, torch.ones(1, 8), torch.Generator().manual_seed(0))
    assert float(seen[0].abs().max()) == 0 and float(out.abs().max()) == 0  # zero output on a zero base


def test_training_pairs_without_a_past_are_first_calls_and_the_corruption_scales_with_the_flow():
    v = videos(episodes=1)
    model = system2(residual=True, crop_scale=(1.0, 1.0), prev_corrupt=1.0, prev_noise_max=1.0)
    cfg = System2Config.model_validate({"unet": UNET, "crop_scale": (1.0, 1.0), "prev_corrupt": 1.0,
                                        "prev_noise_max": 1.0, "end_frames": 0})
    first = system2_batch_fn(v, [(0, 1)] * 64, model, cfg, 64)(0, torch.Generator().manual_seed(0))
    assert float(first["base"].abs().max()) == 0  # i < k: no last motion to add the residual to
    assert 0.8 < float(first["prev"].std()) < 1.2  # the first call's noise
    later = system2_batch_fn(v, [(0, 6)] * 256, model, cfg, 256)(0, torch.Generator().manual_seed(1))
    true = model.to_unit(torch.tensor([-1.0, -0.5]).view(1, 2, 1, 1).expand(1, 2, 16, 16), 1.0)
    rms = float(true.square().mean().sqrt())
    spread = (later["prev"] - true).flatten(1).std(1)  # per sample: U(0, 1) × the flow's RMS
    assert float(spread.max()) <= rms * 1.15 and float(spread.mean()) == pytest.approx(rms / 2, rel=0.2)
    assert torch.allclose(later["base"], -later["prev"])  # the residual's base: the (corrupted) last motion


class ConstantForecast:
    """A toy System 2 whose every forecast is the same flow (px)."""

    def __init__(self, flow: tuple[float, float]) -> None:
        self.flow, self.prevs = flow, []

    def predict(self, images, prev, text, generators):
        self.prevs.append(prev)
        return torch.tensor(self.flow).view(1, 2, 1, 1).expand(len(images), 2, *images.shape[-2:]).clone()


def test_closed_loop_epe_on_a_two_call_toy_with_a_known_forecast():
    v = videos(n=4, size=4, k=2, episodes=1)  # flow rows i = 0, 1, 2: calls at 0 and 2 with period 2
    v.flow[0][2, 1] = (-2.0, 0.0)  # the last observed motion at the second call: (2, 0)
    truths = {(0, 2): (2.0, 0.0), (2, 4): (0.0, 1.0)}

    def truth(e, i, j):
        return np.broadcast_to(np.float32(truths[(i, j)]), (4, 4, 2)).copy(), np.ones((4, 4), bool)

    model = ConstantForecast((1.0, 0.0))
    loop = closed_loop_epe(model, v, 2, 0, truth)
    assert model.prevs[0] is None and model.prevs[1] is not None  # the loop's second call sees the first forecast
    assert loop["calls"] == loop["moving_calls"] == 2
    # by hand: System 2 |(1,0)−(2,0)| = 1, |(1,0)−(0,1)| = √2; zero 2, 1; last 2 (zero at the first call), √5
    assert loop["moving"]["predicted"] == pytest.approx((1 + np.sqrt(2)) / 2)
    assert loop["moving"]["zero_flow"] == pytest.approx(1.5)
    assert loop["moving"]["last_flow"] == pytest.approx((2 + np.sqrt(5)) / 2)
    assert loop["by_call"][1]["moving"]["predicted"] == pytest.approx(np.sqrt(2))
    assert loop["magnitude_ratio"] == pytest.approx(1 / 1.5)
    assert [c["last_flow"] for c in loop["per_call_moving"]] == pytest.approx([2, np.sqrt(5)])
    assert [(c["episode"], c["call"]) for c in loop["per_call_moving"]] == [("e0", 0), ("e0", 1)]


def test_closed_loop_epe_is_the_mean_over_calls_not_pixel_weighted():
    """Call 0 moves all 16 px by (2, 0), call 1 only 4 px by (0, 1) (the rest still): the constant (1, 0) forecast
    errs 1 px on call 0's moving pixels and √2 on call 1's. The mean over calls (LangToMo's pooling) is
    (1 + √2) / 2, not the pixel-weighted (16 + 4√2) / 20; over valid pixels (1 + (4√2 + 12) / 16) / 2."""
    v = videos(n=4, size=4, k=2, episodes=1)
    call1 = np.zeros((4, 4, 2), np.float32)
    call1[0] = (0.0, 1.0)

    def truth(e, i, j):
        flow = np.broadcast_to(np.float32((2.0, 0.0)), (4, 4, 2)).copy() if i == 0 else call1.copy()
        return flow, np.ones((4, 4), bool)

    loop = closed_loop_epe(ConstantForecast((1.0, 0.0)), v, 2, 0, truth)
    assert loop["moving"]["predicted"] == pytest.approx((1 + np.sqrt(2)) / 2)
    assert loop["moving"]["predicted"] != pytest.approx((16 + 4 * np.sqrt(2)) / 20)
    assert loop["valid"]["predicted"] == pytest.approx((1 + (4 * np.sqrt(2) + 12) / 16) / 2)


def test_calls_without_moving_pixels_are_left_out_of_the_moving_means():
    rows = [{"episode": "e0", "call": 0, "valid": {"predicted": 1.0, "zero_flow": 1.0, "last_flow": 1.0},
             "moving": {"predicted": np.nan, "zero_flow": np.nan, "last_flow": np.nan}},
            {"episode": "e0", "call": 1, "valid": {"predicted": 2.0, "zero_flow": 3.0, "last_flow": 4.0},
             "moving": {"predicted": 2.0, "zero_flow": 3.0, "last_flow": 4.0}, "magnitude": (1.0, 2.0)}]
    s = summarise(rows)
    assert s["valid"]["zero_flow"] == 2.0 and s["moving"]["zero_flow"] == 3.0 and s["moving_calls"] == 1
    # the still call is left out of every guess alike, the moving one keeps its episode and call index
    assert s["by_call"][0]["moving"]["predicted"] is None
    assert s["per_call_moving"] == [{"episode": "e0", "call": 1, "predicted": 2.0, "zero_flow": 3.0, "last_flow": 4.0}]


def test_system1_fitted_on_forecasts_sees_them_in_place_of_the_forward_flow():
    v = videos(episodes=1)
    forecasts = roll(system2(), v, period=4, seed=0, starts=range(4))
    assert sorted(forecasts) == [(0, i) for i in range(len(v.flow[0]))]  # every frame has its chain's forecast
    fitted = with_forecasts(v, forecasts)
    assert np.allclose(fitted.flow[0][5, 0], forecasts[(0, 5)], rtol=2e-3, atol=1e-3)  # stored as float16
    assert np.array_equal(fitted.flow[0][:, 1], v.flow[0][:, 1]) and fitted.flow[0] is not v.flow[0]
    assert len(motion_samples(fitted, System2Config())) > 0


def test_the_call_period_is_k_unless_sys1_steps_is_set():
    assert LangToMoConfig().period(8) == 8
    assert LangToMoConfig(sys1_steps=10).period(8) == 10


def test_rows_with_more_seeds_share_the_first_starts_and_unknown_rows_are_refused():
    cfg = EvalMetaWorldConfig(policies=["expert", "ltm_s", "ltm_s_oracle"], seeds=1,
                              seeds_by_policy={"expert": 3, "ltm_s": 3}, workers=1)
    jobs = [j for batch in jobs_for(cfg, ["door-open-v3"], [1000, 1001, 1002]) for j in batch]
    seeds = {p: sorted(j.seed for j in jobs if j.policy == p) for p in cfg.policies}
    assert seeds == {"expert": [1000, 1001, 1002], "ltm_s": [1000, 1001, 1002], "ltm_s_oracle": [1000]}
    rows = [{"policy": j.policy, "task": j.task, "camera": j.camera, "seed": j.seed, "start": f"s{j.seed}",
             "success": j.seed == 1000, "steps": 5} for j in jobs]
    m = summarise_eval(cfg, ["door-open-v3"], [1000, 1001, 1002], rows)
    assert m["protocol"]["same_starts"] and m["policies"]["ltm_s"]["episodes"] == 3
    assert m["policies"]["ltm_s"]["seeds"] == 3 and m["policies"]["ltm_s_oracle"]["seeds"] == 1
    lo, hi = m["policies"]["ltm_s"]["ci95"]
    assert lo < 1 / 3 < hi
    with pytest.raises(ValidationError, match="seeds_by_policy names \\['bc_scratch'\\]"):
        EvalMetaWorldConfig(policies=["expert"], seeds_by_policy={"bc_scratch": 3})


def test_the_other_system1_fit_is_its_own_row_and_folder():
    row = parse_policy("ltm_s_fit_exact_zero_flow")
    assert (row.base, row.fit, row.source) == ("ltm_s", "exact", "zero_flow")
    assert model_folders(row) == ["system1_fit_exact"]
    assert model_folders(parse_policy("ltm_s_fit_forecast")) == ["system1_fit_forecast", "system2"]
    with pytest.raises(ValueError, match="unknown policy"):
        parse_policy("ltm_s_fit_oracle")


def test_the_oracle_rolls_no_further_than_the_episode_s_last_step():
    """A call k − 3 steps before MetaWorld's step limit (a period of k puts one at t = 496 of 500) stops there."""
    from pipeline.data import metaworld as mw
    from pipeline.langtomo.policies import Episode, OracleFlow, exact_between

    menv = mw.make_env("handle-press-v3", "corner", 1000, 32)
    obs = menv.reset()
    ep = Episode(menv, obs, torch.ones(1, 8), np.random.default_rng(0), torch.Generator(), k=8, seed=0)
    menv.env.curr_path_length = menv.env.max_path_length - 3
    flow = OracleFlow(exact_between).one(ep)
    assert flow.shape == (32, 32, 2) and menv.env.curr_path_length == menv.env.max_path_length - 3  # restored
    mw.close_renderer()


def test_choose_on_val_takes_the_lowest_val_closed_loop_epe_and_never_reads_test():
    def loops(val: dict[str, float | None], test: dict[str, float]) -> dict:
        return {t: {"val": {"moving": {"predicted": val[t]}}, "test": {"moving": {"predicted": test[t]}}}
                for t in val}

    cfg = System2Config.model_validate({"prediction": "sample", "extra_targets": ["epsilon", "regress"],
                                        "choose_on_val": True})
    assert choose_target(loops({"sample": 1.9, "epsilon": 2.1, "regress": 1.4},
                               {"sample": 0.1, "epsilon": 0.1, "regress": 9.0}), cfg) == "regress"
    assert choose_target(loops({"sample": 1.4, "epsilon": 1.4, "regress": None},
                               {"sample": 9.0, "epsilon": 0.1, "regress": 0.0}), cfg) == "sample"  # tie: prediction
    fixed = cfg.model_copy(update={"choose_on_val": False})
    assert choose_target(loops({"sample": 1.9, "epsilon": 2.1, "regress": 1.4},
                               {"sample": 1.0, "epsilon": 1.0, "regress": 1.0}), fixed) == "sample"


def test_other_residual_adds_a_flipped_twin_after_each_target():
    cfg = System2Config.model_validate({"prediction": "sample", "extra_targets": ["regress"], "residual": True,
                                        "other_residual": True})
    got = [(name, target, c.residual) for name, target, c in system2_candidates(cfg)]
    assert got == [("sample", "sample", True), ("sample_whole", "sample", False), ("regress", "regress", True),
                   ("regress_whole", "regress", False)]
    assert [n for n, _, _ in system2_candidates(cfg.model_copy(update={"other_residual": False}))] == \
        ["sample", "regress"]
