"""Course rollouts and what every stage measures on them: the layer between the simulator and
the learners (agents, data, irl), below the analyses and the pipeline.

- ``course.rollout_course``: N cars down the course in one vector env, one ``Trajectory`` each
  (``evaluate_policy``).
- ``noise``: the steering noise added to the policy's steering: ``steering_noise`` (one draw of
  the law), ``SteeringNoise`` (a white, held or Ornstein–Uhlenbeck process, step by step).
- ``comfort.comfort_test`` / ``max_abs_after``: the paper's acceptance rule and max |a_y|;
  ``comfort.ComfortConfig``: the criterion itself (``[comfort]``), handed to every stage.
- ``measures.comfort_measures``: RMS a_y, lateral jerk, ISO 2631-1 W_d RMS and comfort band, time
  above 0.1 g and the threshold, steering rate (``ComfortResult.measures``).
- ``judge.judge_policy``: comfort judged for any policy (a saved one, a callable, an SB3 model).
- ``schema.Trajectory``: one episode of one car, as every stage sees it.
- ``normalization.ObsNormalizer``: the observation normaliser the policies and reward models share.
- ``envs.make_env`` / ``make_vector_env``: built-in simulator or SCR clients, by ``EnvConfig.simulator``.
"""

from .comfort import START_TRANSIENT_S, ComfortConfig, ComfortResult, comfort_test, max_abs_after
from .course import evaluate_policy, rollout_course
from .envs import make_env, make_vector_env
from .judge import as_policy, course_metrics, judge_policy
from .measures import MEASURE_KEYS, NUMERIC_MEASURE_KEYS, comfort_measures, measures_from_arrays
from .noise import NOISE_PROCESSES, SteeringNoise, steering_noise
from .normalization import ObsNormalizer
from .schema import SchemaError, Trajectory

__all__ = [
    "rollout_course", "steering_noise", "evaluate_policy", "comfort_test", "ComfortConfig", "ComfortResult", "max_abs_after",
    "START_TRANSIENT_S", "Trajectory", "SchemaError", "ObsNormalizer", "make_env", "make_vector_env",
    "comfort_measures", "measures_from_arrays", "MEASURE_KEYS", "NUMERIC_MEASURE_KEYS",
    "SteeringNoise", "NOISE_PROCESSES", "judge_policy", "course_metrics", "as_policy",
]
