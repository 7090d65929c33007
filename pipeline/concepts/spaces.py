"""Building concept spaces (thesis §3.2.2, §3.2.6): basis vectors from labels and LLM text, label deduplication
by spectral clustering, and representative videos by PCA clustering."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from pipeline.concepts.labels import (
    GROUP_LABELS_PROMPT,
    GROUPS_PROMPT,
    answer_lines,
    description_prompts,
)
from pipeline.errors import LangvideoError


class Encoder(Protocol):
    def encode(self, texts: Sequence[str], batch_size: int = 64) -> np.ndarray: ...


class Asker(Protocol):
    def ask(self, prompt: str) -> str: ...


@dataclass
class ConceptSpace:
    """One set of labels with its category and/or description basis (eq 3.2: b ∈ R^(n, d))."""

    name: str
    labels: list[str]
    category_texts: list[str] = field(default_factory=list)
    category: np.ndarray | None = None
    descriptions: list[list[str]] = field(default_factory=list)
    description: np.ndarray | None = None


def normalize(x: np.ndarray) -> np.ndarray:
    """Eq 3.1: b_i = θ_t(c_i) / ‖θ_t(c_i)‖ (the printed squared norm read as a typo for L2 normalisation)."""
    return (x / np.linalg.norm(x, axis=-1, keepdims=True).clip(1e-12)).astype(np.float32)


def category_space(labels: Sequence[str], prompt: str, encoder: Encoder) -> tuple[list[str], np.ndarray]:
    """Category vectors (§3.2.2): each label turned into a caption by prompting, then embedded (eq 3.1)."""
    texts = [prompt.format(label=lab) for lab in labels]
    return texts, normalize(encoder.encode(texts))


def description_space(labels: Sequence[str], llm: Asker, encoder: Encoder) -> tuple[list[list[str]], np.ndarray]:
    """Description vectors (§3.5.1): the answers to both prompts, one embedding per answer line, averaged."""
    lines_per_label = []
    for lab in labels:
        lines = [line for prompt in description_prompts(lab) for line in answer_lines(llm.ask(prompt))]
        if not lines:
            raise LangvideoError(f"concepts: the LLM's answers for label {lab!r} hold no description lines; "
                                 "check its answers to the two prompts of thesis §3.5.1")
        lines_per_label.append(lines)
    flat = encoder.encode([line for lines in lines_per_label for line in lines])
    bounds = np.cumsum([0] + [len(lines) for lines in lines_per_label])
    means = np.stack([flat[a:b].mean(0) for a, b in zip(bounds[:-1], bounds[1:], strict=True)])
    return lines_per_label, normalize(means)


def spectral_dedup(labels: Sequence[str], embeddings: np.ndarray, keep: int, seed: int) -> list[str]:
    """§3.2.6: spectral clustering of the label embeddings into `keep` groups of similar labels; from each
    group the label closest to its mean stays. Exact duplicates go first; the order of first appearance is kept."""
    from sklearn.cluster import SpectralClustering

    first = {lab: i for i, lab in reversed(list(enumerate(labels)))}
    idx = sorted(first.values())
    labels, emb = [labels[i] for i in idx], normalize(embeddings[idx])
    if len(labels) <= keep:
        return labels
    affinity = np.clip(emb @ emb.T, 0.0, 1.0)  # cosine similarity, negatives cut: a valid affinity matrix
    clusters = SpectralClustering(n_clusters=keep, affinity="precomputed", random_state=seed,
                                  assign_labels="discretize").fit_predict(affinity)
    chosen = []
    for c in np.unique(clusters):
        members = np.flatnonzero(clusters == c)
        centre = normalize(emb[members].mean(0))
        chosen.append(int(members[np.argmax(emb[members] @ centre)]))
    return [labels[i] for i in sorted(chosen)]


def pca_representatives(features: np.ndarray, k: int, dims: int, seed: int) -> list[int]:
    """§3.2.6 (LSS-C): PCA of the video features, k-means into k clusters, the video nearest each centroid."""
    from sklearn.cluster import KMeans
    from sklearn.decomposition import PCA

    n = len(features)
    if n <= k:
        return list(range(n))
    z = PCA(n_components=min(dims, n - 1), random_state=seed).fit_transform(features.reshape(n, -1))
    km = KMeans(n_clusters=k, random_state=seed, n_init=10).fit(z)
    picks = {int(np.argmin(((z - c) ** 2).sum(1))) for c in km.cluster_centers_}
    return sorted(picks)


def variant_b_candidates(llm: Asker, domain: str, groups: int, per_group: int) -> tuple[list[str], list[str]]:
    """LSS-B's two-step asking (§3.2.6): the domain sorted into groups, then labels for every group."""
    names = answer_lines(llm.ask(GROUPS_PROMPT.format(domain=domain, groups=groups)))
    if not names:
        raise LangvideoError("concepts: the LLM named no groups for variant B; check its answer to "
                             f"{GROUPS_PROMPT.format(domain=domain, groups=groups)!r}")
    labels = [lab for g in names for lab in answer_lines(llm.ask(GROUP_LABELS_PROMPT.format(per_group=per_group,
                                                                                             group=g)))]
    return names, labels
