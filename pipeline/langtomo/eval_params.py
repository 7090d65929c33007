"""Params of stage `eval_metaworld`: closed-loop MetaWorld evaluation of LangToMo and its baselines (§6.3.1)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from pydantic import Field, field_validator, model_validator

from pipeline.config import Section, SeedRange, StageParams
from pipeline.data.demos_params import DemosConfig
from pipeline.flow.params import FlowDemosConfig
from pipeline.langtomo.handcrafted import HandcraftedConfig
from pipeline.langtomo.params import LangToMoConfig
from pipeline.train.device import Bf16

BASE_POLICIES = ("expert", "random", "bc_scratch", "ltm_s", "ltm_h")
# System 1 fed another motion source (§6.3 diagnostics, Table 6.4): the expert's own next frames from the same
# simulator state, no motion, or the last observed motion; zero_shot: System 2 as pre-training left it, before any
# fine-tuning on the evaluation tasks (the analog of Tables 6.2 / 6.3)
FLOW_SOURCES = ("oracle", "zero_flow", "last_flow", "zero_shot")
# bc_scratch / ltm_s [_n<N>: the models fitted on N labelled demos per task, langtomo.demo_counts]; ltm_s / ltm_h
# [_<source>]
# ltm_s_same_freq: System 1 decoding all its actions once per System 2 call (Table 6.4 "Sys-1 & 2 same freq")
# ltm_s_fit_<forecast|exact>: the System 1 fitted on the other langtomo.system1.flow_source (also_fit_other)
# ltm_h [_object | _controller] [_<source>]: LTM-H tracking eval_metaworld.handcrafted.track's mask, or the one named
POLICY_PATTERN = re.compile(r"(expert|random)|(bc_scratch)(?:_n(\d+))?|(ltm_s_same_freq)(?:_(\w+))?"
                            r"|(ltm_s)(?:_n(\d+))?(?:_fit_(forecast|exact))?(?:_(\w+))?"
                            r"|(ltm_h)(?:_(object|controller))?(?:_(\w+))?")
ALLOWED = "expert, random, bc_scratch[_n<N>], ltm_s[_n<N>][_fit_forecast|_fit_exact][_<source>], " \
    "ltm_s_same_freq[_<source>], ltm_h[_object|_controller][_<source>]; source: " + ", ".join(FLOW_SOURCES)


@dataclass(frozen=True)
class PolicyName:
    """A parsed row name: base policy, labelled demos per task (None: the default model), motion source."""

    base: str
    demos: int | None = None
    source: str = "system2"
    track: str | None = None  # ltm_h_object / ltm_h_controller: the mask LTM-H tracks; None: handcrafted.track
    fit: str | None = None  # ltm_s_fit_<source>: System 1 fitted on that flow source, not langtomo's default


def parse_policy(name: str) -> PolicyName:
    m = POLICY_PATTERN.fullmatch(name)
    if m is None:
        raise ValueError(f"unknown policy {name}; allowed: {ALLOWED}")
    simple, bc, bc_n, same, same_src, ltm_s, s_n, s_fit, s_src, ltm_h, track, h_src = m.groups()
    source = same_src or s_src or h_src or "system2"
    if source != "system2" and source not in FLOW_SOURCES:
        raise ValueError(f"unknown policy {name}: motion source {source!r}; allowed: {ALLOWED}")
    demos = bc_n or s_n
    return PolicyName(simple or bc or same or ltm_s or ltm_h, int(demos) if demos else None, source, track, s_fit)


class EvalMetaWorldConfig(Section):
    """AVDC's protocol (11 tasks × corner/corner2/corner3 × seeds 0–24) at the paper preset; success =
    info["success"] within max_steps."""

    policies: list[str] = Field(list(BASE_POLICIES), min_length=1, description=f"rows: {ALLOWED}")
    tasks: list[str] = Field([], description="MetaWorld tasks; empty: demos.tasks")
    cameras: list[str] = Field(["corner"], min_length=1, description="evaluation cameras")
    # val selects, test reports: every choice made by looking at closed-loop results reads split val, whose starts
    # are the stage's own (val_seeds); test, demos.eval_seeds, is scored once
    split: Literal["val", "test"] = Field("test", description="the starts the rows run from: val (val_seeds, for "
                                          "choosing settings) or test (demos.eval_seeds, scored once)")
    val_seeds: SeedRange = Field(SeedRange(start=3000, stop=3100), description="closed-loop validation starts; "
                                 "disjoint from every demos seed range (a check refuses an overlap)")
    seeds: int = Field(3, ge=1, description="episodes per task and camera: the first of the split's starts")
    # the rows that carry a claim can take more seeds than the diagnostic ones; a row's seeds are always the first
    # of demos.eval_seeds, so rows share their starts (the claims pair by start)
    seeds_by_policy: dict[str, int] = Field({}, description="rows with another number of seeds than `seeds`")
    max_steps: int = Field(500, ge=1, le=500, description="success must come within this many steps")
    workers: int = Field(2, ge=1, description="episode worker processes (spawned)")
    batch_episodes: int = Field(0, ge=0, description="episodes of one policy a worker runs in lockstep, one "
                                "renderer each and one batched model call a step; 0: a policy's episodes split "
                                "evenly over the workers")
    handcrafted: HandcraftedConfig = HandcraftedConfig()
    videos: int = Field(1, ge=0, description="episodes per policy saved as videos with the forecast flow drawn")
    bf16: Bf16 = Field("auto", description="System 2 and the policies under bf16 autocast; auto: only where the "
                       "CPU runs bf16 natively (fp32 elsewhere, where emulated bf16 is 2-4x slower)")

    @field_validator("policies")
    @classmethod
    def _known(cls, names: list[str]) -> list[str]:
        for n in names:
            parse_policy(n)
        if len(set(names)) != len(names):
            raise ValueError("lists a policy more than once; name each once")
        return names

    @model_validator(mode="after")
    def _seeded_rows_run(self) -> EvalMetaWorldConfig:
        extra = sorted(set(self.seeds_by_policy) - set(self.policies))
        if extra:
            raise ValueError(f"seeds_by_policy names {extra}, which are not in policies; add them or drop them")
        if any(n < 1 for n in self.seeds_by_policy.values()):
            raise ValueError("seeds_by_policy: every row needs at least 1 seed")
        return self

    def row_seeds(self, policy: str) -> int:
        """Episodes per task and camera of one row."""
        return self.seeds_by_policy.get(policy, self.seeds)

    def most_seeds(self) -> int:
        return max([self.seeds, *self.seeds_by_policy.values()])


class FlowUpdates(Section):
    model_config = Section.model_config | {"extra": "ignore"}
    num_updates: int = Field(12, ge=1, description="flow.model.num_updates: the pretrained RAFT's refinements")


class FlowDemosOnly(Section):
    """The parts of section `flow` eval_metaworld reads: the demos' estimator and offset, and the pretrained RAFT
    that made the demo flows (flow.pretrained), which the oracle and last-flow rows then use too."""

    model_config = Section.model_config | {"extra": "ignore"}
    demos: FlowDemosConfig = FlowDemosConfig()
    pretrained: str | None = None
    model: FlowUpdates = FlowUpdates()


class EvalMetaWorldParams(StageParams):
    """What stage `eval_metaworld` reads from params.yaml (no seed: an episode's random state is fixed by its
    (task, camera, seed); the workers run on the CPU, one thread each)."""

    demos: DemosConfig = DemosConfig()  # tasks, eval seeds and the render resolution
    flow: FlowDemosOnly = FlowDemosOnly()
    langtomo: LangToMoConfig = LangToMoConfig()  # period(), text: System 1 steps per System 2 call, encoder
    eval_metaworld: EvalMetaWorldConfig = EvalMetaWorldConfig()

    @model_validator(mode="after")
    def _val_starts_apart(self) -> EvalMetaWorldParams:
        val = self.eval_metaworld.val_seeds
        ranges = {**{f"demos.{k}_seeds": v for k, v in self.demos.split_seeds().items()},
                  "demos.eval_seeds": self.demos.eval_seeds}
        for name, r in ranges.items():
            if val.start < r.stop and r.start < val.stop:
                raise ValueError(f"eval_metaworld.val_seeds {val.start}..{val.stop} overlaps {name} {r.start}.."
                                 f"{r.stop}; give the validation starts a range of their own")
        return self

    def eval_seeds(self) -> list[int]:
        """The starts of eval_metaworld.split: its own val_seeds, or the held-out demos.eval_seeds (test)."""
        return (self.eval_metaworld.val_seeds if self.eval_metaworld.split == "val" else self.demos.eval_seeds).seeds()
