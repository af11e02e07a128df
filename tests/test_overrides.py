"""Config overrides (``--override path=value``): conversion, nesting, errors, CLI wiring."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

import pytest

from battle.attacks.config import BattleConfig, battle_preset
from battle.cli.attack import AttackArgs, build_config
from battle.cli.compare import CompareArgs, compare
from battle.errors import BattleError
from battle.experiments.methods import learned_config
from battle.utils.checkpoint import config_from_dict
from battle.utils.overrides import apply_overrides, convert, parse_overrides


def test_parse_keeps_order_and_refuses_pairs_without_a_value() -> None:
    assert parse_overrides(" a.b=1  c=x d= ") == [("a.b", "1"), ("c", "x"), ("d", "")]
    with pytest.raises(BattleError, match="path=value"):
        parse_overrides("a.b=1 nothing")


@pytest.mark.parametrize(
    ("text", "tp", "value"),
    [
        ("3e-4", float, 3e-4),
        ("512", int, 512),
        ("no", bool, False),
        ("True", bool, True),
        ("256,256", tuple[int, ...], (256, 256)),
        ("", tuple[int, ...], ()),
        ("-5,2.5", tuple[float, float], (-5.0, 2.5)),
        ("none", float | None, None),
        ("0.5", float | None, 0.5),
        ("l2", Literal["linf", "l2", "l1"], "l2"),
    ],
)
def test_convert_follows_the_declared_type(text: str, tp: object, value: object) -> None:
    assert convert(text, tp) == value


@pytest.mark.parametrize(
    ("text", "tp", "match"),
    [
        ("x", int, "invalid literal"),
        ("maybe", bool, "true or false"),
        ("l3", Literal["l1"], "one of"),
    ],
)
def test_convert_refuses_bad_values(text: str, tp: object, match: str) -> None:
    with pytest.raises(BattleError, match=match):
        convert(text, tp)


def test_nested_fields_are_set_and_the_rest_kept() -> None:
    base = battle_preset("demo")
    config = apply_overrides(
        base, "pebble.sac.actor_lr=3e-4 pebble.sac.hidden=256,256 weighting=false"
    )
    assert config.pebble.sac.actor_lr == 3e-4 and config.pebble.sac.hidden == (256, 256)
    assert config.weighting is False
    assert config.pebble.sac.critic_lr == base.pebble.sac.critic_lr == 1e-3
    assert config.pebble.max_feedback == base.pebble.max_feedback
    assert apply_overrides(base, "") == base
    later = apply_overrides(base, "adversary_lr=1e-2 adversary_lr=1e-4")
    assert later.adversary_lr == 1e-4  # left to right


def test_fields_that_must_agree_may_be_overridden_in_any_order() -> None:
    # rounds larger than the cpu preset's 5000 labels fail the PEBBLE config's validation
    # alone; with a budget to match, in either order, they do not
    for text in (
        "pebble.queries_per_round=8000 pebble.max_feedback=8000",
        "pebble.max_feedback=8000 pebble.queries_per_round=8000",
    ):
        pebble = apply_overrides(battle_preset("cpu"), text).pebble
        assert (pebble.queries_per_round, pebble.max_feedback) == (8000, 8000)
    with pytest.raises(BattleError, match="smaller than one query batch"):
        apply_overrides(battle_preset("cpu"), "pebble.queries_per_round=8000")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("pebble.sac.nope=1", r"pebble\.sac has no field 'nope'.*actor_lr"),
        ("nope=1", "the config has no field 'nope'"),
        ("pebble.sac=1", "nested config; set one of"),
        ("adversary_lr.x=1", "not a config"),
        ("intention=bogus", "one of"),
        ("pebble.max_feedback=-5", "label budget"),  # the config's own validation
    ],
)
def test_bad_overrides_name_the_problem(text: str, match: str) -> None:
    with pytest.raises(BattleError, match=match):
        apply_overrides(battle_preset("tiny"), text)


def test_attack_cli_applies_overrides_after_the_other_options() -> None:
    args = AttackArgs(
        preset="tiny", labels=24, override="pebble.max_feedback=16 pebble.sac.tau=0.01"
    )
    config = build_config(args)
    assert config.pebble.max_feedback == 16 and config.pebble.sac.tau == 0.01


def test_learned_config_applies_the_override_to_every_learned_method() -> None:
    for method in ("battle", "sa-rl", "pa-ad"):
        config = learned_config(method, False, 1, "tiny", override="pebble.sac.tau=0.02")
        assert config.pebble.sac.tau == 0.02 and config.pebble.seed == 1
    with pytest.raises(BattleError, match="not a learned method"):
        learned_config("random", False, 1, "tiny")


def test_compare_refuses_a_bad_override_before_any_run(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    args = CompareArgs(
        methods="random,sa-rl", seeds="1", preset="tiny", out=str(out), override="adversary_lr=1"
    )
    with pytest.raises(BattleError, match="no field 'adversary_lr'"):
        compare(args)
    assert not out.exists()


def test_pbrl_refuses_a_bad_override_before_training(tmp_path: Path) -> None:
    from battle.cli.pbrl import PbrlArgs, pbrl

    out = tmp_path / "pbrl"
    with pytest.raises(BattleError, match="no field 'adversary_lr'"):
        pbrl(PbrlArgs(preset="tiny", out=str(out), override="adversary_lr=1e-3"))
    assert not out.exists()


CPU_RECIPE = (
    "pebble.updates_per_step=3 pebble.segment=50 pebble.feedback_every=2000 "
    "pebble.queries_per_round=200 pebble.sac.critic_layer_norm=true"
)


def test_cpu_preset_is_the_recipe_of_the_committed_faucet_close_runs() -> None:
    # the runs were made with the preset then called ``long``, written out here by hand
    by_hand = AttackArgs(
        preset="demo",
        steps=150_000,
        labels=5000,
        seed=4,
        target_tau=1e-4,
        victim_std=0.1,
        override=CPU_RECIPE,
    )
    assert build_config(AttackArgs(preset="cpu", seed=4)) == build_config(by_hand)
    assert AttackArgs().preset == "cpu"  # battle attack's default
    run = Path(__file__).parents[1] / "benchmarks/battle/lnv-faucet-close-seed4/config.json"
    if run.exists():  # the run folder the preset's last change was chosen on
        committed = config_from_dict(BattleConfig, json.loads(run.read_text()))
        assert build_config(AttackArgs(preset="cpu", seed=4, device="cpu")) == committed
    ln = Path(__file__).parents[1] / "benchmarks/battle/ln-faucet-close-seed1/config.json"
    if ln.exists():  # --victim-std 0 (the paper's exact KL) gives the committed ln-* runs
        before = config_from_dict(BattleConfig, json.loads(ln.read_text()))
        exact = AttackArgs(preset="cpu", seed=1, device="cpu", victim_std=0.0)
        assert build_config(exact) == before


def test_cpu_preset_drops_the_averaged_target_where_no_intention_is_learned() -> None:
    assert battle_preset("cpu").target_tau == 1e-4
    assert build_config(AttackArgs(preset="cpu", intention="none")).target_tau == 0.0
    asked = build_config(AttackArgs(preset="cpu", target_tau=1e-3))
    assert asked.target_tau == 1e-3
    assert build_config(AttackArgs(preset="demo", intention="expert")).target_tau == 0.0


@pytest.mark.parametrize(
    ("preset", "base"), [("cpu", "tiny"), ("tiny", "paper"), ("demo", "demo"), ("paper", "cpu")]
)
def test_config_overrides_rebuild_a_config_from_another_preset(preset: str, base: str) -> None:
    from battle.utils.overrides import config_overrides, format_overrides

    config = battle_preset(preset, intention="expert", loss_dims=(0, 1))
    overrides = config_overrides(config, battle_preset(base))
    assert "intention" in overrides and overrides["loss_dims"] == [0, 1]
    text = format_overrides(overrides)
    assert apply_overrides(battle_preset(base), text) == config
    assert config_overrides(config, config) == {} and format_overrides({}) == ""
