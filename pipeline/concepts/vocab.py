"""The paper-scale labels file (§3.2.6, Table 3.5) written from the datasets' own label lists and WordNet 3.0:
variant A = Kinetics-400 + UCF-101 + HMDB-51 labels with overlaps removed (530 in the thesis), unseen = the
Kinetics labels that overlap neither, extra words = the most common WordNet nouns and verbs, extra sentences =
WordNet's example sentences of action verbs."""

from __future__ import annotations

import csv
import json
import re
from collections import Counter
from pathlib import Path

from pipeline.data.adapters import class_names, label_text
from pipeline.errors import ArtifactError, ConfigError

ARTICLES = {"a", "an", "the"}
# WordNet lexicographer files of physical actions (lexnames(5WN)): body, competition, consumption, contact,
# creation, motion — our reading of the thesis's "action verbs"
ACTION_LEXFILES = {29, 33, 34, 35, 36, 38}
_NON_WORD = re.compile(r"[^a-z0-9]+")
_EXAMPLE = re.compile(r'"([^"]+)"')


def _stem(word: str) -> str:
    """A crude suffix strip, enough to match "riding a bike" with "ride bike" and "push ups" with "push up"."""
    for suffix in ("ing", "s", "e"):
        if word.endswith(suffix) and len(word) - len(suffix) >= 2 and not word.endswith("ss"):
            word = word[: -len(suffix)]
    return word


def overlap_key(label: str) -> frozenset[str]:
    """Two labels overlap when their stemmed content words are the same set (articles and punctuation ignored)."""
    words = [w for w in _NON_WORD.sub(" ", label.lower()).split() if w not in ARTICLES]
    return frozenset(_stem(w) for w in words)


def kinetics_labels(path: Path) -> list[str]:
    """Distinct Kinetics labels in first-seen order, from an annotation CSV with a `label` column (the official
    train.csv / validate.csv) or a text file of one label per line."""
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: Kinetics label file not found; point --kinetics at the official train.csv "
                            "or a one-label-per-line list")
    text = path.read_text(encoding="utf-8-sig")
    if path.suffix.lower() == ".csv":
        rows = list(csv.DictReader(text.splitlines()))
        if not rows or "label" not in rows[0]:
            raise ArtifactError(f"{path}: no `label` column; expected the official Kinetics annotation CSV")
        labels = [r["label"].strip() for r in rows]
    else:
        labels = [line.strip() for line in text.splitlines()]
    labels = list(dict.fromkeys(lab for lab in labels if lab))
    if not labels:
        raise ArtifactError(f"{path}: no labels read; expected the official Kinetics annotation CSV")
    return labels


def dataset_vocabulary(kinetics: list[str], ucf101: list[str], hmdb51: list[str]) -> tuple[list[str], list[str]]:
    """(variant A's labels: the union in Kinetics, UCF, HMDB order with overlaps kept once; unseen: the Kinetics
    labels overlapping no UCF/HMDB label, as Table 3.5's "K400 only")."""
    seen: dict[frozenset[str], str] = {}
    for label in [*kinetics, *ucf101, *hmdb51]:
        seen.setdefault(overlap_key(label), label)
    downstream = {overlap_key(lab) for lab in [*ucf101, *hmdb51]}
    unseen = list(dict.fromkeys(lab for lab in kinetics if overlap_key(lab) not in downstream))
    return list(seen.values()), unseen


def _wordnet_file(root: Path, name: str) -> Path:
    path = Path(root) / name
    if not path.is_file():
        raise ArtifactError(f"{path}: WordNet 3.0 database file not found; install Debian's wordnet-base "
                            "(/usr/share/wordnet) or point --wordnet at a WordNet dict/ folder")
    return path


def wordnet_words(root: Path, per_pos: int = 1000) -> list[str]:
    """The `per_pos` most common nouns and as many verbs (Table 3.5's 2,000 words), by the summed tagged-sense
    counts of cntlist.rev; single words only, ties in alphabetical order."""
    counts: dict[str, Counter[str]] = {"1": Counter(), "2": Counter()}
    for no, line in enumerate(_wordnet_file(root, "cntlist.rev").read_text().splitlines(), 1):
        parts = line.split()
        if len(parts) != 3 or "%" not in parts[0]:
            raise ArtifactError(f"{root}/cntlist.rev:{no}: malformed line {line!r}; reinstall WordNet 3.0")
        lemma, rest = parts[0].split("%", 1)
        if rest[:1] in counts and lemma.isalpha():
            counts[rest[:1]][lemma] += int(parts[2])
    words: list[str] = []
    for pos in ("1", "2"):
        ranked = sorted(counts[pos].items(), key=lambda kv: (-kv[1], kv[0]))
        words += [w for w, _ in ranked if w not in words][:per_pos]
    return list(dict.fromkeys(words))


def wordnet_sentences(root: Path, limit: int = 10000) -> list[str]:
    """Up to `limit` distinct example sentences of WordNet verbs (Table 3.5's 10,000): the action verbs'
    (ACTION_LEXFILES, 4,682 in WordNet 3.0) first, then the other verbs' in data.verb order to reach the count."""
    action: list[str] = []
    other: list[str] = []
    for line in _wordnet_file(root, "data.verb").read_text().splitlines():
        if line.startswith("  ") or "|" not in line:
            continue  # the licence header
        fields = line.split(None, 2)
        if len(fields) < 2 or not fields[1].isdigit():
            raise ArtifactError(f"{root}/data.verb: malformed synset line {line[:40]!r}; reinstall WordNet 3.0")
        examples = [s.strip() for s in _EXAMPLE.findall(line.split("|", 1)[1]) if s.strip()]
        (action if int(fields[1]) in ACTION_LEXFILES else other).extend(examples)
    return list(dict.fromkeys(action + other))[:limit]


def build_vocab(kinetics: Path, ucf101_splits: Path, hmdb51_splits: Path, wordnet: Path, words: int = 1000,
                sentences: int = 10000) -> dict[str, list[str]]:
    """The labels file of stage `concepts` (keys of stage.VOCAB_KEYS) at paper scale."""
    if words < 1 or sentences < 1:
        raise ConfigError(f"words={words}, sentences={sentences}: both must be positive")
    ucf = [label_text("ucf101", n) for n in class_names("ucf101", ucf101_splits)]
    hmdb = [label_text("hmdb51", n) for n in class_names("hmdb51", hmdb51_splits)]
    labels, unseen = dataset_vocabulary(kinetics_labels(kinetics), ucf, hmdb)
    return {"dataset_labels": labels, "unseen_labels": unseen, "extra_words": wordnet_words(wordnet, words),
            "extra_sentences": wordnet_sentences(wordnet, sentences)}


def write_vocab(vocab: dict[str, list[str]], out: Path) -> None:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(json.dumps(vocab, indent=1) + "\n")
    tmp.replace(out)
