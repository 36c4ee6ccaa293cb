"""Running policies: the paper's metrics (:mod:`~highway_crosswalk.evaluation.evaluator`),
offscreen videos (:mod:`~highway_crosswalk.evaluation.video`), behaviour analyses
(:mod:`~highway_crosswalk.evaluation.analysis`) and a person playing one agent
(:mod:`~highway_crosswalk.evaluation.play`)."""

from __future__ import annotations

from highway_crosswalk.evaluation.evaluator import EvaluationResult, episode_seed, evaluate

__all__ = ["EvaluationResult", "episode_seed", "evaluate"]
