"""Params of stage `langtomo`: System 2 (language → pixel motion diffusion), the learned System 1 (LTM-S) and the
BC-Scratch baseline (thesis §6.2, §6.5; docs/design.md §6 LangToMo)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from pipeline.config import Deterministic, Device, Section, Seed, StageParams
from pipeline.data.demos_params import DemosConfig
from pipeline.train.params import TrainConfig


class UNetConfig(Section):
    """The diffusers UNet2DConditionModel of System 2: 7 input channels [noisy flow 2, image 3, previous flow 2],
    2 output channels, cross-attention on the instruction embedding in its mid block and lowest down / up blocks."""

    resolution: int = Field(32, ge=8, description="side System 2 predicts at; frames and flows are resized to it "
                            "and the prediction upsampled back (vectors rescaled with the image)")
    block_out_channels: list[int] = Field([16, 32], min_length=1, description="channels per resolution level")
    layers_per_block: int = Field(1, ge=1, description="resnet layers per down / up block")
    attention_head_dim: int = Field(8, ge=1, description="channels per cross-attention head")
    # a transformer block at 32² attends over 1,024 tokens: 46 → 17 ms a forward pass on one thread when only
    # the lowest level (and the mid block) has one
    attention_levels: int = Field(1, ge=0, description="lowest-resolution levels whose down / up blocks have "
                                  "cross-attention (the mid block always has it); paper: all")
    norm_num_groups: int = Field(8, ge=1, description="GroupNorm groups (divides every block width)")


class System2Config(Section):
    """DDPM training / DDIM sampling of pixel motion (§6.2.2, §6.5.4)."""

    unet: UNetConfig = UNetConfig()
    # "epsilon": the noise, as the public code trains; "sample": the clean motion (§6.2.2's "noise input and clean
    # output" read literally); "regress": no diffusion, one pass from a zero input (Table 6.4 "No diffusion")
    prediction: Literal["epsilon", "sample", "regress"] = Field("epsilon", description="what the UNet of the "
                                                                "policies (models/langtomo/system2) predicts")
    extra_targets: list[Literal["epsilon", "sample", "regress"]] = Field(
        ["sample"], description="other targets also trained on the same data, for their EPE only "
        "(models/langtomo/system2_<target>)")
    # val selects (§6.2.2's loop on the val demos): which trained target drives the policies is then a measured
    # choice, not a fixed one; test scores the chosen one once
    choose_on_val: bool = Field(False, description="the policies' System 2 is the one of [prediction] + "
                                "extra_targets (+ their other_residual twins) with the lowest closed-loop val EPE "
                                "on moving pixels (false: prediction)")
    other_residual: bool = Field(False, description="also train each target with `residual` flipped, named "
                                 "<target>_whole (residual false, the thesis's) or <target>_residual")
    # ours, not the thesis's: the UNet forecasts the change over the last motion (the reversed previous flow), so
    # copying it is its zero output; the sample is the base plus the change
    residual: bool = Field(False, description="predict the motion minus the last motion (false: the whole motion, "
                           "as the thesis)")
    # ours: MSE spreads a little motion over the many still pixels, which the mean EPE punishes and MSE hardly does
    loss: Literal["mse", "epe"] = Field("mse", description="training loss: MSE (DDPM's), or the mean end-point "
                                        "error of the prediction")
    train_timesteps: int = Field(1000, ge=10, description="DDPM training timesteps")
    ddim_steps: int = Field(5, ge=1, description="DDIM sampling steps per call (paper 25)")
    # docs/design.md: (flow + W) / (2W) maps motion to [0, 1] with 0.5 still; ×2 − 1 puts it in DDIM's [−1, 1]
    flow_norm: float = Field(0.0, ge=0, description="pixels (at unet.resolution) mapped to 1; 0: the frame width W")
    # DDPM's clip_sample_range: with a small flow_norm the motion exceeds 1 and clipping at 1 would cut it
    clip: float = Field(1.0, ge=0, description="|x0| clipped to this in flow_norm units while sampling; 0: none")
    # §6.2.2: "At the initial step, the model only takes ... random noise as the previous pixel motion"
    first_prev: Literal["noise", "zero"] = Field("noise", description="the previous motion of a rollout's first "
                                                 "call (and of training pairs with none): unit Gaussian noise in "
                                                 "the UNet's units (the thesis), or zero motion")
    prev_corrupt: float = Field(0.5, ge=0, le=1, description="probability the previous flow is corrupted (§6.5.4)")
    # §6.5.4 "a random amount of noise": we read its scale as the flow's own, so a corrupted previous flow spans
    # the true one (std ~0) to one drowned in noise as large as itself
    prev_noise_max: float = Field(1.0, ge=0, description="corruption: Gaussian noise of std U(0, this) × the "
                                  "previous flow's RMS (in the UNet's units)")
    min_motion_px: float = Field(0.25, ge=0, description="pairs whose largest |flow| is below this are dropped")
    end_frames: int = Field(4, ge=0, description="zero-motion targets per video at its last frames (§6.5.4)")
    crop_scale: tuple[float, float] = Field((0.8, 1.0), description="square crop side / frame side, resized back "
                                            "with the flow vectors rescaled (§6.5.4)")
    use_image: bool = Field(True, description="Table 6.4 'Img': the current frame as a condition")
    use_language: bool = Field(True, description="Table 6.4 'Lang': the instruction embedding as a condition")
    use_prev_flow: bool = Field(True, description="Table 6.4 'Prev Flow': the previous motion as a condition")
    # Table 6.4 "CA instead of concat": the frame as patch tokens beside the instruction in cross-attention, the
    # UNet's input then [noisy flow, previous flow] (4 channels)
    image_conditioning: Literal["concat", "cross_attention"] = Field(
        "concat", description="how System 2 sees the frame: input channels, or cross-attention tokens")
    image_patch: int = Field(4, ge=1, description="cross_attention: patch side of the frame's tokens at the UNet's "
                             "resolution")
    pretrain: TrainConfig = Field(TrainConfig(steps=150, batch_size=16, lr=1e-3, weight_decay=0.0,
                                              schedule="cosine", warmup_steps=20, checkpoint_every=100,
                                              log_every=10), description="on the pretrain videos (0 steps: none)")
    finetune: TrainConfig = Field(TrainConfig(steps=150, batch_size=16, lr=5e-4, weight_decay=0.0,
                                              schedule="cosine", warmup_steps=20, checkpoint_every=100,
                                              log_every=10), description="on the evaluation tasks' videos")
    use_pretrain: bool = Field(True, description="Table 6.4 'PT': pre-train on the demos' pretrain videos")
    pretrain_only: bool = Field(False, description="skip fine-tuning: the zero-shot row (Tables 6.2 / 6.3)")
    eval_pairs: int = Field(48, ge=1, description="held-out (x_i, y_i) pairs the EPE is measured on")


class ViTConfig(Section):
    """A ViT-Tiny-style regressor (timm VisionTransformer): hidden 192, 12 layers, 3 heads at the paper preset."""

    patch_size: int = Field(8, ge=2, description="patch side in pixels (paper 16 at 128²)")
    width: int = Field(96, ge=8, description="hidden size (ViT-Tiny 192)")
    layers: int = Field(4, ge=1, description="transformer blocks (ViT-Tiny 12)")
    heads: int = Field(3, ge=1, description="attention heads (ViT-Tiny 3)")


class PolicyTrainConfig(Section):
    """A pixel policy fitted on expert demos with MSE on the 4-d action."""

    vit: ViTConfig = ViTConfig()
    train: TrainConfig = TrainConfig(steps=300, batch_size=32, lr=1e-3, weight_decay=0.01, schedule="cosine",
                                     warmup_steps=20, checkpoint_every=100, log_every=10)
    demos_per_task: int = Field(0, ge=0, description="labelled demos per task (the first train seeds); 0: all")
    cameras: list[str] = Field(["corner"], min_length=1, description="cameras of the labelled demos")


class System1Config(PolicyTrainConfig):
    """LTM-S's learned System 1 on [x_i, x_{i+j}, ŷ_{i,i+k}] (eq 6.3)."""

    # eq 6.3 feeds System 1 the forecast ŷ: "forecast" fits it on System 2's forecasts for the labelled demos,
    # rolled on its own forecasts from each start as an episode runs; "exact" on the demos' flow y
    flow_source: Literal["forecast", "exact"] = Field("exact", description="the motion System 1 is fitted on: "
                                                      "the demos' flow (the public code's) or System 2's forecast "
                                                      "ŷ for them (eq 6.3's input at run time)")
    also_fit_other: bool = Field(False, description="also fit System 1 on the other flow_source "
                                 "(models/langtomo/system1_fit_<other>, row ltm_s_fit_<other>)")


class LangToMoConfig(Section):
    """LangToMo on the demos and their flows: System 2, LTM-S's System 1 and BC-Scratch."""

    system2: System2Config = System2Config()
    system1: System1Config = System1Config()
    # eq 6.3: a_{i+j} = F(ŷ_{i,i+k}, x_i, x_{i+j}) for j ∈ [0, k], i a multiple of k: the call period is k
    sys1_steps: int | None = Field(None, ge=1, description="System 1 control steps per System 2 call (§6.3): "
                                   "x_{i+j}, j < this, is System 1's current frame; null: the flow offset k")
    # Table 6.4 "Sys-1 & 2 same freq": System 1 called once per System 2 call, decoding all sys1_steps actions
    same_freq: bool = Field(False, description="also fit LTM-S's System 1 as a multi-action decoder on [x_i, ŷ] "
                            "(models/langtomo/system1_same_freq, row ltm_s_same_freq)")
    bc: PolicyTrainConfig = PolicyTrainConfig()
    demo_counts: list[int] = Field([], description="also fit LTM-S's System 1 and BC-Scratch on N labelled demos "
                                   "per task for each N (rows ltm_s_n<N>, bc_scratch_n<N>: the scarce-label sweep)")
    sweep_cameras: list[str] = Field(["corner"], min_length=1, description="cameras of the sweep's labelled demos")
    text: str = Field("minilm", description="instruction encoder (pipeline.text.load_encoder spec): the "
                      "packaged all-MiniLM-L6-v2 stands in for the Universal Sentence Encoder (§6.5.3)")

    def period(self, k: int) -> int:
        """System 1 steps per System 2 call: sys1_steps, or the flow offset k (eq 6.3) when unset."""
        return self.sys1_steps or k


class LangToMoParams(StageParams):
    """What stage `langtomo` reads from params.yaml."""

    seed: Seed = 0
    device: Device = "auto"
    deterministic: Deterministic = True
    demos: DemosConfig = DemosConfig()  # the evaluation tasks and the pre-training videos
    langtomo: LangToMoConfig = LangToMoConfig()
