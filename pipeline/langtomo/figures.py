"""The scarce-label figure: closed-loop success against labelled demos per task, one panel per camera, LTM-S
against BC-Scratch (the quality tier's `_n<N>` rows)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.io import atomic_path
from pipeline.langtomo.eval_params import parse_policy


def sweep_points(policies: dict[str, Any]) -> dict[str, list[tuple[int, dict[str, float]]]]:
    """{"bc_scratch" | "ltm_s": [(N, per-camera success)]} of the rows fitted on N demos, System 2's motion."""
    out: dict[str, list[tuple[int, dict[str, float]]]] = {}
    for name, row in policies.items():
        p = parse_policy(name)
        if p.demos is not None and p.source == "system2":
            out.setdefault(p.base, []).append((p.demos, row["cameras"]))
    return {k: sorted(v) for k, v in out.items()}


def write_demo_sweep_plot(path: Path, policies: dict[str, Any], cameras: list[str]) -> Path | None:
    """success (%) against N per camera; None (no file) when no `_n<N>` row ran."""
    points = sweep_points(policies)
    if not points:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(cameras), figsize=(3.2 * len(cameras), 3), sharey=True, squeeze=False)
    for ax, camera in zip(axes[0], cameras, strict=True):
        for base, label, colour in (("ltm_s", "LTM-S", "tab:blue"), ("bc_scratch", "BC-Scratch", "tab:red")):
            if base in points:
                ns = [n for n, _ in points[base]]
                ax.plot(ns, [100 * c[camera] for _, c in points[base]], "o-", color=colour, label=label)
        ax.set_xscale("log")
        ax.set_title(camera + (" (demos' camera)" if camera == "corner" else ""), fontsize=9)
        ax.set_xlabel("labelled demos per task")
    axes[0][0].set_ylabel("success (%)")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    return path
