"""battle: behaviour-oriented adversarial attacks on deep-RL agents (BATTLE / RAT)."""

from battle.errors import BattleError

__version__ = "0.1.0"

__all__ = ["BattleError", "__version__"]
