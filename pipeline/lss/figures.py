"""The collapse figure: the teacher's mean concept distribution with and without the uniform prior (Table 3.6)."""

from __future__ import annotations

from pathlib import Path

import torch

from pipeline.io import atomic_path
from pipeline.lss.losses import normalized_entropy


def write_collapse_plot(path: Path, with_udp: torch.Tensor, without_udp: torch.Tensor) -> Path:
    """Two bar charts over the concepts, sorted by mass; PNG without time stamps, so reruns are byte-identical."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(8, 3), sharey=True)
    for ax, dist, title in ((axes[0], with_udp, "LSS"), (axes[1], without_udp, "LSS w/o UDP")):
        p = torch.sort(dist, descending=True).values.numpy()
        ax.bar(range(len(p)), p, color="tab:blue" if title == "LSS" else "tab:red")
        ax.axhline(1 / len(p), color="grey", lw=0.8, ls="--")
        ax.set_title(f"{title}: entropy/log n = {normalized_entropy(dist):.3f}", fontsize=9)
        ax.set_xlabel("concept (sorted by mass)")
    axes[0].set_ylabel("teacher mean score distribution")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    return path
