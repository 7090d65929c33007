# Stage order of DESIGN.md §1. Each stage lists exactly the params it reads, its code, and its outs.
stages:
  world:
    cmd: python -m pipeline world
    deps:
      - pipeline/data/world.py
      - pipeline/data/world_qa.py
      - pipeline/io
    params:
      - seed
      - world
    outs:
      - data/world
      - reports/world.md:
          cache: false
    metrics:
      - reports/world.json:
          cache: false

  demos:
    cmd: python -m pipeline demos
    deps:
      - pipeline/data/metaworld.py
      - pipeline/data/demos.py
      - pipeline/io
    params:
      - demos  # env seeds are demos.train_seeds; the expert is deterministic
    outs:
      - data/demos
      - reports/demos.md:
          cache: false
    metrics:
      - reports/demos.json:
          cache: false

  flow:
    cmd: python -m pipeline flow
    deps:
      - pipeline/flow
      - pipeline/train
      - pipeline/io
      - data/world
      - data/demos
    params:
      - seed
      - flow
    outs:
      - models/flow
      - data/flow
      - reports/flow.md:
          cache: false
      - reports/plots/flow:
          cache: false
    metrics:
      - reports/flow.json:
          cache: false
    plots:
      - reports/train/flow/plots/metrics:
          x: step
          cache: false
