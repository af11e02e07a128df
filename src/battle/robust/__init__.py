"""Robust training and its evaluation (the paper's Table 1): ATLA-style alternation of a SAC
agent and an attacker (BATTLE, SA-RL or PA-AD), then every agent against every attack.

``battle robust train`` runs :func:`battle.robust.atla.train_robust`; ``battle robust eval``
runs :func:`battle.robust.evaluate.evaluate_robust`; ``battle robust median`` takes the
median agent over seeds (:func:`battle.robust.median.median_table`). Settings and presets:
:mod:`battle.robust.config`. See docs/robust.md.
"""
