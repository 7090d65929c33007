"""System 2 (§6.2.1–6.2.2): a conditional diffusers UNet that forecasts the pixel motion x_i → x_{i+k} from the
current frame, the previous motion and the instruction embedding, trained as DDPM and sampled with DDIM.

Saved as a folder: system2.json (our config), unet/ and scheduler/ (diffusers' own save_pretrained)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from safetensors.torch import save_file
from torch import nn

from pipeline.errors import ArtifactError, one_line
from pipeline.io import load_safetensors

CONFIG = "system2.json"
IMAGE_TOKENS = "image_tokens.safetensors"  # image_conditioning cross_attention: the frame's patch embedding


def image_in_channels(config: dict[str, Any]) -> bool:
    return config.get("image_conditioning", "concat") == "concat"  # folders saved before the param: concat


def build_unet(config: dict[str, Any]) -> nn.Module:
    """in 7 = [noisy flow 2, image 3, previous flow 2] (4 without the image, when it goes through cross-attention),
    out 2; cross-attention in the mid block and the down / up blocks of the `attention_levels` lowest resolutions
    (the reference has it in the mid block only: docs/design.md §6 LangToMo)."""
    from diffusers import UNet2DConditionModel

    u = config["unet"]
    levels = len(u["block_out_channels"])
    attn = [i >= levels - u["attention_levels"] for i in range(levels)]  # level 0 is the full resolution
    return UNet2DConditionModel(
        sample_size=u["resolution"], in_channels=7 if image_in_channels(config) else 4, out_channels=2,
        down_block_types=tuple("CrossAttnDownBlock2D" if a else "DownBlock2D" for a in attn),
        up_block_types=tuple("CrossAttnUpBlock2D" if a else "UpBlock2D" for a in reversed(attn)),
        block_out_channels=tuple(u["block_out_channels"]), layers_per_block=u["layers_per_block"],
        cross_attention_dim=config["text_dim"], attention_head_dim=u["attention_head_dim"],
        norm_num_groups=u["norm_num_groups"])


class System2(nn.Module):
    """Flows here are in pixels of the frames (B, 2, H, W); the UNet sees them resized to unet.resolution and
    divided by the flow norm, so a still pixel is 0 and |flow| = W maps to 1."""

    def __init__(self, config: dict[str, Any], unet: nn.Module | None = None) -> None:
        from diffusers import DDIMScheduler, DDPMScheduler

        super().__init__()
        self.config = dict(config)
        self.unet = unet if unet is not None else build_unet(self.config)
        if unet is None and self.residual:  # a new residual model starts at the last motion
            nn.init.zeros_(self.unet.conv_out.weight)
            nn.init.zeros_(self.unet.conv_out.bias)
        kind = "epsilon" if config["prediction"] == "epsilon" else "sample"  # "regress" never samples
        clip = float(config.get("clip", 1.0))  # folders saved before the param clip at 1
        self.train_scheduler = DDPMScheduler(num_train_timesteps=config["train_timesteps"], clip_sample=clip > 0,
                                             clip_sample_range=clip or 1.0, prediction_type=kind)
        self.sample_scheduler = DDIMScheduler.from_config(self.train_scheduler.config)
        if not image_in_channels(self.config):  # Table 6.4 "CA": patch tokens of the frame, with positions
            p, d = int(self.config["image_patch"]), int(self.config["text_dim"])
            self.image_tokens = nn.Conv2d(3, d, p, stride=p)
            self.image_positions = nn.Parameter(torch.zeros(1, (self.res // p) ** 2, d))

    @property
    def res(self) -> int:
        return int(self.config["unet"]["resolution"])

    def norm(self) -> float:
        return float(self.config["flow_norm"] or self.res)

    # --- conditions and targets at the UNet's resolution ---------------------------------------------------------

    def to_unit(self, flow_px: torch.Tensor, scale: float) -> torch.Tensor:
        """Flow in pixels of a frame `scale` × the UNet side -> the UNet's units at its resolution."""
        if flow_px.shape[-1] != self.res:
            flow_px = F.interpolate(flow_px, size=(self.res, self.res), mode="bilinear", align_corners=False)
        return flow_px / scale / self.norm()

    def from_unit(self, y: torch.Tensor, size: int) -> torch.Tensor:
        """The UNet's units -> pixels of a size × size frame (upsampled, vectors rescaled with the image)."""
        flow = y * self.norm() * (size / self.res)
        return F.interpolate(flow, size=(size, size), mode="bilinear", align_corners=False) if size != self.res \
            else flow

    def condition(self, images: torch.Tensor, prev_unit: torch.Tensor, text: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor]:
        """([image in [−1, 1], previous flow] (B, 5, r, r), text (B, 1, D)); a condition switched off
        (Table 6.4) is zeros. With image_conditioning cross_attention: ([previous flow] (B, 2, r, r), [text, frame
        patch tokens] (B, 1 + (r / patch)², D))."""
        if images.shape[-1] != self.res:
            images = F.interpolate(images, size=(self.res, self.res), mode="bilinear", antialias=True)
        images = images * 2 - 1
        if not self.config["use_image"]:
            images = torch.zeros_like(images)
        if not self.config["use_prev_flow"]:
            prev_unit = torch.zeros_like(prev_unit)
        if not self.config["use_language"]:
            text = torch.zeros_like(text)
        if image_in_channels(self.config):
            return torch.cat([images, prev_unit], 1), text[:, None, :]
        tokens = self.image_tokens(images).flatten(2).transpose(1, 2) + self.image_positions
        return prev_unit, torch.cat([text[:, None, :], tokens], 1)

    @property
    def residual(self) -> bool:
        """system2.residual: the UNet forecasts the change over the last motion (folders saved before it: False)."""
        return bool(self.config.get("residual", False))

    @property
    def first_prev(self) -> str:
        """system2.first_prev: the previous motion of a first call, "noise" (§6.2.2) or "zero" (folders saved
        before the param: zero when residual, else noise)."""
        return str(self.config.get("first_prev", "zero" if self.residual else "noise"))

    def base(self, prev_unit: torch.Tensor) -> torch.Tensor:
        """What the UNet's output is added to: the last motion (the reversed previous flow) when system2.residual,
        else zero motion (the thesis's System 2 predicts the whole flow)."""
        if not self.residual or not self.config["use_prev_flow"]:
            return torch.zeros_like(prev_unit)
        return -prev_unit

    def forward(self, noisy: torch.Tensor, timesteps: torch.Tensor, cond: torch.Tensor,
                text: torch.Tensor) -> torch.Tensor:
        return self.unet(torch.cat([noisy, cond], 1), timesteps, encoder_hidden_states=text).sample

    # --- training (eq 6.2 as the DDPM objective) ---------------------------------------------------------------

    def loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The prediction's error: MSE (DDPM's), or with system2.loss "epe" the mean end-point error, the metric's
        own form. batch: image (B,3,r,r) in [0,1], target / prev (B,2,r,r) in UNet units, noise (B,2,r,r),
        timesteps (B,) — all drawn by the batch function, so the loss is reproducible."""
        cond, text = self.condition(batch["image"], batch["prev"], batch["text"])
        base = batch["base"] if "base" in batch else self.base(batch["prev"])  # zero for first-call pairs
        x0, noise, t = batch["target"] - base, batch["noise"], batch["timesteps"]
        kind = self.config["prediction"]
        if kind == "regress":  # Table 6.4 "No diffusion": a direct regressor from a zero input
            return self.error(self(torch.zeros_like(x0), torch.zeros_like(t), cond, text), x0)
        noisy = self.train_scheduler.add_noise(x0, noise, t)
        return self.error(self(noisy, t, cond, text), noise if kind == "epsilon" else x0)

    def error(self, out: torch.Tensor, want: torch.Tensor) -> torch.Tensor:
        if self.config.get("loss", "mse") == "mse":
            return F.mse_loss(out, want)
        return ((out - want).square().sum(1) + 1e-6).sqrt().mean()  # smoothed at 0, where the norm has no gradient

    # --- inference (§6.2.2: DDIM from noise; the first call with noise as the previous flow) -------------------

    @torch.no_grad()
    def predict(self, images: torch.Tensor, prev_px: torch.Tensor | None, text: torch.Tensor,
                generator: torch.Generator | list[torch.Generator], steps: int | None = None) -> torch.Tensor:
        """images (B, 3, H, W) in [0, 1], prev_px (B, 2, H, W) pixels or None (the first call: the previous motion
        is noise or zero, per first_prev, and a residual model's base is zero), text (B, D) -> the forecast flow
        (B, 2, H, W) in pixels of the frames. One generator per sample makes each sample's noise independent of
        what else is in the batch."""
        self.eval()
        device = next(self.parameters()).device
        size, b = images.shape[-1], images.shape[0]
        shape = (b, 2, self.res, self.res)
        gens = generator if isinstance(generator, list) else None

        def noise() -> torch.Tensor:
            if gens is None:
                return torch.randn(shape, generator=generator).to(device)
            return torch.stack([torch.randn(shape[1:], generator=g) for g in gens]).to(device)

        if prev_px is not None:
            prev = self.to_unit(prev_px.to(device), size / self.res)
        else:  # §6.2.2: "at the initial step ... random noise as the previous pixel motion"
            prev = noise() if self.first_prev == "noise" else torch.zeros(shape, device=device)
        cond, emb = self.condition(images.to(device), prev, text.to(device))
        if self.config["prediction"] == "regress":
            y = self(torch.zeros(shape, device=device), torch.zeros(b, device=device, dtype=torch.long), cond, emb)
        else:
            sched = self.sample_scheduler
            sched.set_timesteps(steps or self.config["ddim_steps"])
            y = noise()
            for t in sched.timesteps:
                out = self(y, t.expand(b).to(device), cond, emb)
                y = sched.step(out, t, y, eta=0.0).prev_sample
        if prev_px is None or not self.residual:
            return self.from_unit(y, size)
        return self.from_unit(y, size) + self.base(prev_px.to(device))  # the last motion at the frames' resolution

    # --- folders ----------------------------------------------------------------------------------------------

    def save_pretrained(self, folder: str | Path) -> None:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / CONFIG).write_text(json.dumps(self.config, indent=2, sort_keys=True) + "\n")
        self.unet.save_pretrained(folder / "unet", safe_serialization=True)
        self.train_scheduler.save_pretrained(folder / "scheduler")
        if not image_in_channels(self.config):
            save_file({k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()
                       if k.startswith("image_")}, str(folder / IMAGE_TOKENS))

    @classmethod
    def from_pretrained(cls, folder: str | Path) -> System2:
        from diffusers import UNet2DConditionModel

        folder = Path(folder)
        if not (folder / CONFIG).is_file() or not (folder / "unet").is_dir():
            raise ArtifactError(f"{folder}: no System 2 model ({CONFIG} and unet/); run `dvc repro langtomo`")
        try:
            unet = UNet2DConditionModel.from_pretrained(folder / "unet", low_cpu_mem_usage=False)  # no accelerate
        except Exception as exc:  # diffusers raises OSError, SafetensorError, ValueError … for a corrupt folder
            raise ArtifactError(f"{folder / 'unet'}: not a readable UNet ({one_line(exc)}); run `dvc repro "
                                "langtomo`") from None
        model = cls(json.loads((folder / CONFIG).read_text()), unet)
        if not image_in_channels(model.config):
            if not (folder / IMAGE_TOKENS).is_file():
                raise ArtifactError(f"{folder}: no {IMAGE_TOKENS} for its cross-attention image tokens; run "
                                    "`dvc repro langtomo`")
            state = load_safetensors(folder / IMAGE_TOKENS, "run `dvc repro langtomo`")
            if set(state) != {k for k in model.state_dict() if k.startswith("image_")}:
                raise ArtifactError(f"{folder}/{IMAGE_TOKENS}: holds {sorted(state)}, not the image tokens' "
                                    "weights; run `dvc repro langtomo`")
            model.load_state_dict(state, strict=False)  # the UNet's weights came with it above
        return model
