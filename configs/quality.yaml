# Quality tier (DESIGN.md §2): overrides of params.yaml; same data, trained long enough on this CPU
# (hours) to test the thesis's claims. Run with `make quality`; reports go to results/quality/.
demos:
  train_seeds: {start: 0, stop: 5}
