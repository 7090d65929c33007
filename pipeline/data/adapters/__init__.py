"""Readers for real dataset layouts on disk: UCF-101 and HMDB-51 action videos with their official splits, and an
unlabelled folder of videos."""

from pipeline.data.adapters.action_videos import (
    DATASETS,
    ActionVideo,
    class_names,
    label_text,
    read_dataset,
    read_hmdb51,
    read_ucf101,
    sample_frames,
)
from pipeline.data.adapters.video_folder import VIDEO_SUFFIXES, VideoFolder

__all__ = [
    "DATASETS",
    "VIDEO_SUFFIXES",
    "ActionVideo",
    "class_names",
    "label_text",
    "read_dataset",
    "read_hmdb51",
    "read_ucf101",
    "sample_frames",
    "VideoFolder",
]
