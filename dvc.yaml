# Stage order of docs/design.md §1. Each stage lists exactly the params it reads, the code it can import
# (`python -m pipeline STAGE` runs pipeline/commands/STAGE.py alone; tests/test_deps.py checks these lists
# against the static import graph), and its outs. Reports, figures and training curves are `cache: false`
# outputs committed to git, so every revision and experiment carries its own (README "Compare variants");
# wall times and speeds vary run to run, so they live apart in reports/timings/ (no lock entry).
metrics:
  - reports/timings/world.json
  - reports/timings/demos.json
  - reports/timings/flow.json

stages:
  world:
    cmd: python -m pipeline world
    deps:
      - pipeline/__init__.py
      - pipeline/__main__.py
      - pipeline/commands/__init__.py
      - pipeline/commands/world.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/data/__init__.py
      - pipeline/data/world.py
      - pipeline/data/world_params.py
      - pipeline/data/world_qa.py
      - pipeline/io
      - pipeline/report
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
      - pipeline/__init__.py
      - pipeline/__main__.py
      - pipeline/commands/__init__.py
      - pipeline/commands/demos.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/data/__init__.py
      - pipeline/data/camera.py
      - pipeline/data/demos.py
      - pipeline/data/demos_params.py
      - pipeline/data/metaworld.py
      - pipeline/io
      - pipeline/report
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
      - pipeline/__init__.py
      - pipeline/__main__.py
      - pipeline/commands/__init__.py
      - pipeline/commands/flow.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/data/__init__.py
      - pipeline/data/camera.py
      - pipeline/flow
      - pipeline/io
      - pipeline/report
      - pipeline/train
      - data/world
      - data/demos
    params:
      - seed
      - device
      - deterministic
      - flow
    outs:
      - models/flow
      - data/flow
      - reports/flow.md:
          cache: false
    metrics:
      - reports/flow.json:
          cache: false
      - reports/train/flow/metrics.json:
          cache: false
    plots:
      - reports/plots/flow:  # compare_*.png: frame, ground truth and every method's flow and EPE map
          cache: false
      - reports/train/flow/plots/metrics:
          x: step
          cache: false
