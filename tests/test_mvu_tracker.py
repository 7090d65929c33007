"""MVU tracker: identities through a same-category crossing (with distinct and identical features, and a switch
when constant-velocity prediction is off), category gating, gaps against max_age, max_cost, the normalised
(x, y, area) location, IDF1 against hand-computed identity counts, empty input, and inverted boxes refused where
they enter (the IoU is boxes.detect.box_ious)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from pipeline.boxes.detect import box_ious
from pipeline.errors import ArtifactError
from pipeline.mvu.tracker import (
    Track,
    Tracker,
    TrackInput,
    _Live,
    box_centre_area,
    idf1,
    idf1_many,
    mean_location,
)

RED, BLUE = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])


def _crossing(identical: bool) -> tuple[list[list[TrackInput]], dict[int, dict[int, tuple]]]:
    """10 px boxes on one row, 4 px/frame towards each other over 12 frames: they overlap from frame 4 to 7 and
    swap sides between frames 5 and 6 (each frame's last-box IoU then favours the other object). Detections of
    odd frames come in reverse order, so list order cannot carry identity."""
    fa, fb = (RED, RED) if identical else (RED, BLUE)
    truth: dict[int, dict[int, tuple]] = {0: {}, 1: {}}
    frames = []
    for t in range(12):
        truth[0][t], truth[1][t] = (4.0 * t, 20.0, 4.0 * t + 10, 30.0), (44.0 - 4 * t, 20.0, 54.0 - 4 * t, 30.0)
        dets = [TrackInput("red circle", truth[0][t], fa), TrackInput("red circle", truth[1][t], fb)]
        frames.append(dets[::-1] if t % 2 else dets)
    return frames, truth


@pytest.mark.parametrize("identical", [False, True])
def test_crossing_keeps_identities(identical: bool) -> None:
    frames, truth = _crossing(identical)
    tracks = Tracker()(frames)
    assert [t.track_id for t in tracks] == [0, 1]
    assert {tuple(t.boxes) for t in tracks} == {tuple(path[f] for f in range(12)) for path in truth.values()}
    assert all(t.frames == list(range(12)) for t in tracks)
    score = idf1(tracks, truth)
    assert score["idf1"] == 1.0 and score["num_switches"] == 0
    assert Tracker()(frames) == tracks  # deterministic


def test_crossing_switches_without_prediction() -> None:
    """The same identical-feature crossing with the last box as prediction: at frame 6 each track's last box
    coincides with the other object's detection, so both identities swap (each track half right)."""
    frames, truth = _crossing(identical=True)
    score = idf1(Tracker(predict=False)(frames), truth)
    assert score["num_switches"] > 0
    assert score["idf1"] == pytest.approx(0.5)
    assert idf1(Tracker(predict=False)(_crossing(identical=False)[0]), truth)["idf1"] == 1.0  # features save it


def test_categories_never_share_a_track() -> None:
    """A red circle and a blue square with the same feature swap places every frame: cross-category pairs have
    IoU 1 with the last box, yet each track keeps one category."""
    a, b = (0.0, 0.0, 10.0, 10.0), (30.0, 0.0, 40.0, 10.0)
    frames = [[TrackInput("red circle", a if t % 2 == 0 else b, RED),
               TrackInput("blue square", b if t % 2 == 0 else a, RED)] for t in range(6)]
    tracks = Tracker(predict=False)(frames)
    assert [(t.category, t.frames) for t in tracks] == [("red circle", list(range(6))), ("blue square", list(range(6)))]
    lone = Tracker()([[TrackInput("red circle", a, RED)], [TrackInput("blue square", a, RED)]])
    assert [(t.track_id, t.category, t.frames) for t in lone] == [(0, "red circle", [0]), (1, "blue square", [1])]


def _moving(frames: list[int], n: int) -> list[list[TrackInput]]:
    """One object moving 2 px/frame, detected only in `frames` of n."""
    dets = {t: [TrackInput("red circle", (2.0 * t, 0.0, 2.0 * t + 10, 10.0), RED)] for t in frames}
    return [dets.get(t, []) for t in range(n)]


def test_gap_up_to_max_age_relinks_and_longer_gap_starts_a_new_track() -> None:
    tracks = Tracker(max_age=3)(_moving([0, 1, 2, 6, 7], 8))  # frames 3-5 missed: 3 = max_age
    assert [t.frames for t in tracks] == [[0, 1, 2, 6, 7]]
    tracks = Tracker(max_age=3)(_moving([0, 1, 2, 7, 8], 9))  # frames 3-6 missed: 4 > max_age
    assert [(t.track_id, t.frames) for t in tracks] == [(0, [0, 1, 2]), (1, [7, 8])]


def test_max_cost_rejects_a_far_different_detection() -> None:
    near, far = (0.0, 0.0, 10.0, 10.0), (80.0, 80.0, 90.0, 90.0)
    # cost 1 (no overlap) + 1 (orthogonal features) = 2 > 1.5: a new track
    tracks = Tracker()([[TrackInput("red circle", near, RED)], [TrackInput("red circle", far, BLUE)]])
    assert [t.frames for t in tracks] == [[0], [1]]
    # the same feature costs 1 <= 1.5: linked, unless max_cost is below it
    same = [[TrackInput("red circle", near, RED)], [TrackInput("red circle", far, RED)]]
    assert [t.frames for t in Tracker()(same)] == [[0, 1]]
    assert [t.frames for t in Tracker(max_cost=0.9)(same)] == [[0], [1]]


def test_iou_of_zero_area_boxes_is_zero() -> None:
    a = np.array([[0.0, 0.0, 10.0, 10.0], [5.0, 5.0, 5.0, 5.0]])
    iou = box_ious(a, np.array([[5.0, 0.0, 15.0, 10.0], [5.0, 5.0, 5.0, 5.0]]))
    assert iou == pytest.approx(np.array([[50 / 150, 0.0], [0.0, 0.0]]))


@pytest.mark.parametrize("box", [(10.0, 0.0, 4.0, 10.0), (0.0, 10.0, 10.0, 4.0), (0.0, 0.0, float("nan"), 10.0)])
def test_inverted_boxes_are_refused_where_they_enter(box: tuple) -> None:
    with pytest.raises(ArtifactError, match=re.escape(f"tracker input 'red circle': box {box} is not (x1, y1, x2, "
                                                      "y2) with x2 >= x1 and y2 >= y1")):
        TrackInput("red circle", box, RED)
    with pytest.raises(ArtifactError, match=re.escape(f"idf1 truth object 0 frame 2: box {box}")):
        idf1(SWAP_TRACKS, {0: {1: A, 2: box}})
    with pytest.raises(ArtifactError, match=re.escape(f"idf1 track 0 frame 1: box {box}")):
        idf1([Track(0, "x", [1], [box])], SWAP_TRUTH)
    TrackInput("red circle", (5.0, 5.0, 5.0, 5.0), RED)  # an empty box is a box


def test_a_prediction_shrunk_past_empty_is_held_empty() -> None:
    """10 px wide, then 2 px a frame later (x1 +4, x2 -4 a frame): constant velocity extrapolates an inverted box
    (width -6 the next frame, -14 the one after), held empty at its x1."""
    live = _Live(Track(0, "red circle", [0, 1], [(0.0, 0.0, 10.0, 10.0), (4.0, 0.0, 6.0, 10.0)]), RED, 2)
    assert Tracker()._predicted_box(live, 2).tolist() == [8.0, 0.0, 8.0, 10.0]
    assert Tracker()._predicted_box(live, 3).tolist() == [12.0, 0.0, 12.0, 10.0]
    assert Tracker(predict=False)._predicted_box(live, 3).tolist() == [4.0, 0.0, 6.0, 10.0]


def test_box_centre_area_and_mean_location_by_hand() -> None:
    assert box_centre_area((10, 20, 30, 60), width=100, height=200) == pytest.approx((0.2, 0.2, 0.04))
    track = Track(0, "red circle", [0, 3], [(0.0, 0.0, 10.0, 10.0), (10.0, 10.0, 30.0, 30.0)])
    assert mean_location(track, 100, 100) == pytest.approx(((0.05 + 0.2) / 2, (0.05 + 0.2) / 2, (0.01 + 0.04) / 2))


A, B = (0.0, 0.0, 10.0, 10.0), (50.0, 0.0, 60.0, 10.0)
SWAP_TRUTH = {0: dict.fromkeys(range(4), A), 1: dict.fromkeys(range(4), B)}
SWAP_TRACKS = [Track(0, "x", [0, 1, 2, 3], [A, A, B, B]), Track(1, "x", [0, 1, 2, 3], [B, B, A, A])]


def test_idf1_of_one_swap_halfway_by_hand() -> None:
    """Best one-to-one id match pairs object 0 with track 0 and 1 with 1: IDTP = 2 + 2 = 4 of 8 truth and 8 track
    boxes, IDFP = IDFN = 4, so IDF1 = 2*4 / (2*4 + 4 + 4) = 0.5 = IDP = IDR; one switch per object."""
    score = idf1(SWAP_TRACKS, SWAP_TRUTH)
    assert score == {"idf1": 0.5, "idp": 0.5, "idr": 0.5, "num_switches": 2, "idtp": 4, "idfp": 4, "idfn": 4}


def test_idf1_iou_threshold_by_hand() -> None:
    """A track on object 0 whose frame-3 box has IoU 1/3: unmatched at 0.5 (IDTP 3, IDFP = IDFN = 1, IDF1 = 6/8),
    matched at 0.3."""
    truth = {0: dict.fromkeys(range(4), A)}
    tracks = [Track(0, "x", [0, 1, 2, 3], [A, A, A, (5.0, 0.0, 15.0, 10.0)])]
    score = idf1(tracks, truth)
    assert (score["idtp"], score["idfp"], score["idfn"]) == (3, 1, 1)
    assert score["idf1"] == pytest.approx(2 * 3 / (2 * 3 + 1 + 1))
    assert idf1(tracks, truth, iou_threshold=0.3)["idf1"] == 1.0


def test_idf1_many_sums_identity_counts() -> None:
    """A perfect video (IDTP 4) and the swap video (IDTP 4, IDFP = IDFN = 4): 16 / (16 + 8) = 2/3 overall, not the
    mean 0.75 of the per-video IDF1."""
    perfect = ([Track(0, "x", [0, 1, 2, 3], [A] * 4)], {0: dict.fromkeys(range(4), A)})
    score = idf1_many([perfect, (SWAP_TRACKS, SWAP_TRUTH)])
    assert (score["idtp"], score["idfp"], score["idfn"], score["num_switches"]) == (8, 4, 4, 2)
    assert score["idf1"] == pytest.approx(2 / 3)


def test_no_detections_give_no_tracks() -> None:
    assert Tracker()([]) == []
    assert Tracker()([[], [], []]) == []
    assert [t.frames for t in Tracker()([[], _moving([1], 2)[1], []])] == [[1]]
