# Quality tier (docs/design.md §2): overrides of params.yaml; same data, trained long enough on this CPU
# (hours) to test the thesis's claims. Run with `make quality`; reports go to results/quality/.
demos:
  train_seeds: {start: 0, stop: 5}

flow:
  # two training runs (seeds 0 and 1) for the spread; bf16 autocast measured as accurate as fp32 here (EPE
  # equal to 4 digits) and 1.4× (training) to 2× (inference) faster
  runs: 2
  train: {steps: 1000, bf16: true, checkpoint_every: 250}
