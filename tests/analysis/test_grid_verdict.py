"""The 2 x 2 grid's verdict (analysis.sections.grid_verdict) and the controls' verdict with the
oracle as an upper bound, on hand-built rows with known counts."""

from comfort_irl.analysis.sections import grid_verdict
from comfort_irl.pipeline.controls import verdict


def _row(bound, stop, reward, comfortable, ay, p=None, n=10):
    r = {"bound": bound, "stop": stop, "reward": reward, "n": n, "comfortable": comfortable, "finished": n,
         "summary": {"max_lat_acc_g": {"median": ay}}}
    if reward != "learned":
        r["comfort_p_learned_better"] = p
    return r


def test_grid_verdict_counts_the_cells_that_meet_each_part_of_the_goal():
    rows = []
    for bound, stop, learned in ((0.1, "first finish", 10), (0.1, "whole budget", 3)):
        rows += [_row(bound, stop, "learned", learned, 0.2 if learned == 10 else 0.45),
                 _row(bound, stop, "kai", 4, 0.4, 0.01), _row(bound, stop, "tutorial", 5, 0.4, 0.02),
                 _row(bound, stop, "survival", 1, 0.6, 0.0001 if learned == 10 else 0.3),
                 _row(bound, stop, "permuted", 0, 0.7, 0.00001 if learned == 10 else 0.1),
                 _row(bound, stop, "oracle", 10, 0.1, 1.0)]
    text = grid_verdict({"rows": rows})
    assert len(text) == 3
    assert text[0].startswith("**±0.1, first finish**: learned 10/10 comfortable (0.200 g); kai 4/10 (0.400 g, p = 0.01)")
    assert "oracle 10/10 (0.100 g, p = 1)" in text[0]
    assert "closes 80% of the survival-to-oracle gap in median max |a_y| (2× the oracle's)" in text[0]  # (0.6 - 0.2) / (0.6 - 0.1)
    assert "closes 30% of" in text[1]  # (0.6 - 0.45) / (0.6 - 0.1)
    assert text[2] == ("Of the 2 cells, the learned reward is comfortable in ≥ 9 of 10 seeds in 1; the rewards without "
                       "comfort information (survival, permuted) stay at ≤ 3 of 10 with p < 0.01 in 1; the learned reward "
                       "is comfortable at least as often as kai and tutorial in 1.")


def _ctl(reward, comfortable, ay, p=None):
    row = {"trainer": "plain", "reward": reward, "n": 10,
           "summary": {"comfort_rate": comfortable / 10, "success_rate": 1.0,
                       "max_lat_acc_g": {"median": ay}, "max_lat_acc_proxy_g": {"median": ay}}}
    if reward != "learned":
        row["comfort_p_learned_better"] = p
    return row


def test_the_oracle_is_an_upper_bound_not_a_control_the_learned_reward_must_beat():
    rows = [_ctl("learned", 10, 0.2), _ctl("survival", 0, 0.6, 0.00001), _ctl("oracle", 10, 0.12, 1.0)]
    text = verdict(rows, 0.3)[0]
    assert "Upper bound, a reward that reads the physical a_y: oracle (10/10 comfortable" in text
    assert "Every control is clearly worse" in text  # the oracle, not clearly worse, does not count against it


def test_the_reports_first_screen_gives_every_cell_of_the_grid():
    from comfort_irl.analysis.report import first_screen

    rows = [_row(0.1, "first finish", "learned", 10, 0.2), _row(0.1, "first finish", "survival", 1, 0.6, 0.0001),
            _row(0.25, "whole budget", "learned", 0, 0.8), _row(0.25, "whole budget", "survival", 0, 1.2, 1.0)]
    results = {"profile": "history", "controls": {"verdict": ["**discriminating trainer**: the learned reward gave 10/10"]},
               "robustness": {"rows": rows, "seeds": list(range(100, 110)), "trainer": "discriminating"}}
    texts = [b[1] for b in first_screen(results, {}) if b[0] == "p"]
    assert texts[0].startswith("**discriminating trainer**")
    assert texts[1].startswith("**Every cell of the 2 × 2 grid** (discriminating trainer")
    assert texts[2].startswith("**±0.1, first finish**: learned 10/10") and texts[3].startswith("**±0.25, whole budget**: learned 0/10")
    assert texts[4].startswith("Of the 2 cells, the learned reward is comfortable in ≥ 9 of 10 seeds in 1;")
