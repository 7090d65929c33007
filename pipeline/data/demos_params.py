"""Params of stage `demos`: MetaWorld expert rollouts (docs/design.md §3, §5)."""

from __future__ import annotations

from pydantic import Field, field_validator, model_validator

from pipeline.config import Section, SeedRange, StageParams

AVDC_TASKS = [
    "door-open-v3", "door-close-v3", "basketball-v3", "shelf-place-v3", "button-press-v3",
    "button-press-topdown-v3", "faucet-close-v3", "faucet-open-v3", "handle-press-v3", "hammer-v3",
    "assembly-v3",
]  # the 11 tasks of the AVDC protocol (§6.4, Table 6.1)


class DemosConfig(Section):
    """MetaWorld expert rollouts (docs/design.md §3, §5)."""

    tasks: list[str] = Field(default_factory=lambda: list(AVDC_TASKS), min_length=1,
                             description="MetaWorld v3 task names, each once")
    cameras: list[str] = Field(default_factory=lambda: ["corner"], min_length=1,
                               description="MetaWorld camera names, each once")
    train_seeds: SeedRange = SeedRange(start=0, stop=2)
    eval_seeds: SeedRange = SeedRange(start=1000, stop=1025)
    resolution: int = Field(64, ge=32, le=512, description="rendered height and width")
    max_steps: int = Field(500, ge=10, le=500, description="episode truncation")
    steps_after_success: int = Field(10, ge=0, description="steps recorded after the first success")
    workers: int = Field(2, ge=1, description="rendering worker processes (spawned)")
    keep_failed: bool = Field(False, description="keep episodes the expert failed")

    @field_validator("tasks", "cameras")
    @classmethod
    def _each_once(cls, names: list[str]) -> list[str]:
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:  # a repeat would roll out (and weight) the same episodes twice
            raise ValueError(f"lists {', '.join(repeated)} more than once; name each one once")
        return names

    @model_validator(mode="after")
    def _disjoint_seeds(self) -> DemosConfig:
        a, b = self.train_seeds, self.eval_seeds
        if a.start < b.stop and b.start < a.stop:
            raise ValueError(f"train_seeds {a.start}..{a.stop} and eval_seeds {b.start}..{b.stop} overlap")
        return self


class DemosParams(StageParams):
    """What stage `demos` reads: its section only (the env seeds are demos.train_seeds themselves)."""

    demos: DemosConfig = DemosConfig()
