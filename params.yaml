# Fixture tier (docs/design.md §2): runs with no network on a 2-core CPU; `make repro` ≤ 30 minutes.
# One section per stage, each validated by its package's params module (unknown keys are errors).
seed: 0
device: auto          # torch device of training and inference: auto (CUDA when present), cpu, cuda, cuda:N
deterministic: true   # torch deterministic algorithms: byte-identical outputs on CPU

world:
  num_videos: 48
  num_frames: 16
  size: 64
  max_objects: 3
  max_speed: 2.5
  val_fraction: 0.15
  test_fraction: 0.15
  drift_speed: 0.3
  texture_contrast: 40.0

demos:
  tasks: [door-open-v3, door-close-v3, basketball-v3, shelf-place-v3, button-press-v3,
          button-press-topdown-v3, faucet-close-v3, faucet-open-v3, handle-press-v3, hammer-v3,
          assembly-v3]
  cameras: [corner]
  train_seeds: {start: 0, stop: 2}
  eval_seeds: {start: 1000, stop: 1025}
  resolution: 64
  max_steps: 500
  steps_after_success: 10
  workers: 2
  keep_failed: false

flow:
  # raft_small widths, 3 correlation levels so 64 px frames fit; convex upsampling for object edges
  model: {preset: small, corr_levels: 3, corr_radius: 3, num_updates: 12, convex_upsample: true, upscale: 1}
  train:
    steps: 300
    batch_size: 8
    lr: 0.0004
    weight_decay: 0.0001
    schedule: onecycle
    pct_start: 0.05
    grad_clip: 1.0
    checkpoint_every: 100
    log_every: 10
  gamma: 0.8
  crop: 64
  max_shift: 8        # pans of x_{t+1}, shrinking from 8 px to 0 over the first 80 % of the steps
  pan_fraction: 0.8
  paste_shift: 4      # a pasted object moved by up to 4 px in every sample
  eval_pairs: 0
  # 300 CPU steps do not make RAFT beat DIS (reports/flow.json says which wins): the demos get the flow of
  # the best baseline at this tier; configs/quality.yaml switches them to raft
  demos: {offset: 8, estimator: dis_fast, bf16: false}
