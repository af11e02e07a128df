"""Robust training and its evaluation (the paper's Table 1): ATLA-style alternation of a SAC
agent and an attacker (BATTLE, SA-RL or PA-AD), then every agent against every attack.

``battle robust train`` runs :func:`battle.robust.atla.train_robust`; ``battle robust eval``
runs :func:`battle.robust.evaluate.evaluate_robust`. Settings and presets:
:mod:`battle.robust.config`. See docs/robust.md.
"""
