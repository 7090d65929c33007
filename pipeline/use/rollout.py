"""`langvideo rollout --task TASK --policy ltm_s`: one closed-loop MetaWorld episode of LangToMo (LTM-S, LTM-H) or
BC-Scratch through stage eval_metaworld's own rollout code (pipeline/langtomo/rollout.py), its success and steps
printed and, with --out, its video with the forecast motion drawn on every frame."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.commands import clean_errors

COMMAND = "rollout"


@clean_errors
def command(
    task: Annotated[str, typer.Option(help="MetaWorld v3 task, e.g. door-open-v3 (an unknown one lists them all)")]
    = "",
    camera: Annotated[str, typer.Option(help="camera the policy sees: topview, corner, corner2, corner3, corner4, "
                                             "behindGripper or gripperPOV (AVDC's: corner, corner2, corner3)")]
    = "corner",
    instruction: Annotated[str | None, typer.Option(help="the instruction System 2 and BC-Scratch get; default: "
                                                         "the task's own, as in stage eval_metaworld")] = None,
    policy: Annotated[str, typer.Option(help="ltm_s (System 2 → learned System 1), ltm_h (System 2 → hand-crafted "
                                             "System 1) or bc_scratch (frame + instruction → action); §6.3.1")]
    = "ltm_s",
    seed: Annotated[int | None, typer.Option(help="episode seed: it fixes the object and goal positions and every "
                                                  "random draw, as in the stage; default: the first start of "
                                                  "eval_metaworld.split (test: demos.eval_seeds; val: "
                                                  "eval_metaworld.val_seeds), the stage's first episode")] = None,
    max_steps: Annotated[int, typer.Option(help="success must come within this many control steps (at most "
                                                "500); 0: the params' eval_metaworld.max_steps")] = 0,
    out: Annotated[Path | None, typer.Option(help="PATH.mp4: every frame of the episode (steps + 1: each step's "
                                                  "frame before its action, then the last state) at 10 frames/s, "
                                                  "enlarged 4×, the motion System 1 follows drawn as arrows (ltm_s, "
                                                  "ltm_h), the last frame saying success or failure; default: no "
                                                  "video")] = None,
    model: Annotated[Path, typer.Option(help="stage langtomo's models folder (system2/, system1/, bc_scratch/), "
                                             "e.g. a paper-tier one")] = Path("models/langtomo"),
    params: Annotated[Path, typer.Option("--params", help="params file: eval_metaworld (max_steps, bf16, "
                                         "handcrafted, split, val_seeds), demos (resolution, eval_seeds), "
                                         "langtomo (sys1_steps, text) and flow.demos.offset, as the stage reads "
                                         "them")] = Path(
        "params.yaml"),
    device: Annotated[str, typer.Option(help="where System 2's DDIM calls run: auto (CUDA when present), cpu, cuda "
                                             "or cuda:N; System 1, BC-Scratch and the simulator run on the CPU, "
                                             "one thread, as in the stage")] = "auto",
) -> None:
    """One closed-loop MetaWorld episode (thesis §6.3.1) through stage eval_metaworld's own code, from the start
    its (task, camera, seed) fixes: success and steps printed, the video written with --out."""
    from pipeline.config import load_params
    from pipeline.data.metaworld import INSTRUCTIONS, check_camera, check_task
    from pipeline.errors import ConfigError
    from pipeline.langtomo.eval_params import EvalMetaWorldParams
    from pipeline.langtomo.rollout import check_models, check_policy
    from pipeline.train.device import resolve_device
    from pipeline.use.files import check_output

    check_task(task, "--task")
    check_camera(camera, "--camera")
    check_policy(policy)
    if instruction is not None and not instruction.strip():
        raise ConfigError("--instruction is empty; say the task in words, or leave it out for the task's own")
    if not 0 <= max_steps <= 500:
        raise ConfigError(f"--max-steps {max_steps}: give 1 to 500 (MetaWorld's episode limit), or 0 for the "
                          "params' eval_metaworld.max_steps")
    if out is not None:
        if out.suffix.lower() != ".mp4":
            raise ConfigError(f"--out {out}: give a .mp4 path")
        check_output(out, COMMAND)
    p = load_params(params, EvalMetaWorldParams)
    dev = resolve_device(device)
    dims = check_models(model, policy, p.demos.resolution)
    text = instruction if instruction is not None else INSTRUCTIONS[task]
    seed = p.eval_seeds()[0] if seed is None else seed
    steps = max_steps or p.eval_metaworld.max_steps

    import diffusers  # noqa: F401  (before mujoco and cv2: the other order crashed, docs/design.md §3)

    from pipeline.langtomo.rollout import rollout_setup, run_rollout, write_video
    from pipeline.text import load_encoder
    from pipeline.use.files import output_file

    encoder = load_encoder(p.langtomo.text)
    for folder, dim in dims.items():
        if dim != int(encoder.dim):
            raise ConfigError(f"{model / folder}: takes {dim}-d instructions, langtomo.text '{p.langtomo.text}' "
                              f"gives {encoder.dim}-d; give the --params of the run that trained it")
    setup = rollout_setup(p, model, task, encoder.encode([text])[0], steps)
    episode = run_rollout(setup, policy, task, camera, seed, dev)
    typer.echo(f"{policy} on {task} ({camera}, seed {seed}), instruction '{text}'")
    typer.echo(f"success: {str(episode['success']).lower()}")
    typer.echo(f"steps: {episode['steps']} (max {steps})")
    if out is not None:
        with output_file(out, COMMAND) as tmp:
            write_video(tmp, episode)
        typer.echo(f"wrote {out} ({len(episode['frames'])} frames)")
