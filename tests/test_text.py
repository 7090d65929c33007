"""pipeline.text: the real MiniLM encoder, LLM backends on a real loopback server, the static file and the cache."""

from __future__ import annotations

import json
import threading
import time
from collections import Counter
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.errors import ArtifactError, ConfigError
from pipeline.text import (
    CachedLLM,
    HTTPBackend,
    LLMConfig,
    LLMError,
    LocalBackend,
    ResponseCache,
    Sampling,
    StaticBackend,
    encoder_path,
    load_encoder,
    make_backend,
)

SENTENCES = ["the red circle moves left", "a blue square grows", "the green star rotates slowly",
             "answer : the object moves right", "what is the motion of the yellow heart ?"]
CHAT_TEMPLATE = ("{% for m in messages %}<s> user : {{ m['content'] }} {% endfor %}"
                 "{% if add_generation_prompt %}answer :{% endif %}")
GREEDY = Sampling(max_tokens=8)


# ---------------------------------------------------------------- sentence encoder

def test_minilm_encoder_shape_norm_determinism_and_meaning() -> None:
    enc = load_encoder()
    assert load_encoder() is enc and enc.dim == 384
    texts = ["a dog runs", "a puppy is running", "a stock market report"]
    a, b = enc.encode(texts), enc.encode(texts, batch_size=1)
    assert a.shape == (3, 384) and a.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-5)
    assert np.array_equal(a, enc.encode(texts))
    np.testing.assert_allclose(a, b, atol=1e-5)
    assert a[0] @ a[1] > a[0] @ a[2] + 0.2
    assert enc.encode([]).shape == (0, 384)
    assert enc.torch_module.training is False


def test_encoder_path_missing_folder(tmp_path: Path) -> None:
    assert (encoder_path("minilm") / "modules.json").is_file()
    with pytest.raises(ConfigError, match="nope.*local"):
        encoder_path(str(tmp_path / "nope"))


# ---------------------------------------------------------------- a tiny local LM and a real server

@pytest.fixture(scope="module")
def tiny_lm(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-layer Llama with a WordLevel tokenizer trained on a few sentences, saved like any HF model."""
    import torch
    from tokenizers import Tokenizer, models, pre_tokenizers, trainers
    from transformers import LlamaConfig, LlamaForCausalLM, PreTrainedTokenizerFast

    raw = Tokenizer(models.WordLevel(unk_token="[UNK]"))
    raw.pre_tokenizer = pre_tokenizers.Whitespace()
    raw.train_from_iterator(SENTENCES + ["user"], trainers.WordLevelTrainer(special_tokens=["[UNK]", "[PAD]", "<s>",
                                                                                             "</s>"]))
    tok = PreTrainedTokenizerFast(tokenizer_object=raw, unk_token="[UNK]", pad_token="[PAD]", bos_token="<s>",
                                  eos_token="</s>")
    tok.chat_template = CHAT_TEMPLATE
    torch.manual_seed(0)
    cfg = LlamaConfig(vocab_size=len(tok), hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                      num_attention_heads=2, num_key_value_heads=2, max_position_embeddings=128,
                      bos_token_id=tok.bos_token_id, eos_token_id=tok.eos_token_id, pad_token_id=tok.pad_token_id)
    folder = tmp_path_factory.mktemp("tiny_lm")
    LlamaForCausalLM(cfg).save_pretrained(folder)
    tok.save_pretrained(folder)
    return folder


@pytest.fixture(scope="module")
def local(tiny_lm: Path) -> LocalBackend:
    return LocalBackend(tiny_lm)


class _Server:
    """An OpenAI-compatible loopback server; the first path segment picks a behaviour, counted per segment."""

    def __init__(self, backend: LocalBackend) -> None:
        self.backend = backend
        self.counts: Counter[str] = Counter()
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def _send(self, status: int, body: bytes) -> None:
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(body)))
                    self.end_headers()
                    self.wfile.write(body)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timeout test)

            def do_POST(self) -> None:
                req = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                mode, _, rest = self.path.lstrip("/").partition("/")
                mode, rest = ("model", self.path.lstrip("/")) if mode == "v1" else (mode, rest)
                if rest != "v1/chat/completions":
                    return self._send(404, b'{"error": "not found"}')
                server.counts[mode] += 1
                n = server.counts[mode]
                if mode == "slow":
                    time.sleep(1.0)
                if mode == "down" or (mode == "flaky" and n <= 2):
                    return self._send(500, b'{"error": "internal"}')
                if mode == "garbage":
                    return self._send(200, b"<html>not json</html>")
                if mode == "model":
                    s = Sampling(req["temperature"], req["max_tokens"], req["top_p"], req["seed"])
                    text = server.backend.complete(req["messages"][-1]["content"], s)
                else:
                    text = f"{mode} ok"
                answer = {"object": "chat.completion", "model": req["model"],
                          "choices": [{"index": 0, "message": {"role": "assistant", "content": text},
                                       "finish_reason": "stop"}]}
                return self._send(200, json.dumps(answer).encode())

        return Handler


@pytest.fixture(scope="module")
def server(local: LocalBackend) -> Iterator[_Server]:
    srv = _Server(local)
    thread = threading.Thread(target=srv.httpd.serve_forever, daemon=True)
    thread.start()
    yield srv
    srv.httpd.shutdown()
    srv.httpd.server_close()


def test_local_backend_greedy_and_seeded(local: LocalBackend, tmp_path: Path) -> None:
    prompt = "what is the motion of the red circle ?"
    greedy = local.complete(prompt, GREEDY)
    assert greedy and greedy == local.complete(prompt, GREEDY)
    hot = Sampling(temperature=1.5, max_tokens=8, seed=3)
    assert local.complete(prompt, hot) == local.complete(prompt, hot)
    with pytest.raises(ConfigError, match="missing"):
        LocalBackend(tmp_path / "missing")


def test_http_matches_local_and_cache_hits(server: _Server, local: LocalBackend, tmp_path: Path) -> None:
    prompt = "the blue square grows"
    http = HTTPBackend(server.url + "/v1/", "tiny", timeout=30)
    assert http.complete(prompt, GREEDY) == local.complete(prompt, GREEDY) != ""

    path = tmp_path / "nested" / "cache" / "responses.parquet"
    llm = CachedLLM(http, ResponseCache(path), GREEDY)
    first = llm.ask(prompt)
    before = server.counts["model"]
    assert llm.ask_many([prompt, prompt]) == [first, first]
    assert server.counts["model"] == before and (llm.hits, llm.misses) == (2, 1)

    offline = CachedLLM(None, ResponseCache(path), GREEDY, backend_name="http", model="tiny")
    assert len(offline.cache) == 1 and offline.ask(prompt) == first
    row = pq.read_table(path).to_pylist()[0]
    assert row["prompt"] == prompt and json.loads(row["params"]) == GREEDY.as_dict() and row["backend"] == "http"


def test_http_timeout_retries_then_fails(server: _Server) -> None:
    http = HTTPBackend(server.url + "/slow", "tiny", timeout=0.3, retries=2, backoff=0.01)
    with pytest.raises(LLMError, match=r"timed out after 0\.3 s \(3 attempts\)") as err:
        http.complete("hi", GREEDY)
    assert server.counts["slow"] == 3 and "\n" not in str(err.value) and "/slow/v1/chat/completions" in str(err.value)


def test_http_5xx_retry_and_4xx_fail_fast(server: _Server) -> None:
    assert HTTPBackend(server.url + "/flaky", "m", retries=2, backoff=0.01).complete("hi", GREEDY) == "flaky ok"
    assert server.counts["flaky"] == 3
    with pytest.raises(LLMError, match=r"HTTP 500.*\(3 attempts\)") as err:
        HTTPBackend(server.url + "/down", "m", retries=2, backoff=0.01).complete("hi", GREEDY)
    assert "\n" not in str(err.value) and server.counts["down"] == 3
    with pytest.raises(LLMError, match=r"HTTP 404.*\(1 attempt\)"):
        HTTPBackend(server.url + "/nowhere/deeper", "m", retries=3, backoff=0.01).complete("hi", GREEDY)
    with pytest.raises(LLMError, match="malformed answer"):
        HTTPBackend(server.url + "/garbage", "m", retries=0).complete("hi", GREEDY)


def test_http_connection_refused_is_one_line() -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(LLMError, match=r"connection failed.*\(2 attempts\).*llm\.url") as err:
        HTTPBackend(f"http://127.0.0.1:{port}", "m", timeout=2, retries=1, backoff=0.01).complete("hi", GREEDY)
    assert "\n" not in str(err.value)


# ---------------------------------------------------------------- cache and static answers

def test_cache_miss_without_backend_names_prompt(tmp_path: Path) -> None:
    llm = CachedLLM(None, ResponseCache(tmp_path / "r.parquet"), section="concepts.llm")
    with pytest.raises(LLMError, match=r"'describe a red circle'.*r\.parquet.*concepts\.llm\.backend"):
        llm.ask("describe a red circle")
    assert not (tmp_path / "r.parquet").exists()


def test_response_cache_roundtrip_and_corrupt_files(tmp_path: Path) -> None:
    path = tmp_path / "r.parquet"
    cache = ResponseCache(path)
    key = cache.put("static", "fixture", "p", {"temperature": 0.0}, "answer")
    assert key == ResponseCache.key("static", "fixture", "p", {"temperature": 0.0}) and len(key) == 64
    assert key != ResponseCache.key("static", "fixture", "p", {"temperature": 0.5})
    assert ResponseCache(path).get(key) == "answer" and cache.get("0" * 64) is None
    path.write_bytes(b"PAR1 definitely not parquet")
    with pytest.raises(ArtifactError, match=r"r\.parquet.*delete it"):
        ResponseCache(path)
    pq.write_table(pa.table({"key": ["k"], "answer": ["a"]}), path)
    with pytest.raises(ArtifactError, match=r"r\.parquet.*columns.*delete it"):
        ResponseCache(path)


def _answers(tmp_path: Path, content: object) -> Path:
    path = tmp_path / "answers.json"
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    return path


def test_static_backend_answers_and_rejects_bad_files(tmp_path: Path) -> None:
    good = _answers(tmp_path, {"model": "hand-written-fixture", "answers": {"describe a circle": "round"}})
    static = StaticBackend(good)
    assert (static.name, static.model) == ("static", "hand-written-fixture")
    assert static.complete("describe a circle", GREEDY) == "round"
    with pytest.raises(LLMError, match=r"no answer for prompt 'describe a star' in .*answers\.json; add it"):
        static.complete("describe a star", GREEDY)
    cfg = LLMConfig(backend="static", answers=str(good))
    assert isinstance(make_backend(cfg), StaticBackend) and cfg.sampling() == Sampling(0.0, 256)
    assert make_backend(LLMConfig(backend="none")) is None
    with pytest.raises(ConfigError, match=r"llm\.model"):
        make_backend(LLMConfig(backend="http"))
    bad = ["{not json", [1, 2], {"model": "m"}, {"model": "m", "answers": {}, "extra": 1},
           {"model": "m", "answers": {"ok": "fine", "describe a star": 5}},
           {"model": "m", "answers": {"describe a star": "  "}}]
    for content in bad:
        with pytest.raises(ArtifactError, match=r"answers\.json") as err:
            StaticBackend(_answers(tmp_path, content))
        if isinstance(content, dict) and "ok" in content.get("answers", {}):
            assert "describe a star" in str(err.value)
