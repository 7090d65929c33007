# Stage order of docs/design.md §1. Each stage lists exactly the params it reads, the code it can import
# (`python -m pipeline STAGE` runs pipeline/commands/STAGE.py alone; tests/test_deps.py checks these lists
# against the static import graph), and its outs. Reports, figures and training curves are `cache: false`
# outputs committed to git, so every revision and experiment carries its own (README "Compare variants");
# wall times and speeds vary run to run, so they live apart in reports/timings/ (no lock entry).
metrics:
  - reports/timings/world.json
  - reports/timings/demos.json
  - reports/timings/flow.json
  - reports/timings/concepts.json
  - reports/timings/itp.json
  - reports/timings/lss.json
  - reports/timings/langtomo.json
  - reports/timings/eval_metaworld.json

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
      - pipeline/data/world_spec.py
      - pipeline/io
      - pipeline/report/__init__.py
      - pipeline/report/tables.py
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
      - pipeline/report/__init__.py
      - pipeline/report/tables.py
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
      - pipeline/report/__init__.py
      - pipeline/report/tables.py
      - pipeline/train
      - data/world
      - data/demos
      # flow.pretrained (a local torchvision RAFT .pth, null by default) is read by path, not listed here: DVC has
      # no optional deps and a dep must exist; the `flow` params rerun the stage when the path changes, and
      # reports/flow.json's demos.pretrained.sha256 records the file's bytes
    params:
      - seed
      - device
      - deterministic
      - flow  # includes flow.pretrained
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

  locvlm_world:  # LocVLM's own world: data/world's generator at locvlm.world_videos videos (null: the same ones)
    cmd: python -m pipeline locvlm_world
    deps:
      - pipeline/__init__.py
      - pipeline/__main__.py
      - pipeline/commands/__init__.py
      - pipeline/commands/locvlm_world.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/data/__init__.py
      - pipeline/data/locvlm_world.py
      - pipeline/data/world.py
      - pipeline/data/world_params.py
      - pipeline/data/world_qa.py
      - pipeline/data/world_spec.py
      - pipeline/io
      - pipeline/locvlm/__init__.py
      - pipeline/locvlm/codecs.py
      - pipeline/locvlm/params.py
      - pipeline/report/__init__.py
      - pipeline/report/tables.py
      - pipeline/train
    params:
      - seed
      - world
      - locvlm.world_videos
    outs:
      - data/locvlm_world
      - reports/locvlm_world.md:
          cache: false
    metrics:
      - reports/locvlm_world.json:
          cache: false

  boxes:
    cmd: python -m pipeline boxes
    deps:
      - pipeline/__init__.py
      - pipeline/__main__.py
      - pipeline/commands/__init__.py
      - pipeline/commands/boxes.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/boxes
      - pipeline/data/__init__.py
      - pipeline/data/videos.py
      - pipeline/data/world_spec.py
      - pipeline/io
      - pipeline/report/__init__.py
      - pipeline/report/tables.py
      - data/locvlm_world
      - data/demos
    params:
      - boxes
    outs:
      - data/boxes
      - reports/boxes.md:
          cache: false
    metrics:
      - reports/boxes.json:
          cache: false

  concepts:
    cmd: python -m pipeline concepts
    deps:
      - pipeline/__init__.py
      - pipeline/__main__.py
      - pipeline/commands/__init__.py
      - pipeline/commands/concepts.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/concepts/__init__.py
      - pipeline/concepts/labels.py
      - pipeline/concepts/params.py
      - pipeline/concepts/spaces.py
      - pipeline/concepts/stage.py
      - pipeline/data/__init__.py
      - pipeline/data/world_qa.py
      - pipeline/data/world_spec.py
      - pipeline/io
      - pipeline/report/__init__.py
      - pipeline/report/tables.py
      - pipeline/text
      - data/world
      - data/fixtures/concept_vocab.json
      - data/fixtures/concept_answers.json
    params:
      - seed
      - concepts
    outs:
      - data/concepts
      - reports/concepts.md:
          cache: false
    metrics:
      - reports/concepts.json:
          cache: false

  itp:
    cmd: python -m pipeline itp
    deps:
      - pipeline/__init__.py
      - pipeline/__main__.py
      - pipeline/commands/__init__.py
      - pipeline/commands/itp.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/data/__init__.py
      - pipeline/data/augment.py
      - pipeline/data/videos.py
      - pipeline/data/world_spec.py
      - pipeline/io
      - pipeline/itp
      - pipeline/report/__init__.py
      - pipeline/report/tables.py
      - pipeline/text
      - pipeline/train
      - data/world
    params:
      - seed
      - device
      - deterministic
      - itp
    outs:
      - models/itp
      - reports/itp.md:
          cache: false
    metrics:
      - reports/itp.json:
          cache: false
      - reports/train/itp/metrics.json:
          cache: false
    plots:
      - reports/train/itp/plots/metrics:
          x: step
          cache: false

  lss:
    cmd: python -m pipeline lss
    deps:
      - pipeline/__init__.py
      - pipeline/__main__.py
      - pipeline/commands/__init__.py
      - pipeline/commands/lss.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/concepts/__init__.py
      - pipeline/concepts/labels.py
      - pipeline/data/__init__.py
      - pipeline/data/adapters
      - pipeline/data/augment.py
      - pipeline/data/videos.py
      - pipeline/data/world_qa.py
      - pipeline/data/world_spec.py
      - pipeline/io
      - pipeline/itp/__init__.py
      - pipeline/itp/modeling_itp.py
      - pipeline/lss
      - pipeline/report/__init__.py
      - pipeline/report/claims.py
      - pipeline/report/outcomes.py
      - pipeline/report/tables.py
      - pipeline/text
      - pipeline/train
      - data/world
      - data/concepts
      - models/itp
    params:
      - seed
      - device
      - deterministic
      - concepts.prompt
      - lss
    outs:
      - models/lss
      - reports/lss.md:
          cache: false
      - reports/outcomes/lss.parquet:  # one row per (claim, arm, seed, item): what its claims are computed from
          cache: false
      - reports/plots/lss:  # collapse.png: the teacher's mean concept distribution with and without UDP
          cache: false
      - reports/train/lss:  # one dvclive folder of losses per trained row
          cache: false
    metrics:
      - reports/lss.json:
          cache: false
  locvlm:
    cmd: python -m pipeline locvlm
    deps:
      - pipeline/__init__.py
      - pipeline/__main__.py
      - pipeline/commands/__init__.py
      - pipeline/commands/locvlm.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/boxes/__init__.py
      - pipeline/boxes/detect.py
      - pipeline/data/__init__.py
      - pipeline/data/boxes.py
      - pipeline/data/videos.py
      - pipeline/data/world_params.py
      - pipeline/data/world_qa.py
      - pipeline/data/world_spec.py
      - pipeline/io
      - pipeline/itp/__init__.py
      - pipeline/itp/modeling_itp.py
      - pipeline/likelihood.py
      - pipeline/locvlm/__init__.py
      - pipeline/locvlm/claims.py
      - pipeline/locvlm/codecs.py
      - pipeline/locvlm/data.py
      - pipeline/locvlm/evaluate.py
      - pipeline/locvlm/inputs.py
      - pipeline/locvlm/instructions.py
      - pipeline/locvlm/meteor.py
      - pipeline/locvlm/modeling_locvlm.py
      - pipeline/locvlm/params.py
      - pipeline/locvlm/probe.py
      - pipeline/locvlm/report.py
      - pipeline/locvlm/stage.py
      - pipeline/locvlm/templates.py
      - pipeline/locvlm/tokenizer.py
      - pipeline/locvlm/training.py
      - pipeline/locvlm/video.py
      - pipeline/report
      - pipeline/train
      - data/locvlm_world
      - data/boxes
      - models/itp
    params:
      - seed
      - device
      - deterministic
      - locvlm
    outs:
      - models/locvlm
      - reports/locvlm.md:
          cache: false
      - reports/outcomes/locvlm.parquet:  # one row per (claim, arm, seed, item): what its claims are computed from
          cache: false
      - reports/plots/locvlm:  # examples.png: LocPred answers drawn on held-out frames
          cache: false
      - reports/train/locvlm:  # one dvclive folder of losses per training phase and arm
          cache: false
    metrics:
      - reports/locvlm.json:
          cache: false

  mvu:
    cmd: python -m pipeline mvu
    deps:
      - pipeline/__init__.py
      - pipeline/__main__.py
      - pipeline/commands/__init__.py
      - pipeline/commands/mvu.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/boxes/__init__.py
      - pipeline/boxes/detect.py
      - pipeline/data/__init__.py
      - pipeline/data/videos.py
      - pipeline/data/world.py
      - pipeline/data/world_params.py
      - pipeline/data/world_qa.py
      - pipeline/data/world_spec.py
      - pipeline/io
      - pipeline/itp/__init__.py
      - pipeline/itp/modeling_itp.py
      - pipeline/likelihood.py
      - pipeline/locvlm/__init__.py
      - pipeline/locvlm/modeling_locvlm.py
      - pipeline/locvlm/tokenizer.py
      - pipeline/mvu/__init__.py
      - pipeline/mvu/extract.py
      - pipeline/mvu/finetune.py
      - pipeline/mvu/generation.py
      - pipeline/mvu/metaworld_qa.py
      - pipeline/mvu/open_ended.py
      - pipeline/mvu/params.py
      - pipeline/mvu/questions.py
      - pipeline/mvu/report.py
      - pipeline/mvu/rows.py
      - pipeline/mvu/scoring.py
      - pipeline/mvu/stage.py
      - pipeline/mvu/templates.py
      - pipeline/mvu/tracker.py
      - pipeline/mvu/vlm.py
      - pipeline/mvu/world_tools.py
      - pipeline/report
      - pipeline/text
      - pipeline/train
      - data/world
      - data/demos
      - models/locvlm
    params:
      - seed
      - device
      - deterministic
      - mvu
    outs:
      - data/mvu
      - models/mvu
      - reports/mvu.md:
          cache: false
      - reports/outcomes/mvu.parquet:  # one row per (claim, arm, seed, item): what its claims are computed from
          cache: false
      - reports/train/mvu:  # one dvclive folder of losses per fine-tune seed
          cache: false
    metrics:
      - reports/mvu.json:
          cache: false

  langtomo:
    cmd: python -m pipeline langtomo
    deps:
      - pipeline/__init__.py
      - pipeline/__main__.py
      - pipeline/commands/__init__.py
      - pipeline/commands/langtomo.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/data/__init__.py
      - pipeline/data/camera.py
      - pipeline/data/demos_params.py
      - pipeline/flow/exact.py
      - pipeline/flow/metrics.py
      - pipeline/io
      - pipeline/langtomo/__init__.py
      - pipeline/langtomo/closed_loop.py
      - pipeline/langtomo/data.py
      - pipeline/langtomo/modeling_policy.py
      - pipeline/langtomo/modeling_system2.py
      - pipeline/langtomo/params.py
      - pipeline/langtomo/report.py
      - pipeline/langtomo/stage.py
      - pipeline/report/__init__.py
      - pipeline/report/claims.py
      - pipeline/report/outcomes.py
      - pipeline/report/tables.py
      - pipeline/text
      - pipeline/train
      - data/demos
      - data/flow
    params:
      - seed
      - device
      - deterministic
      - demos
      - langtomo
    outs:
      - models/langtomo
      - reports/langtomo.md:
          cache: false
      - reports/outcomes/langtomo.parquet:  # one row per (claim, arm, seed, item): what its claims are computed from
          cache: false
      - reports/train/langtomo:  # one dvclive folder of losses per trained model and phase
          cache: false
    metrics:
      - reports/langtomo.json:
          cache: false
  eval_metaworld:
    cmd: python -m pipeline eval_metaworld
    deps:
      - pipeline/__init__.py
      - pipeline/__main__.py
      - pipeline/commands/__init__.py
      - pipeline/commands/eval_metaworld.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/data/__init__.py
      - pipeline/data/camera.py
      - pipeline/data/demos_params.py
      - pipeline/data/metaworld.py
      - pipeline/flow/baselines.py
      - pipeline/flow/configuration_flow.py
      - pipeline/flow/estimators.py
      - pipeline/flow/exact.py
      - pipeline/flow/modeling_flow.py
      - pipeline/flow/params.py
      - pipeline/io
      - pipeline/langtomo/__init__.py
      - pipeline/langtomo/eval_params.py
      - pipeline/langtomo/evaluate.py
      - pipeline/langtomo/figures.py
      - pipeline/langtomo/handcrafted.py
      - pipeline/langtomo/metaworld_report.py
      - pipeline/langtomo/modeling_policy.py
      - pipeline/langtomo/modeling_system2.py
      - pipeline/langtomo/params.py
      - pipeline/langtomo/policies.py
      - pipeline/langtomo/videos.py
      - pipeline/report/__init__.py
      - pipeline/report/claims.py
      - pipeline/report/outcomes.py
      - pipeline/report/tables.py
      - pipeline/text
      - pipeline/train
      - models/langtomo
      - models/flow
    params:
      - demos
      - flow.demos
      - flow.pretrained
      - flow.model.num_updates
      - langtomo
      - eval_metaworld
    outs:
      - reports/eval_metaworld.md:
          cache: false
      - reports/outcomes/eval_metaworld.parquet:  # one row per (claim, arm, seed, item): what its claims are computed from
          cache: false
      - reports/metaworld.md:
          cache: false
      - reports/plots/metaworld:  # rollout videos with the forecast flow drawn; success_vs_demos.png (sweep)
          cache: false
    metrics:
      - reports/eval_metaworld.json:
          cache: false
      - reports/metaworld.json:
          cache: false
