"""`langvideo forecast IMAGE --instruction TEXT`: LangToMo's System 2 forecast of the pixel motion from a frame and an
instruction (§6.2.2), the closed loop's own call (pipeline/langtomo/forecast.py)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from pipeline.commands import clean_errors

if TYPE_CHECKING:
    import numpy as np

COMMAND = "forecast"


def read_prev(path: Path, height: int, width: int) -> np.ndarray:
    """A previous forecast: an (H, W, 2) array of finite pixel motions at the image's size."""
    import numpy as np

    from pipeline.errors import ArtifactError, one_line

    if not Path(path).is_file():
        raise ArtifactError(f"{path}: --prev file not found; give a .npy this command wrote")
    try:
        flow = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"{path}: --prev is not a readable .npy array ({one_line(exc)}); give a .npy this "
                            "command wrote") from None
    if flow.shape != (height, width, 2) or flow.dtype.kind not in "fiu":
        raise ArtifactError(f"{path}: --prev holds a {flow.dtype} array of shape {flow.shape}, not the ({height}, "
                            f"{width}, 2) flow of the image's size; give the .npy of a forecast of a "
                            f"{width}×{height} image")
    if not np.isfinite(flow).all():
        raise ArtifactError(f"{path}: --prev holds NaN or infinite values; give a .npy this command wrote")
    return flow.astype(np.float32)


@clean_errors
def command(
    image: Annotated[Path, typer.Argument(help="the current frame: an image file (PNG, JPEG, ...); a non-square one "
                                               "is squeezed to the square camera frame System 2 sees "
                                               "(demos.resolution²) and the forecast stretched back")],
    instruction: Annotated[str, typer.Option(help="the task in words, e.g. 'open the door' (required)")] = "",
    prev: Annotated[Path | None, typer.Option(help="the last forecast, an (H, W, 2) .npy at the image's size (this "
                                                   "command's --out .npy of the frame k steps before), reversed "
                                                   "into the previous motion as the closed loop does; default: a "
                                                   "first call, whose previous motion is the model's "
                                                   "system2.first_prev (noise: unit Gaussian noise, §6.2.2; zero: "
                                                   "no motion)")] = None,
    steps: Annotated[int, typer.Option(help="DDIM steps; 0: the model's own (the langtomo.system2.ddim_steps it "
                                            "was trained with), as the closed loop samples")] = 0,
    seed: Annotated[int, typer.Option(help="seed of the sampler's noise (the DDIM start and a first call's "
                                           "noise previous motion)")] = 0,
    out: Annotated[Path | None, typer.Option(help="PATH.png: the flow as a colour wheel picture (hue = direction, "
                                                  "brightness = speed) and PATH.npy beside it, the (H, W, 2) "
                                                  "float32 flow in pixels (x, y) at the image's size; default: "
                                                  "only the summary is printed")] = None,
    model: Annotated[Path, typer.Option(help="stage langtomo's models folder (its system2/) or a System 2 folder "
                                             "(system2.json, unet/), e.g. a paper-tier one")] = Path(
        "models/langtomo"),
    params: Annotated[Path, typer.Option("--params", help="params file: demos.resolution (the side of the square "
                                         "frame System 2 sees) and langtomo.text (the instruction encoder)")] = Path(
        "params.yaml"),
    device: Annotated[str, typer.Option(help="auto (CUDA when present), cpu, cuda or cuda:N")] = "auto",
) -> None:
    """System 2's forecast of the pixel motion x_i → x_{i+k} from a frame and an instruction (thesis §6.2.2):
    one DDIM call of the closed loop's own sampling, printed as a summary and written as PNG + NPY with --out."""
    from pipeline.config import load_params
    from pipeline.errors import ConfigError
    from pipeline.langtomo.forecast import system2_folder, text_dim
    from pipeline.langtomo.params import LangToMoParams
    from pipeline.train.device import resolve_device
    from pipeline.use.files import check_output, read_image

    if not instruction.strip():
        raise ConfigError("--instruction is empty; say the task in words, e.g. --instruction 'open the door'")
    if steps < 0:
        raise ConfigError(f"--steps {steps}: give 1 or more DDIM steps, or 0 for the model's own")
    outputs = []
    if out is not None:
        if out.suffix.lower() != ".png":
            raise ConfigError(f"--out {out}: give a .png path; the .npy is written beside it with the same stem")
        outputs = [out, out.with_suffix(".npy")]
        for path in outputs:
            check_output(path, COMMAND)
    p = load_params(params, LangToMoParams)
    dev = resolve_device(device)
    rgb = read_image(image)
    last = None if prev is None else read_prev(prev, *rgb.shape[:2])
    folder = system2_folder(model)
    dim = text_dim(folder)

    import diffusers  # noqa: F401  (before mujoco and cv2: the other order crashed, docs/design.md §3)
    import numpy as np

    from pipeline.flow.viz import flow_to_rgb, write_png
    from pipeline.langtomo.forecast import forecast_image
    from pipeline.langtomo.modeling_system2 import System2
    from pipeline.text import load_encoder
    from pipeline.use.files import output_file

    encoder = load_encoder(p.langtomo.text)
    if int(encoder.dim) != dim:
        raise ConfigError(f"{folder}: takes {dim}-d instructions, langtomo.text '{p.langtomo.text}' "
                          f"gives {encoder.dim}-d; give the --params of the run that trained it")
    text = encoder.encode([instruction])[0]
    system2 = System2.from_pretrained(folder).to(dev)
    flow = forecast_image(system2, rgb, text, p.demos.resolution, seed, last, steps or None)
    speed = np.linalg.norm(flow, axis=-1)
    h, w = flow.shape[:2]
    first = f"the last forecast {prev}, reversed" if prev is not None else f"{system2.first_prev} (a first call)"
    typer.echo(f"forecast of {image} ({w}×{h}) for '{instruction}': mean |flow| {speed.mean():.3f} px, max "
               f"{speed.max():.3f} px, mean motion ({flow[..., 0].mean():+.3f}, {flow[..., 1].mean():+.3f}) px")
    sampler = "one regression pass" if system2.config["prediction"] == "regress" else \
        f"{steps or system2.config['ddim_steps']} DDIM steps"
    typer.echo(f"previous motion: {first}; {sampler}, seed {seed}; {folder} on {dev}")
    if outputs:
        with output_file(outputs[0], COMMAND) as png, output_file(outputs[1], COMMAND) as npy:
            write_png(png, flow_to_rgb(flow))
            np.save(npy, flow)
        typer.echo(f"wrote {outputs[0]} and {outputs[1]}")
