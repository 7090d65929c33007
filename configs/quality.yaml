# Quality tier (DESIGN.md §2): overrides of params.yaml; same data, trained long enough on this CPU
# (hours) to test the thesis's claims. Run with `make quality`; reports go to results/quality/.
demos:
  train_seeds: {start: 0, stop: 5}

flow:
  # RAFT on frames enlarged 2× (a 16×16 grid instead of 8×8 at 64²): the variant that learns object motion
  # on this CPU; bf16 autocast measured as accurate as fp32 here and ~1.4× faster
  model: {upscale: 2}
  train: {steps: 3000, bf16: true, checkpoint_every: 250}
  max_shift: 4        # pans shrink from 4 px (8 px, one grid cell, at the enlarged size) to 0
  demos: {estimator: raft}
