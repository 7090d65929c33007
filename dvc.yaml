# Stage order of DESIGN.md §1. Each stage lists exactly the params it reads.
stages:
  world:
    cmd: python -m pipeline world
    deps:
      - pipeline/data/world.py
    params:
      - seed
      - world
    outs:
      - data/world
    metrics:
      - reports/world.json:
          cache: false
