# Paper tier (DESIGN.md §2): the thesis's sizes, on GPUs, pretrained weights from local paths.
# Overrides of params.yaml: `dvc exp run $(langvideo tier-args configs/paper.yaml)`.
world:
  num_videos: 4000
  num_frames: 32
  size: 128
  max_objects: 4

demos:
  cameras: [corner, corner2, corner3]   # AVDC protocol (§6.4)
  train_seeds: {start: 100, stop: 120}  # 20 expert demos a task and camera (LangToMo System 1)
  eval_seeds: {start: 0, stop: 25}      # AVDC evaluation seeds 0–24 per camera
  resolution: 128
  workers: 8
