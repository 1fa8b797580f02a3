"""Loss curves of a LogReg-IRL training history (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..rollout.figures import save_figure

__all__ = ["plot_loss_curves"]

_STAGES = (("density_ratio", "F(s): eq. 21 on states"), ("state_cost_value", "q̃(s), Ṽ(s): eq. 21 form on eq. 23 logits"))


def plot_loss_curves(history: dict[str, Any], out_path: str | Path) -> Path:
    """Plot train (with dropout) and held-out (eval mode) losses per epoch for both stages of
    ``train_logreg_irl``'s history, the best epoch marked; written atomically to ``out_path``
    (format from its suffix). Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    for ax, (key, title) in zip(axes, _STAGES):
        if key not in history:
            raise KeyError(f"plot_loss_curves: history has no {key!r} stage (keys: {sorted(history)})")
        h = history[key]
        epochs = range(1, len(h["val_loss"]) + 1)
        ax.plot(epochs, h["train_loss"], label="train (dropout on)")
        ax.plot(epochs, h["val_loss"], label="held-out")
        if h.get("best_epoch"):
            ax.axvline(h["best_epoch"], color="grey", ls="--", lw=1, label=f"best epoch {h['best_epoch']}")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("epoch")
        ax.set_ylabel("loss (data term, nats)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(fig, out_path, dpi=120)
