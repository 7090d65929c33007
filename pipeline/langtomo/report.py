"""reports/langtomo.md: System 2's held-out EPE against zero and last motion, per prediction target, and the
training curves' ends of every model of the stage."""

from __future__ import annotations

from typing import Any

from pipeline.flow.metrics import POOLINGS, Pooling
from pipeline.langtomo.params import LangToMoConfig
from pipeline.report import markdown_table
from pipeline.report.claims import claims_markdown

GUESSES = ("predicted", "zero_flow", "last_flow")
POOLING: Pooling = "pair_mean"  # LangToMo's EPE: the mean of each pair's (each call's) own EPE, a pair an item
CLAIM_HEADING = "## The claim on this run\n"


def claim_section(claims: list[dict[str, Any]]) -> str:
    """The report's claims section: its heading and the claims table (pipeline/report/claims.py)."""
    return f"{CLAIM_HEADING}\n{claims_markdown(claims)}"


def langtomo_markdown(m: dict[str, Any], cfg: LangToMoConfig) -> str:
    s2, d = cfg.system2, m["data"]
    default = m["default_target"]
    label = {default: f"{default} (the policies')", "pretrain_only": f"{s2.prediction}, pre-training only (zero-shot)"}
    rows = [[label.get(target, target), *[e[w][g] for w in ("valid", "moving") for g in GUESSES],
             e["predicted"], e["zero_flow"], e["last_flow"], e["pairs"]]
            for target, e in m["epe_by_target"].items()]
    train_rows = []
    for name, t in m["training"].items():
        for phase, v in (t.items() if name.startswith("system2") else [("", t)]):
            train_rows.append([f"{name} {phase}".strip(), v["first_loss"], v["last_loss"]])
    return "\n".join([
        "# langtomo: System 2 (language → pixel motion) and the pixel policies\n",
        f"System 2: a diffusers UNet2DConditionModel at {s2.unet.resolution}² (channels "
        f"{s2.unet.block_out_channels}), inputs [noisy flow, image, previous flow], cross-attention on the "
        f"instruction's `{cfg.text}` embedding (the stand-in for the Universal Sentence Encoder, §6.5.3); DDPM "
        f"with {s2.train_timesteps} timesteps, DDIM {s2.ddim_steps} steps per call. Motion x_i → x_{{i+{m['k']}}}"
        + ("; the UNet forecasts the change over the last motion (`system2.residual`, ours)"
           if m.get("default_residual", s2.residual) else "")
        + ". "
        f"Pre-trained on {d['pretrain_videos']} action-free videos of {len(d['pretrain_tasks'])} other tasks "
        f"({', '.join(d['pretrain_tasks']) or 'none'}), fine-tuned on {d['finetune_videos']} training videos of the "
        f"evaluation tasks" + (" — **fine-tuning skipped: the pre-training-only (zero-shot) row**" if s2.pretrain_only
                               else "") + ".\n",
        claim_section(m["claims"]),
        "## Closed loop: System 2 on its own forecasts\n",
        f"System 2 (`{default}`) rolled over every held-out demo episode from its start frame as an episode runs it "
        f"(§6.2.2): a call every {m['period']} frames, the first with "
        + ("noise" if s2.first_prev == "noise" else "zero motion") + " as the previous motion "
        "(`system2.first_prev`), each later one with its last forecast, reversed. Scored at every call against the "
        f"simulator's exact flow (EPE px, {POOLINGS[POOLING]}: a call's pair is one), beside zero motion and the "
        "last observed motion (zero at the first call). "
        "Val chooses settings; test is the claim's. |forecast| / |true|: mean magnitudes on moving pixels.\n",
        markdown_table(["split", "valid: System 2", "zero flow", "last flow", "moving: System 2", "zero flow",
                        "last flow", "|forecast| / |true|", "calls", "calls with moving pixels"],
                       [[split, *[loop[w][g] for w in ("valid", "moving") for g in GUESSES], loop["magnitude_ratio"],
                         loop["calls"], loop["moving_calls"]] for split, loop in m["closed_loop"].items()]),
        "Every trained target in the same loop (moving pixels; "
        + ("val chose the policies' target, `system2.choose_on_val`" if m.get("choose_on_val") else
           "the policies' target is `system2.prediction`") + "):\n",
        markdown_table(["target", "val: System 2", "zero flow", "last flow", "|forecast| / |true|", "test: System 2",
                        "zero flow", "last flow", "|forecast| / |true|"],
                       [[label.get(t, t), *[x for split in ("val", "test") for x in
                                            (*[by[split]["moving"][g] for g in GUESSES], by[split]["magnitude_ratio"])]]
                        for t, by in m.get("closed_loop_by_target", {}).items()]),
        "Per call on test (the first calls of each episode; moving pixels):\n",
        markdown_table(["call", "System 2", "zero flow", "last flow", "episodes"],
                       [[c, *[b["moving"][g] for g in GUESSES], b["calls"]]
                        for c, b in enumerate(m["closed_loop"]["test"]["by_call"][:8])]),
        "## End-point error on held-out seeds, the true previous flow given\n",
        f"EPE in pixels of the frames, {POOLINGS[POOLING]}, on evenly spaced moving pairs of the test-split "
        "episodes, the previous flow "
        "given (the true one): against the simulator's exact flow on its valid (non-occluded) pixels and on its "
        "moving ones (|flow| > 0.5 px, as the flow stage scores), and over every pixel against the demos' flow "
        "(the training target). `epsilon` predicts the noise (the "
        "public code's target), `sample` the clean motion, `regress` is one pass without diffusion; the row marked "
        "the policies' drives LTM-S and LTM-H (`langtomo.system2.prediction`, or the val closed loop's choice with "
        "`system2.choose_on_val`); `_whole` / `_residual`: the same target with `system2.residual` flipped. The "
        "thesis reports no EPE: no "
        "thesis column.\n",
        markdown_table(["target", "valid: System 2", "zero flow", "last flow", "moving: System 2", "zero flow",
                        "last flow", "every pixel: System 2", "zero flow", "last flow", "pairs"], rows),
        "## Training\n",
        f"LTM-S System 1: {d['system1_demos']} labelled demos ({', '.join(cfg.system1.cameras)}), fitted on "
        + ("System 2's forecasts for them (eq 6.3's ŷ, rolled as in an episode from every start r < the period)"
           if m["system1_flow_source"] == "forecast" else "their flow") + "; BC-Scratch: "
        f"{d['bc_demos']}. Loss: System 2 "
        + ("the mean end-point error" if s2.loss == "epe" else "MSE") + " of its prediction target; policies MSE of "
        "the 4-d action.\n",
        markdown_table(["model", "first loss", "last loss"], train_rows),
        f"Samples seen: System 1 {cfg.system1.train.steps} steps × {cfg.system1.train.batch_size} = "
        f"{cfg.system1.train.steps * cfg.system1.train.batch_size:,}, BC-Scratch {cfg.bc.train.steps} × "
        f"{cfg.bc.train.batch_size} = {cfg.bc.train.steps * cfg.bc.train.batch_size:,} (thesis §6.3: 10,000 × 128 = "
        "1,280,000).\n",
        "Held-out action error on the val demos (MSE of the 4-d action): System 1 fed the demos' own flow against "
        "its motion channel zeroed; a System 1 that reads its flow does better with it.\n",
        markdown_table(["model", "fed the demos' flow", "fed zero flow", "frame only"],
                       [[k, _num(v.get("flow")), _num(v.get("zero_flow")), _num(v.get("frame"))]
                        for k, v in m.get("val_action_mse", {}).items()]),
        "Training and stage times: timings/langtomo.json.\n",
        "Closed-loop success of every policy: reports/metaworld.md.\n",
    ])


def _num(v: float | None) -> str:
    return "—" if v is None else f"{v:.4f}"
