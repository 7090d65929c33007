"""Shared text tools of the concepts, locvlm and mvu stages: the MiniLM sentence encoder, LLM backends (HTTP,
local, static answers file) and their response cache (docs/design.md §2, §4)."""

from pipeline.text.cache import ResponseCache
from pipeline.text.encoder import MINILM, SentenceEncoder, encoder_path, load_encoder
from pipeline.text.llm import (
    CachedLLM,
    HTTPBackend,
    LLMBackend,
    LLMError,
    LocalBackend,
    StaticBackend,
    make_backend,
)
from pipeline.text.params import EncoderConfig, LLMConfig, Sampling

__all__ = [
    "MINILM", "CachedLLM", "EncoderConfig", "HTTPBackend", "LLMBackend", "LLMConfig", "LLMError", "LocalBackend",
    "ResponseCache", "Sampling", "SentenceEncoder", "StaticBackend", "encoder_path", "load_encoder", "make_backend",
]
