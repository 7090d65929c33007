"""Stage mvu: the templates of Tables 5.8 / 5.9 / 5.11 as exact strings, the rows' inputs, bad QA files, and the
stage end to end on a tiny world and tiny synthetic demos."""

from __future__ import annotations

import itertools
import json
import re

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import torch

from pipeline.data.world import run_world
from pipeline.data.world_params import WorldConfig
from pipeline.errors import ArtifactError
from pipeline.io import write_table
from pipeline.mvu.extract import Modalities, track_modalities
from pipeline.mvu.finetune import fine_tune
from pipeline.mvu.params import MVUConfig
from pipeline.mvu.questions import Question, read_questions
from pipeline.mvu.report import qa_frame, question_ids
from pipeline.mvu.rows import OPEN_ROWS, ROWS, Context, Row, row_input
from pipeline.mvu.stage import run_mvu
from pipeline.mvu.templates import (
    listed,
    ls_prompt,
    naive_prompt,
    omt_item,
    osl_item,
    parse_object_list,
    with_modality,
)
from pipeline.mvu.tracker import Track
from pipeline.mvu.vlm import load_vlm
from pipeline.report.claims import interval95
from pipeline.report.trivial import QA_TRIVIALS, qa_trivials


def test_modality_items_are_table_5_9s_strings():
    assert osl_item("stove", (0.5212, 0.6371, 0.59549)) == "stove located at (0.52, 0.64, 0.595)"
    assert osl_item("dishwasher", (0.5, 0.5, 0.991)) == "dishwasher located at (0.5, 0.5, 0.991)"
    assert omt_item("stove", [(0.5, 0.5, 0.991), (0.51, 0.69, 0.397)]) == \
        "stove trajectory: (0.5,0.5,0.991)->(0.51,0.69,0.397)"
    assert omt_item("dish", [(0.41, 0.75, 0.077)]) == "dish trajectory: (0.41,0.75,0.077)"


def test_templates_are_table_5_8_and_5_11_as_written():
    q = "What is the red circle doing?"
    assert with_modality(None, ["x"], q) == q
    assert with_modality("goi", ["person", "oven"], q) == \
        "Consider following objects in video to answer the question:person, oven. What is the red circle doing?"
    assert with_modality("osl", ["a located at (0.1, 0.2, 0.3)"], q) == (
        "Consider following objects with spatial location as (x, y, area) coordinates in video to answer the "
        "question:a located at (0.1, 0.2, 0.3). What is the red circle doing?")
    assert with_modality("omt", ["a trajectory: (0.1,0.2,0.3)", "b trajectory: (0.4,0.5,0.6)"], q) == (
        "Consider following objects moving along (x, y, area) trajectories in video to answer the question:"
        "a trajectory: (0.1,0.2,0.3), b trajectory: (0.4,0.5,0.6). What is the red circle doing?")
    assert listed(["grow", "stay"]) == ["Response 0:grow", "Response 1:stay"]
    assert ls_prompt("Q?", ["a", "b", "c", "d", "e"]) == (
        "Considering given frames of a long video, select the most suitable response to the following question "
        "from the five options provided. Question: Q? Response 0:a Response 1:b Response 2:c Response 3:d "
        "Response 4:e The correct response best answering the question about the given video is")
    assert naive_prompt("Q?", 5) == (
        "Considering given frames of a long video, select the most suitable response to the following question "
        "from the five options provided. Question: Q? The correct response best answering the question about the "
        "given video is")


def test_captioner_answers_parse_into_object_names():
    assert parse_object_list("a red circle, a blue star and an orange cross.") == \
        ["red circle", "blue star", "orange cross"]
    assert parse_object_list("red circle, red circle, sink") == ["red circle", "sink"]
    assert parse_object_list("an empty scene.") == []


def test_osl_is_the_mean_and_omt_the_sequence_of_a_tracks_locations():
    t = Track(0, "red circle", [0, 1], [(0, 0, 10, 10), (10, 0, 20, 10)])
    osl, omt = track_modalities([t], 20, 10)
    assert osl == ["red circle located at (0.5, 0.5, 0.5)"]
    assert omt == ["red circle trajectory: (0.25,0.5,0.5)->(0.75,0.5,0.5)"]


def _context() -> Context:
    frame = np.zeros((8, 8, 3), np.uint8)
    a = Modalities(["red circle"], ["red circle located at (0.1, 0.2, 0.3)"], ["red circle trajectory: (0.1,0.2,0.3)"])
    b = Modalities(["blue star"], ["blue star located at (0.5, 0.5, 0.5)"], ["blue star trajectory: (0.5,0.5,0.5)"])
    return Context({"a": frame, "b": frame + 1}, {"a": a, "b": b}, {"a": b, "b": a}, {"a": "b", "b": "a"})


def test_each_row_reads_its_own_inputs():
    ctx, q = _context(), Question("a", "What is the red circle doing?", ("grow", "stay"), 1, "motion")
    frame, prompt, cands, answer = row_input(ROWS["just_llm"], q, ctx)
    assert frame is None and "Consider following" not in prompt and cands == ["Response 0:grow", "Response 1:stay"]
    assert answer == 1
    frame, prompt, _, _ = row_input(ROWS["omt"], q, ctx)
    assert frame.max() == 0 and "red circle trajectory: (0.1,0.2,0.3). What is" in prompt
    assert "blue star trajectory" in row_input(ROWS["omt_other_video"], q, ctx)[1]
    assert "blue star located" in row_input(ROWS["oracle_osl"], q, ctx)[1]  # the oracle source of this context
    frame, prompt, _, _ = row_input(ROWS["frame_other_video"], q, ctx)
    assert frame.max() == 1 and "red circle trajectory" in prompt
    _, prompt, cands, _ = row_input(ROWS["ls_naive"], q, ctx)
    assert cands == ["grow", "stay"] and "Response 0" not in prompt
    _, prompt, cands, answer = row_input(OPEN_ROWS["omt"], q, ctx)  # Table 5.13: no candidates in the prompt
    assert prompt == ("Considering given frames of a long video, answer the following question in a few words. "
                      "Question: Consider following objects moving along (x, y, area) trajectories in video to answer "
                      "the question:red circle trajectory: (0.1,0.2,0.3). What is the red circle doing? The correct "
                      "response best answering the question about the given video is") and cands[answer] == "stay"
    _, prompt, cands, answer = row_input(ROWS["nway_omt"], q, ctx)  # every motion label, the generic question
    assert len(cands) == 11 and cands[answer] == "Response 7:stay" and "What happens in the video?" in prompt
    ctx.videos = {"a": np.arange(6)[:, None, None, None] * np.ones((6, 8, 8, 3), np.uint8)}
    ctx.captions = {"a": {f: f"a red circle in frame {f}." for f in range(6)}}
    _, prompt, _, _ = row_input(Row(modality="frames", frames=3), q, ctx)
    assert "descriptions of video frames to answer the question:Frame 0: a red circle in frame 0, Frame 1: a red " \
           "circle in frame 2, Frame 2: a red circle in frame 5. What is" in prompt
    frames, _, _, _ = row_input(Row(image="video", frames=3), q, ctx)
    assert frames.shape == (3, 8, 8, 3) and list(frames[:, 0, 0, 0]) == [0, 2, 5]


@pytest.mark.parametrize("answer_idx, why", [(None, "answer_idx None"), (7, "answer_idx 7")])
def test_a_qa_file_with_a_missing_or_out_of_range_answer_is_refused_with_one_line(tmp_path, answer_idx, why):
    rows = [{"video_id": "v0", "question": "What?", "candidates": ["a", "b"], "answer_idx": answer_idx,
             "qtype": "motion"}]
    write_table(tmp_path / "qa.parquet", rows, "qa")
    with pytest.raises(ArtifactError, match=why) as err:
        read_questions(tmp_path / "qa.parquet")
    assert "\n" not in str(err.value) and "qa.parquet" in str(err.value)


def _demos(root, tasks=("open the door", "close the door", "press the button", "turn the faucet", "pick the nut",
                        "slide the plate")):
    """Synthetic demos in the demos stage's layout: episodes.parquet and rgb / seg arrays (object 1, gripper 2); a
    task a train episode (seed 0) and a test one (seed 200)."""
    rows = []
    for (i, instruction), (seed, split) in itertools.product(enumerate(tasks), ((0, "train"), (200, "test"))):
        eid = f"task{i}-v3__corner__{seed:04d}"
        folder = root / "episodes" / eid
        folder.mkdir(parents=True)
        seg = np.zeros((6, 32, 32), np.uint8)
        for t in range(6):
            seg[t, 4:10, 2 + 3 * t:8 + 3 * t] = 1
            seg[t, 20:26, 20:26] = 2
        np.save(folder / "rgb.npy", np.full((6, 32, 32, 3), 40 * i, np.uint8))
        np.save(folder / "seg.npy", seg)
        rows.append({"episode_id": eid, "task": f"task{i}-v3", "camera": "corner", "seed": seed, "split": split,
                     "num_steps": 6, "success": True, "first_success_step": 5, "height": 32, "width": 32,
                     "instruction": instruction, "object_name": "door_link"})
    write_table(root / "episodes.parquet", rows, "episodes")
    return root


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from locvlm_tiny import tiny_model

    root = tmp_path_factory.mktemp("mvu")
    run_world(WorldConfig(num_videos=10, num_frames=6, val_fraction=0.1, test_fraction=0.3), 0, root / "world",
              root / "reports")
    tiny_model().save_pretrained(root / "locvlm" / "baseline")
    cfg = MVUConfig.model_validate({
        "tools": {"caption_frames": 2, "detect_frames": 3}, "max_positions": 2048, "max_new_tokens": 4,
        "metaworld_frames": 3, "seeds": 2, "frame_counts": [2, 16], "llovi_frames": [2, 3], "multi_frame": [1, 3],
        "train": {"steps": 4, "batch_size": 2, "lr": 1e-3, "schedule": "constant", "checkpoint_every": 4,
                  "log_every": 2}})
    from pipeline.mvu import stage

    placed = []  # the device every answering model of the stage is loaded onto or fine-tuned on
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(stage, "load_vlm", lambda *a, **k: placed.append(a[2] if len(a) > 2 else k.get("device"))
                   or load_vlm(*a, **k))
        mp.setattr(stage, "fine_tune", lambda *a, **k: placed.append(k.get("device")) or fine_tune(*a, **k))
        m = run_mvu(cfg, 0, root / "world", _demos(root / "demos"), root / "locvlm", root / "data",
                    root / "models", root / "reports", root / "ckpt", device="cpu")
    m["_placed"] = placed
    return root, cfg, m


def test_every_answering_model_is_placed_on_the_configured_device(tiny):
    _, cfg, m = tiny
    assert m["_placed"] == ["cpu"] * (1 + cfg.seeds)  # the V-LLM once, then each fine-tune


def test_the_report_says_how_far_each_row_runs_past_the_trained_length(tiny):
    root, _, m = tiny
    past = m["past_trained"]
    assert set(past) <= set(m["tokens"]) and {"omt", "just_llm", "zero_shot"} <= set(past)
    for p in past.values():
        assert p["trained"] == 128 and 0 <= p["over"] <= p["questions"]  # tests/locvlm_tiny.py's LM
        assert (p["over"] > 0) == (p["longest"] > 128) and (p["max_over"] == max(p["longest"] - 128, 0))
    assert past["omt"]["longest"] > past["just_llm"]["longest"]  # the modality list and the image add tokens
    assert "past trained" in (root / "reports" / "mvu.md").read_text()


def test_the_stage_scores_every_row_with_one_model_and_writes_its_outputs(tiny):
    root, cfg, m = tiny
    n, n_abl = m["questions"]["all"], m["questions"]["ablation"]
    assert n > 0 and 0 < n_abl <= n and m["split"] == "test"
    for r in ("just_llm", "sf_vlm", "goi", "osl", "omt"):
        assert m["rows"][r]["n"] == n * cfg.seeds and 0 <= m["rows"][r]["accuracy"] <= 1
    for r in ("ls_naive", "omt_other_video", "frame_other_video", "oracle_osl", "oracle_omt", "generation",
              "omt_2f", "omt_16f", "llovi_2", "llovi_3"):
        assert m["rows"][r]["n"] == n_abl * cfg.seeds, r
    for r in ("zero_shot", "multi_frame_1", "multi_frame_3"):  # the untuned model, scored once
        assert m["rows"][r]["n"] == n_abl, r
    assert m["rows"]["nway_omt"]["n"] == cfg.seeds * sum(q == "motion" for q in m["ablation_question_qtypes"])
    assert len(m["rows"]["omt"]["per_seed"]) == cfg.seeds
    assert all(np.asarray(v).shape == (cfg.seeds, n_abl) for v in m["correct"].values())
    assert m["tokens"]["oracle_omt"] > m["tokens"]["sf_vlm"] > m["tokens"]["just_llm"]  # OMT lists cost tokens
    assert m["tokens"]["multi_frame_3"] > m["tokens"]["multi_frame_1"]
    assert {c["id"] for c in m["claims"]} == {"mvu_omt_motion", "mvu_ls_vs_generation", "mvu_vs_just_llm_metaworld"}
    assert m["metaworld"]["episodes"] == 12 and m["metaworld"]["rows"]["omt"]["n"] == 12  # every demo in the table
    assert 0 <= m["tools"]["tracker"]["idf1"] <= 1 and set(m["tools"]["goi"]) == {"captioner", "detector"}
    table = pq.read_table(root / "data" / "modalities.parquet").to_pylist()
    assert {r["source"] for r in table} == {"tools", "oracle"} and len(table) == 2 * 10
    oracle = [r for r in table if r["source"] == "oracle"][0]
    assert all(s.count("->") == 2 for s in oracle["omt"] if "->" in s)  # 3 detect frames, one point each
    assert (root / "models" / "seed0" / "locvlm.json").is_file() and (root / "models" / "seed1").is_dir()
    report = json.loads((root / "reports" / "mvu.json").read_text())
    assert report["claims"] == m["claims"]
    md = (root / "reports" / "mvu.md").read_text()
    assert "thesis ES-S %" in md and "MetaWorld instruction QA" in md and "Open-ended QA (Table 5.13" in md
    oe = m["open_ended"]  # generated, judged by the rule judge, beside the majority answer on the same questions
    assert set(oe["rows"]) == {"sf_vlm", "omt"} and oe["n"] == n_abl and oe["judge"].startswith("rule judge")
    assert all(v["n"] == n_abl * cfg.seeds and 0 <= v["score"] <= 5 for v in oe["rows"].values())
    assert oe["trivial"]["majority_answer"]["n"] == n_abl and len(oe["examples"]) == 2 * min(3, n_abl)
    timings = json.loads((root / "reports" / "timings" / "mvu.json").read_text())
    assert {"captioner", "detector", "tracker", "fine_tune", "likelihood_selection", "generation", "open_ended"} <= \
        set(timings["tools"])


def _world_questions(root, split):
    videos = pq.read_table(root / "world" / "videos.parquet").to_pylist()
    splits = {v["video_id"]: v["split"] for v in videos}
    return [q for q in read_questions(root / "world" / "qa.parquet") if splits[q.video_id] == split]


def test_every_claim_recomputes_from_the_outcome_table_the_stage_writes(tiny):
    from pipeline.report.claims import VERDICTS, judge, recompute

    root, _, m = tiny
    table = pd.read_parquet(root / "reports" / "outcomes" / "mvu.parquet")
    assert list(table.columns) == ["claim", "arm", "seed", "item", "cluster", "stratum", "value"]
    assert set(table["claim"]) == {c["id"] for c in m["claims"]}
    for c in m["claims"]:
        again = recompute(c, table)
        for k in ("diff", "ci95", "ci95_trivial", "verdict", "trivial"):
            assert again[k] == c[k], (c["id"], k)
        assert c["verdict"] in VERDICTS and judge(c["ci95"], c["ci95_trivial"])[0] == c["verdict"]
        assert set(QA_TRIVIALS) <= set(c["trivial"]["candidates"]), c["id"]  # the QA family, question prior included
        assert c["interval_seeds"] == "joint" and c["ci95"][0] <= c["diff"] <= c["ci95"][1]


def test_world_claims_score_videos_questions_with_the_trivials_on_their_own_items(tiny):
    root, cfg, m = tiny
    table = pd.read_parquet(root / "reports" / "outcomes" / "mvu.parquet")
    train, test = _world_questions(root, "train"), _world_questions(root, "test")
    motion = [q for q in test if q.qtype == "motion"]
    claims = {c["id"]: c for c in m["claims"]}
    rows = table[table["claim"] == "mvu_omt_motion"]
    treated = rows[rows["arm"] == "treatment"]
    assert sorted(treated["seed"].unique()) == [0, 1] and (rows[~rows["arm"].isin(["treatment", "control"])]["seed"]
                                                         == -1).all()
    assert set(treated["item"]) == {f"{q.video_id}/{q.question}" for q in motion}
    assert (rows["cluster"] == rows["item"].str.split("/").str[0]).all()  # the video is the independent unit
    c = claims["mvu_omt_motion"]
    assert c["n"] == len(motion) and c["clusters"] == len({q.video_id for q in motion}) and c["seeds"] == cfg.seeds
    prior = qa_trivials(qa_frame(motion), qa_frame(train))["question_prior"]  # on the motion items alone
    assert c["trivial"]["candidates"]["question_prior"] == pytest.approx(prior.mean())
    assert c["thesis_gap"] == 0.045 and "motion questions" in c["split"]
    assert claims["mvu_ls_vs_generation"]["n"] == m["questions"]["ablation"]
    # the descriptive row intervals: over questions, each question's answers averaged over the seeds
    per_question = np.asarray(m["correct"]["generation"], float).mean(0)
    _, ci = interval95(per_question)
    assert m["rows"]["generation"]["ci95"] == pytest.approx(ci)
    assert m["rows"]["generation"]["n"] == per_question.size * cfg.seeds


def test_the_metaworld_claim_scores_the_test_demos_clustered_by_start(tiny):
    root, _, m = tiny
    table = pd.read_parquet(root / "reports" / "outcomes" / "mvu.parquet")
    rows = table[table["claim"] == "mvu_vs_just_llm_metaworld"]
    assert set(rows["item"]) == {f"task{i}-v3/corner/200" for i in range(6)}  # test demos only
    assert (rows["cluster"] == rows["item"].str.replace("/corner", "")).all()
    assert (rows["stratum"] == rows["item"].str.split("/").str[0]).all()
    assert set(rows[rows["arm"] == "treatment"]["seed"]) == {1}  # the last fine-tune's model
    c = next(c for c in m["claims"] if c["id"] == "mvu_vs_just_llm_metaworld")
    assert c["n"] == 6 and c["clusters"] == 6 and not c["stratified"] and c["split"].startswith("test demos")
    omt = np.asarray(m["metaworld"]["correct"]["omt"], float)[1::2]  # episode order: a task's seed 0, then 200
    assert c["treatment"] == pytest.approx(omt.mean()) and c["thesis_gap"] == 0.085


def test_question_ids_are_unique_when_a_video_repeats_a_question():
    qs = [Question("v1", "Q?", ("a", "b"), 0, "motion"), Question("v1", "R?", ("a", "b"), 0, "static"),
          Question("v1", "Q?", ("a", "b"), 1, "motion"), Question("v2", "Q?", ("a", "b"), 1, "motion")]
    assert question_ids(qs) == ["v1/Q?/0", "v1/R?", "v1/Q?/2", "v2/Q?"]


def test_metaworld_questions_hold_the_episodes_instruction_among_four_others(tiny):
    from pipeline.mvu.metaworld_qa import metaworld_items

    root, _, _ = tiny
    items = metaworld_items(root / "demos", 3, 0)
    for it in items:
        q = it["question"]
        assert len(set(q.candidates)) == 5 and q.candidates[q.answer_idx] in q.candidates
        assert [t.category for t in it["tracks"]] == ["door", "gripper"] and len(it["tracks"][0].frames) == 3


def test_the_fine_tuned_model_reloads_and_scores_like_the_stage(tiny):
    from pipeline.mvu.likelihood import likelihood_select_vlm
    from pipeline.mvu.vlm import load_vlm

    root, cfg, _ = tiny
    vlm = load_vlm(root / "models" / "seed0", cfg.max_positions)
    choice, scores = likelihood_select_vlm(vlm, torch.rand(1, 3, 32, 32), ls_prompt("Q?", ["a", "b"]),
                                           listed(["a", "b"]))
    assert choice in (0, 1) and len(scores) == 2 and all(np.isfinite(scores))


def _video(path, frames=8, size=64):
    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 8, (size, size))
    for t in range(frames):
        img = np.full((size, size, 3), 90, np.uint8)
        img[20:36, 4 + 4 * t:20 + 4 * t] = (40, 40, 220)  # BGR: a red square moving right
        writer.write(img)
    writer.release()
    return path


def test_ask_answers_a_video_file_with_every_options_score(tiny, tmp_path):
    from typer.testing import CliRunner

    from pipeline.cli import app

    root, cfg, _ = tiny
    params = tmp_path / "params.yaml"
    params.write_text(json.dumps({"mvu": cfg.model_dump()}))
    args = [str(_video(tmp_path / "clip.mp4")), "--question", "What is the red square doing?", "--option", "grow",
            "--option", "move right", "--option", "stay", "--model", str(root / "models" / "seed0"), "--captioner",
            str(root / "locvlm" / "baseline"), "--params", str(params)]
    result = CliRunner().invoke(app, ["ask", *args])
    assert result.exit_code == 0, result.output
    out = result.stdout.replace("\r", "\n")  # transformers' progress bars share the stream
    answer = re.findall(r"answer: (.+) \(option (\d)\)", out)
    assert len(answer) == 1 and answer[0][0] == ["grow", "move right", "stay"][int(answer[0][1])], out
    assert len(re.findall(r"^  [012]  \d+\.\d{4}  ", out, re.M)) == 3, out
    assert "row omt: GOI" in out and "prompt: Considering given frames" in out
    for bad, why in ((["missing.mp4", *args[1:]], "missing.mp4"), ([*args[:-12], *args[-8:]], "option"),
                     ([args[0], "--question", " ", *args[3:]], "question is empty")):
        out = CliRunner().invoke(app, ["ask", *bad])
        assert out.exit_code == 2 and why in out.output and out.output.count("error:") == 1, out.output


def test_without_the_fine_tune_every_row_is_the_untuned_model(tiny, tmp_path):
    from transformers import LlamaConfig, LlamaForCausalLM

    from pipeline.locvlm.tokenizer import train_tokenizer

    root, cfg, m = tiny
    tok = train_tokenizer(["Considering given frames of a long video Response 0:grow"] * 20, 300)
    torch.manual_seed(0)
    LlamaForCausalLM(LlamaConfig(vocab_size=len(tok), hidden_size=16, intermediate_size=32, num_hidden_layers=1,
                                 num_attention_heads=2, num_key_value_heads=2, max_position_embeddings=2048,
                                 bos_token_id=tok.bos_token_id, eos_token_id=tok.eos_token_id,
                                 pad_token_id=tok.pad_token_id)).save_pretrained(tmp_path / "llm")
    tok.save_pretrained(tmp_path / "llm")
    plain = cfg.model_copy(update={"finetune": False, "metaworld": False, "text_llm": str(tmp_path / "llm")})
    out = run_mvu(plain, 0, root / "world", root / "demos", root / "locvlm", tmp_path / "data", tmp_path / "models",
                  tmp_path / "reports", tmp_path / "ckpt", device="cpu")
    assert out["seeds"] == 1 and out["training"] == {} and not list((tmp_path / "models").glob("seed*"))
    assert out["correct"]["omt"] == out["correct"]["zero_shot"]  # the same model given the same inputs
    assert "untrained, as the thesis" in (tmp_path / "reports" / "mvu.md").read_text()
    assert out["rows"]["just_llm_text"]["n"] == out["questions"]["all"]  # the text LLM's Just-LLM row
    with pytest.raises(ArtifactError, match="no text LLM"):
        run_mvu(plain.model_copy(update={"text_llm": str(tmp_path / "nothing")}), 0, root / "world", root / "demos",
                root / "locvlm", tmp_path / "d2", tmp_path / "m2", tmp_path / "r2", tmp_path / "c2", device="cpu")


def test_mvu_benchmark_answers_egoschema_and_nextqa_layouts(tiny, tmp_path):
    from test_mvu_adapters import EGO_ANSWERS, EGO_UIDS, NEXT_MAP, NEXT_ROWS, _ego_question, _next_csv
    from typer.testing import CliRunner

    from pipeline.cli import app

    root, cfg, _ = tiny
    params = tmp_path / "params.yaml"
    params.write_text(json.dumps({"mvu": cfg.model_dump()}))
    ego = tmp_path / "ego"
    ego.mkdir()
    (ego / "questions.json").write_text(json.dumps([_ego_question(u) for u in EGO_UIDS]))
    (ego / "subset_answers.json").write_text(json.dumps(EGO_ANSWERS))
    (ego / "videos").mkdir()
    for u in EGO_UIDS:
        _video(ego / "videos" / f"{u}.mp4", 4)
    nq = tmp_path / "nextqa"
    nq.mkdir()
    (nq / "val.csv").write_text(_next_csv(NEXT_ROWS))
    (nq / "map_vid_vidorID.json").write_text(json.dumps(NEXT_MAP))
    for rel in NEXT_MAP.values():
        (nq / "NExTVideo" / rel).parent.mkdir(parents=True, exist_ok=True)
        _video(nq / "NExTVideo" / f"{rel}.mp4", 4)
    common = ["--model", str(root / "models" / "seed0"), "--captioner", str(root / "locvlm" / "baseline"),
              "--params", str(params)]
    result = CliRunner().invoke(app, ["mvu-benchmark", "egoschema", str(ego), "--full", "--submission",
                                      str(tmp_path / "sub.csv"), "--out", str(tmp_path / "ego.json"), *common])
    assert result.exit_code == 0, result.output
    ego_out = json.loads((tmp_path / "ego.json").read_text())
    assert set(ego_out["predictions"]) == set(EGO_UIDS) and ego_out["accuracy"]["all"]["n"] == len(EGO_ANSWERS)
    assert (tmp_path / "sub.csv").read_text().splitlines()[0] == "q_uid,answer"
    result = CliRunner().invoke(app, ["mvu-benchmark", "nextqa", str(nq), "--split", "val", "--out",
                                      str(tmp_path / "nq.json"), *common])
    assert result.exit_code == 0, result.output
    acc = json.loads((tmp_path / "nq.json").read_text())["accuracy"]
    assert set(acc) == {"causal", "temporal", "descriptive", "all"} and acc["all"]["n"] == len(NEXT_ROWS)
