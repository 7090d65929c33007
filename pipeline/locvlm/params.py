"""Params of stage `locvlm`: localisation instruction tuning of a visual LLM (thesis §4.2, §4.5)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from pipeline.config import Deterministic, Device, Section, Seed, StageParams
from pipeline.data.world_params import WorldConfig
from pipeline.train.params import TrainConfig


class LMConfig(Section):
    """The fixture's causal LM: a `transformers` Llama from config (paper: LLaVA's LLaMA from `pretrained`)."""

    hidden_size: int = Field(96, ge=8, description="token width")
    intermediate_size: int = Field(192, ge=8, description="MLP width")
    num_hidden_layers: int = Field(2, ge=1, description="decoder blocks")
    num_attention_heads: int = Field(4, ge=1, description="attention heads")
    num_key_value_heads: int = Field(4, ge=1, description="key / value heads")
    max_position_embeddings: int = Field(256, ge=32, description="longest sequence, visual tokens included")


def _train(steps: int, lr: float, warmup: int) -> TrainConfig:
    return TrainConfig(steps=steps, batch_size=16, lr=lr, weight_decay=0.0, schedule="cosine", warmup_steps=warmup,
                       checkpoint_every=100, log_every=10)


class VideoTrainConfig(TrainConfig):
    """Vid-B's and Vid-B+'s optimiser, where 0 steps means no video stage (the image arms alone)."""

    steps: int = Field(150, ge=0, description="optimiser steps of each of Vid-B and Vid-B+ (0: no video stage)")


class VideoConfig(Section):
    """The video stage (§4.2.5, §4.5.4) from the LocVLM arm: Vid-B trains the adapter alone on video QA, Vid-B+ the
    adapter and LM on video QA plus LocPred / NegPred / RevLoc of the videos' static objects."""

    frames: int = Field(4, ge=1, description="uniformly spaced frames a video (thesis 8)")
    train: VideoTrainConfig = Field(VideoTrainConfig(steps=150, batch_size=8, lr=3e-3, weight_decay=0.0,
                                                     schedule="cosine", warmup_steps=15, checkpoint_every=100,
                                                     log_every=10),
                                    description="each of Vid-B and Vid-B+ (0 steps: no video stage)")


class LocVLMConfig(Section):
    """Vision tower (the itp stage's) → adapter → LM; LM pre-training on the fixture corpus, stage 1 (adapter on
    captions), stage 2 (adapter + LM on instruction data), for the baseline arm and the localisation arm."""

    # not in the thesis (its 665k + 200k instruction samples): LocPred binds a name to its box only after tens of
    # thousands of samples, and on a few hundred training videos the LocVLM arm memorises them instead
    world_videos: int | None = Field(None, ge=3, description="videos of LocVLM's own world (stage locvlm_world: "
                                     "the world section's generator at this count); null: world.num_videos, the "
                                     "same videos as data/world")
    codec: Literal["nfp", "ivb", "diga"] = Field("ivb", description="coordinates as text (§4.5.1; Table 4.1)")
    # §4.2.2's 224 bins are the 224-px input's pixels; on 64-px frames they would make a bin a third of a pixel, so
    # null reads "a bin per pixel of the frame" (DIGA: rounded up to whole 14-bin anchors, 64 -> 70)
    bins: int | None = Field(None, ge=14, description="IVB bins / DIGA space (paper: B 224, L 336); null: the "
                             "frame side")
    form: Literal["box", "point"] = Field("box", description="locations as boxes or centre points (Table 4.10)")
    adapter: Literal["linear", "mlp"] = Field("linear", description="B: linear, L: MLP (§4.2.1)")
    # §4.2.1 builds on LLaVA, whose adapter reads the vision tower's penultimate layer (vision_feature_layer −2)
    vision_layer: int | None = Field(-2, description="the tower block whose patch tokens feed the adapter (−1 the "
                                     "last, −2 the penultimate); null: the final tokens after the tower's LayerNorm")
    # not in the thesis: its 7B LLM reads CLIP-L's implicit positions; a small LM trained here may need them explicit
    grid_positions: bool = Field(False, description="a learned embedding per patch-grid cell added to the adapter's "
                                 "output, so each visual token tells the LM its 2-D cell directly")
    # LLaVA's paper puts the image before or after the question at random; its code (and our default) before it
    image_position: Literal["before", "after"] = Field("before", description="the visual tokens before the "
                                                       "question (`USER: <image> q`) or after it (`USER: q <image>`)")
    vocab_size: int = Field(512, ge=300, description="BPE vocabulary of the fixture tokenizer")
    lm: LMConfig = LMConfig()
    lm_pretrain: TrainConfig = Field(_train(200, 2e-3, 30), description="LM pre-training on the fixture corpus "
                                     "(fixture only: no pretrained LLM exists here)")
    # not in the thesis (its LLM never saw these boxes): text alone cannot tell where an object is, so pre-training on
    # the localisation answers teaches the LM a box from the question's words before it ever sees a frame
    lm_pretrain_localisation: bool = Field(True, description="the LM pre-training corpus holds the localisation "
                                           "arm's texts (LocPred / NegPred / RevLoc); false: captions and QA only "
                                           "(the tokenizer still reads every text)")
    stage1: TrainConfig = Field(_train(100, 2e-3, 15), description="adapter only, on frame captions")
    stage2: TrainConfig = Field(_train(300, 1e-3, 90), description="adapter + LM on instruction data (paper: "
                                "10 epochs, batch 64, lr 2e-5, warm-up 0.3, cosine)")
    objectives: list[Literal["locpred", "negpred", "revloc"]] = Field(
        ["locpred", "negpred", "revloc"], min_length=1, description="the localisation arm's objectives (Table "
        "4.10 top); at least one, or the two arms would be the same model")
    # the thesis's Localize-Instruct-200K outnumbers LLaVA's instruction data; a LocPred answer is learnt only after
    # tens of thousands of them (bench/locvlm_learn_locpred.py), which 1:1 batches reach slowly
    localisation_batch: int | None = Field(None, ge=1, description="the LocVLM arm's localisation items beside each "
                                           "stage-2 batch of base items; null: stage2.batch_size (1:1)")
    negatives: int = Field(1, ge=0, description="NegPred questions per annotated frame")
    # not in the thesis: COCO's 118k images give positions the world's few hundred training videos do not
    flips: bool = Field(False, description="the localisation arm's samples also on their frames mirrored, upside "
                        "down and both, boxes flipped with them (4x the positions; the baseline items unflipped)")
    # not in the thesis, which draws a question per sample: a drawn wording that differs between a frame's objects
    # lets a small LM memorise its training boxes by the wording instead of the object's name
    shared_question: bool = Field(False, description="the LocPred / NegPred samples of a training frame asked in "
                                  "one drawn wording of the five, so the wording never tells its objects apart")
    novel_shapes: list[str] = Field(["heart"], description="shapes kept out of stage 2 (the LM and stage 1 still "
                                    "see them): Table 4.7's Hal-ADE analog asks about them")
    seeds: int = Field(1, ge=1, description="stage-2 seeds of both arms (the quality tier's 95 % intervals)")
    eval_frames: int = Field(1, ge=1, description="annotated frames a test video contributes to the evaluation")
    # val selects, test reports: a run that chooses a setting (layer, bins, steps, warm-up, lr) scores val
    eval_split: Literal["test", "val"] = Field("test", description="the world split every score of the stage "
                                               "reads: val for choosing settings, test (once) for the report")
    likelihood: Literal["mean", "sum"] = Field("mean", description="likelihood selection's score of a candidate "
                                               "(§5.2): mean, eq 5.4's mean token cross-entropy; sum, its total "
                                               "(lm-evaluation-harness's acc)")
    max_new_tokens: int = Field(24, ge=1, description="generation length")
    temperature: float = Field(0.2, ge=0, description="sampling temperature (§4.3.1): the spatial test's sampled "
                               "answers and the reproducibility check")
    spatial_samples: int = Field(3, ge=1, description="answers sampled per spatial question (§4.5.5's keyword rule "
                                 "scores each)")
    pseudo_captions: int = Field(200, ge=0, description="§4.2.4 self-training: single-instance objects the "
                                 "stage-1 model describes, whose descriptions join LocPred / RevLoc in place of "
                                 "the label (0: no pseudo-data, Table 4.10's 'PD' off)")
    video: VideoConfig = VideoConfig()
    pretrained: str = Field("", description="paper scale: a local LLaVA checkpoint folder; empty: the fixture LM")

    @model_validator(mode="after")
    def _diga_bins(self) -> LocVLMConfig:
        from pipeline.locvlm.codecs import ANCHOR

        if self.codec == "diga" and self.bins is not None and self.bins % ANCHOR:
            raise ValueError(f"bins = {self.bins}: DIGA's anchors are {ANCHOR} bins a side, so bins must be a "
                             f"multiple of {ANCHOR} (224 or 336, §4.5.1); change locvlm.bins or locvlm.codec")
        return self

    def bins_for(self, side: int) -> int:
        """`bins`, or with bins null the frame side (DIGA: the next multiple of its 14-bin anchors)."""
        from pipeline.locvlm.codecs import ANCHOR

        if self.bins is not None:
            return self.bins
        return -(-side // ANCHOR) * ANCHOR if self.codec == "diga" else side


class LocVLMParams(StageParams):
    """What stage `locvlm` reads from params.yaml."""

    seed: Seed = 0
    device: Device = "auto"
    deterministic: Deterministic = True
    locvlm: LocVLMConfig = LocVLMConfig()


class LocVLMWorldParams(StageParams):
    """What stage `locvlm_world` reads from params.yaml: the world section and locvlm.world_videos."""

    seed: Seed = 0
    world: WorldConfig = WorldConfig()
    locvlm: LocVLMConfig = LocVLMConfig()
