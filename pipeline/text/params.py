"""Params of the shared text tools: the LLM backend with its cache, and the sentence encoder (docs/design.md §2)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

from pydantic import Field

from pipeline.config import Section


@dataclass(frozen=True)
class Sampling:
    """Decoding params; part of the cache key."""

    temperature: float = 0.0
    max_tokens: int = 256
    top_p: float = 1.0
    seed: int = 0

    def as_dict(self) -> dict[str, Any]:
        """The params as a plain dict (JSON-ready)."""
        return asdict(self)


class LLMConfig(Section):
    """Which LLM writes the text the thesis has an LLM write (e.g. the concept prompts of §3.5.1)."""

    backend: Literal["static", "http", "local", "none"] = Field(
        "static", description="static: a committed answers file; http: an OpenAI-compatible server (vLLM, "
        "llama.cpp, Ollama); local: a transformers causal LM folder; none: the response cache only")
    answers: str = Field("data/fixtures/concept_answers.json", description="answers file of the static backend")
    url: str = Field("http://127.0.0.1:8000", description="base URL of the http backend, with or without /v1")
    model: str = Field("", description="model name the http server serves")
    path: str = Field("", description="model folder of the local backend")
    timeout: float = Field(60, gt=0, description="seconds per HTTP request")
    retries: int = Field(3, ge=0, description="HTTP retries after a timeout, connection error, 5xx or 429")
    cache: str = Field(".cache/llm/responses.parquet", description="Parquet response cache; every answer is "
                       "stored there at once and reused")
    temperature: float = Field(0.0, ge=0, description="sampling temperature; 0: greedy")
    max_tokens: int = Field(256, ge=1, description="most new tokens per answer")

    def sampling(self) -> Sampling:
        """The sampling params these settings ask for."""
        return Sampling(temperature=self.temperature, max_tokens=self.max_tokens)


class EncoderConfig(Section):
    """Sentence encoder of concept, caption and label embeddings."""

    spec: str = Field("minilm", description="minilm: the packaged all-MiniLM-L6-v2; else a local "
                      "sentence-transformers folder")
