"""LLM backends behind one interface (HTTP, local transformers, static answers file) and a cached front end.

The thesis has an LLM write text (concept descriptions §3.5.1, captions §4.5.3, answers §5.2); at the fixture tier
no LLM weights exist here, so a committed answers file stands in (docs/design.md §2), and every other backend is
real and tested on loopback.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol

import requests

from pipeline.errors import ArtifactError, ConfigError, LangvideoError
from pipeline.text.cache import ResponseCache
from pipeline.text.params import LLMConfig, Sampling

_RETRY_STATUS = 429  # besides every 5xx


class LLMError(LangvideoError):
    """An LLM call that failed or has no answer: the message says where and how to fix it."""


class LLMBackend(Protocol):
    """Anything that turns one user prompt into one answer."""

    name: str
    model: str

    def complete(self, prompt: str, sampling: Sampling) -> str: ...


def _short(text: str, limit: int = 60) -> str:
    """A prompt or body on one line, cut to `limit` characters."""
    one = " ".join(text.split())
    return one if len(one) <= limit else one[:limit - 1] + "…"


def _attempts(n: int) -> str:
    return f"{n} attempt" + ("" if n == 1 else "s")


class HTTPBackend:
    """OpenAI-compatible chat completions (vLLM, llama.cpp server, Ollama) with retries and backoff."""

    name = "http"

    def __init__(self, base_url: str, model: str, timeout: float = 60.0, retries: int = 3, backoff: float = 1.0,
                 api_key: str | None = None) -> None:
        base = base_url.rstrip("/")
        base = base[:-3] if base.endswith("/v1") else base
        self.url = f"{base}/v1/chat/completions"
        self.model = model
        self.timeout = timeout
        self.retries = retries
        self.backoff = backoff
        self.api_key = api_key

    def _fail(self, what: str, attempts: int, hint: str) -> LLMError:
        return LLMError(f"POST {self.url}: {what} ({_attempts(attempts)}); {hint}")

    def complete(self, prompt: str, sampling: Sampling) -> str:
        """POST the prompt as one user message; retry timeouts, connection errors, 5xx and 429."""
        body = {"model": self.model, "messages": [{"role": "user", "content": prompt}], **sampling.as_dict()}
        headers = {"Authorization": f"Bearer {self.api_key}"} if self.api_key else {}
        server_hint = "is the server running at that address? set llm.url (and llm.model) to a running server"
        for attempt in range(self.retries + 1):
            last = attempt == self.retries
            try:
                resp = requests.post(self.url, json=body, headers=headers, timeout=self.timeout)
            except requests.Timeout as exc:
                if last:
                    raise self._fail(f"timed out after {self.timeout:g} s", attempt + 1,
                                     "is the server overloaded? raise llm.timeout or " + server_hint) from exc
            except requests.ConnectionError as exc:
                if last:
                    raise self._fail(f"connection failed ({type(exc).__name__})", attempt + 1, server_hint) from exc
            else:
                if resp.status_code == 200:
                    return self._answer(resp, attempt + 1)
                retryable = resp.status_code >= 500 or resp.status_code == _RETRY_STATUS
                if last or not retryable:
                    hint = server_hint if retryable else "check llm.url and llm.model against the server"
                    raise self._fail(f"HTTP {resp.status_code}: {_short(resp.text, 120)!r}", attempt + 1, hint)
            time.sleep(self.backoff * 2 ** attempt)
        raise AssertionError("unreachable")

    def _answer(self, resp: requests.Response, attempts: int) -> str:
        """choices[0].message.content of a 200 answer."""
        try:
            content = resp.json()["choices"][0]["message"]["content"]
        except (ValueError, KeyError, IndexError, TypeError) as exc:
            raise self._fail(f"malformed answer {_short(resp.text, 120)!r}", attempts,
                             "is this an OpenAI-compatible server? set llm.url to its base URL") from exc
        if not isinstance(content, str):
            raise self._fail(f"answer content is {type(content).__name__}, not text", attempts,
                             "is this an OpenAI-compatible server? set llm.url to its base URL")
        return content


class LocalBackend:
    """A local transformers causal LM folder; chat template when the tokenizer has one, else the raw prompt."""

    name = "local"

    def __init__(self, path: str | Path, device: str = "cpu") -> None:
        from transformers import AutoModelForCausalLM, AutoTokenizer  # slow import: only when a model is built

        folder = Path(path)
        if not folder.is_dir():
            raise ConfigError(f"local LLM folder '{folder}' does not exist; set llm.path to a local transformers "
                              "model folder (config.json, weights, tokenizer)")
        try:
            self.tokenizer = AutoTokenizer.from_pretrained(folder, local_files_only=True)
            self.lm = AutoModelForCausalLM.from_pretrained(folder, local_files_only=True).to(device).eval()
        except (OSError, ValueError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ConfigError(f"local LLM folder '{folder}': not a loadable transformers causal LM ({reason}); "
                              "set llm.path to a complete model folder") from exc
        self.model = str(path)
        self.device = device
        self._lock = threading.Lock()  # one generate at a time (a server thread may share this backend)

    def _inputs(self, prompt: str) -> dict[str, Any]:
        tok = self.tokenizer
        if getattr(tok, "chat_template", None):
            text = tok.apply_chat_template([{"role": "user", "content": prompt}], tokenize=False,
                                           add_generation_prompt=True)
            enc = tok(text, return_tensors="pt", add_special_tokens=False)
        else:
            enc = tok(prompt, return_tensors="pt")
        return {k: v.to(self.device) for k, v in enc.items() if k in ("input_ids", "attention_mask")}

    def complete(self, prompt: str, sampling: Sampling) -> str:
        """Greedy at temperature 0, else seeded sampling; only the new text, stripped."""
        import torch

        inputs = self._inputs(prompt)
        pad = self.tokenizer.pad_token_id if self.tokenizer.pad_token_id is not None else self.tokenizer.eos_token_id
        kwargs: dict[str, Any] = {"max_new_tokens": sampling.max_tokens, "pad_token_id": pad}
        if sampling.temperature > 0:
            kwargs |= {"do_sample": True, "temperature": sampling.temperature, "top_p": sampling.top_p}
        else:
            kwargs |= {"do_sample": False, "temperature": None, "top_p": None, "top_k": None}
        with self._lock, torch.no_grad():
            if sampling.temperature > 0:
                torch.manual_seed(sampling.seed)
            out = self.lm.generate(**inputs, **kwargs)
        new = out[0, inputs["input_ids"].shape[1]:]
        return self.tokenizer.decode(new, skip_special_tokens=True).strip()


class StaticBackend:
    """A committed, hand-written answers file: {"model": name, "answers": {prompt: answer}} (docs/design.md §2)."""

    name = "static"

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.model, self.answers = self._load()

    def _load(self) -> tuple[str, dict[str, str]]:
        p = self.path
        if not p.is_file():
            raise ArtifactError(f"{p}: answers file not found; write it or set llm.answers to an existing file")
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise ArtifactError(f"{p}: not valid JSON ({exc}); fix the file") from exc
        if not isinstance(data, dict):
            raise ArtifactError(f"{p}: top level is {type(data).__name__}, expected an object "
                                '{"model": ..., "answers": {...}}; fix the file')
        keys = sorted(data)
        if keys != ["answers", "model"]:
            raise ArtifactError(f"{p}: top-level keys {keys}, expected exactly ['answers', 'model']; fix the file")
        model, answers = data["model"], data["answers"]
        if not isinstance(model, str) or not model.strip():
            raise ArtifactError(f"{p}: 'model' must be a non-empty string naming who wrote the answers; fix it")
        if not isinstance(answers, dict):
            raise ArtifactError(f"{p}: 'answers' is {type(answers).__name__}, expected an object prompt → answer")
        for prompt, answer in answers.items():
            if not isinstance(answer, str):
                raise ArtifactError(f"{p}: answer for prompt '{_short(prompt)}' is {type(answer).__name__}, "
                                    "expected a string; fix that entry")
            if not answer.strip():
                raise ArtifactError(f"{p}: answer for prompt '{_short(prompt)}' is empty; write it or remove it")
        return model, answers

    def complete(self, prompt: str, sampling: Sampling) -> str:
        """The file's answer to exactly this prompt (sampling is ignored)."""
        if prompt not in self.answers:
            raise LLMError(f"no answer for prompt '{_short(prompt)}' in {self.path}; add it there or configure an "
                           "http/local backend")
        return self.answers[prompt]


class CachedLLM:
    """Ask through the response cache: a hit costs nothing, a miss calls the backend and is stored at once."""

    def __init__(self, backend: LLMBackend | None, cache: ResponseCache, sampling: Sampling = Sampling(), *,
                 backend_name: str = "none", model: str = "none", section: str = "llm") -> None:
        self.backend = backend
        self.cache = cache
        self.sampling = sampling
        self.backend_name = backend.name if backend is not None else backend_name
        self.model = backend.model if backend is not None else model
        self.section = section
        self.hits = 0
        self.misses = 0

    def ask(self, prompt: str) -> str:
        """The answer to one prompt, from the cache when it holds one."""
        params = self.sampling.as_dict()
        key = ResponseCache.key(self.backend_name, self.model, prompt, params)
        cached = self.cache.get(key)
        if cached is not None:
            self.hits += 1
            return cached
        if self.backend is None:
            raise LLMError(f"no cached answer for prompt '{_short(prompt)}' in {self.cache.path} (backend "
                           f"'{self.backend_name}', model '{self.model}'), and no LLM backend is configured; set "
                           f"{self.section}.backend")
        self.misses += 1
        answer = self.backend.complete(prompt, self.sampling)
        self.cache.put(self.backend_name, self.model, prompt, params, answer)
        return answer

    def ask_many(self, prompts: Iterable[str]) -> list[str]:
        """Answers to several prompts, in order; each new one is cached as soon as it arrives."""
        return [self.ask(p) for p in prompts]


def make_backend(cfg: LLMConfig, section: str = "llm") -> LLMBackend | None:
    """The backend `cfg` names; None for backend "none" (cache only)."""
    if cfg.backend == "static":
        return StaticBackend(cfg.answers)
    if cfg.backend == "http":
        if not cfg.model:
            raise ConfigError(f"{section}.model is empty; set it to the model name the server at {cfg.url} serves")
        return HTTPBackend(cfg.url, cfg.model, timeout=cfg.timeout, retries=cfg.retries)
    if cfg.backend == "local":
        if not cfg.path:
            raise ConfigError(f"{section}.path is empty; set it to a local transformers model folder")
        return LocalBackend(cfg.path)
    return None
