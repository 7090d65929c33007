# Quality tier (docs/design.md §2): overrides of params.yaml; same data, trained long enough on this CPU
# (hours) to test the thesis's claims. Run with `make quality`; reports go to results/quality/.
demos:
  train_seeds: {start: 0, stop: 10}
  cameras: [corner, corner2, corner3]
  pretrain: {tasks: [drawer-open-v3, drawer-close-v3, window-open-v3, window-close-v3, reach-v3, push-v3,
                     plate-slide-v3, coffee-button-v3, door-lock-v3, lever-pull-v3, sweep-into-v3, dial-turn-v3]}

flow:
  # RAFT on frames enlarged 2× (a 16×16 grid instead of 8×8 at 64²): measured on chairs-only training, 200
  # steps reach val EPE 1.44 px at 2× against 3.13 at 1× (zero flow: 3.30); bf16 autocast measured as accurate
  # as fp32 here (EPE equal to 4 digits) and 1.4× (training) to 2× (inference) faster. Two runs (seeds 0, 1)
  # give the spread; the better on val is kept.
  model: {upscale: 2}
  runs: 2
  train: {steps: 1000, bf16: auto, checkpoint_every: 250}  # auto: bf16 where native, as the kept results ran

# LSS group (`make quality STAGES="world concepts itp lss"`): a 10× larger shapes world (world takes seconds; the
# other stages keep their fixture outputs), the image tower trained 12× longer, the LSS rows 20× longer at twice
# the batch. The thesis's teacher follows the student at momentum 1 − 2e-4 with lr 1e-5 (§3.3): the student moves
# lr × 5,000 = 0.05 per EMA time constant. One time constant at 1 − 2e-4 is 5,000 steps, ~40 min a row on this CPU
# (a row's 400 steps at batch 16 took 170–182 s, results/quality/timings/lss.json at 7a967a1), so the quality tier
# runs both 10× faster, momentum 1 − 2e-3 and lr 1e-4: the same 0.05 per time constant, in 800 steps = 1.6
# constants. Measured reason not to keep the previous 0.99 (4 constants, 0.01 per constant: a teacher 5× quicker
# than the thesis's relative to its student): at the tower's scale both rows collapsed to one class (teacher
# entropy / log n 0.015 with UDP, 0.000 without; the 3-seed diagnosis at 7a967a1, docs/findings.md).
# Rows: lss and no_udp with 3 seeds (the claims), lss_scale_1 and no_udp_scale_1 with one (the scale diagnosis
# beside them; its 3-seed run on the untied world is kept in docs/findings.md).
world:
  num_videos: 480
  # half the actors are their motion's typical one, so the typical-actor labels are a label set appearance partly
  # shows: chosen on the val videos with bench/lss_label_set.py (the quality tower of the untied world, 2026-12-17):
  # CLIP† 11.1 / 13.9 / 19.4 / 26.4 / 31.9 % at shares 0 / 0.25 / 0.5 / 0.75 / 1 (chance 9.1, majority 12.5);
  # 0.5 leaves room both ways. Not yet run at this tier: the kept world, itp, lss and locvlm results predate it
  typical_actor: 0.5

itp:
  train: {steps: 3000, checkpoint_every: 500}

lss:
  objective: {momentum: 0.998}
  train: {steps: 800, batch_size: 16, lr: 0.0001, warmup_steps: 40, checkpoint_every: 200}
  transductive_steps: 150
  seeds: 3
  rows: [lss, no_udp, lss_scale_1, no_udp_scale_1]
  seed_rows: [lss, no_udp]

# MVU group. Full form: `make quality STAGES="world boxes locvlm mvu"` (the quality LocVLM baseline arm, ~96 min,
# results/quality/timings/locvlm.json). Run as the stated subset `make quality STAGES="world demos mvu"`: the quality
# world and demos (432 episodes for the MetaWorld QA), with boxes / itp / locvlm at their fixture params retrained on
# the quality world (a fixture-size V-LLM, ~5 min). Here: the fine-tune 12x longer at twice the batch, 3 seeds for the
# claims' paired intervals, OSL / OMT on the thesis's 16 frames, every question type in the ablations (GOI should move
# static / presence, OSL spatial, OMT motion), MVU's MetaWorld QA on 16 frames (Table 5.4)
mvu:
  # GOI's names from the detector's categories, not the captioner: on the val split's 72 motion questions the
  # captioner-grounded OMT held the asked object's trajectory for 11 % of them (captioner precision 0.11 / recall
  # 0.13 against the world's objects), while a hand rule reads the answer from the exact lists on 83 %
  # (bench/mvu_omt_reader.py on the first run, f5806ac); the detector's categories score 0.90 / 1.00
  tools: {detect_frames: 16, goi_source: detector}
  max_positions: 2048   # oracle OMT on 16 frames runs to ~1300 tokens (722 on the fixture's 8)
  frame_counts: [4, 8]
  train: {steps: 2000, batch_size: 16, warmup_steps: 200, checkpoint_every: 500}
  seeds: 3
  ablation_qtypes: [motion, static, spatial, presence]
  metaworld_frames: 16

# LangToMo group (`make quality STAGES="demos langtomo eval_metaworld"`; flow keeps its fixture tier: the demo flows
# are the simulator's exact flow, flow.demos.estimator: exact). Action-free videos are plentiful (every training
# seed, all three cameras, 12 other tasks for pre-training) while labelled demos are scarce: LTM-S and BC-Scratch
# are fitted on N ∈ {1, 3, 10} demos a task on `corner` and scored on held-out seeds on all three cameras
# (viewpoint transfer); the default System 1 / BC rows use the thesis's own setting, ~20 demos a task over the three
# cameras (7 a camera). These demos sections override the flow group's `demos.train_seeds: 0..5` above: its
# committed results (results/quality/flow.*, provenance.json) were made with 5 seeds on corner.
# System 2: measured on the fixture data at 300 + 300 steps (held-out EPE, zero flow 0.202 px, last flow 0.159):
# epsilon at DDIM 5 / 25 1.96 / 0.71 px (DDIM 5's last jump, t 200 → 0, turns the ε error into ~1 px of motion);
# sample 0.26 px and regress 0.24 at flow_norm 4; sample 0.23 and regress 0.19 at flow_norm 0.5 (the motion ×8
# larger in the UNet's units, clip widened to match, the previous-flow noise scaled with it). So here the policies
# use the clean-motion target at flow_norm 0.5, DDIM 5 (25 would add ~8 s an episode at this CPU's UNet speed);
# regress (and each target's residual twin) is trained on the same data and reported beside it.
langtomo:
  system2:
    prediction: sample
    ddim_steps: 5             # the fixture's 3 were chosen for its time budget; these results were made at 5
    # epsilon (the worst with the true previous flow at 9ca8c0e: 1.32 px on moving test pixels vs sample 1.20,
    # regress 1.09) is left out for the residual twins' time
    extra_targets: [regress]
    # the policies' System 2 is whichever of sample, sample_whole, regress, regress_whole has the lowest
    # closed-loop EPE on the val demos' moving pixels. At 9ca8c0e only residual `sample` was rolled: 1.95 px vs
    # zero 1.91, last motion 1.35 on val, its excess on still pixels growing call by call (0.014 px at the first
    # call, 0.07-0.10 by the sixth): the residual base adds each forecast's error to the next
    choose_on_val: true
    other_residual: true
    flow_norm: 0.5
    clip: 8.0
    # the change over the last motion, trained on its end-point error: with the thesis's whole-motion MSE target
    # (prev_noise_max 0.8) the held-out EPE was 0.156 px against 0.100 for the last motion (docs/design.md; that
    # probe read the test split: later choices read the closed loop's val split, reports/langtomo.md)
    residual: true
    loss: epe
    # first_prev noise and prev_noise_max 1 (× the flow's RMS) are params.yaml's, as §6.2.2 / §6.5.4 run the loop;
    # the earlier 0.1 (of the flow norm) with a zero first call left the closed loop's forecasts at zero motion
    pretrain: {steps: 1000, warmup_steps: 10, checkpoint_every: 250}
    finetune: {steps: 1000, warmup_steps: 10, checkpoint_every: 250}
    eval_pairs: 300
  # fitted on the demos' own flow (params.yaml, as the public code), and again on System 2's forecasts (eq 6.3's ŷ):
  # row ltm_s_fit_forecast (the committed test rows were made at 8277c3d with the forecast fit the default and
  # the exact fit the row ltm_s_fit_exact)
  system1: {train: {steps: 1000, checkpoint_every: 250}, cameras: [corner, corner2, corner3], demos_per_task: 7,
            also_fit_other: true}
  bc: {train: {steps: 1000, checkpoint_every: 250}, cameras: [corner, corner2, corner3], demos_per_task: 7}
  demo_counts: [1, 3, 10]     # fitted on corner alone (langtomo.sweep_cameras)

# The rows that carry the chapter's claims on 3 seeds a task and camera (99 episodes, paired by start); the
# diagnostic rows on 1 (33). ~9 s of one core an LTM-S episode of 500 rendered steps in fp32, 2 workers.
eval_metaworld:
  max_steps: 500              # the protocol's episode length (the fixture caps at 300)
  # (the n10 model's oracle / zero / last-flow rows of the earlier run gave way to the default model's, on 99)
  policies: [expert, random, bc_scratch_n1, ltm_s_n1, bc_scratch_n3, ltm_s_n3, bc_scratch_n10, ltm_s_n10,
             bc_scratch, ltm_s, ltm_s_zero_flow, ltm_s_oracle, ltm_s_fit_forecast, ltm_s_last_flow, ltm_s_zero_shot,
             ltm_h, ltm_h_zero_flow, ltm_h_oracle]
  cameras: [corner, corner2, corner3]
  seeds: 1
  seeds_by_policy: {expert: 3, random: 3, bc_scratch: 3, ltm_s: 3, ltm_s_zero_flow: 3, ltm_s_oracle: 3,
                    ltm_s_fit_forecast: 3, ltm_h: 3, ltm_h_zero_flow: 3}
  bf16: false                 # the results below were made in fp32 (the fixture runs its calls under bf16)

# LocVLM group (`make quality STAGES="world itp boxes locvlm"`): the 480-video world above, the tower at its quality
# training (zero-shot shape 0.18 against the fixture training's 0.07, colour 0.63 against 0.61; the runs before
# 2026-12-22 kept the fixture tower, `make quality STAGES="world boxes locvlm"`), the adapter on its penultimate
# block (locvlm.vision_layer, params.yaml) and a bin per frame pixel (locvlm.bins null), a 4 × 128 Llama, stage 2 of both arms 2500 steps (8× the fixture's) for 3 seeds
# (the 95 % intervals of reports/locvlm.md "Over stage-2 seeds"), 3 frames a held-out video. Both arms take the
# same steps on the same baseline items; the LocVLM arm's batches add the localisation items on top, so its steps
# cost ~2.3× the baseline's: at 4000 steps stage 2 took 60 min for the LocVLM arm over its 3 seeds and 25 min for
# the baseline's, the locvlm stage 96 min (at 1600 steps: 24 and 11 min, the stage 46 min). The 4 × 256 Llama
# planned first measured 0.5 s a pre-training step (18× the fixture's): ~7 h at 3 × 2500 an arm.
# Chosen on the val videos (1 seed, no video stage; results/quality/val/locvlm_*, docs/findings.md): at 4000 steps
# LocPred read 0.255 IoU on training objects but 0.061 on val ones (mean box 0.070): it overfits. At 1500 steps:
# 0.077, without the stage-1 pseudo-captions (all "a green triangle") 0.084; the adapter on block 0 0.070, lr 3e-4
# 0.068, lr 2e-3 0.070; at 2500 steps without pseudo-captions 0.091 (training objects 0.118), the best measured.
# The kept test run on these (035becd, 3 seeds): LocPred 0.070 ± 0.028 against a test mean box of 0.087; the seed
# spread is as wide as the 1-seed val grid, so the next re-pick scores 2+ seeds a variant.
boxes:
  frames: 8
locvlm:
  lm: {hidden_size: 128, intermediate_size: 344, num_hidden_layers: 4, num_attention_heads: 4, num_key_value_heads: 4,
       max_position_embeddings: 320}
  vocab_size: 1024
  lm_pretrain: {steps: 2000, warmup_steps: 200, checkpoint_every: 500}
  stage1: {steps: 400, warmup_steps: 40, checkpoint_every: 200}
  # chosen on val (results/quality/val/, docs/findings.md): on the 480-video world the LocVLM arm memorises its
  # training boxes (LocPred 0.42 on training objects, 0.093 on val); on 1920 videos with 64 localisation items a
  # step (about 89k LocPred samples in 3500 steps) and grid positions, val LocPred reads 0.192 against the mean
  # box's 0.069 and the best constant box's 0.112 (locvlm_world4x_localisation_batch64, 1 seed)
  world_videos: 1920
  localisation_batch: 64
  grid_positions: true
  stage2: {steps: 3500, warmup_steps: 1050, checkpoint_every: 500}   # warm-up 0.3 of the steps, as the paper's
  pseudo_captions: 0          # the stage-1 model this small names every object "a green triangle" (val: 0.084 vs 0.077)
  video: {frames: 8, train: {steps: 300, warmup_steps: 30, checkpoint_every: 150}}
  seeds: 3
  eval_frames: 1             # the 1920-video world's 289 test videos, a frame each, outnumber 480 videos' 72 x 3
