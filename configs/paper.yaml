# Paper tier (docs/design.md §2): the thesis's sizes, on GPUs, pretrained weights from local paths.
# Overrides of params.yaml: `dvc exp run $(langvideo tier-args configs/paper.yaml)`.
world:
  num_videos: 4000
  num_frames: 32
  size: 128
  max_objects: 4

demos:
  cameras: [corner, corner2, corner3]   # AVDC protocol (§6.4)
  train_seeds: {start: 100, stop: 120}  # 20 expert demos a task and camera (LangToMo System 1)
  val_seeds: {start: 300, stop: 305}    # held out: flow ranking / model selection
  test_seeds: {start: 400, stop: 405}   # held out: scored once
  eval_seeds: {start: 0, stop: 25}      # AVDC evaluation seeds 0–24 per camera
  resolution: 128
  workers: 8

flow:
  # raft_large widths with 4 correlation levels (torchvision's raft_large; needs ≥128 px) at 128²
  model: {preset: large, corr_levels: 4, corr_radius: 4, num_updates: 12, convex_upsample: true}
  train: {steps: 100000, batch_size: 10, lr: 0.0004, weight_decay: 0.0001, pct_start: 0.05, grad_clip: 1.0,
          checkpoint_every: 5000, log_every: 100, num_workers: 4}   # RAFT's FlyingChairs recipe
  crop: 128
  max_shift: 8    # pans shrink from one 1/8 grid cell to 0
  paste_shift: 8
  demos: {estimator: raft}
