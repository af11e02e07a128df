"""Preference-based reward learning (PEBBLE / B-Pref) as composable parts.

* :mod:`~battle.preferences.segments`: recent episodes and the segments cut from them;
* :mod:`~battle.preferences.selection`: which pairs to query (uniform, disagreement, entropy);
* :mod:`~battle.preferences.teachers`: the scripted teacher (B-Pref variants), labels from a file;
* :mod:`~battle.preferences.labels`: the durable label store (SQLite) and the budget;
* :mod:`~battle.preferences.losses`: Bradley-Terry maths as pure functions;
* :mod:`~battle.preferences.reward_model`: the reward ensemble;
* :mod:`~battle.preferences.entropy`: the k-NN state-entropy reward of pre-training;
* :mod:`~battle.preferences.pebble_config`: its configuration and the named presets;
* :mod:`~battle.preferences.pebble`: the schedule that ties them together, driven per step;
* :mod:`~battle.preferences.learner`: SAC + PEBBLE advanced one env step at a time;
* :mod:`~battle.preferences.intention`: SAC + PEBBLE, the intention policy's trainer.
"""

from battle.preferences.entropy import RunningMeanStd, knn_distance, state_entropy_reward
from battle.preferences.intention import evaluate_intention, load_intention, train_intention
from battle.preferences.labels import LabelledPairs, LabelStore
from battle.preferences.learner import IntentionLearner
from battle.preferences.losses import (
    bradley_terry_loss,
    preference_accuracy,
    preference_probability,
)
from battle.preferences.pebble import Pebble
from battle.preferences.pebble_config import PEBBLE_PRESETS, PebbleConfig, pebble_preset, with_steps
from battle.preferences.reward_model import EnsembleMLP, RewardEnsemble, RewardModelConfig
from battle.preferences.segments import EpisodeStore, SegmentPairs, Segments
from battle.preferences.selection import select_pairs
from battle.preferences.teachers import (
    TEACHER_PRESETS,
    FileTeacher,
    ScriptedTeacher,
    Teacher,
    TeacherConfig,
)

__all__ = [
    "PEBBLE_PRESETS",
    "TEACHER_PRESETS",
    "EnsembleMLP",
    "EpisodeStore",
    "FileTeacher",
    "IntentionLearner",
    "LabelStore",
    "LabelledPairs",
    "Pebble",
    "PebbleConfig",
    "RewardEnsemble",
    "RewardModelConfig",
    "RunningMeanStd",
    "ScriptedTeacher",
    "SegmentPairs",
    "Segments",
    "Teacher",
    "TeacherConfig",
    "bradley_terry_loss",
    "evaluate_intention",
    "knn_distance",
    "load_intention",
    "pebble_preset",
    "preference_accuracy",
    "preference_probability",
    "select_pairs",
    "state_entropy_reward",
    "train_intention",
    "with_steps",
]
