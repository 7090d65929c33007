"""Params of stage `boxes`: pseudo-boxes of the fixture videos for LocVLM's instruction data (§4.2.4, §4.5.3)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from pipeline.config import Section, StageParams


class BoxesConfig(Section):
    """Detector boxes on uniformly sampled frames of the shapes world, segmentation boxes on the demos."""

    detector: Literal["colour", "owlvit"] = Field("colour", description="shapes-world detector: the classical "
                                                  "colour / shape one, or OWL-ViT from owlvit_dir (paper scale)")
    owlvit_dir: str = Field("models/pretrained/owlvit-base-patch32", description="local OWL-ViT checkpoint "
                            "(config.json, weights, processor files)")
    frames: int = Field(8, ge=1, description="uniformly spaced frames annotated per video (§4.5.3: 8)")
    static_px: float = Field(5.0, ge=0, description="static object: box centre within this of its mean (§4.5.4)")
    iou: float = Field(0.5, gt=0, le=1, description="IoU of a true positive, detector against the world's boxes")
    min_saturation: float = Field(45.0, ge=0, description="colour detector: max − min channel of a shape pixel")
    min_area: int = Field(6, ge=1, description="colour detector: smallest component kept, in pixels")
    demos: bool = Field(True, description="also box the demos' task object and gripper from their segmentation")


class BoxesParams(StageParams):
    """What stage `boxes` reads from params.yaml."""

    boxes: BoxesConfig = BoxesConfig()
