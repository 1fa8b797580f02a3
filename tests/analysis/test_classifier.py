"""Confusion matrix and Table III indices: the paper's own numbers as the known answer."""

from __future__ import annotations

import types

import numpy as np
import pytest

from comfort_irl.analysis.classifier import (
    PAPER_TABLE_II,
    PAPER_TABLE_III_PERCENT,
    classifier_indices,
    confusion_matrix,
    evaluate_density_ratio_classifier,
)


def test_table_ii_to_table_iii_paper_convention():
    ind = classifier_indices(PAPER_TABLE_II)["paper_convention"]
    for name, pct in PAPER_TABLE_III_PERCENT.items():
        if name == "false_baseline_rate":
            continue
        assert round(100 * ind[name], 2) == pct, name  # both the float nearest to one 2-decimal number
    # 52474/194437 = 26.988 %: rounds to 26.99, the paper prints 27.00 (its rounding, 0.01 pp).
    assert 100 * ind["false_baseline_rate"] == pytest.approx(26.9877, abs=5e-5)  # tol: 4 decimals: half a unit
    assert abs(100 * ind["false_baseline_rate"] - PAPER_TABLE_III_PERCENT["false_baseline_rate"]) < 0.015


def test_table_ii_textbook_indices():
    ind = classifier_indices(PAPER_TABLE_II)
    tb = ind["textbook"]
    assert round(100 * tb["specificity"], 2) == 99.69
    assert round(100 * tb["false_baseline_rate"], 2) == 39.57
    assert round(100 * tb["false_expert_rate"], 2) == 0.31
    # The four shared indices agree between the conventions.
    for k in ("accuracy", "recall", "precision", "f_score"):
        assert tb[k] == ind["paper_convention"][k]
    assert ind["counts"] == {"tp": 80131, "fp": 444, "fn": 52474, "tn": 141963}


def test_confusion_matrix_layout():
    pred = [True, True, False, False, False, True]
    true = [True, False, True, False, False, True]
    cm = confusion_matrix(pred, true)
    # rows predicted (expert, baseline), columns true (expert, baseline)
    assert cm.tolist() == [[2, 1], [1, 2]]
    assert confusion_matrix([], []).tolist() == [[0, 0], [0, 0]]


def test_confusion_matrix_bad_input():
    with pytest.raises(ValueError, match="must match"):
        confusion_matrix([True], [True, False])
    with pytest.raises(ValueError, match="booleans"):
        confusion_matrix([0, 2], [1, 0])
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        classifier_indices(np.zeros((3, 2)))


def test_zero_denominator_is_nan():
    ind = classifier_indices([[0, 0], [0, 5]])["textbook"]
    assert np.isnan(ind["precision"]) and np.isnan(ind["recall"]) and ind["specificity"] == 1.0


class _LinearF:
    """F(s) = s[:, 0]: expert states have feature 0 > 0."""

    def density_ratio(self, s):
        return np.asarray(s)[:, 0]


def _arrays():
    # expert: 3 episodes × 4 states; baseline: 2 episodes × 5 states; one miss in each class.
    es = np.ones((12, 31)); es[0, 0] = -1.0  # one expert state predicted baseline (episode 0)
    bs = -np.ones((10, 31)); bs[9, 0] = 2.0  # one baseline state predicted expert (episode 1)
    return types.SimpleNamespace(
        expert_s=es, baseline_s=bs,
        expert_episode=np.repeat([0, 1, 2], 4), baseline_episode=np.repeat([0, 1], 5),
    )


def test_evaluate_with_given_split():
    res = evaluate_density_ratio_classifier(_LinearF(), _arrays(), split={"expert": [0], "baseline": [1]})
    assert res["holdout"]["confusion_matrix"] == [[3, 1], [1, 4]]
    assert res["train"]["confusion_matrix"] == [[8, 0], [0, 5]]
    assert res["all"]["confusion_matrix"] == [[11, 1], [1, 9]]
    assert res["all"]["n"] == 22


def test_evaluate_default_split_is_seeded_and_disjoint():
    a = evaluate_density_ratio_classifier(_LinearF(), _arrays(), seed=3)
    b = evaluate_density_ratio_classifier(_LinearF(), _arrays(), seed=3)
    assert a["holdout_episodes"] == b["holdout_episodes"]
    assert len(a["holdout_episodes"]["expert"]) == 1 and len(a["holdout_episodes"]["baseline"]) == 1
    assert a["train"]["n"] + a["holdout"]["n"] == 22


def test_split_from_model_meta():
    m = _LinearF()
    m.meta = {"data": {"val_expert_groups": [2], "val_baseline_groups": [0]}}
    res = evaluate_density_ratio_classifier(m, _arrays())
    assert res["holdout_episodes"] == {"expert": [2], "baseline": [0]}
    assert res["holdout"]["confusion_matrix"] == [[4, 0], [0, 5]]
    assert res["split_source"].startswith("model.meta")


def test_split_from_model_meta_holdout_mapping():
    m = _LinearF()
    m.meta = {"data": {"holdout_episodes": {"expert": [0, 1], "baseline": [1]}}}
    res = evaluate_density_ratio_classifier(m, _arrays())
    assert res["holdout"]["confusion_matrix"] == [[7, 1], [1, 4]]
