"""The instruction templates of LocVLM, verbatim from the thesis (typos included: "the the" is the thesis's text).

§4.5.2: LocPred / NegPred share five questions (one drawn per sample, so the question never tells the two apart);
RevLoc has three. §4.5.3: the pseudo-caption prompt. §4.5.5: the spatial-reasoning questions, direct and
in-context."""

from __future__ import annotations

import random

# §4.5.2, LocPred and NegPred: {category} the object's label or pseudo-description, {repr} REPR[...]
LOC_QUESTIONS = (
    "Where is the object described {category} located in image in terms of {repr}?",
    "What is the location of object described {category} in terms of {repr}?",
    "Localize the object described {category} in terms of {repr}?",
    "Provide a {repr} for the the object described {category}?",
    "Generate a {repr} for the the object described {category}?",
)
REPR = {"box": "(x1,y1,x2,y2) bbox", "point": "(cx,cy) point"}  # rep_bbox, rep_point
LOCPRED_TARGET = "It is located at {loc}"
NEGPRED_TARGET = "There is no such object in the image"

# §4.5.2, RevLoc: {loc} a coordinate text of pipeline.locvlm.codecs
REVLOC_QUESTIONS = (
    "Describe the object located at {loc}?",
    "Provide a caption for object at {loc}?",
    "What is at location {loc} in image?",
)
REVLOC_TARGET = "There is a {category}."

# §4.5.3: the stage-one model captions each single-instance object with this prompt
PSEUDO_CAPTION_PROMPT = ("Describe the {category} in this image using one short sentence, referring to its visual "
                         "features and spatial position relative to other objects in image.")

# §4.5.5: "Which side of obj_1 is obj_2 located?"; the in-context answers' wording. One convention throughout:
# the answer is the side of the question's second object ({b}) relative to its first ({a})
SPATIAL_QUESTION = "Which side of {a} is {b} located?"
SPATIAL_ANSWER = "The {b} is located to the {side} of {a}."
# the world QA's own phrasing (pipeline/data/world_qa.py), asked of the same pair: {b}'s side relative to {a}
TRAINING_SPATIAL_QUESTION = "Is the {b} to the left or to the right of the {a}?"
TRAINING_SPATIAL_ANSWER = "{side}."
SPATIAL_PHRASINGS = {"thesis": (SPATIAL_QUESTION, SPATIAL_ANSWER),
                     "training": (TRAINING_SPATIAL_QUESTION, TRAINING_SPATIAL_ANSWER)}


def locpred(category: str, loc: str, form: str, rng: random.Random, question: str | None = None
            ) -> tuple[str, str]:
    """(question, target) of LocPred for an object present once in the image, in one of the five questions drawn
    from `rng`, or in `question` (one of them) when given."""
    question = question or rng.choice(LOC_QUESTIONS)
    return question.format(category=category, repr=REPR[form]), LOCPRED_TARGET.format(loc=loc)


def negpred(category: str, form: str, rng: random.Random, question: str | None = None) -> tuple[str, str]:
    """(question, target) of NegPred for a category absent from the image: the same five questions."""
    return (question or rng.choice(LOC_QUESTIONS)).format(category=category, repr=REPR[form]), NEGPRED_TARGET


def revloc(category: str, loc: str, rng: random.Random) -> tuple[str, str]:
    """(question, target) of RevLoc: describe what is at a location."""
    return rng.choice(REVLOC_QUESTIONS).format(loc=loc), REVLOC_TARGET.format(category=category)


def spatial_direct(a: str, b: str, phrasing: str = "thesis") -> str:
    """§4.5.5 direct VQA: where is b relative to a."""
    return SPATIAL_PHRASINGS[phrasing][0].format(a=a, b=b)


def spatial_in_context(obj1: str, obj2: str, obj3: str, side_of_1: str, phrasing: str = "thesis") -> str:
    """§4.5.5 in-context VQA, in the thesis's order: obj_1 on one side, obj_2 and obj_3 on the other; two solved
    examples (obj_1 vs obj_2 both ways), then the query about obj_1 against obj_3, whose answer is side_of_1 ("left"
    | "right", the side obj_1 is on). The thesis's example answers name the side of the question's first object
    ("The obj_1 is located to the left of obj_2" for "Which side of obj_1 is obj_2 located?"); ours name the
    second's, the convention of its question text and of its target."""
    question, answer = SPATIAL_PHRASINGS[phrasing]
    other = {"left": "right", "right": "left"}[side_of_1]
    return (f"Q: {question.format(a=obj1, b=obj2)} A: {answer.format(a=obj1, b=obj2, side=other)} "
            f"Q: {question.format(a=obj2, b=obj1)} A: {answer.format(a=obj2, b=obj1, side=side_of_1)} "
            f"Q: {question.format(a=obj3, b=obj1)}")
