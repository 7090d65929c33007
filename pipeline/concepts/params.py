"""Params of stage `concepts`: the action concept spaces of thesis §3.2.2, §3.2.6 and §3.5.1."""

from __future__ import annotations

from pydantic import Field

from pipeline.config import Section, Seed, StageParams
from pipeline.text.params import EncoderConfig, LLMConfig


class VariantBConfig(Section):
    """LSS-B (§3.2.6): LLM-generated label lists, deduplicated by spectral clustering of their embeddings."""

    domain: str = Field("motions of simple shapes in a video", description="what the LLM is asked to group "
                        "(paper: human actions / activities)")
    groups: int = Field(4, ge=1, description="groups the LLM sorts the domain into (paper 20)")
    per_group: int = Field(6, ge=1, description="labels asked for per group (paper: at least 100)")
    keep: int = Field(12, ge=1, description="labels kept after deduplication (paper 1000)")


class VariantCConfig(Section):
    """LSS-C (§3.2.6): labels from captions of representative training videos picked by PCA clustering."""

    captioner: str = Field("static_scene", description="static_scene: the world's caption with every motion "
                           "word removed (until the LocVLM captioner exists)")
    pool: int = Field(0, ge=0, description="random subset of training videos clustered (paper 50,000); 0: all")
    videos: int = Field(12, ge=1, description="representative videos = PCA + k-means clusters (paper 2000)")
    pca_dims: int = Field(16, ge=1, description="PCA components of the centre frames")
    keep: int = Field(8, ge=1, description="labels kept after deduplication (paper 500)")


class ConceptsConfig(Section):
    """Concept spaces: category vectors from prompted labels, description vectors from LLM answers."""

    vocab: str = Field("data/fixtures/concept_vocab.json", description="labels file: dataset_labels (variant "
                       "A), unseen_labels (disjoint from the evaluation classes), extra_words, extra_sentences")
    prompt: str = Field("a video of {label}.", description="category caption of a label (CLIP-style prompting)")
    encoder: EncoderConfig = EncoderConfig()
    llm: LLMConfig = LLMConfig()
    variant_b: VariantBConfig = VariantBConfig()
    variant_c: VariantCConfig = VariantCConfig()


class ConceptsParams(StageParams):
    """What stage `concepts` reads from params.yaml."""

    seed: Seed = 0
    concepts: ConceptsConfig = ConceptsConfig()
