"""The paper's own numbers (LogReg-IRL on TORCS, ../shared/seed): what every report table sets
ours beside. Its own module so that each section reads it without importing the report."""

from __future__ import annotations

from typing import Any

__all__ = ["PAPER"]

PAPER: dict[str, Any] = {
    "experts_k": 10,
    "expert_training_episodes": 7000,
    "comfort_threshold_g": 0.3,
    "expert_noise": 0.01,
    "baseline_noise": 0.2,
    "transitions": 275012,
    "table2": [[80131, 444], [52474, 141963]],  # rows predicted expert/baseline, columns true expert/baseline
    "table3": {
        "accuracy": 0.8076,
        "recall": 0.6043,
        "precision": 0.9945,
        "specificity": 0.7301,
        "f_score": 0.7518,
        "false_baseline_rate": 0.2700,
        "false_expert_rate": 0.0055,
    },
    "shaped_max_lat_acc_g": 0.01,  # Fig. 7, read by the authors' code as the proxy Δ speedY/Δt
    "gradient_positive": ["speedZ", "track10"],
    "gradient_negative": ["track9", *[f"track{i}" for i in range(11, 20)]],
}
