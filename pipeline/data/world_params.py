"""Params of stage `world`: the procedural shapes world of docs/design.md §5."""

from __future__ import annotations

from pydantic import Field

from pipeline.config import Section, Seed, StageParams


class WorldConfig(Section):
    """The procedural shapes world of docs/design.md §5."""

    num_videos: int = Field(48, ge=3, description="videos in total, split by seed")
    num_frames: int = Field(16, ge=4, le=64, description="frames per video")
    size: int = Field(64, ge=32, le=512, description="frame height and width in pixels")
    max_objects: int = Field(3, ge=1, le=4, description="objects per video, 1..max_objects")
    max_speed: float = Field(2.5, gt=0, description="largest translation in pixels per frame")
    val_fraction: float = Field(0.15, ge=0, lt=1, description="share of videos in the val split")
    test_fraction: float = Field(0.15, ge=0, lt=1, description="share of videos in the test split")
    drift_speed: float = Field(0.3, ge=0, description="largest drift of non-actor objects in pixels per frame")
    texture_contrast: float = Field(40.0, ge=0, le=100, description="background texture amplitude in grey levels")
    typical_actor: float = Field(0.0, ge=0, le=1, description="probability that a video's actor has its motion's "
                                 "typical colour and shape (TYPICAL_ACTORS), so appearance carries part of the "
                                 "action label, as in HMDB-51 and UCF-101; 0: actors independent of motions")


class WorldParams(StageParams):
    """What stage `world` reads from params.yaml."""

    seed: Seed = 0
    world: WorldConfig = WorldConfig()
