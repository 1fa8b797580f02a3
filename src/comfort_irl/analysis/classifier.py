"""F(s) as a classifier of expert vs baseline states (paper Tables II and III).

The confusion matrix follows the paper's Table II: rows are the *predicted* class, columns the
*true* class, expert first::

                    true expert   true baseline
    pred. expert        TP             FP
    pred. baseline      FN             TN

"Positive" is expert. Accuracy, recall, precision and F-score in Table III follow their
printed (textbook) formulas. The other three were computed over the predicted rows
(the paper's Tables II and III): the paper's "specificity" 73.01 % is
TN/(TN+FN) (the negative predictive value), its "false baseline rate" 27.00 % is FN/(FN+TN)
and its "false expert rate" 0.55 % is FP/(TP+FP). ``classifier_indices`` reports both
conventions, each under a name that says what it is.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "confusion_matrix",
    "classifier_indices",
    "evaluate_density_ratio_classifier",
    "heldout_episodes",
    "PAPER_TABLE_II",
    "PAPER_TABLE_III_PERCENT",
]

PAPER_TABLE_II = np.array([[80131, 444], [52474, 141963]], dtype=np.int64)
"""The paper's Table II (rows predicted expert/baseline, columns true expert/baseline)."""

PAPER_TABLE_III_PERCENT = {
    "accuracy": 80.76,
    "recall": 60.43,
    "precision": 99.45,
    "specificity": 73.01,
    "f_score": 75.18,
    "false_baseline_rate": 27.00,  # its counts give 26.988 %: printed rounded up
    "false_expert_rate": 0.55,
}
"""The paper's Table III as printed [%] (its own convention for the last three)."""


def confusion_matrix(pred_expert: Any, true_expert: Any) -> np.ndarray:
    """2×2 int64 confusion matrix, rows predicted (expert, baseline), columns true (expert,
    baseline), as the paper's Table II. Inputs are boolean-like arrays of equal length
    (True = expert)."""
    p = np.asarray(pred_expert).reshape(-1)
    t = np.asarray(true_expert).reshape(-1)
    if p.shape != t.shape:
        raise ValueError(f"pred_expert has {p.shape[0]} entries, true_expert {t.shape[0]}: they must match")
    for name, a in (("pred_expert", p), ("true_expert", t)):
        if a.dtype != bool and not np.all(np.isin(a, (0, 1))):
            raise ValueError(f"{name}: expected booleans (True = expert), got values {np.unique(a)[:5]}")
    p = p.astype(bool)
    t = t.astype(bool)
    return np.array(
        [[np.sum(p & t), np.sum(p & ~t)], [np.sum(~p & t), np.sum(~p & ~t)]], dtype=np.int64
    )


def _ratio(num: float, den: float) -> float:
    return float(num) / float(den) if den else float("nan")


def classifier_indices(cm: Any) -> dict[str, dict[str, float]]:
    """The seven indices of Table III from a Table-II-layout matrix, as fractions in [0, 1].

    Returns ``{"textbook": {...}, "paper_convention": {...}}``. Both hold ``accuracy``,
    ``recall`` (expert true positive rate), ``precision``, ``f_score``, ``specificity``,
    ``false_baseline_rate`` and ``false_expert_rate`` under Table III's names:

    - textbook: specificity = TN/(TN+FP), false baseline rate = FN/(TP+FN) (miss rate),
      false expert rate = FP/(FP+TN) (false positive rate);
    - paper_convention (how Table III's numbers were computed): specificity = TN/(TN+FN)
      (negative predictive value), false baseline rate = FN/(FN+TN) (false omission rate),
      false expert rate = FP/(TP+FP) (false discovery rate).

    The first four indices are the same in both. ``"counts"`` repeats TP, FP, FN, TN.
    An undefined ratio (zero denominator) is NaN.
    """
    cm = np.asarray(cm)
    if cm.shape != (2, 2):
        raise ValueError(f"confusion matrix: expected shape (2, 2) (rows predicted, columns true), got {cm.shape}")
    if np.any(cm < 0):
        raise ValueError(f"confusion matrix: negative count in {cm.tolist()}")
    tp, fp = float(cm[0, 0]), float(cm[0, 1])
    fn, tn = float(cm[1, 0]), float(cm[1, 1])
    precision = _ratio(tp, tp + fp)
    recall = _ratio(tp, tp + fn)
    common = {
        "accuracy": _ratio(tp + tn, tp + fp + fn + tn),
        "recall": recall,
        "precision": precision,
        "f_score": _ratio(2 * precision * recall, precision + recall),
    }
    textbook = dict(common)
    textbook.update(
        specificity=_ratio(tn, tn + fp),
        false_baseline_rate=_ratio(fn, tp + fn),
        false_expert_rate=_ratio(fp, fp + tn),
    )
    paper = dict(common)
    paper.update(
        specificity=_ratio(tn, tn + fn),
        false_baseline_rate=_ratio(fn, fn + tn),
        false_expert_rate=_ratio(fp, tp + fp),
    )
    return {
        "textbook": textbook,
        "paper_convention": paper,
        "counts": {"tp": int(tp), "fp": int(fp), "fn": int(fn), "tn": int(tn)},
    }


def _density_ratio_values(model: Any, states: np.ndarray, batch: int = 65536) -> np.ndarray:
    """F(s) for raw states, in batches, as a 1-D float64 array."""
    out = []
    for i in range(0, states.shape[0], batch):
        f = model.density_ratio(states[i : i + batch])
        if hasattr(f, "detach"):
            f = f.detach().cpu().numpy()
        out.append(np.asarray(f, dtype=np.float64).reshape(-1))
    return np.concatenate(out) if out else np.zeros(0)


def evaluate_density_ratio_classifier(
    model: Any,
    arrays: Any,
    split: Any = None,
    *,
    holdout_fraction: float = 0.2,
    seed: int = 0,
) -> dict[str, Any]:
    """Confusion matrices and indices of "expert when F(s) > 0" on training and held-out data.

    ``model`` has ``density_ratio(states) -> (N,)`` on raw states; ``arrays`` is an
    ``IRLArrays`` (``comfort_irl.data.loader``). ``split`` says which episodes were held out of
    IRL training: a mapping ``{"expert": [episode ids], "baseline": [episode ids]}`` or an
    object with ``holdout_expert_episodes`` / ``holdout_baseline_episodes``. Without it, the
    model's own record is used when it has one (``model.meta["data"]["holdout_episodes"]`` as
    that mapping, or ``["val_expert_groups"]`` and ``["val_baseline_groups"]``: the episodes
    IRL training held out); otherwise a seeded split
    by episode holds out ``holdout_fraction`` of each class's episodes (at least one per class
    when a class has two or more) — then "holdout" is only held out if IRL training used the
    same episodes, which ``split_source`` says. The states s of each transition are classified
    (as in the paper, which classifies states).

    Returns ``{"train": {...}, "holdout": {...}, "all": {...}, "holdout_episodes",
    "split_source"}``, the first three each with ``confusion_matrix`` (list of lists, Table II
    layout), ``indices`` (``classifier_indices``) and ``n``.
    """
    held, source = heldout_episodes(model, arrays, split, holdout_fraction=holdout_fraction, seed=seed)
    result: dict[str, Any] = {
        "holdout_episodes": {k: sorted(int(e) for e in v) for k, v in held.items()},
        "split_source": source,
    }
    f_exp = _density_ratio_values(model, np.asarray(arrays.expert_s))
    f_base = _density_ratio_values(model, np.asarray(arrays.baseline_s))
    ho_exp = np.isin(arrays.expert_episode, list(held["expert"]))
    ho_base = np.isin(arrays.baseline_episode, list(held["baseline"]))
    for name, me, mb in (
        ("train", ~ho_exp, ~ho_base),
        ("holdout", ho_exp, ho_base),
        ("all", np.ones_like(ho_exp), np.ones_like(ho_base)),
    ):
        pred = np.concatenate([f_exp[me] > 0, f_base[mb] > 0])
        true = np.concatenate([np.ones(int(me.sum()), bool), np.zeros(int(mb.sum()), bool)])
        cm = confusion_matrix(pred, true)
        result[name] = {"confusion_matrix": cm.tolist(), "indices": classifier_indices(cm), "n": int(cm.sum())}
    return result


def heldout_episodes(model: Any, arrays: Any, split: Any = None, *, holdout_fraction: float = 0.2,
                     seed: int = 0) -> tuple[dict[str, set[int]], str]:
    """({"expert": ids, "baseline": ids}, where they came from): the episodes held out of IRL
    training, as ``evaluate_density_ratio_classifier`` describes (``split`` given, else the
    model's record, else a seeded split that is not IRL's own). ``arrays`` needs only
    ``expert_episode`` and ``baseline_episode``."""
    source = "given"
    if split is None:
        meta = getattr(model, "meta", None)
        meta = meta if isinstance(meta, dict) else {}
        data = meta.get("training_data") or meta.get("data") or {}
        if isinstance(data.get("holdout_episodes"), dict):
            split = data["holdout_episodes"]
            source = "model.meta (IRL training's held-out episodes)"
        elif "val_expert_groups" in data and "val_baseline_groups" in data:
            split = {"expert": data["val_expert_groups"], "baseline": data["val_baseline_groups"]}
            source = "model.meta (IRL training's held-out episodes)"
        else:
            source = f"seeded episode split (seed {seed}, fraction {holdout_fraction}); not IRL's own"
    return _holdout_episodes(arrays, split, holdout_fraction, seed), source


def _holdout_episodes(arrays: Any, split: Any, fraction: float, seed: int) -> dict[str, set[int]]:
    if split is not None:
        if isinstance(split, dict):
            return {"expert": set(split.get("expert", ())), "baseline": set(split.get("baseline", ()))}
        return {
            "expert": set(getattr(split, "holdout_expert_episodes")),
            "baseline": set(getattr(split, "holdout_baseline_episodes")),
        }
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"holdout_fraction: {fraction} is not in [0, 1)")
    rng = np.random.default_rng(seed)
    held = {}
    for cls, ep in (("expert", arrays.expert_episode), ("baseline", arrays.baseline_episode)):
        ids = np.unique(np.asarray(ep))
        k = int(round(fraction * ids.size))
        if fraction > 0 and ids.size >= 2:
            k = min(max(k, 1), ids.size - 1)
        held[cls] = set(rng.choice(ids, size=k, replace=False).tolist()) if k else set()
    return held
