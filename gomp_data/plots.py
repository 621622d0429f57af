"""Loss curves of the project's trainers, as PNG files."""

from __future__ import annotations

from pathlib import Path


def plot_losses(history: dict[str, list[float]], path: Path, title: str, xlabel: str = "epoch",
                steps: list[int] | None = None) -> None:
    """Each named loss curve on a log scale, saved as a PNG (at `steps` when given)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=90)
    for name, values in history.items():
        ax.plot(steps if steps is not None else range(1, len(values) + 1), values, label=name)
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("loss")
    ax.set_title(title, fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
