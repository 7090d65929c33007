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
  val_seeds: {start: 100, stop: 101}    # held out: flow estimator ranking (model selection)
  test_seeds: {start: 200, stop: 201}   # held out: scored once
  eval_seeds: {start: 1000, stop: 1025} # closed-loop evaluation starts; no demos recorded
  resolution: 64
  max_steps: 500
  steps_after_success: 10
  workers: 2
  keep_failed: false
  # action-free videos of other tasks from every camera: LangToMo System 2's pre-training data (§6.3's OpenX)
  pretrain: {tasks: [drawer-open-v3, drawer-close-v3, window-open-v3, window-close-v3, reach-v3, push-v3],
             cameras: [corner, corner2, corner3], seeds: {start: 500, stop: 501}}

flow:
  # raft_small widths, 3 correlation levels so 64 px frames fit; convex upsampling for object edges
  model: {preset: small, corr_levels: 3, corr_radius: 3, num_updates: 12, convex_upsample: true, upscale: 1}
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
  max_shift: 8        # pans of x_{t+1}, shrinking from 8 px to 0 over the first 80 % of the steps
  pan_fraction: 0.8
  paste_shift: 4      # a pasted object moved by up to 4 px in every sample
  runs: 1             # training runs (seeds seed, seed + 1, ...); the best on the val benchmarks is kept
  # training sources, drawn per sample: shapes world, FlyingChairs-style textured affine pairs, exact flow of
  # the training demos (offsets 1..demos.offset)
  mix: {shapes: 0.4, chairs: 0.4, metaworld: 0.2}
  chairs: {layers: [1, 3], layer_size: [0.2, 0.6], max_translation: 12.0, max_rotation: 10.0, max_scale: 0.1,
           background_motion: 0.3}
  eval_pairs: 48      # pairs per benchmark and split (shapes, chairs, metaworld_k1, metaworld_k8 × val, test)
  # auto: the method ranked best on exact MetaWorld flow of the val episodes at k = offset (reports/flow.md);
  # exact: the simulator's exact flow
  # LangToMo's targets: the simulator's exact flow. No estimator of this tier beats zero flow on exact MetaWorld
  # flow at k = 8 (reports/flow.md), and the thesis's RAFT stands in for an exact flow real videos lack.
  # bf16 (here and eval_bf16): the raft estimator under bf16 autocast, 1.2× faster where the CPU runs bf16
  # natively (AMX, AVX-512-BF16); auto turns it on only there: on an AVX2-only CPU it is 18× slower
  demos: {offset: 8, estimator: exact, bf16: auto}
  eval_bf16: auto     # also score the kept model under bf16 (the raft_bf16 row)
  pretrained: null    # local torchvision RAFT .pth for the demo flows (paper: raft_large, §6.5.2); null: trained one

boxes:
  detector: colour            # colour (the classical shapes-world detector) | owlvit (paper: owlvit_dir)
  owlvit_dir: models/pretrained/owlvit-base-patch32
  frames: 8                   # uniformly spaced frames boxed per video (§4.5.3)
  static_px: 5.0              # §4.5.4: box centre within 5 px of its mean = static
  iou: 0.5
  min_saturation: 45.0
  min_area: 6
  demos: true

concepts:
  vocab: data/fixtures/concept_vocab.json   # dataset (A) and unseen labels, extra words and sentences
  prompt: "a video of {label}."
  encoder: {spec: minilm}                   # the packaged all-MiniLM-L6-v2 (no CLIP text tower exists here)
  # no LLM weights exist on this machine: the fixture's LLM answers are hand-written (data/fixtures), read by the
  # static backend through the response cache; http (vLLM, llama.cpp, Ollama) and local backends are the others
  llm: {backend: static, answers: data/fixtures/concept_answers.json, cache: .cache/llm/responses.parquet}
  variant_b: {domain: motions of simple shapes in a video, groups: 4, per_group: 6, keep: 12}
  variant_c: {captioner: static_scene, pool: 0, videos: 12, pca_dims: 16, keep: 8}

itp:
  tower: {kind: vit, image_size: 64, patch_size: 8, width: 128, layers: 4, heads: 4, mlp_ratio: 4.0}
  text: {spec: minilm}                      # locked (LiT): the same encoder as concepts.encoder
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
  crop_scale: [0.6, 1.0]

lss:
  views: {frames: 4, size: 64, min_span: 0.5, crop_scale: [0.4, 1.0], flip: 0.0, jitter: 0.8, grayscale: 0.2}
  # logit_scale: the text classifier's cosines times the tower's learned scale (§3.2.3, Text4Vis's classifier)
  objective: {lambda_teacher: 0.1, lambda_student: 1.0, tau: 0.5, momentum: 0.9998, logit_scale: tower}
  train:
    steps: 15                 # a row's training costs ~0.3-0.4 s a step here: at 25 steps concepts + itp + lss took
                              # 349 s of their 300 from a fresh clone; the quality tier trains the claims
    batch_size: 8
    lr: 0.0001
    weight_decay: 0.05
    schedule: cosine
    warmup_steps: 5
    checkpoint_every: 50
    log_every: 10
  transductive_steps: 10
  rows: [cd_c, cd_c_d, lss, no_udp, no_ws, variant_b, variant_c, svt, unseen_lss, unseen_no_udp, unseen_no_ws,
         plus_words, plus_sentences, transductive, lss_scale_1, no_udp_scale_1]
  seeds: 1                    # training seeds of seed_rows (quality: 3, the claims' paired intervals)
  seed_rows: [lss, no_udp, lss_scale_1, no_udp_scale_1]
  eval: {frames: 4, crops: 3, crop_fraction: 0.875, probe_steps: 300, probe_lr: 0.001}

locvlm:
  world_videos: null          # LocVLM's own world (stage locvlm_world); null: data/world's videos (quality: 1920)
  codec: ivb                  # nfp | ivb | diga (§4.5.1, Table 4.1)
  bins: null                  # null: a bin per frame pixel (64; DIGA 70, whole anchors); paper: B 224, L 336
  form: box                   # box | point (Table 4.10)
  adapter: linear             # B: linear, L: mlp
  vision_layer: -2            # the tower block feeding the adapter: LLaVA's penultimate; null: the final tokens
  vocab_size: 512
  lm: {hidden_size: 96, intermediate_size: 192, num_hidden_layers: 2, num_attention_heads: 4, num_key_value_heads: 4,
       max_position_embeddings: 256}
  lm_pretrain: {steps: 200, batch_size: 16, lr: 0.002, weight_decay: 0.0, schedule: cosine, warmup_steps: 30,
                checkpoint_every: 100, log_every: 10}
  stage1: {steps: 100, batch_size: 16, lr: 0.002, weight_decay: 0.0, schedule: cosine, warmup_steps: 15,
           checkpoint_every: 100, log_every: 10}
  stage2: {steps: 300, batch_size: 16, lr: 0.001, weight_decay: 0.0, schedule: cosine, warmup_steps: 90,
           checkpoint_every: 100, log_every: 10}
  objectives: [locpred, negpred, revloc]
  localisation_batch: null    # the LocVLM arm's localisation items beside each stage-2 batch; null: stage2.batch_size
  negatives: 1
  novel_shapes: [heart]       # kept out of stage 2: the Hal-ADE analog (Table 4.7) asks about them
  seeds: 1                    # stage-2 seeds of both arms (quality: 3, for 95 % intervals)
  eval_frames: 1
  eval_split: test            # val: a run that chooses a setting scores the world's val videos; test once, for the report
  max_new_tokens: 24
  likelihood: mean            # §5.2's candidate score for VQA / POPE / spatial likelihoods: mean (eq 5.4) | sum
  temperature: 0.2            # §4.3.1: the spatial test samples at it
  spatial_samples: 3          # sampled answers per spatial question, each scored by §4.5.5's keyword rule
  pseudo_captions: 200        # §4.2.4: objects the stage-1 model describes for LocPred / RevLoc; 0: no pseudo-data
  video:                      # Vid-B / Vid-B+ from the LocVLM arm (§4.2.5); 0 steps: none
    frames: 4                 # thesis 8
    # Vid-B's frozen LM never saw a motion answer in stage 2, so its loss stalls near 1.4 on fixed batches
    # (motion 7.2 -> 3.7, the image question types at their floor); 300 steps at batch 16 still make it fall > 40 %
    train: {steps: 300, batch_size: 16, lr: 0.003, weight_decay: 0.0, schedule: cosine, warmup_steps: 30,
            checkpoint_every: 100, log_every: 10}
  pretrained: ""              # paper: a local LLaVA checkpoint folder

# MVU (thesis chapter 5): the V-LLM (models/locvlm/<vlm>) fine-tuned once on world QA over the row configurations,
# then every row answers by likelihood selection; fixture: OSL / OMT on 8 frames, the ablations on motion questions
mvu:
  vlm: baseline
  tools: {caption_frames: 8, detect_frames: 8, detector: colour, goi_source: captioner}
  max_positions: 1024
  train: {steps: 160, batch_size: 8, lr: 0.001, weight_decay: 0.0, schedule: cosine, warmup_steps: 16,
          checkpoint_every: 80, log_every: 10}
  seeds: 1
  eval_split: test
  ablation_qtypes: [motion]
  likelihood: mean            # eq 5.4's mean token cross-entropy | sum (lm-evaluation-harness's acc)
  open_ended: {rows: [sf_vlm, omt], judge: rule, max_new_tokens: 12}   # Table 5.13; rule: no LLM judge here
  metaworld: true
  metaworld_frames: 8

langtomo:
  system2:
    unet: {resolution: 32, block_out_channels: [16, 32], layers_per_block: 1, attention_head_dim: 8,
           attention_levels: 1, norm_num_groups: 8}
    prediction: epsilon       # the policies' System 2: epsilon (the public code) | sample (the clean motion) | regress
    extra_targets: [sample]   # also trained, for their held-out EPE only
    choose_on_val: false      # true: the policies' System 2 is the candidate with the lowest closed-loop val EPE
    other_residual: false     # true: also each target with system2.residual flipped (<target>_whole / _residual)
    train_timesteps: 1000
    ddim_steps: 3             # paper 25; the fixture's few steps keep langtomo + eval_metaworld within 8 min
    # UNet pixels mapped to 1 (0: the frame width W, docs/design.md's (flow + W) / (2W)); MetaWorld's mean motion
    # is sub-pixel, so W would shrink the target to ~0.005 and blow DDIM's residual noise up ×32
    flow_norm: 4.0
    clip: 1.0                 # |x0| clipped to this (flow_norm units) while sampling; 0: none
    first_prev: noise         # §6.2.2: a rollout's first call (and training pairs with no past) gets noise | zero
    prev_corrupt: 0.5         # §6.5.4: half the previous flows corrupted with noise of std U(0, 1) × their RMS
    prev_noise_max: 1.0
    min_motion_px: 0.25
    end_frames: 4
    crop_scale: [0.8, 1.0]
    use_image: true
    use_language: true
    use_prev_flow: true
    # 40 + 40 steps a target: the fixture proves the mechanics (quality: 1000 + 1000) within its time budget
    pretrain: {steps: 40, batch_size: 16, lr: 0.001, weight_decay: 0.0, schedule: cosine, warmup_steps: 8,
               checkpoint_every: 20, log_every: 10}
    finetune: {steps: 40, batch_size: 16, lr: 0.0005, weight_decay: 0.0, schedule: cosine, warmup_steps: 8,
               checkpoint_every: 20, log_every: 10}
    use_pretrain: true
    pretrain_only: false
    eval_pairs: 48
  system1:                    # LTM-S's learned System 1 on [x_i, x_{i+j}, ŷ]
    vit: {patch_size: 8, width: 96, layers: 4, heads: 3}
    train: {steps: 200, batch_size: 32, lr: 0.001, weight_decay: 0.01, schedule: cosine, warmup_steps: 20,
            checkpoint_every: 100, log_every: 10}
    demos_per_task: 0         # 0: every training demo
    cameras: [corner]
    # exact: the demos' own flow x_i -> x_{i+k} (the public code fits it on the true frames' flow; System 2's
    # forecasts carry a quarter of the true motion, so a System 1 fitted on them learns to ignore the channel)
    flow_source: exact        # exact | forecast: System 2's forecasts ŷ for the demos (row ltm_s_fit_forecast)
    also_fit_other: false     # true: also fit on the other source (row ltm_s_fit_forecast / ltm_s_fit_exact)
  sys1_steps: null            # System 1 control steps per System 2 call; null: the flow offset k (eq 6.3)
  bc:                         # BC-Scratch: the current frame and the instruction
    vit: {patch_size: 8, width: 96, layers: 4, heads: 3}
    train: {steps: 200, batch_size: 32, lr: 0.001, weight_decay: 0.01, schedule: cosine, warmup_steps: 20,
            checkpoint_every: 100, log_every: 10}
    demos_per_task: 0
    cameras: [corner]
  demo_counts: []            # e.g. [1, 3, 10]: also fit both policies on N labelled demos per task
  sweep_cameras: [corner]
  text: minilm

eval_metaworld:
  policies: [expert, random, bc_scratch, ltm_s, ltm_s_zero_flow, ltm_h, ltm_h_zero_flow, ltm_h_oracle]  # the _zero_flow
              # rows: the controls of the claims ltm_s_vs_zero_flow and ltm_h_vs_zero_flow; ltm_h_oracle: LTM-H gated on its oracle
  tasks: []                   # empty: demos.tasks (the 11 of AVDC's protocol)
  cameras: [corner]
  seeds: 2                    # the first 2 of demos.eval_seeds per task and camera (22 episodes a row)
  seeds_by_policy: {}         # rows with other seeds, e.g. {ltm_s: 9}: the claims' rows more than the diagnostics
  max_steps: 300              # the fixture's cap (quality and paper: 500, the protocol's): the eval costs about
                              # its episodes × steps; 33 × 500 put langtomo + eval_metaworld over its 8 min in fp32;
                              # of the quality run's 254 successes, 11 came after step 300
  workers: 2
  batch_episodes: 0           # episodes run in lockstep by one worker; 0: a policy's episodes split over the workers
  # §6.5.5: LTM-H moves the controller by the motion of its own mask (row ltm_h_object: the task object's, AVDC's)
  handcrafted: {track: controller}
  split: test                 # test: demos.eval_seeds, scored once | val: val_seeds, for every choice made on results
  val_seeds: {start: 3000, stop: 3100}
  videos: 1
  bf16: auto                  # System 2 and the policies' calls: 1.3× faster under bf16 on an AMX CPU, 3.8×
                              # slower on an AVX2-only one; auto: bf16 only where native (training under bf16
                              # measured 0.7×, so the langtomo stage keeps fp32)
