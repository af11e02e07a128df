"""Evaluation: success rates (at any step and at the last step) of policies in scenarios."""

from battle.evaluation.evaluate import EvalResult, evaluate_policy, run_episodes

__all__ = ["EvalResult", "evaluate_policy", "run_episodes"]
