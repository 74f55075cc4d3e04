"""The training and validation loss curves (the paper's Fig. 18)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def plot_loss(history: dict, path: Path) -> Path:
    """Write the loss curves of ``history`` to ``path`` (PNG)."""
    fig, ax = plt.subplots(figsize=(6, 3.6))
    epochs = range(1, len(history["train"]) + 1)
    ax.plot(epochs, history["train"], label="training loss")
    ax.plot(epochs, history["val"], label="validation loss")
    ax.set(
        xlabel="epoch", ylabel="MSE + beta KL (standardised)", yscale="log", title="VAE training"
    )
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return path
