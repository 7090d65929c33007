"""§4.5.1's coordinate codecs: the thesis's worked example as golden tests, round trips within each codec's
quantisation error, and malformed text refused with a ValueError."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.locvlm.codecs import CODECS, decode_box, decode_point, encode_box, encode_point, quantisation_px

CAT = (10, 120, 30, 145)  # §4.5.1: a cat in a 512 × 512 image


def test_the_thesis_worked_example():
    assert encode_box(CAT, 512, 512, "nfp") == "[0.0195, 0.2344, 0.0586, 0.2832]"
    assert encode_box(CAT, 512, 512, "ivb") == "[4, 52, 13, 63]"
    # anchor (0, 4) centred at (7, 63); the thesis prints the deviations unsigned: (0, 4, 3, 11, 6, 0)
    assert encode_box(CAT, 512, 512, "diga") == "[0, 4, -3, -11, 6, 0]"
    assert encode_point((20, 132.5), 512, 512, "nfp") == "[0.0391, 0.2588]"
    assert encode_point((20, 132.5), 512, 512, "ivb") == "[9, 58]"  # 224·20/512 = 8.75, 224·132.5/512 = 57.97


def test_the_worked_example_decodes_back_within_a_bin():
    for codec in CODECS:
        got = decode_box(encode_box(CAT, 512, 512, codec), 512, 512, codec)
        ex, ey = quantisation_px(512, 512, codec)
        errors = [abs(g - v) for g, v in zip(got, CAT, strict=True)]
        assert max(errors[0::2]) <= ex + 1e-9 and max(errors[1::2]) <= ey + 1e-9
    assert decode_box("[4, 52, 13, 63]", 512, 512, "ivb") == (4 * 512 / 224, 52 * 512 / 224, 13 * 512 / 224,
                                                                 63 * 512 / 224)


def test_an_answer_sentence_decodes_and_the_large_grid_of_variant_l():
    assert decode_box("It is located at [4, 52, 13, 63]", 512, 512, "ivb") == decode_box("[4, 52, 13, 63]", 512,
                                                                                             512, "ivb")
    text = encode_box(CAT, 512, 512, "diga", bins=336)  # 24² anchors
    assert decode_box(text, 512, 512, "diga", bins=336) == pytest.approx(
        decode_box(encode_box(CAT, 512, 512, "ivb", bins=336), 512, 512, "ivb", bins=336))


sizes = st.tuples(st.integers(16, 1024), st.integers(16, 1024))


@settings(max_examples=300, deadline=None)
@given(size=sizes, a=st.floats(0, 1), b=st.floats(0, 1), c=st.floats(0, 1), d=st.floats(0, 1),
       codec=st.sampled_from(CODECS), bins=st.sampled_from([224, 336]))
def test_boxes_round_trip_within_the_quantisation_error(size, a, b, c, d, codec, bins):
    w, h = size
    box = (min(a, c) * w, min(b, d) * h, max(a, c) * w, max(b, d) * h)
    got = decode_box(encode_box(box, w, h, codec, bins), w, h, codec, bins)
    ex, ey = quantisation_px(w, h, codec, bins)
    for i, (g, v) in enumerate(zip(got, box, strict=True)):
        assert abs(g - v) <= (ex if i % 2 == 0 else ey) * (1 + 1e-9) + 1e-9


@settings(max_examples=200, deadline=None)
@given(size=sizes, a=st.floats(0, 1), b=st.floats(0, 1), codec=st.sampled_from(CODECS))
def test_points_round_trip_within_the_quantisation_error(size, a, b, codec):
    w, h = size
    got = decode_point(encode_point((a * w, b * h), w, h, codec), w, h, codec)
    ex, ey = quantisation_px(w, h, codec)
    assert abs(got[0] - a * w) <= ex * (1 + 1e-9) + 1e-9 and abs(got[1] - b * h) <= ey * (1 + 1e-9) + 1e-9


@pytest.mark.parametrize(("text", "codec", "message"), [
    ("It is located at", "ivb", "found 0"),
    ("[1, 2, 3] or [4, 5, 6, 7]", "ivb", "found 2"),
    ("[1, 2, 3]", "ivb", "expected 4 comma-separated integers"),
    ("[1, 2, x, 4]", "ivb", "expected 4 comma-separated integers"),
    ("[1.5, 2, 3, 4]", "ivb", "expected 4 comma-separated integers"),
    ("[1, 2, 3, 250]", "ivb", "bins must lie in 0..224"),
    ("[0.1, 0.2, 1.3, 0.4]", "nfp", "must lie in \\[0, 1\\]"),
    ("[0.1, 0.2, 0.3]", "nfp", "expected 4 comma-separated numbers"),
    ("[16, 4, 0, 0, 1, 1]", "diga", "outside the 16×16 grid"),
    ("[0, 4, -3, -11, 6]", "diga", "expected 6 comma-separated integers"),
    ("[0, 0, -9, 0, 1, 1]", "diga", "bins must lie in"),
])
def test_malformed_text_is_refused_with_a_clear_error(text, codec, message):
    with pytest.raises(ValueError, match=message):
        decode_box(text, 512, 512, codec)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="unknown coordinate codec 'xyz'"):
        encode_box(CAT, 512, 512, "xyz")
    with pytest.raises(ValueError, match="a box is"):
        encode_box((1, 2, 3), 512, 512, "ivb")
    with pytest.raises(ValueError, match="multiple of 14"):
        encode_box(CAT, 512, 512, "diga", bins=100)
    with pytest.raises(ValueError, match="must be positive"):
        decode_box("[1, 2, 3, 4]", 0, 512, "ivb")
