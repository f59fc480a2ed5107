"""Legibility evaluation and the user-study toolkit (issue 4).

* Simulated observer: :func:`goal_posterior` (Bayesian goal inference, FOV-gated by O*).
* Scores: :func:`legibility_score` (the paper's Eq. 11, hard and soft), :func:`dragan_legibility`.
* Metrics: :func:`navigation_metrics`; everything at once: :func:`evaluate_run`.
* Ceilings: :func:`belief_ceiling` (exact), :func:`legibility_ceiling` (search within a path budget).
* Study: :func:`analyze_responses`, :func:`power_wmw`; stimuli: :func:`render_observer_view`,
  :func:`render_study_stimuli`, :func:`project_point`.
* CLI: :mod:`legibot_jax.evaluation.commands` (``evaluate``, ``compare``, ``study``), which imports this
  package and is never imported by it.

All functions take a :class:`~legibot_jax.scenario.Scenario` and a trajectory ``(T, 4)`` with rows
``[t s, x m, y m, yaw rad]`` (a run dict or a ``RunResult`` works too).
"""

from legibot_jax.evaluation.ceiling import belief_ceiling, legibility_ceiling
from legibot_jax.evaluation.evaluate import compare_planners, evaluate_run, load_run
from legibot_jax.evaluation.legibility import (correctness, dragan_legibility, eq11_score, legibility_score,
                                               partial_beliefs, partial_end_indices)
from legibot_jax.evaluation.metrics import heading_reversals, navigation_metrics, obstacle_clearance, people_gaps
from legibot_jax.evaluation.observer import goal_posterior, in_field_of_view
from legibot_jax.evaluation.render import (Camera, observer_camera, project_point, render_observer_view,
                                           render_study_stimuli)
from legibot_jax.evaluation.study import (analyze_responses, benjamini_hochberg, bootstrap_ci, mann_whitney,
                                          power_wmw, power_wmw_details, read_responses)
from legibot_jax.tables import format_table

__all__ = [
    "Camera", "analyze_responses", "belief_ceiling", "benjamini_hochberg", "bootstrap_ci", "compare_planners", "correctness",
    "dragan_legibility", "eq11_score", "evaluate_run", "format_table", "goal_posterior", "heading_reversals",
    "in_field_of_view", "legibility_ceiling", "legibility_score", "load_run", "mann_whitney", "navigation_metrics", "observer_camera",
    "obstacle_clearance", "partial_beliefs", "partial_end_indices", "people_gaps", "power_wmw", "power_wmw_details",
    "project_point", "read_responses", "render_observer_view", "render_study_stimuli",
]
