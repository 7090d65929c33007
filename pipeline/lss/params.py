"""Params of stage `lss`: views, objective, training and evaluation of Language-based Self-Supervision (§3.2–§3.4)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from pipeline.config import Deterministic, Device, Section, Seed, StageParams
from pipeline.train.params import TrainConfig

# every trained row of the report (Tables 3.4–3.6): name -> (concept space, objective switches); see stage.ROWS
RowName = Literal["cd_c", "cd_c_d", "lss", "no_udp", "no_ws", "variant_b", "variant_c", "svt", "unseen_lss",
                  "unseen_no_udp", "unseen_no_ws", "plus_words", "plus_sentences", "transductive",
                  "lss_scale_1", "no_udp_scale_1"]  # the last two: lss and no_udp at logit scale 1 (the diagnosis)
ALL_ROWS: tuple[str, ...] = RowName.__args__  # type: ignore[attr-defined]


class ViewsConfig(Section):
    """§3.4: two random intervals of a video, `frames` frames uniformly inside each, CVRL-style augmentation."""

    frames: int = Field(4, ge=1, description="T frames per view (paper 8)")
    size: int = Field(64, ge=16, description="view side in pixels (paper 224)")
    min_span: float = Field(0.5, gt=0, le=1, description="an interval covers at least this share of the video")
    crop_scale: tuple[float, float] = Field((0.4, 1.0), description="random-resized-crop area range (CVRL)")
    # CVRL flips with p 0.5; in the shapes world a flip turns "moves to the left" into "moves to the right", so
    # the fixture keeps views unflipped (paper: 0.5)
    flip: float = Field(0.0, ge=0, le=1, description="horizontal flip probability")
    jitter: float = Field(0.8, ge=0, le=1, description="colour jitter probability (CVRL)")
    grayscale: float = Field(0.2, ge=0, le=1, description="grayscale probability (CVRL)")


class ObjectiveConfig(Section):
    """Eqs 3.4–3.11 and the EMA teacher."""

    lambda_teacher: float = Field(0.1, gt=0, description="λ1, teacher softmax temperature (eq 3.4)")
    lambda_student: float = Field(1.0, gt=0, description="λ2, student softmax temperature (eq 3.4)")
    tau: float = Field(0.5, gt=0, le=1, description="τ of the uniform prior's moving average (eq 3.8)")
    # §3.2.3 builds the text classifier "inspired by [274]" (Text4Vis), whose classifier multiplies the cosine
    # similarities by CLIP's logit scale: read as f̃ = s · b f/‖f‖ before eq 3.4, s the frozen tower's own scale
    logit_scale: Literal["tower"] | float = Field("tower", description="s multiplying the text classifier's "
                                                  "cosine scores before eqs 3.4–3.9 and zero-shot: tower (the "
                                                  "image tower's learned scale, CLIP's at paper scale) or a "
                                                  "number (1: raw cosines)")

    @model_validator(mode="after")
    def _positive_scale(self) -> ObjectiveConfig:
        if self.logit_scale != "tower" and not self.logit_scale > 0:
            raise ValueError(f"logit_scale = {self.logit_scale}: give tower or a number above 0")
        return self
    # §3.3: "updated from student weights after each training iteration with a decay ratio of 2e-4", read as
    # momentum 1 − 2e-4 per step
    momentum: float = Field(0.9998, ge=0, lt=1, description="EMA teacher momentum per step")


class DownstreamConfig(Section):
    """What the zero-shot and linear-probe rows classify: the shapes world's held-out videos, or an action
    dataset in its official layout (paper: UCF-101 and HMDB-51, averaged over the 3 splits)."""

    dataset: Literal["world", "ucf101", "hmdb51"] = Field("world", description="world, ucf101 or hmdb51")
    video_root: str = Field("", description="ucf101 / hmdb51: the folder of class folders of videos")
    splits_dir: str = Field("", description="ucf101: ucfTrainTestlist/; hmdb51: testTrainMulti_7030_splits/")
    splits: list[Literal[1, 2, 3]] = Field([1, 2, 3], description="official splits scored and averaged")
    max_videos: int = Field(0, ge=0, description="at most this many videos per split side, evenly spaced; 0: all")


class EvalConfig(Section):
    """Zero-shot, linear probe and retrieval (§3.3, §3.5.2)."""

    downstream: DownstreamConfig = DownstreamConfig()
    frames: int = Field(4, ge=1, description="uniformly spaced frames per video (paper 8)")
    crops: Literal[1, 3] = Field(3, description="spatial crops averaged (paper 3)")
    crop_fraction: float = Field(0.875, gt=0, le=1, description="crop side / frame side (3 crops)")
    probe_steps: int = Field(300, ge=1, description="full-batch AdamW steps of the linear probe")
    probe_lr: float = Field(1e-3, gt=0, description="linear probe learning rate, cosine (§3.3)")


class SSLDataConfig(Section):
    """The unlabelled videos LSS self-distils on (§3.3: Kinetics-400's training set, labels never read)."""

    source: Literal["world", "video_folder"] = Field("world", description="world: the shapes world's training "
                                                     "videos; video_folder: every video file under root")
    root: str = Field("", description="video_folder: the folder of training videos, any depth")
    decode_frames: int = Field(16, ge=1, description="video_folder: frames decoded uniformly per video, among "
                               "which each view's interval picks its T")
    decode_size: int = Field(0, ge=0, description="video_folder: short side of decoded frames; 0 = views.size")
    max_videos: int = Field(0, ge=0, description="video_folder: at most this many videos, evenly spaced; 0: all")
    entropy_videos: int = Field(0, ge=0, description="training videos, evenly spaced, over which the collapse "
                                "entropies are measured; 0: all")


class LSSConfig(Section):
    """Language-based Self-Supervision on unlabelled videos (the fixture: the shapes world's training videos)."""

    data: SSLDataConfig = SSLDataConfig()
    views: ViewsConfig = ViewsConfig()
    objective: ObjectiveConfig = ObjectiveConfig()
    # the thesis fine-tunes CLIP at lr 1e-5 for 15 epochs; the fixture's tiny tower and few steps need more
    train: TrainConfig = TrainConfig(steps=40, batch_size=8, lr=1e-4, weight_decay=0.05, schedule="cosine",
                                     warmup_steps=5, checkpoint_every=50, log_every=10)
    transductive_steps: int = Field(20, ge=1, description="further SSL steps on the unlabelled evaluation videos")
    rows: list[RowName] = Field(list(ALL_ROWS), description="trained rows to run (the baselines clip and "
                                "clip_dagger always run); rows left out are reported as not run")
    eval: EvalConfig = EvalConfig()
    seeds: int = Field(1, ge=1, description="training seeds of seed_rows (seed, seed + 1, …): the claims' 95 % "
                       "intervals pair them; every other row trains on the first seed only")
    seed_rows: list[RowName] = Field(["lss", "no_udp", "lss_scale_1", "no_udp_scale_1"],
                                     description="rows retrained for every extra seed (those also in rows)")

    @model_validator(mode="after")
    def _consistent(self) -> LSSConfig:
        if self.eval.frames > self.views.frames:  # the video encoder's time embedding has views.frames rows
            raise ValueError(f"eval.frames = {self.eval.frames} exceeds views.frames = {self.views.frames}, the "
                             "length of the time embedding; lower lss.eval.frames or raise lss.views.frames")
        if bad := [r for r in self.seed_rows if r in ("svt", "transductive")]:
            raise ValueError(f"seed_rows: {bad} cannot be retrained per seed (svt has no concept scores, "
                             "transductive continues the lss row); drop them from lss.seed_rows")
        if "transductive" in self.rows and "lss" not in self.rows:
            raise ValueError("rows: transductive continues training the lss row's model; add lss to lss.rows or "
                             "drop transductive")
        return self


class ConceptsPrompt(Section):
    """The one key of section `concepts` that lss reads: the prompt of its zero-shot classifier."""

    model_config = Section.model_config | {"extra": "ignore"}
    prompt: str = Field("a video of {label}.", description="category caption of a label (concepts.prompt)")


class LSSParams(StageParams):
    """What stage `lss` reads from params.yaml."""

    seed: Seed = 0
    device: Device = "auto"
    deterministic: Deterministic = True
    concepts: ConceptsPrompt = ConceptsPrompt()
    lss: LSSConfig = LSSConfig()
