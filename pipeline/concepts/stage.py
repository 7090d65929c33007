"""Stage `concepts`: the category and description concept spaces of variants A, B and C, the unseen space and
its extensions (thesis §3.2.2, §3.2.6, Table 3.5), as concepts.parquet plus basis matrices in safetensors."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.concepts.labels import static_scene_caption
from pipeline.concepts.params import ConceptsConfig
from pipeline.concepts.spaces import (
    ConceptSpace,
    category_space,
    description_space,
    normalize,
    pca_representatives,
    spectral_dedup,
    variant_b_candidates,
)
from pipeline.errors import ArtifactError, ConfigError
from pipeline.io import atomic_dir, load_npy, read_table, save_safetensors, write_table
from pipeline.report import markdown_table, write_report
from pipeline.text import CachedLLM, ResponseCache, SentenceEncoder, load_encoder, make_backend

VOCAB_KEYS = ("dataset_labels", "unseen_labels", "extra_words", "extra_sentences")
BASES = "bases.safetensors"
TABLE = "concepts.parquet"


def read_vocab(path: Path) -> dict[str, list[str]]:
    """The labels file: each of VOCAB_KEYS a non-empty list of distinct non-empty strings."""
    try:
        vocab = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"concepts.vocab: {path} not found; point it at a labels file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ArtifactError(f"{path}: not valid JSON ({exc}); fix the labels file") from None
    if not isinstance(vocab, dict) or sorted(vocab) != sorted(VOCAB_KEYS):
        got = sorted(vocab) if isinstance(vocab, dict) else type(vocab).__name__
        raise ArtifactError(f"{path}: needs exactly the keys {list(VOCAB_KEYS)}; got {got}")
    for key in VOCAB_KEYS:
        items = vocab[key]
        if not (isinstance(items, list) and items and all(isinstance(s, str) and s.strip() for s in items)):
            raise ArtifactError(f"{path}: {key} must be a non-empty list of non-empty strings")
        if len(set(items)) != len(items):
            raise ArtifactError(f"{path}: {key} repeats a label; every label must be distinct")
    return vocab


def _world_train(world_dir: Path) -> list[dict[str, Any]]:
    videos = [v for v in read_table(world_dir / "videos.parquet", "videos").to_pylist() if v["split"] == "train"]
    if not videos:
        raise ArtifactError(f"{world_dir}/videos.parquet: no training videos; make world.num_videos larger")
    return videos


def variant_c_labels(cfg: ConceptsConfig, seed: int, world_dir: Path) -> tuple[list[str], list[str]]:
    """LSS-C (§3.2.6): representative training videos by PCA clustering of their centre frames, captioned."""
    c = cfg.variant_c
    if c.captioner != "static_scene":
        raise ConfigError(f"concepts.variant_c.captioner: {c.captioner!r} is unknown; use static_scene")
    videos = _world_train(world_dir)
    if c.pool and c.pool < len(videos):
        videos = [videos[i] for i in sorted(np.random.default_rng(seed).choice(len(videos), c.pool, False))]
    frames = np.stack([load_npy(world_dir / "frames" / f"{v['video_id']}.npy", "uint8", 4)[v["num_frames"] // 2]
                       for v in videos]).astype(np.float32) / 255.0
    picks = pca_representatives(frames, c.videos, c.pca_dims, seed)
    return [videos[i]["video_id"] for i in picks], [static_scene_caption(videos[i]["caption"]) for i in picks]


def build_spaces(cfg: ConceptsConfig, seed: int, world_dir: Path, encoder: SentenceEncoder,
                 llm: CachedLLM) -> tuple[dict[str, ConceptSpace], dict[str, Any]]:
    """Every space the lss stage uses, and what went into variants B and C."""
    vocab = read_vocab(Path(cfg.vocab))

    def full(name: str, labels: list[str]) -> ConceptSpace:
        texts, cat = category_space(labels, cfg.prompt, encoder)
        lines, desc = description_space(labels, llm, encoder)
        return ConceptSpace(name, list(labels), texts, cat, lines, desc)

    b = cfg.variant_b
    groups, b_candidates = variant_b_candidates(llm, b.domain, b.groups, b.per_group)
    b_labels = spectral_dedup(b_candidates, encoder.encode(b_candidates), b.keep, seed)
    c_videos, c_captions = variant_c_labels(cfg, seed, world_dir)
    c_labels = spectral_dedup(c_captions, encoder.encode(c_captions), cfg.variant_c.keep, seed)
    words_texts, words = category_space(vocab["extra_words"], cfg.prompt, encoder)
    sentences = vocab["extra_sentences"]
    spaces = {
        "a": full("a", vocab["dataset_labels"]),
        "b": full("b", b_labels),
        "c": full("c", c_labels),
        "unseen": full("unseen", vocab["unseen_labels"]),
        # Table 3.5: extra words extend the category space only, extra sentences the description space only
        "words": ConceptSpace("words", vocab["extra_words"], words_texts, words),
        "sentences": ConceptSpace("sentences", sentences, descriptions=[[s] for s in sentences],
                                  description=normalize(encoder.encode(sentences))),
    }
    info = {"b_groups": groups, "b_candidates": len(b_candidates), "b_unique": len(set(b_candidates)),
            "c_videos": c_videos, "c_captions": len(c_captions), "c_unique": len(set(c_captions))}
    return spaces, info


def _rows(spaces: dict[str, ConceptSpace]) -> list[dict[str, Any]]:
    rows = []
    for s in spaces.values():
        for i, lab in enumerate(s.labels):
            rows.append({"space": s.name, "index": i, "label": lab,
                         "category_text": s.category_texts[i] if s.category_texts else "",
                         "descriptions": s.descriptions[i] if s.descriptions else []})
    return rows


def _tensors(spaces: dict[str, ConceptSpace]) -> dict[str, torch.Tensor]:
    out = {}
    for s in spaces.values():
        for side in ("category", "description"):
            mat = getattr(s, side)
            if mat is not None:
                out[f"{s.name}.{side}"] = torch.from_numpy(np.ascontiguousarray(mat))
    return out


def _markdown(m: dict[str, Any], cfg: ConceptsConfig) -> str:
    rows = [(name, s["labels"], s["category"], s["description"], s["example"]) for name, s in m["spaces"].items()]
    static = m["llm"]["backend"] == "static"
    source = (f"**The concept text of this run is hand-written, not generated**: no LLM exists on the fixture "
              f"machine, so the answers to the prompts of thesis §3.2.6 and §3.5.1 come from `{cfg.llm.answers}`, "
              "written by hand for the shapes-world vocabulary and read by the static backend. Set "
              "`concepts.llm.backend` to `http` or `local` to have an LLM write them." if static else
              f"The concept text of this run was written by the `{m['llm']['backend']}` LLM backend "
              f"(model `{m['llm']['model']}`); answers are cached in `{cfg.llm.cache}`.")
    return "\n".join([
        "# Concepts\n", source + "\n",
        f"Sentence encoder: `{m['encoder']}` ({m['dim']}-d). Category vectors embed each label prompted as "
        f"`{cfg.prompt}`; description vectors average the embeddings of every line of the answers to the two "
        "prompts of §3.5.1 (eq 3.1: unit L2 norm).\n",
        markdown_table(["space", "labels", "category", "description", "example label"], rows),
        f"Variant B: {m['variant_b']['candidates']} generated labels ({m['variant_b']['unique']} distinct) in "
        f"{len(m['variant_b']['groups'])} groups ({', '.join(m['variant_b']['groups'])}), deduplicated by "
        f"spectral clustering to {m['spaces']['b']['labels']}.\n",
        f"Variant C: {m['variant_c']['videos']} representative training videos by PCA + k-means of their centre "
        f"frames, captioned by `{cfg.variant_c.captioner}` — the world's own caption with every motion word "
        "removed, standing in for a visual captioner until the LocVLM model exists — giving "
        f"{m['variant_c']['unique']} distinct captions, deduplicated to {m['spaces']['c']['labels']}.\n",
        "Unseen: labels disjoint from the evaluation classes (the analog of Table 3.5's *K400 only*), extended by "
        "`words` (category space) and `sentences` (description space).\n",
    ])


def run_concepts(cfg: ConceptsConfig, seed: int, world_dir: Path, out_dir: Path, reports_dir: Path) -> dict:
    """Stage `concepts`: write concepts.parquet and bases.safetensors into out_dir, and the report."""
    start = time.perf_counter()
    encoder = load_encoder(cfg.encoder.spec)
    backend = make_backend(cfg.llm, section="concepts.llm")
    llm = CachedLLM(backend, ResponseCache(Path(cfg.llm.cache)), cfg.llm.sampling(), section="concepts.llm")
    spaces, info = build_spaces(cfg, seed, Path(world_dir), encoder, llm)
    with atomic_dir(out_dir, "concepts") as tmp:
        write_table(tmp / TABLE, _rows(spaces), "concepts")
        save_safetensors(tmp / BASES, _tensors(spaces))
    metrics = {
        "encoder": cfg.encoder.spec, "dim": int(encoder.dim),
        "llm": {"backend": cfg.llm.backend, "model": getattr(backend, "model", "none"),
                "hand_written": cfg.llm.backend == "static"},
        "spaces": {name: {"labels": len(s.labels), "category": s.category is not None,
                          "description": s.description is not None, "example": s.labels[0]}
                   for name, s in spaces.items()},
        "variant_b": {"groups": info["b_groups"], "candidates": info["b_candidates"], "unique": info["b_unique"]},
        "variant_c": {"videos": len(info["c_videos"]), "captions": info["c_captions"], "unique": info["c_unique"],
                      "picked": info["c_videos"]},
    }
    seconds = time.perf_counter() - start
    write_report(reports_dir, "concepts", metrics, _markdown(metrics, cfg),
                 timings={"seconds": round(seconds, 2), "llm_cache_hits": llm.hits, "llm_cache_misses": llm.misses})
    sizes = ", ".join(f"{k} {len(s.labels)}" for k, s in spaces.items())
    print(f"concepts: {sizes} labels; LLM {cfg.llm.backend} ({llm.hits} cached, {llm.misses} asked); "
          f"{seconds:.1f} s -> {out_dir}")
    return metrics
