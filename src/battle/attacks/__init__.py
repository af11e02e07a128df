"""Attacks: the shared threat model, the BATTLE attack and the baselines."""

from battle.attacks.threat import ThreatModel, check_budget, project

__all__ = ["ThreatModel", "check_budget", "project"]
