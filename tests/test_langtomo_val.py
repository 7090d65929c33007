"""LangToMo's val starts and oracle gates: eval_metaworld's own validation starts, disjoint from every demos range;
the policy grammar's LTM-H trackers; the gates on split val through the claims layer; System 1's held-out action
error fed its flow against none."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from pydantic import ValidationError

from pipeline.langtomo.eval_params import EvalMetaWorldParams, parse_policy
from pipeline.report.claims import recompute

ROOT = Path(__file__).resolve().parents[1]


def test_val_and_test_starts_are_disjoint_and_chosen_by_split() -> None:
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    p = EvalMetaWorldParams.model_validate({k: raw[k] for k in ("demos", "eval_metaworld")})
    assert p.eval_metaworld.split == "test" and p.eval_seeds() == p.demos.eval_seeds.seeds()
    val = p.model_copy(update={"eval_metaworld": p.eval_metaworld.model_copy(update={"split": "val"})})
    assert val.eval_seeds() == p.eval_metaworld.val_seeds.seeds()
    assert not set(val.eval_seeds()) & set(p.eval_seeds())
    demos = {s for r in (*p.demos.split_seeds().values(), p.demos.eval_seeds) for s in r.seeds()}
    assert not set(val.eval_seeds()) & demos  # no validation start is a demo or a test start
    quality = yaml.safe_load((ROOT / "configs" / "quality.yaml").read_text())
    for section in ("demos", "eval_metaworld"):
        raw[section] = {**raw[section], **quality.get(section, {})}
    EvalMetaWorldParams.model_validate({k: raw[k] for k in ("demos", "eval_metaworld")})  # the quality tier too
    for overlap in ({"start": 1010, "stop": 1030}, {"start": 0, "stop": 5}):
        with pytest.raises(ValidationError, match="val_seeds .* overlaps demos"):
            EvalMetaWorldParams.model_validate({"eval_metaworld": {"val_seeds": overlap}})


def test_ltm_h_rows_name_the_mask_they_track() -> None:
    assert parse_policy("ltm_h").track is None  # eval_metaworld.handcrafted.track's (controller by default)
    assert parse_policy("ltm_h_object").track == "object"
    assert parse_policy("ltm_h_object_oracle").track == "object" and parse_policy("ltm_h_object_oracle").source == \
        "oracle"
    assert parse_policy("ltm_h_controller_zero_flow").track == "controller"
    with pytest.raises(ValueError, match=r"ltm_h\[_object\|_controller\]"):
        parse_policy("ltm_h_gripper")


def test_the_defaults_are_the_thesis_s() -> None:
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    assert raw["langtomo"]["system1"]["flow_source"] == "exact"
    assert raw["eval_metaworld"]["handcrafted"]["track"] == "controller"


def _episodes(policy: str, seeds: list[int], success) -> list[dict]:
    return [{"policy": policy, "task": t, "camera": c, "seed": s, "success": success(t, c, s)}
            for t in ("door-open-v3", "hammer-v3") for c in ("corner", "corner2", "corner3") for s in seeds]


def test_the_oracle_gates_run_on_val_through_the_claims_layer() -> None:
    from pipeline.langtomo.metaworld_report import gates_section, metaworld_gates, metaworld_outcomes

    seeds = [3000, 3001, 3002, 3003]
    episodes = (_episodes("ltm_s_oracle", seeds, lambda t, c, s: c != "corner3")  # 2/3
                + _episodes("ltm_s_zero_flow", seeds, lambda t, c, s: c == "corner" and s == 3000)  # 1/12
                + _episodes("bc_scratch", seeds, lambda t, c, s: c == "corner2")  # 1/3
                + _episodes("ltm_h_oracle", seeds, lambda t, c, s: c == "corner2" and s < 3002)  # 1/6
                + _episodes("random", seeds, lambda t, c, s: False))
    m = {"protocol": {"split": "val", "seeds": seeds}, "episodes": episodes,
         "policies": {p: {} for p in ("ltm_s_oracle", "ltm_s_zero_flow", "bc_scratch", "ltm_h_oracle", "random")}}
    table = metaworld_outcomes(m)
    gates = {g["id"]: g for g in metaworld_gates(m, table)}
    s_zero, s_bc, h_bc, obj = (gates[k] for k in ("ltm_s_oracle_vs_zero_flow", "ltm_s_oracle_vs_bc_scratch",
                                                  "ltm_h_oracle_vs_bc_scratch", "ltm_h_object_oracle_vs_bc_scratch"))
    assert s_zero["treatment"] == pytest.approx(2 / 3) and s_zero["control"] == pytest.approx(1 / 12)
    assert s_zero["n"] == 24 and s_zero["clusters"] == 8 and s_zero["passed"] is True  # 8x, 58 points, CI > 0
    assert s_bc["passed"] is True and h_bc["passed"] is False  # 1/6 is below BC-Scratch's 1/3
    assert obj["passed"] is None and obj["verdict"] == "not_measured" and "ltm_h_object_oracle" in obj["note"]
    assert s_zero["split"].startswith("val:")
    for g in gates.values():  # every gate recomputes from the stored outcomes
        assert {k: recompute(g, table)[k] for k in ("diff", "ci95")} == {k: g[k] for k in ("diff", "ci95")}
    assert "## Oracle gates (val)" in gates_section(list(gates.values()))
    test = {**m, "protocol": {"split": "test", "seeds": seeds}}
    assert metaworld_gates(test, metaworld_outcomes(test)) == []  # test is scored once, in the claims


def test_action_error_tells_a_system_1_that_reads_its_flow() -> None:
    from pipeline.langtomo.data import DemoVideos, action_error

    rng = np.random.default_rng(0)
    n, k = 6, 2
    flow = rng.normal(1.0, 0.5, size=(n + 1 - k, 2, 8, 8, 2)).astype(np.float16)
    actions = np.zeros((n, 4), np.float32)
    actions[: n + 1 - k, 0] = flow[:, 0, ..., 0].astype(np.float32).mean((1, 2))  # the action is the flow's mean x
    videos = DemoVideos([{}], [rng.integers(0, 255, (n + 1, 8, 8, 3), dtype=np.uint8)], [flow], [actions],
                        np.zeros((1, 3), np.float32), k)

    class ReadsFlow(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.w = torch.nn.Parameter(torch.ones(1))

        def forward(self, x: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
            from pipeline.langtomo.modeling_policy import FLOW_SCALE_PX

            mean_x = x[:, 6].mean((1, 2)) * FLOW_SCALE_PX * self.w
            return torch.stack([mean_x, *[torch.zeros_like(mean_x)] * 3], 1)

    model = ReadsFlow()
    assert action_error(model, videos, "ltm_s", 1) == pytest.approx(0, abs=1e-6)
    assert action_error(model, videos, "ltm_s", 1, zero_flow=True) > 0.1  # ~1 px of x motion missed
