"""Params of stage `demos`: MetaWorld expert rollouts (docs/design.md §3, §5)."""

from __future__ import annotations

from pydantic import Field, field_validator, model_validator

from pipeline.config import Section, SeedRange, StageParams

AVDC_TASKS = [
    "door-open-v3", "door-close-v3", "basketball-v3", "shelf-place-v3", "button-press-v3",
    "button-press-topdown-v3", "faucet-close-v3", "faucet-open-v3", "handle-press-v3", "hammer-v3",
    "assembly-v3",
]  # the 11 tasks of the AVDC protocol (§6.4, Table 6.1)


class PretrainVideos(Section):
    """Action-free expert videos of tasks outside the evaluation tasks, from every camera: LangToMo System 2's
    pre-training data (the fixture analog of OpenX, §6.3); their actions are recorded but never trained on."""

    tasks: list[str] = Field(default_factory=list, description="MetaWorld v3 task names, each once; none: no "
                             "pre-training videos")
    cameras: list[str] = Field(default_factory=lambda: ["corner", "corner2", "corner3"], min_length=1,
                               description="MetaWorld camera names, each once")
    seeds: SeedRange = SeedRange(start=500, stop=501)


class DemosConfig(Section):
    """MetaWorld expert rollouts (docs/design.md §3, §5)."""

    tasks: list[str] = Field(default_factory=lambda: list(AVDC_TASKS), min_length=1,
                             description="MetaWorld v3 task names, each once")
    cameras: list[str] = Field(default_factory=lambda: ["corner"], min_length=1,
                               description="MetaWorld camera names, each once")
    train_seeds: SeedRange = SeedRange(start=0, stop=2)
    val_seeds: SeedRange = Field(SeedRange(start=100, stop=101), description="held-out episodes for model "
                                 "selection (flow estimator ranking); nothing trains on them")
    test_seeds: SeedRange = Field(SeedRange(start=200, stop=201), description="held-out episodes scored once")
    eval_seeds: SeedRange = Field(SeedRange(start=1000, stop=1025), description="closed-loop evaluation "
                                  "starts (eval_metaworld); no demos are recorded for them")
    resolution: int = Field(64, ge=32, le=512, description="rendered height and width")
    max_steps: int = Field(500, ge=10, le=500, description="episode truncation")
    steps_after_success: int = Field(10, ge=0, description="steps recorded after the first success")
    workers: int = Field(2, ge=1, description="rendering worker processes (spawned)")
    keep_failed: bool = Field(False, description="keep episodes the expert failed")
    pretrain: PretrainVideos = PretrainVideos()

    @field_validator("tasks", "cameras")
    @classmethod
    def _each_once(cls, names: list[str]) -> list[str]:
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:  # a repeat would roll out (and weight) the same episodes twice
            raise ValueError(f"lists {', '.join(repeated)} more than once; name each one once")
        return names

    def split_seeds(self) -> dict[str, SeedRange]:
        """The recorded splits of demos.tasks in table order: train, val, test."""
        return {"train": self.train_seeds, "val": self.val_seeds, "test": self.test_seeds}

    @model_validator(mode="after")
    def _pretrain_tasks_apart(self) -> DemosConfig:
        for names, what in ((self.pretrain.tasks, "tasks"), (self.pretrain.cameras, "cameras")):
            repeated = sorted({n for n in names if names.count(n) > 1})
            if repeated:
                raise ValueError(f"pretrain.{what} lists {', '.join(repeated)} more than once; name each once")
        shared = sorted(set(self.pretrain.tasks) & set(self.tasks))
        if shared:  # pre-training on the evaluation tasks would blur the pre-training-only (zero-shot) row
            raise ValueError(f"pretrain.tasks {', '.join(shared)} are also in tasks; pre-train on other tasks")
        return self

    @model_validator(mode="after")
    def _disjoint_seeds(self) -> DemosConfig:
        ranges = {**{f"{k}_seeds": v for k, v in self.split_seeds().items()}, "eval_seeds": self.eval_seeds}
        names = list(ranges)
        for i, x in enumerate(names):
            for y in names[i + 1:]:
                a, b = ranges[x], ranges[y]
                if a.start < b.stop and b.start < a.stop:
                    raise ValueError(f"{x} {a.start}..{a.stop} and {y} {b.start}..{b.stop} overlap; "
                                     "every seed range must be disjoint from the others")
        return self


class DemosParams(StageParams):
    """What stage `demos` reads: its section only (the env seeds are demos.train_seeds themselves)."""

    demos: DemosConfig = DemosConfig()
