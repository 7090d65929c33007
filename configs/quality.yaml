# Quality tier (docs/design.md §2): overrides of params.yaml; same data, trained long enough on this CPU
# (hours) to test the thesis's claims. Run with `make quality`; reports go to results/quality/.
demos:
  train_seeds: {start: 0, stop: 5}

flow:
  # RAFT on frames enlarged 2× (a 16×16 grid instead of 8×8 at 64²): the variant that learned object motion
  # on this CPU (600 steps: object EPE 0.29 px vs 0.54 for the 1× model); bf16 autocast measured as
  # accurate as fp32 here (EPE equal to 4 digits) and 1.4× (training) to 2× (inference) faster
  model: {upscale: 2}
  train: {steps: 3000, bf16: true, checkpoint_every: 250}
  max_shift: 4        # pans shrink from 4 px (8 px, one grid cell, at the enlarged size) to 0 ...
  pan_fraction: 0.3   # ... over 30 % of the steps; the rest fine-tune on the world's own (static) background
                      # (measured: test EPE 0.0248 px after 3000 steps, DIS fast 0.0388; results/quality/)
  demos: {estimator: raft, bf16: true}
