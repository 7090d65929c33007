seed: 0
device: auto
deterministic: true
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
  tasks:
  - door-open-v3
  - door-close-v3
  - basketball-v3
  - shelf-place-v3
  - button-press-v3
  - button-press-topdown-v3
  - faucet-close-v3
  - faucet-open-v3
  - handle-press-v3
  - hammer-v3
  - assembly-v3
  cameras:
  - corner
  - corner2
  - corner3
  train_seeds:
    start: 0
    stop: 10
  val_seeds:
    start: 100
    stop: 101
  test_seeds:
    start: 200
    stop: 201
  eval_seeds:
    start: 1000
    stop: 1025
  resolution: 64
  max_steps: 500
  steps_after_success: 10
  workers: 2
  keep_failed: false
  pretrain:
    tasks:
    - drawer-open-v3
    - drawer-close-v3
    - window-open-v3
    - window-close-v3
    - reach-v3
    - push-v3
    - plate-slide-v3
    - coffee-button-v3
    - door-lock-v3
    - lever-pull-v3
    - sweep-into-v3
    - dial-turn-v3
    cameras:
    - corner
    - corner2
    - corner3
    seeds:
      start: 500
      stop: 501
flow:
  model:
    preset: small
    corr_levels: 3
    corr_radius: 3
    num_updates: 12
    convex_upsample: true
    upscale: 1
  train:
    steps: 250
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
  max_shift: 8
  pan_fraction: 0.8
  paste_shift: 4
  runs: 1
  mix:
    shapes: 0.4
    chairs: 0.4
    metaworld: 0.2
  chairs:
    layers:
    - 1
    - 3
    layer_size:
    - 0.2
    - 0.6
    max_translation: 12.0
    max_rotation: 10.0
    max_scale: 0.1
    background_motion: 0.3
  eval_pairs: 48
  demos:
    offset: 8
    estimator: exact
    bf16: auto
  eval_bf16: auto
  pretrained: null
boxes:
  detector: colour
  owlvit_dir: models/pretrained/owlvit-base-patch32
  frames: 8
  static_px: 5.0
  iou: 0.5
  min_saturation: 45.0
  min_area: 6
  demos: true
concepts:
  vocab: data/fixtures/concept_vocab.json
  prompt: a video of {label}.
  encoder:
    spec: minilm
  llm:
    backend: static
    answers: data/fixtures/concept_answers.json
    cache: .cache/llm/responses.parquet
  variant_b:
    domain: motions of simple shapes in a video
    groups: 4
    per_group: 6
    keep: 12
  variant_c:
    captioner: static_scene
    pool: 0
    videos: 12
    pca_dims: 16
    keep: 8
itp:
  tower:
    kind: vit
    image_size: 64
    patch_size: 8
    width: 128
    layers: 4
    heads: 4
    mlp_ratio: 4.0
  text:
    spec: minilm
  train:
    steps: 250
    batch_size: 64
    lr: 0.001
    weight_decay: 0.05
    schedule: cosine
    warmup_steps: 30
    checkpoint_every: 100
    log_every: 10
    bf16: false
  video_caption_share: 0.5
  crop_scale:
  - 0.6
  - 1.0
lss:
  views:
    frames: 4
    size: 64
    min_span: 0.5
    crop_scale:
    - 0.4
    - 1.0
    flip: 0.0
    jitter: 0.8
    grayscale: 0.2
  objective:
    lambda_teacher: 0.1
    lambda_student: 1.0
    tau: 0.5
    momentum: 0.9998
    logit_scale: tower
  train:
    steps: 15
    batch_size: 8
    lr: 0.0001
    weight_decay: 0.05
    schedule: cosine
    warmup_steps: 5
    checkpoint_every: 50
    log_every: 10
  transductive_steps: 10
  rows:
  - cd_c
  - cd_c_d
  - lss
  - no_udp
  - no_ws
  - variant_b
  - variant_c
  - svt
  - unseen_lss
  - unseen_no_udp
  - unseen_no_ws
  - plus_words
  - plus_sentences
  - transductive
  - lss_scale_1
  - no_udp_scale_1
  seeds: 1
  seed_rows:
  - lss
  - no_udp
  - lss_scale_1
  - no_udp_scale_1
  eval:
    frames: 4
    crops: 3
    crop_fraction: 0.875
    probe_steps: 300
    probe_lr: 0.001
locvlm:
  world_videos: null
  codec: ivb
  bins: null
  form: box
  adapter: linear
  vision_layer: -2
  vocab_size: 512
  lm:
    hidden_size: 96
    intermediate_size: 192
    num_hidden_layers: 2
    num_attention_heads: 4
    num_key_value_heads: 4
    max_position_embeddings: 256
  lm_pretrain:
    steps: 200
    batch_size: 16
    lr: 0.002
    weight_decay: 0.0
    schedule: cosine
    warmup_steps: 30
    checkpoint_every: 100
    log_every: 10
  stage1:
    steps: 100
    batch_size: 16
    lr: 0.002
    weight_decay: 0.0
    schedule: cosine
    warmup_steps: 15
    checkpoint_every: 100
    log_every: 10
  stage2:
    steps: 300
    batch_size: 16
    lr: 0.001
    weight_decay: 0.0
    schedule: cosine
    warmup_steps: 90
    checkpoint_every: 100
    log_every: 10
  objectives:
  - locpred
  - negpred
  - revloc
  localisation_batch: null
  negatives: 1
  novel_shapes:
  - heart
  seeds: 1
  eval_frames: 1
  eval_split: test
  max_new_tokens: 24
  likelihood: mean
  temperature: 0.2
  spatial_samples: 3
  pseudo_captions: 200
  video:
    frames: 4
    train:
      steps: 300
      batch_size: 16
      lr: 0.003
      weight_decay: 0.0
      schedule: cosine
      warmup_steps: 30
      checkpoint_every: 100
      log_every: 10
  pretrained: ''
mvu:
  vlm: baseline
  tools:
    caption_frames: 8
    detect_frames: 8
    detector: colour
    goi_source: captioner
  max_positions: 1024
  train:
    steps: 160
    batch_size: 8
    lr: 0.001
    weight_decay: 0.0
    schedule: cosine
    warmup_steps: 16
    checkpoint_every: 80
    log_every: 10
  seeds: 1
  eval_split: test
  ablation_qtypes:
  - motion
  likelihood: mean
  open_ended:
    rows:
    - sf_vlm
    - omt
    judge: rule
    max_new_tokens: 12
  metaworld: true
  metaworld_frames: 8
langtomo:
  system2:
    unet:
      resolution: 32
      block_out_channels:
      - 16
      - 32
      layers_per_block: 1
      attention_head_dim: 8
      attention_levels: 1
      norm_num_groups: 8
    prediction: sample
    extra_targets: []
    choose_on_val: false
    other_residual: false
    train_timesteps: 1000
    ddim_steps: 5
    flow_norm: 0.5
    clip: 8.0
    first_prev: noise
    prev_corrupt: 0.5
    prev_noise_max: 1.0
    min_motion_px: 0.25
    end_frames: 4
    crop_scale:
    - 0.8
    - 1.0
    use_image: true
    use_language: true
    use_prev_flow: true
    pretrain:
      steps: 1000
      batch_size: 16
      lr: 0.001
      weight_decay: 0.0
      schedule: cosine
      warmup_steps: 10
      checkpoint_every: 250
      log_every: 10
    finetune:
      steps: 1000
      batch_size: 16
      lr: 0.0005
      weight_decay: 0.0
      schedule: cosine
      warmup_steps: 10
      checkpoint_every: 250
      log_every: 10
    use_pretrain: true
    pretrain_only: false
    eval_pairs: 300
    residual: true
    loss: epe
  system1:
    vit:
      patch_size: 8
      width: 96
      layers: 4
      heads: 3
    train:
      steps: 3000
      batch_size: 32
      lr: 0.001
      weight_decay: 0.01
      schedule: cosine
      warmup_steps: 20
      checkpoint_every: 250
      log_every: 10
    demos_per_task: 7
    cameras:
    - corner
    - corner2
    - corner3
    flow_source: exact
    also_fit_other: false
  sys1_steps: null
  bc:
    vit:
      patch_size: 8
      width: 96
      layers: 4
      heads: 3
    train:
      steps: 3000
      batch_size: 32
      lr: 0.001
      weight_decay: 0.01
      schedule: cosine
      warmup_steps: 20
      checkpoint_every: 250
      log_every: 10
    demos_per_task: 7
    cameras:
    - corner
    - corner2
    - corner3
  demo_counts: []
  sweep_cameras:
  - corner
  text: minilm
eval_metaworld:
  policies:
  - random
  - bc_scratch
  - ltm_s_oracle
  - ltm_s_zero_flow
  - ltm_h_oracle
  - ltm_h_zero_flow
  - ltm_h_object_oracle
  tasks: []
  cameras:
  - corner
  - corner2
  - corner3
  seeds: 3
  seeds_by_policy: {}
  max_steps: 500
  workers: 2
  batch_episodes: 0
  handcrafted:
    track: controller
  split: val
  val_seeds:
    start: 3000
    stop: 3100
  videos: 1
  bf16: false
