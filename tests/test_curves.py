"""TensorBoard curves: what CurveWriter writes reads back; without tensorboard it writes nothing;
the DDPG trainer's evaluation losses are the TD and actor losses of the newest replay rows."""

import numpy as np
import pytest
import torch

from comfort_irl.agents.events import TrainingEvent
from comfort_irl.io import CurveWriter, tensorboard_available


def _scalars(folder):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_ddpg_events_read_back(tmp_path):
    assert tensorboard_available()  # the [test] extra installs it
    tb = CurveWriter(tmp_path / "tb")
    tb.ddpg_event(TrainingEvent("episode", 64, {"episode_return": -1.5, "length": 40, "success": True,
                                                "max_abs_lat_acc_g": float("nan")}))
    tb.ddpg_event(TrainingEvent("eval", 4000, {"max_abs_lat_acc_g": 0.25, "critic_loss": 0.125, "passed": False}))
    tb.ddpg_event(TrainingEvent("checkpoint", 4000, {}))  # not a curve
    tb.scalar("density_ratio/val_loss", 0.5, 3)
    tb.scalar("note", "text", 1)  # not a number: left out
    tb.close()
    got = _scalars(tmp_path / "tb")
    assert got == {"episode/episode_return": [(64, -1.5)], "episode/length": [(64, 40.0)], "episode/success": [(64, 1.0)],
                   "eval/max_abs_lat_acc_g": [(4000, 0.25)], "eval/critic_loss": [(4000, 0.125)],
                   "eval/passed": [(4000, 0.0)], "density_ratio/val_loss": [(3, 0.5)]}


def test_disabled_writer_writes_nothing(tmp_path):
    tb = CurveWriter(tmp_path / "tb", enabled=False)
    tb.scalar("x", 1.0, 1)
    tb.ddpg_event(TrainingEvent("eval", 1, {"critic_loss": 1.0}))
    tb.close()
    assert not tb.enabled and not (tmp_path / "tb").exists()


def test_learner_losses_are_the_td_and_actor_losses():
    from comfort_irl.agents.ddpg import DDPGConfig
    from comfort_irl.agents.learner import Learner

    torch.manual_seed(0)
    cfg = DDPGConfig(hidden_sizes=(8, 8))
    lr = Learner(cfg, 3, 1)
    g = torch.Generator().manual_seed(1)
    s, s2 = torch.randn(5, 3, generator=g), torch.randn(5, 3, generator=g)
    a, r = torch.rand(5, 1, generator=g) * 2 - 1, torch.randn(5, 1, generator=g)
    d = torch.tensor([[0.0], [1.0], [0.0], [0.0], [1.0]])
    before = lr.flat.clone()
    got = lr.losses((s, a, r, s2, d))
    with torch.no_grad():
        y = r + cfg.gamma * (1 - d) * lr.critic_target(s2, lr.actor_target.unit(s2))
        critic = float(((lr.critic(s, a) - y) ** 2).mean())
        actor = float(-lr.critic(s, lr.actor.unit(s)).mean())
    # the same modules on the same tensors, and mse_loss is (x - y)·(x - y) then mean as here: the same bits
    assert got == {"critic_loss": critic, "actor_loss": actor}
    assert torch.equal(lr.flat, before)  # nothing learned


def test_latest_rows_are_the_newest_transitions():
    from comfort_irl.agents.replay import ReplayBuffer

    buf = ReplayBuffer(4, 1, 1)
    for k in range(6):  # wraps around: holds 2, 3, 4, 5
        buf.add(np.array([[k]], np.float32), np.zeros((1, 1)), np.array([float(k)]), np.zeros((1, 1), np.float32), np.zeros(1))
    s, _, r, _, _ = buf.split(buf.latest_rows(3))
    assert s[:, 0].tolist() == [5.0, 4.0, 3.0] and r[:, 0].tolist() == [5.0, 4.0, 3.0]
    assert len(buf.latest_rows(10)) == 4
