"""The paper-scale labels file from the datasets' label lists and the real WordNet 3.0 (Debian's wordnet-base),
and the unlabelled video folder LSS self-distils on at paper scale."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from test_adapters import _colour_video

from pipeline.concepts.stage import read_vocab
from pipeline.concepts.vocab import (
    dataset_vocabulary,
    kinetics_labels,
    overlap_key,
    wordnet_sentences,
    wordnet_words,
)
from pipeline.data.adapters import VideoFolder
from pipeline.errors import ArtifactError
from pipeline.lss.params import LSSConfig
from pipeline.lss.stage import ssl_videos
from pipeline.lss.views import view_batch_fn

WORDNET = Path("/usr/share/wordnet")


def test_overlapping_labels_share_a_key():
    assert overlap_key("riding a bike") == overlap_key("ride bike")  # Kinetics vs HMDB wording
    assert overlap_key("Playing Guitar") == overlap_key("playing guitar")
    assert overlap_key("push ups") == overlap_key("push up")
    assert overlap_key("playing guitar") != overlap_key("playing violin")


def test_dataset_vocabulary_removes_overlaps_and_keeps_unseen_kinetics_labels():
    kinetics = ["riding a bike", "playing guitar", "abseiling", "abseiling"]
    labels, unseen = dataset_vocabulary(kinetics, ["playing guitar", "yo yo"], ["ride bike", "cartwheel"])
    assert labels == ["riding a bike", "playing guitar", "abseiling", "yo yo", "cartwheel"]
    assert unseen == ["abseiling"]


def test_kinetics_labels_from_the_official_csv_and_a_plain_list(tmp_path):
    csv = tmp_path / "train.csv"
    csv.write_text("label,youtube_id,time_start,time_end,split,is_cc\n"
                   "abseiling,aaa,0,10,train,0\nair drumming,bbb,3,13,train,0\nabseiling,ccc,1,11,train,0\n")
    assert kinetics_labels(csv) == ["abseiling", "air drumming"]
    plain = tmp_path / "labels.txt"
    plain.write_text("abseiling\n\nair drumming\n")
    assert kinetics_labels(plain) == ["abseiling", "air drumming"]
    bad = tmp_path / "bad.csv"
    bad.write_text("youtube_id,split\naaa,train\n")
    with pytest.raises(ArtifactError, match="no `label` column"):
        kinetics_labels(bad)
    with pytest.raises(ArtifactError, match="not found"):
        kinetics_labels(tmp_path / "missing.csv")


def test_wordnet_words_and_sentences_from_the_real_database():
    words = wordnet_words(WORDNET, 1000)
    assert len(words) == len(set(words)) == 2000  # a verb already among the nouns is skipped, not counted
    assert words[0] == "person" and "be" in words and "walk" in words
    sentences = wordnet_sentences(WORDNET, 10000)
    assert len(sentences) == 10000 and len(set(sentences)) == 10000
    assert sentences[0] == "I can breathe better when the air is clean"  # verb.body, the first action file


def test_wordnet_folder_without_the_database_is_named(tmp_path):
    with pytest.raises(ArtifactError, match="cntlist.rev: WordNet 3.0 database file not found"):
        wordnet_words(tmp_path)


def test_concept_vocab_command_writes_a_labels_file_the_stage_reads(tmp_path):
    ucf, hmdb = tmp_path / "ucfTrainTestlist", tmp_path / "splits"
    ucf.mkdir()
    hmdb.mkdir()
    (ucf / "classInd.txt").write_text("1 PlayingGuitar\n2 YoYo\n")
    for name in ("ride_bike", "cartwheel"):
        (hmdb / f"{name}_test_split1.txt").write_text("")
    (tmp_path / "k400.txt").write_text("riding a bike\nplaying guitar\nabseiling\n")
    out = tmp_path / "vocab.json"
    run = subprocess.run([sys.executable, "-m", "pipeline.cli", "concept-vocab", "--kinetics",
                          str(tmp_path / "k400.txt"), "--ucf101-splits", str(ucf), "--hmdb51-splits", str(hmdb),
                          "--out", str(out), "--words", "5", "--sentences", "7"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    vocab = read_vocab(out)
    assert vocab["dataset_labels"] == ["riding a bike", "playing guitar", "abseiling", "yo yo", "cartwheel"]
    assert vocab["unseen_labels"] == ["abseiling"]
    assert len(vocab["extra_words"]) == 10 and len(vocab["extra_sentences"]) == 7
    assert json.loads(out.read_text()) == vocab


def test_video_folder_lists_videos_at_any_depth_and_feeds_the_views(tmp_path):
    for rel in ("b/clip2.avi", "a/deeper/clip1.avi", "clip3.avi"):
        _colour_video(tmp_path / "videos" / rel)
    (tmp_path / "videos" / "notes.txt").write_text("not a video")
    folder = VideoFolder(tmp_path / "videos", frames=5, size=16)
    assert [p.name for p in folder.paths] == ["clip1.avi", "clip2.avi", "clip3.avi"] and len(folder) == 3
    assert folder[0].shape == (5, 16, 16, 3) and folder[0].dtype == np.uint8
    assert len(VideoFolder(tmp_path / "videos", 5, 16, max_videos=2)) == 2
    cfg = LSSConfig.model_validate({"data": {"source": "video_folder", "root": str(tmp_path / "videos"),
                                             "decode_frames": 5}, "views": {"frames": 2, "size": 16},
                                   "eval": {"frames": 2}})
    videos = ssl_videos(cfg, None)
    batch = view_batch_fn(videos, cfg.views, 2)(0, torch.Generator().manual_seed(0))
    assert batch["view1"].shape == batch["view2"].shape == (2, 2, 3, 16, 16)


def test_video_folder_errors_name_the_folder(tmp_path):
    with pytest.raises(ArtifactError, match="video folder not found"):
        VideoFolder(tmp_path / "absent", 4, 16)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ArtifactError, match="no video files"):
        VideoFolder(tmp_path / "empty", 4, 16)
    cfg = LSSConfig.model_validate({"data": {"source": "video_folder"}})
    with pytest.raises(Exception, match="lss.data.root: empty"):
        ssl_videos(cfg, None)
