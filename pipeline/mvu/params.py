"""Params of stage `mvu`: object-centric video modalities as text and likelihood selection (thesis chapter 5)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from pipeline.config import Deterministic, Device, Section, Seed, StageParams
from pipeline.text.params import LLMConfig
from pipeline.train.params import TrainConfig

GoiSource = Literal["captioner", "detector", "oracle"]
# the question types pipeline/data/world_qa.py's make_qa writes (tests/test_bad_input.py keeps the two in step)
WorldQType = Literal["motion", "static", "spatial", "presence"]
Count = Annotated[int, Field(ge=1)]  # a frame count: one or more


class ToolsConfig(Section):
    """The vision tools (§5.3.1): captioner, detector, tracker."""

    caption_frames: int = Field(8, ge=1, description="uniform frames the captioner lists objects on (§5.3.2: 8)")
    detect_frames: int = Field(8, ge=1, description="uniform frames the detector and tracker see (thesis: 16)")
    detector: Literal["colour", "owlvit"] = Field("colour", description="the shapes world's colour / shape "
                                                  "detector, or OWL-ViT from owlvit_dir (paper scale)")
    owlvit_dir: str = Field("models/pretrained/owlvit-base-patch32", description="local OWL-ViT checkpoint")
    goi_source: GoiSource = Field("captioner", description="where GOI's names come from: the captioner (thesis), "
                                  "the detector's categories, or the world's exact objects (oracle)")
    feature_weight: float = Field(1.0, ge=0, description="tracker: weight of 1 − cosine of appearance features")
    iou_weight: float = Field(1.0, ge=0, description="tracker: weight of 1 − IoU against the predicted box")
    max_cost: float = Field(1.5, gt=0, description="tracker: a pair costing more starts a new track")
    max_age: int = Field(3, ge=0, description="tracker: frames a track may go undetected")


class OpenEndedConfig(Section):
    """Open-ended QA (§5.6.10, Table 5.13): the rows' inputs with no candidates, answers generated and judged."""

    rows: list[Literal["sf_vlm", "omt"]] = Field(["sf_vlm", "omt"], description="rows asked open-ended (on the "
                                                 "ablation questions; both see the centre frame); empty: none")
    judge: Literal["rule", "llm"] = Field("rule", description="rule: ours, the answer's words as a phrase in the "
                                          "prediction (no LLM at the fixture / quality tiers); llm: the llm below "
                                          "judges in the style of Video-ChatGPT [160]")
    llm: LLMConfig = Field(LLMConfig(backend="none", cache=".cache/llm/judge.parquet"),
                           description="the judge LLM (judge: llm), any pipeline.text backend")
    max_new_tokens: int = Field(12, ge=1, description="tokens generated per open-ended answer")


class MVUConfig(Section):
    """One answering model for every row: the V-LLM fine-tuned once on world QA whose inputs are drawn uniformly
    over the row configurations (a deviation: the thesis injects the modalities into a pretrained VLM untrained)."""

    vlm: str = Field("baseline", description="models/locvlm/<arm> answering every row (baseline: the LLaVA "
                     "analog)")
    pretrained: str | None = Field(None, description="paper scale: a local LLaVA-1.5 folder answering every row "
                                   "instead of models/locvlm/<vlm> (§5.6.2: LLaVA-1.5-13B)")
    text_llm: str | None = Field(None, description="a local text LLM folder (transformers; §5.6.2: Mistral-7B-"
                                 "Instruct, Llama-2-7b-Chat or Gemma-7b-IT) answering a second Just-LLM row")
    finetune: bool = Field(True, description="fine-tune the V-LLM once on world QA (the fixture / quality "
                           "deviation); false: every row is the untuned model, as the thesis (paper preset)")
    tools: ToolsConfig = ToolsConfig()
    max_positions: int = Field(1024, ge=64, description="the LM's context after the fine-tune (RoPE positions "
                               "need no new weights; OMT lists are long)")
    train: TrainConfig = TrainConfig(steps=160, batch_size=8, lr=1e-3, weight_decay=0.0, schedule="cosine",
                                     warmup_steps=16, checkpoint_every=80, log_every=10)
    seeds: int = Field(1, ge=1, description="fine-tune seeds (quality: 3, the claims' paired intervals)")
    eval_split: Literal["val", "test"] = Field("test", description="the world split the rows are scored on")
    ablation_qtypes: list[WorldQType] = Field(["motion"], description="question types the control / ablation "
                                              "rows run on (every qtype for the main rows)")
    likelihood: Literal["mean", "sum"] = Field("mean", description="likelihood selection's score of a candidate "
                                               "(§5.2): mean, eq 5.4's mean token cross-entropy; sum, its total "
                                               "(lm-evaluation-harness's acc)")
    max_new_tokens: int = Field(12, ge=1, description="generation-and-match: tokens generated per answer")
    frame_counts: list[Count] = Field([4, 16], description="OMT rows at these detector / tracker frame counts "
                                      "besides tools.detect_frames (Table 5.16), on the ablation questions")
    llovi_frames: list[Count] = Field([8, 16], description="LLoVi-style rows: the captioner's descriptions of "
                                      "this many uniform frames replace the modality list (Table 5.7)")
    multi_frame: list[Count] = Field([1, 8, 16], description="the untuned V-LLM on this many frames pooled "
                                     "(§4.5.4), no modality list (Table 5.18)")
    open_ended: OpenEndedConfig = OpenEndedConfig()
    metaworld: bool = Field(True, description="also the MetaWorld instruction QA (Tables 5.4 / 5.10) on data/demos")
    metaworld_frames: int = Field(8, ge=1, description="MetaWorld QA: frames per episode (§5.6.4: 8; MVU 16)")

    @model_validator(mode="after")
    def _goi_source(self) -> MVUConfig:
        if self.tools.goi_source == "detector" and self.tools.detector == "owlvit":
            raise ValueError("tools.goi_source detector needs a closed-vocabulary detector (colour); OWL-ViT is "
                             "queried with GOI's names, so use captioner or oracle")
        return self


class MVUParams(StageParams):
    """What stage `mvu` reads from params.yaml."""

    seed: Seed = 0
    device: Device = "auto"
    deterministic: Deterministic = True
    mvu: MVUConfig = MVUConfig()
