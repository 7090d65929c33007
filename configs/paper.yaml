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
  # System 2's pre-training videos: the other 39 MetaWorld tasks from AVDC's three cameras (the analog of the
  # OpenX subset, §6.3), 5 seeds each; actions are never trained on
  pretrain:
    tasks: [bin-picking-v3, box-close-v3, button-press-topdown-wall-v3, button-press-wall-v3, coffee-button-v3,
            coffee-pull-v3, coffee-push-v3, dial-turn-v3, disassemble-v3, door-lock-v3, door-unlock-v3,
            drawer-close-v3, drawer-open-v3, hand-insert-v3, handle-press-side-v3, handle-pull-side-v3,
            handle-pull-v3, lever-pull-v3, peg-insert-side-v3, peg-unplug-side-v3, pick-out-of-hole-v3,
            pick-place-v3, pick-place-wall-v3, plate-slide-back-side-v3, plate-slide-back-v3, plate-slide-side-v3,
            plate-slide-v3, push-back-v3, push-v3, push-wall-v3, reach-v3, reach-wall-v3, soccer-v3, stick-pull-v3,
            stick-push-v3, sweep-into-v3, sweep-v3, window-close-v3, window-open-v3]
    cameras: [corner, corner2, corner3]
    seeds: {start: 500, stop: 505}

flow:
  # raft_large widths with 4 correlation levels (torchvision's raft_large; needs ≥128 px) at 128²
  model: {preset: large, corr_levels: 4, corr_radius: 4, num_updates: 12, convex_upsample: true}
  train: {steps: 100000, batch_size: 10, lr: 0.0004, weight_decay: 0.0001, pct_start: 0.05, grad_clip: 1.0,
          checkpoint_every: 5000, log_every: 100, num_workers: 4}   # RAFT's FlyingChairs recipe
  crop: 128
  max_shift: 8    # pans shrink from one 1/8 grid cell to 0
  paste_shift: 8
  demos: {estimator: raft}
  # §6.5.2: the demo flows by pretrained RAFT: torchvision's raft_large (Raft_Large_Weights.C_T_SKHT_V2) state_dict
  pretrained: models/pretrained/raft_large_C_T_SKHT_V2.pth

concepts:
  # variant A: the 530 labels of Kinetics-400 + UCF-101 + HMDB-51 (overlaps removed), unseen: Kinetics-400 without
  # the UCF/HMDB classes, 2,000 extra words / 10,000 sentences from WordNet (Table 3.5); written from the datasets'
  # own label files by `langvideo concept-vocab --kinetics data/paper/kinetics400/annotations/train.csv
  # --ucf101-splits data/paper/ucfTrainTestlist --hmdb51-splits data/paper/testTrainMulti_7030_splits`
  vocab: data/paper/concept_vocab.json
  encoder: {spec: "open_clip:ViT-B-16:weights/clip/ViT-B-16.pt"}   # CLIP's own text tower
  llm: {backend: http, url: "http://127.0.0.1:8000", model: served-llm, cache: .cache/llm/responses.parquet}
  variant_b: {domain: human actions / activities, groups: 20, per_group: 100, keep: 1000}
  variant_c: {pool: 50000, videos: 2000, keep: 500}

itp:
  tower: {kind: open_clip, open_clip_model: ViT-B-16, checkpoint: weights/clip/ViT-B-16.pt}
  text: {spec: "open_clip:ViT-B-16:weights/clip/ViT-B-16.pt"}

lss:
  # §3.3: self-distillation on Kinetics-400's training videos, labels never read
  data: {source: video_folder, root: data/paper/kinetics400/train, decode_frames: 32, decode_size: 256,
         entropy_videos: 2000}
  views: {frames: 8, size: 224, flip: 0.5}
  # §3.3: 15 epochs of Kinetics-400 (240k videos) at batch 32 = 112,500 steps, AdamW lr 1e-5, cosine (Table 3.1's
  # caption says 20 epochs: 150,000 steps)
  train: {steps: 112500, batch_size: 8, lr: 0.00001, weight_decay: 0.05, warmup_steps: 0, checkpoint_every: 2000,
          log_every: 100, bf16: true, num_workers: 4}   # batch 8 per GPU × 4 GPUs = 32
  transductive_steps: 30000
  eval: {frames: 8, crops: 3, probe_steps: 2000}

boxes:
  detector: owlvit                      # §4.5.3's pseudo-labels: OWL-ViT, "photo of a {x}", 0.5 → 0.1 → 0.05
  owlvit_dir: models/pretrained/owlvit-base-patch32
  frames: 8

locvlm:                                 # LocVLM-B (§4.2, §4.5): LLaVA-1.5-7B from a local folder, IVB 224 bins
  pretrained: models/pretrained/llava-1.5-7b-hf
  codec: ivb
  bins: 224
  stage1: {steps: 2000, batch_size: 64, lr: 0.001, warmup_steps: 60}
  # stage 2: 10 epochs at batch 64, lr 2e-5, warm-up 0.3, cosine; the steps are 10 epochs of the instruction data
  stage2: {steps: 30000, batch_size: 64, lr: 0.00002, warmup_steps: 9000, schedule: cosine, bf16: true}
  video: {frames: 8, train: {steps: 3000, batch_size: 32, lr: 0.00002, warmup_steps: 900, bf16: true}}
  seeds: 1
  eval_frames: 4
  max_new_tokens: 48

langtomo:
  system2:
    # 128² pixel-level UNet with cross-attention at every level; DDIM 25 (§6.3); pre-training 300k iterations at
    # lr 1e-4, fine-tuning 100k at 1e-5, cosine with 500 warm-up steps, batch 32 per device (8 A100 / 4 A5000)
    unet: {resolution: 128, block_out_channels: [128, 256, 256, 512], layers_per_block: 2, attention_head_dim: 8,
           attention_levels: 4, norm_num_groups: 32}
    ddim_steps: 25
    pretrain: {steps: 300000, batch_size: 32, lr: 0.0001, weight_decay: 0.0, schedule: cosine, warmup_steps: 500,
               checkpoint_every: 5000, log_every: 100, bf16: true, num_workers: 4}
    finetune: {steps: 100000, batch_size: 32, lr: 0.00001, weight_decay: 0.0, schedule: cosine, warmup_steps: 500,
               checkpoint_every: 5000, log_every: 100, bf16: true, num_workers: 4}
    eval_pairs: 500
  system1:
    # ViT-Tiny (hidden 192, 12 layers, 3 heads, patch 16 at 128²), 10k iterations at batch 128, lr 1e-4 (§6.3),
    # on the 20 expert demos a task and camera
    vit: {patch_size: 16, width: 192, layers: 12, heads: 3}
    train: {steps: 10000, batch_size: 128, lr: 0.0001, weight_decay: 0.01, schedule: cosine, warmup_steps: 500,
            checkpoint_every: 1000, log_every: 100, bf16: true}
    cameras: [corner, corner2, corner3]
  bc:
    vit: {patch_size: 16, width: 192, layers: 12, heads: 3}
    train: {steps: 10000, batch_size: 128, lr: 0.0001, weight_decay: 0.01, schedule: cosine, warmup_steps: 500,
            checkpoint_every: 1000, log_every: 100, bf16: true}
    cameras: [corner, corner2, corner3]

eval_metaworld:
  max_steps: 500              # the protocol's episode length (the fixture caps at 300)
  # AVDC's protocol (Table 6.1): 11 tasks × corner/corner2/corner3 × seeds 0–24
  cameras: [corner, corner2, corner3]
  seeds: 25
  workers: 8

mvu:                                    # MVU (§5.6.2): LLaVA-1.5-13B answers every row untrained, OWL-ViT on 16 frames
  pretrained: models/pretrained/llava-1.5-13b-hf
  text_llm: models/pretrained/Mistral-7B-Instruct-v0.2   # Just-LLM's text LLM (§5.6.2; Llama-2-7b-Chat, Gemma-7b-IT)
  finetune: false
  tools: {detector: owlvit, owlvit_dir: models/pretrained/owlvit-base-patch32, caption_frames: 8, detect_frames: 16}
  max_positions: 4096
  ablation_qtypes: [motion, static, spatial, presence]
  metaworld_frames: 16
  open_ended:                           # Table 5.13: judged by an LLM, as Video-ChatGPT's evaluation [160]
    judge: llm
    llm: {backend: http, url: "http://127.0.0.1:8000", model: served-llm, cache: .cache/llm/judge.parquet}
