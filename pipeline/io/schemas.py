"""Every artifact table's pyarrow schema, defined once (docs/design.md §5, §7)."""

import pyarrow as pa

VIDEOS = pa.schema([
    ("video_id", pa.string()),
    ("split", pa.string()),          # train | val | test
    ("seed", pa.int64()),            # the generator seed of this video (splits are by seed)
    ("motion", pa.string()),         # motion program = action label
    ("caption", pa.string()),
    ("num_frames", pa.int32()),
    ("height", pa.int32()),
    ("width", pa.int32()),
    ("num_objects", pa.int32()),
])

OBJECTS = pa.schema([
    ("video_id", pa.string()),
    ("frame", pa.int32()),
    ("object_id", pa.int32()),
    ("category", pa.string()),       # shape, e.g. "circle"
    ("color", pa.string()),          # colour name, e.g. "red"
    ("x1", pa.float32()),
    ("y1", pa.float32()),
    ("x2", pa.float32()),
    ("y2", pa.float32()),
    ("visible", pa.bool_()),
])

QA = pa.schema([
    ("video_id", pa.string()),
    ("question", pa.string()),
    ("candidates", pa.list_(pa.string())),
    ("answer_idx", pa.int32()),
    ("qtype", pa.string()),          # motion | static | spatial | presence
])

EPISODES = pa.schema([
    ("episode_id", pa.string()),
    ("task", pa.string()),
    ("camera", pa.string()),
    ("seed", pa.int64()),
    ("split", pa.string()),          # train, held out (val: model selection, test: scored once), or pretrain
    ("num_steps", pa.int32()),       # frames recorded = num_steps + 1 (the reset frame)
    ("success", pa.bool_()),
    ("first_success_step", pa.int32()),  # -1 when never successful
    ("height", pa.int32()),
    ("width", pa.int32()),
    ("instruction", pa.string()),
    ("object_name", pa.string()),    # body whose pixels form segmentation id 1
])

STEPS = pa.schema([
    ("episode_id", pa.string()),
    ("step", pa.int32()),
    ("action", pa.list_(pa.float32(), 4)),
    ("obs", pa.list_(pa.float32(), 39)),
    ("reward", pa.float32()),
    ("success", pa.bool_()),
])

FLOW_INDEX = pa.schema([
    ("episode_id", pa.string()),
    ("frame", pa.int32()),           # index i of the current frame x_i
    ("offset", pa.int32()),          # k: forward flow x_i -> x_{i+k}, backward flow x_i -> x_{i-k}
    ("file", pa.string()),           # .npy file relative to the index
    ("row", pa.int32()),             # row of that file holding frame i
    ("has_backward", pa.bool_()),    # False at i < k, where the backward flow is zeros
])

CONCEPTS = pa.schema([
    ("space", pa.string()),          # a | b | c | unseen (category + description) | words | sentences (one side)
    ("index", pa.int32()),           # row of the space's basis matrices in bases.safetensors
    ("label", pa.string()),          # action label (words: the word; sentences: the sentence)
    ("category_text", pa.string()),  # the prompted caption embedded as the category vector ("" if none)
    ("descriptions", pa.list_(pa.string())),  # answer lines averaged into the description vector
])

BOXES = pa.schema([                  # stage boxes: one row per box on an annotated frame
    ("video_id", pa.string()),       # world video_id or demos episode_id
    ("source", pa.string()),         # world | demos
    ("split", pa.string()),
    ("frame", pa.int32()),
    ("category", pa.string()),       # world: "<colour> <shape>"; demos: the task object's name or "gripper"
    ("x1", pa.float32()),
    ("y1", pa.float32()),
    ("x2", pa.float32()),
    ("y2", pa.float32()),
    ("score", pa.float32()),
])

BOX_VIDEOS = pa.schema([             # stage boxes: one row per video
    ("video_id", pa.string()),
    ("source", pa.string()),
    ("split", pa.string()),
    ("width", pa.int32()),
    ("height", pa.int32()),
    ("frames", pa.list_(pa.int32())),        # the annotated frames (uniformly spaced)
    ("present", pa.list_(pa.string())),      # categories with a box on some annotated frame
    ("absent", pa.list_(pa.string())),       # the source's categories never boxed: NegPred's negatives
    ("static", pa.list_(pa.string())),       # static objects (§4.5.4), in the order of static_boxes
    ("static_boxes", pa.list_(pa.list_(pa.float32(), 4))),  # their mean boxes
])

SCHEMAS: dict[str, pa.Schema] = {
    "videos": VIDEOS,
    "objects": OBJECTS,
    "qa": QA,
    "episodes": EPISODES,
    "steps": STEPS,
    "flow_index": FLOW_INDEX,
    "concepts": CONCEPTS,
    "boxes": BOXES,
    "box_videos": BOX_VIDEOS,
}
