"""LocVLM's instruction data and evaluation items: the templates rendered against the thesis's text, LocPred only
for single-instance objects, NegPred from absent categories, POPE's three negative settings and metrics by hand,
and the spatial-reasoning triplets of §4.5.5."""

from __future__ import annotations

import random
from collections import Counter

import pytest

from pipeline.locvlm.codecs import decode_box
from pipeline.locvlm.instructions import (
    FLIP_LR,
    FLIP_UD,
    action_items,
    cooccurrence,
    flip_box,
    flipped_samples,
    frame_boxes,
    keyword_correct,
    keyword_counts,
    localisation_samples,
    mentions,
    novel_pope_items,
    pope_items,
    pope_metrics,
    spatial_items,
)
from pipeline.locvlm.templates import (
    LOC_QUESTIONS,
    PSEUDO_CAPTION_PROMPT,
    REPR,
    REVLOC_QUESTIONS,
    locpred,
    negpred,
    revloc,
    spatial_in_context,
)


def test_every_template_renders_as_the_thesis_writes_it():
    rng = random.Random(0)
    seen = {locpred("dog", "[4, 52, 13, 63]", "box", rng)[0] for _ in range(200)}
    assert seen == {
        "Where is the object described dog located in image in terms of (x1,y1,x2,y2) bbox?",
        "What is the location of object described dog in terms of (x1,y1,x2,y2) bbox?",
        "Localize the object described dog in terms of (x1,y1,x2,y2) bbox?",
        "Provide a (x1,y1,x2,y2) bbox for the the object described dog?",
        "Generate a (x1,y1,x2,y2) bbox for the the object described dog?"}
    assert locpred("dog", "[9, 58]", "point", rng)[1] == "It is located at [9, 58]"
    assert "(cx,cy) point" in locpred("dog", "[9, 58]", "point", rng)[0]
    q, a = negpred("cat", "box", rng)
    assert q in {t.format(category="cat", repr="(x1,y1,x2,y2) bbox") for t in LOC_QUESTIONS}
    assert a == "There is no such object in the image"
    assert {revloc("dog", "[1, 2, 3, 4]", rng)[0] for _ in range(100)} == {
        "Describe the object located at [1, 2, 3, 4]?", "Provide a caption for object at [1, 2, 3, 4]?",
        "What is at location [1, 2, 3, 4] in image?"}
    assert revloc("dog", "[1, 2, 3, 4]", rng)[1] == "There is a dog."
    assert len(REVLOC_QUESTIONS) == 3
    assert PSEUDO_CAPTION_PROMPT.format(category="dog") == (
        "Describe the dog in this image using one short sentence, referring to its visual features and spatial "
        "position relative to other objects in image.")
    # one convention: each answer names the side of the question's second object relative to its first
    assert spatial_in_context("cup", "dog", "cat", "left") == (
        "Q: Which side of cup is dog located? A: The dog is located to the right of cup. "
        "Q: Which side of dog is cup located? A: The cup is located to the left of dog. "
        "Q: Which side of cat is cup located?")
    assert spatial_in_context("cup", "dog", "cat", "left", "training") == (
        "Q: Is the dog to the left or to the right of the cup? A: right. "
        "Q: Is the cup to the left or to the right of the dog? A: left. "
        "Q: Is the cup to the left or to the right of the cat?")


def _box(video, frame, category, x1, y1, x2, y2):
    return {"video_id": video, "frame": frame, "category": category, "x1": x1, "y1": y1, "x2": x2, "y2": y2}


VIDEOS = [{"video_id": "v0", "width": 64, "height": 64, "frames": [0], "present": ["red circle", "blue star"],
           "absent": ["green heart", "yellow cross"]},
          {"video_id": "v1", "width": 64, "height": 64, "frames": [0], "present": ["red circle", "green heart"],
           "absent": ["blue star", "yellow cross"]}]
ROWS = [_box("v0", 0, "red circle", 2, 2, 10, 10), _box("v0", 0, "blue star", 40, 40, 50, 50),
        _box("v0", 0, "blue star", 52, 2, 60, 8),  # a second star: not single-instance, no LocPred for it
        _box("v1", 0, "red circle", 2, 30, 10, 38), _box("v1", 0, "green heart", 50, 30, 60, 40)]


def test_localisation_samples_keep_single_instance_objects_and_parse_back():
    samples = localisation_samples(VIDEOS, frame_boxes(ROWS), "ivb", "box", 224, random.Random(0))
    tasks = Counter((s.video_id, s.task) for s in samples)
    assert tasks == {("v0", "locpred"): 1, ("v0", "revloc"): 1, ("v0", "negpred"): 1, ("v1", "locpred"): 2,
                     ("v1", "revloc"): 2, ("v1", "negpred"): 1}
    for s in samples:
        if s.task == "locpred":
            got = decode_box(s.answer, 64, 64, "ivb")
            assert max(abs(g - b) for g, b in zip(got, s.box, strict=True)) <= 64 / 224 / 2 + 1e-9
        if s.task == "negpred":
            assert "star" not in s.question or s.video_id == "v1"  # negatives come from the absent list


def wording(sample) -> str:
    """The §4.5.2 question a LocPred / NegPred sample was asked in."""
    (hit,) = [q for q in LOC_QUESTIONS if q.format(category=sample.category, repr=REPR["box"]) == sample.question]
    return hit


def test_a_shared_question_asks_every_object_of_a_frame_in_one_wording():
    def wordings(shared: bool, seed: int) -> dict:
        samples = localisation_samples(VIDEOS, frame_boxes(ROWS), "ivb", "box", 64, random.Random(seed),
                                       shared_question=shared)
        samples += flipped_samples(samples, 64, 64, "ivb", "box", 64, random.Random(seed), shared)
        out: dict = {}
        for s in samples:
            if s.task != "revloc":
                out.setdefault((s.video_id, s.frame, s.flip), set()).add(wording(s))
        return out

    for seed in range(20):
        assert all(len(w) == 1 for w in wordings(True, seed).values())
    # the thesis's per-sample draw gives a frame's three samples (v1: two LocPred, one NegPred) several wordings
    assert any(len(w) > 1 for seed in range(20) for w in wordings(False, seed).values())
    before = localisation_samples(VIDEOS, frame_boxes(ROWS), "ivb", "box", 64, random.Random(3))
    assert before == localisation_samples(VIDEOS, frame_boxes(ROWS), "ivb", "box", 64, random.Random(3),
                                          shared_question=False)


def test_flipped_boxes_by_hand_and_flipped_samples_parse_back():
    # a 64 x 48 frame, the box x 10..20, y 5..9 in pixel edges: mirrored x 44..54, upside down y 39..43
    assert flip_box((10, 5, 20, 9), 64, 48, FLIP_LR) == (44, 5, 54, 9)
    assert flip_box((10, 5, 20, 9), 64, 48, FLIP_UD) == (10, 39, 20, 43)
    assert flip_box((10, 5, 20, 9), 64, 48, FLIP_LR | FLIP_UD) == (44, 39, 54, 43)
    samples = localisation_samples(VIDEOS, frame_boxes(ROWS), "ivb", "box", 64, random.Random(0))
    flipped = flipped_samples(samples, 64, 64, "ivb", "box", 64, random.Random(1))
    assert len(flipped) == 3 * len(samples)
    assert Counter(s.flip for s in flipped) == {1: len(samples), 2: len(samples), 3: len(samples)}
    for s in flipped:
        assert s.task != "negpred" or (s.box is None and s.answer == "There is no such object in the image")
        if s.task == "locpred":
            assert decode_box(s.answer, 64, 64, "ivb", 64) == pytest.approx(s.box, abs=0.5)


def test_pope_settings_and_metrics_by_hand():
    boxes = frame_boxes(ROWS)
    co = cooccurrence(boxes)
    assert co["red circle"] == Counter({"blue star": 1, "green heart": 1})
    rng = random.Random(0)
    for setting in ("random", "popular", "adversarial"):
        items = pope_items(VIDEOS, boxes, setting, rng, co)
        assert [a for *_, a in items].count("yes") == [a for *_, a in items].count("no") == 2
    popular = pope_items(VIDEOS, boxes, "popular", rng, co)
    assert ("v1", 0, "Is there a blue star in the image?", "no") in popular  # the corpus's most frequent absent
    m = pope_metrics(["Yes, there is.", "no", "yes", "No."], ["yes", "yes", "no", "no"])
    assert m == {"accuracy": 0.5, "precision": 0.5, "recall": 0.5, "f1": 0.5, "yes_ratio": 0.5}
    with pytest.raises(ValueError, match="unknown POPE setting"):
        pope_items(VIDEOS, boxes, "hard", rng)


def test_spatial_triplets_follow_the_thesis_rules():
    rows = [_box("v", 0, "red circle", 2, 2, 10, 10), _box("v", 0, "blue star", 44, 40, 52, 48),
            _box("v", 0, "green heart", 50, 2, 60, 12)]
    video = [{"video_id": "v", "width": 64, "height": 64, "frames": [0]}]
    items = spatial_items(video, frame_boxes(rows))
    direct = {i.prompt: i.target for i in items if not i.in_context}
    assert direct["Which side of red circle is blue star located?"] == "right"
    assert direct["Which side of green heart is red circle located?"] == "left"
    # the training QA's phrasing asks the same pairs with the same target: the side of the second-named object
    assert direct["Is the blue star to the left or to the right of the red circle?"] == "right"
    assert len(direct) == 8  # the two opposite-side pairs, both ways, in both phrasings
    assert Counter(i.phrasing for i in items) == {"thesis": 5, "training": 5}
    icl = {i.phrasing: i for i in items if i.in_context}
    assert icl["thesis"].prompt.startswith("Q: Which side of red circle is blue star located? A: The blue star is "
                                           "located to the right of red circle.")
    # the query "Which side of obj_3 is obj_1 located?" asks obj_1's side: red circle, alone on the left
    assert icl["thesis"].prompt.endswith("Q: Which side of green heart is red circle located?")
    assert icl["thesis"].target == icl["training"].target == "left"
    central = rows[:2] + [_box("v", 0, "green heart", 28, 2, 36, 12)]  # a centre in the central 20 %
    assert spatial_items(video, frame_boxes(central)) == []


def test_the_keyword_rule_as_section_4_5_5_states_it():
    # "we simply query if the terms left or right are present in the generated outputs, and rate it a success if
    # the target term is present in the generated response"
    assert keyword_correct("The blue star is located to the left of red circle.", "left")
    assert keyword_correct("left or right", "left") and keyword_correct("Left.", "left")  # present: a success
    assert not keyword_correct("It is to the right.", "left")
    assert not keyword_correct("leftover", "left") and not keyword_correct("", "right")  # whole words only


def test_left_right_keyword_counts_of_table_4_13_by_hand():
    texts = ["The cup is to the left of the dog.", "Turn right.", "the right side, the right one", "leftover"]
    assert keyword_counts(texts) == {
        "left": {"texts": 1, "the {} ": 1, "{} side": 0, "to the {}": 1},
        "right": {"texts": 2, "the {} ": 2, "{} side": 1, "to the {}": 0}}


def test_meteor_with_and_without_wordnet_synonyms():
    from pipeline.locvlm.meteor import load_synonyms, meteor

    wordnet = load_synonyms()  # Debian's wordnet-base, installed by make setup
    assert wordnet is not None and "ball" in {w for s in wordnet.synsets("globe") for w in s.words}
    # 4 of 5 words exact in one chunk: F 0.8 × (1 − 0.5 · (1/4)³); with "globe" ~ "ball", all 5: 1 − 0.5 · (1/5)³
    assert meteor(["There is a red ball."], ["There is a red globe."], None) == pytest.approx(0.8 * (1 - 0.5 / 64))
    assert meteor(["There is a red ball."], ["There is a red globe."], wordnet) == pytest.approx(1 - 0.5 / 125)
    assert load_synonyms("/nonexistent") is None


def test_novel_category_and_absent_action_items():
    assert mentions("Is there a green heart?", ["heart"]) and not mentions("hearts", ["heart"])
    videos = [{**VIDEOS[1], "absent": ["blue heart", "yellow cross"]}]
    items = novel_pope_items(videos, frame_boxes(ROWS), ["heart"], random.Random(0))
    assert items == [("v1", 0, "Is there a green heart in the image?", "yes"),
                     ("v1", 0, "Is there a blue heart in the image?", "no")]
    verbs = {"move left": "moves to the left", "grow": "grows"}
    acts = action_items(["grow", "swap"], verbs, random.Random(0))  # swap is not a one-object motion: skipped
    assert acts == [(0, "Is there an object that grows in the video?", "yes"),
                    (0, "Is there an object that moves to the left in the video?", "no")]


def test_a_flipped_item_sees_its_frame_flipped():
    import types

    import numpy as np

    from pipeline.locvlm.data import Item, pixels

    frames = np.arange(2 * 3 * 4 * 5 * 3, dtype=np.uint8).reshape(2, 3, 4, 5, 3)  # (videos, T, H, W, 3)
    world = types.SimpleNamespace(frames=frames)
    seen = pixels(world, [Item(1, 2, "", "", "locpred", flip) for flip in (0, FLIP_LR, FLIP_UD, FLIP_LR | FLIP_UD)])
    hwc = (seen * 255).round().permute(0, 2, 3, 1).numpy().astype(np.uint8)
    f = frames[1, 2]
    for got, want in zip(hwc, (f, f[:, ::-1], f[::-1], f[::-1, ::-1]), strict=True):
        assert (got == want).all()
