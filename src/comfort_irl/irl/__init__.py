"""LogReg-IRL (paper §II-B): density-ratio, state-cost and state-value networks, the shaped
reward of eq. 24, and Gymnasium wrappers that train any agent on it.

Typical use::

    from comfort_irl.irl import IRLConfig, train_logreg_irl, RewardModel, ShapedRewardWrapper
    model, history = train_logreg_irl(exp_s, exp_s1, base_s, base_s1, IRLConfig())
    model.save("run/irl/reward_model")
    env = ShapedRewardWrapper(env, RewardModel.load("run/irl/reward_model", expected_obs_dim=31))
"""

from .losses import density_ratio_loss, l2_penalty, shaped_reward, transition_logit, transition_loss
from .networks import density_ratio_net, mlp, state_cost_net, state_value_net
from .plots import plot_loss_curves
from .reward_model import DEFAULT_TERMINAL_PRICING, RewardModel, TerminalPricing
from .trainer import DDPG_DEFAULT_GAMMA, IRLConfig, train_logreg_irl
from .wrappers import ShapedRewardVectorWrapper, ShapedRewardWrapper

__all__ = [
    "mlp",
    "density_ratio_net",
    "state_cost_net",
    "state_value_net",
    "density_ratio_loss",
    "transition_logit",
    "transition_loss",
    "shaped_reward",
    "l2_penalty",
    "IRLConfig",
    "train_logreg_irl",
    "DDPG_DEFAULT_GAMMA",
    "RewardModel",
    "TerminalPricing",
    "DEFAULT_TERMINAL_PRICING",
    "ShapedRewardWrapper",
    "ShapedRewardVectorWrapper",
    "plot_loss_curves",
]
