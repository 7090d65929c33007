# Quality tier (docs/design.md §2): overrides of params.yaml; same data, trained long enough on this CPU
# (hours) to test the thesis's claims. Run with `make quality`; reports go to results/quality/.
demos:
  train_seeds: {start: 0, stop: 5}

flow:
  # RAFT on frames enlarged 2× (a 16×16 grid instead of 8×8 at 64²): measured on chairs-only training, 200
  # steps reach val EPE 1.44 px at 2× against 3.13 at 1× (zero flow: 3.30); bf16 autocast measured as accurate
  # as fp32 here (EPE equal to 4 digits) and 1.4× (training) to 2× (inference) faster. Two runs (seeds 0, 1)
  # give the spread; the better on val is kept.
  model: {upscale: 2}
  runs: 2
  train: {steps: 1000, bf16: true, checkpoint_every: 250}

# LSS group (`make quality STAGES="world concepts itp lss"`): a larger shapes world (world is cheap: seconds),
# a longer-trained image tower and every LSS row trained 10× longer. Not yet run: results/quality/lss.* will
# hold its reports once it is.
world:
  num_videos: 480

itp:
  train: {steps: 3000, bf16: true, checkpoint_every: 500}

lss:
  train: {steps: 600, batch_size: 16, checkpoint_every: 200}
  transductive_steps: 200
