"""PEBBLE machinery: BT maths, teachers, label store, reward model, selection, entropy, runs."""

import json
import math
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file as load_numpy

from battle.agents import ReplayBuffer
from battle.envs import make_scenario
from battle.errors import BattleError
from battle.preferences import (
    PEBBLE_PRESETS,
    EpisodeStore,
    FileTeacher,
    LabelStore,
    Pebble,
    RewardEnsemble,
    RewardModelConfig,
    RunningMeanStd,
    ScriptedTeacher,
    SegmentPairs,
    Segments,
    TeacherConfig,
    bradley_terry_loss,
    knn_distance,
    load_intention,
    pebble_preset,
    preference_accuracy,
    preference_probability,
    select_pairs,
    train_intention,
    with_steps,
)
from battle.preferences.intention import KEPT_FILES, KEPT_INTENTION, pearson
from battle.preferences.labels import LabelledPairs
from battle.preferences.selection import disagreement_scores, entropy_scores
from battle.preferences.teachers import myopic_returns, scripted_labels, segment_margin
from battle.utils.logging import read_metrics

T = torch.tensor


def make_pairs(
    rew0: np.ndarray, rew1: np.ndarray, obs_dim: int = 2, act_dim: int = 1
) -> SegmentPairs:
    """Pairs with given per-step teacher rewards, zero states, ids (i, 0) and (i, 1)."""
    rew0, rew1 = np.asarray(rew0, float), np.asarray(rew1, float)
    n, k = rew0.shape

    def seg(rew: np.ndarray, start: int) -> Segments:
        ids = np.stack([np.arange(n), np.full(n, start)], axis=1)
        return Segments(
            np.zeros((n, k, obs_dim), np.float32), np.zeros((n, k, act_dim), np.float32), rew, ids
        )

    return SegmentPairs(seg(rew0, 0), seg(rew1, 1))


def filled_store(rng: np.random.Generator, episodes: int = 6, length: int = 40, obs_dim: int = 3):
    store = EpisodeStore(obs_dim, 2, max_episodes=100)
    for _ in range(episodes):
        for t in range(length):
            obs = rng.normal(size=obs_dim)
            store.add(obs, rng.normal(size=2), float(obs[0]), done=t == length - 1)
    return store


# --- Bradley-Terry maths ------------------------------------------------------------------


def test_bradley_terry_golden_numbers() -> None:
    ret0 = T([0.0, 2.0, 2.0, 0.0], dtype=torch.float64)
    ret1 = T([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    label = T([1.0, 1.0, 0.0, 0.5], dtype=torch.float64)
    # by hand: ln 2; softplus(2) = ln(1 + e^2); softplus(-2) = ln(1 + e^-2);
    # 0.5 ln(1 + e^-1) + 0.5 ln(1 + e)
    expected = [0.6931471806, 2.1269280110, 0.1269280110, 0.8132616875]
    per_pair = bradley_terry_loss(ret0, ret1, label, reduction="none")
    torch.testing.assert_close(per_pair, T(expected, dtype=torch.float64))
    assert bradley_terry_loss(ret0, ret1, label).item() == pytest.approx(0.9400662225)
    assert preference_probability(T([0.0]), T([1.0])).item() == pytest.approx(0.7310585786)
    with pytest.raises(ValueError):
        bradley_terry_loss(ret0, ret1[:2], label)


def test_soft_labels_pull_returns_together() -> None:
    ret0 = T([0.3], requires_grad=True)
    ret1 = T([0.3], requires_grad=True)
    bradley_terry_loss(ret0, ret1, T([0.5])).backward()
    assert ret1.grad is not None and abs(ret1.grad.item()) < 1e-7  # tie at equal returns: optimum
    ret1 = T([1.3], requires_grad=True)
    bradley_terry_loss(ret0.detach(), ret1, T([0.5])).backward()
    assert ret1.grad.item() == pytest.approx(1 / (1 + math.exp(-1.0)) - 0.5)  # sigmoid(d) - y
    # accuracy counts hard labels only
    acc = preference_accuracy(T([0.0, 1.0, 0.0]), T([1.0, 0.0, 5.0]), T([1.0, 1.0, 0.5]))
    assert acc == 0.5
    assert math.isnan(preference_accuracy(T([0.0]), T([1.0]), T([0.5])))


# --- teachers -----------------------------------------------------------------------------


def test_rational_teacher_and_myopia(rng: np.random.Generator) -> None:
    rew0 = np.array([[1.0, 0.0], [2.0, 1.0], [1.0, 1.0]])
    rew1 = np.array([[1.0, 1.0], [0.5, 0.5], [0.0, 2.0]])
    labels = scripted_labels(rew0, rew1, TeacherConfig(), rng)
    np.testing.assert_array_equal(labels, [1.0, 0.0, 0.5])  # exact tie -> 0.5
    assert myopic_returns(np.array([[1.0, 2.0, 3.0]]), 0.5)[0] == pytest.approx(4.25)
    # 1 + 0 vs 0 + 0.9: rational prefers σ⁰; gamma 0.5 weighs the last step more -> σ¹
    early, late = np.array([[1.0, 0.0]]), np.array([[0.0, 0.9]])
    assert scripted_labels(early, late, TeacherConfig(), rng)[0] == 0.0
    assert scripted_labels(early, late, TeacherConfig(gamma=0.5), rng)[0] == 1.0


def test_stochastic_and_mistake_teachers(rng: np.random.Generator) -> None:
    n = 20000
    rew0, rew1 = np.zeros((n, 1)), np.ones((n, 1))
    noisy = scripted_labels(rew0, rew1, TeacherConfig(beta=1.0), rng)
    assert noisy.mean() == pytest.approx(1 / (1 + math.exp(-1.0)), abs=0.015)
    sharp = scripted_labels(rew0, rew1, TeacherConfig(beta=50.0), rng)
    assert sharp.mean() == 1.0
    mistaken = scripted_labels(rew0, rew1, TeacherConfig(eps_mistake=0.2), rng)
    assert set(np.unique(mistaken)) == {0.0, 1.0}
    assert (1 - mistaken.mean()) == pytest.approx(0.2, abs=0.015)
    assert scripted_labels(rew0, rew1, TeacherConfig(eps_mistake=1.0), rng).max() == 0.0


def test_skip_and_equal_use_eps_once(rng: np.random.Generator) -> None:
    # margin 10, eps 0.5 -> threshold 5 (B-Pref's eps^2 bug would give 2.5)
    rew0 = np.array([[1.0, 1.0], [3.0, 0.0], [2.0, 4.0]])
    rew1 = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 3.5]])
    teacher = ScriptedTeacher(TeacherConfig(eps_skip=0.5), rng)
    for _ in range(3):  # refreshing the margin never compounds eps
        teacher.margin = 10.0
        labels = teacher.label(make_pairs(rew0, rew1))
        assert np.isnan(labels[:2]).all() and labels[2] == 1.0
    # equal: |R⁰ - R¹| < 0.1 * 10 = 1 -> 0.5
    equal = scripted_labels(rew0, rew1, TeacherConfig(eps_equal=0.1), rng, margin=10.0)
    np.testing.assert_array_equal(equal, [0.0, 0.0, 0.5])
    assert segment_margin(np.array([10.0, 20.0]), np.array([10, 20]), segment=5) == 5.0
    with pytest.raises(BattleError):
        TeacherConfig(beta=0.0)


def test_file_teacher_reads_labels_and_names_bad_lines(tmp_path: Path) -> None:
    pairs = make_pairs(np.zeros((3, 2)), np.zeros((3, 2)))  # ids "i:0" vs "i:1"
    path = tmp_path / "labels.jsonl"
    path.write_text(
        '{"query": 7, "seg0": "0:0", "seg1": "0:1", "label": 1}\n\n'
        '{"seg0": "1:1", "seg1": "1:0", "label": 0}\n'  # swapped order -> 1 - y
        '{"seg0": "9:9", "seg1": "8:8", "label": 0.5}\n'  # a query not asked yet: waits
    )
    teacher = FileTeacher(path, missing="skip")
    np.testing.assert_array_equal(teacher.label(pairs)[:2], [1.0, 1.0])
    assert np.isnan(teacher.label(pairs)[2])  # no line: no answer
    with pytest.raises(BattleError, match=r"no label for the query 2:0 vs 2:1 \(pair 3 of 3"):
        FileTeacher(path).label(pairs)  # missing="error", the default
    bad = {
        '{"seg0": "0:0", "seg1": "0:1", "label": 0.7}': "label must be",
        "[1, 2, 3]": "expected an object",
        '{"seg0": "0:0", "label": 1}': "missing fields",
        '{"seg0": "0:0", "seg1": "0:1", "label": 1, "who": "me"}': "unknown fields",
        '{"seg0": "0:0", "seg1": "0:1", "label": [1]}': "label must be",
        '{"seg0": "0:0", "seg1": "0:1", "label": NaN}': "label must be",
        '{"seg0": "0:0", "seg1": "0:1", "label": 1, "digest": "xyz"}': "digest must be",
        '{"seg0": "0:0", "seg1": "0:1", "label": 1, "query": "7"}': "query must be",
        '{"seg0": "zero", "seg1": "0:1", "label": 1}': "episode:start",
        "{not json": "not JSON",
    }
    for line, message in bad.items():
        path.write_text('{"seg0": "0:0", "seg1": "0:1", "label": 1}\n' + line + "\n")
        with pytest.raises(BattleError, match=f"line 2: .*{message}"):
            teacher.label(pairs)
        with pytest.raises(BattleError, match=f"line 2: .*{message}"):
            FileTeacher(path)  # checked when made, before a run writes anything


def test_file_teacher_matches_a_digest_only_to_the_same_content(tmp_path: Path) -> None:
    from battle.preferences.labels import float32_bytes, pair_digest

    pairs = make_pairs(np.zeros((2, 3)), np.zeros((2, 3)))
    pairs.first.obs[1] += 1.0  # pair 1 differs from pair 0 in its states
    digest = pair_digest(*(float32_bytes(x[0]) for x in (*pairs.first[:2], *pairs.second[:2])))
    path = tmp_path / "labels.jsonl"
    lines = [
        {"query": 1, "seg0": "0:0", "seg1": "0:1", "label": 0, "digest": digest},
        {"query": 2, "seg0": "1:0", "seg1": "1:1", "label": None, "digest": digest},  # skipped
    ]
    path.write_text("".join(json.dumps(line) + "\n" for line in lines))
    out = FileTeacher(path, missing="skip").label(pairs)
    assert out[0] == 0.0 and np.isnan(out[1])  # line 2's digest is not pair 1's content
    with pytest.raises(BattleError, match="its line 2 \\(query 2\\) names these segments, but"):
        FileTeacher(path).label(pairs)
    swapped = SegmentPairs(pairs.second, pairs.first).take(np.arange(1))
    assert FileTeacher(path).label(swapped)[0] == 1.0  # same content, swapped: 1 - y


# --- label store --------------------------------------------------------------------------


def test_label_store_is_durable_and_counts_exactly(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    store = filled_store(rng)
    pairs = store.cut_pairs(4, 10, rng)
    labels = LabelStore(tmp_path, 3, 2, segment=10, budget=10, batch_size=4)
    labels.append(pairs, np.array([1.0, 0.0, np.nan, 0.5]), step=100)
    labels.append(pairs, np.array([0.0, 0.0, 1.0, 1.0]), step=200)
    assert len(labels) == 8 and labels.remaining == 2 and labels.num_labelled == 7
    with pytest.raises(BattleError, match="exceed the label budget"):
        labels.append(pairs, np.ones(4), step=300)
    before = labels.labelled()
    labels.close()  # a new process opens the same folder
    again = LabelStore(tmp_path, 3, 2, segment=10, budget=10, batch_size=4)
    assert len(again) == 8 and again.num_labelled == 7 and again.rounds == 2
    after = again.labelled()
    for x, y in zip(before, after, strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(after.obs0[0], pairs.first.obs[0])
    np.testing.assert_array_equal(after.label, [1.0, 0.0, 0.5, 0.0, 0.0, 1.0, 1.0])
    again.append(pairs.take(np.arange(2)), np.array([1.0, 1.0]), step=300)
    assert again.remaining == 0 and len(again) == 10
    # the store's lines are FileTeacher lines
    counts = again.export_jsonl(tmp_path / "export.jsonl")
    assert counts == {"queries": 10, "labelled": 9, "skipped": 1}
    teacher = FileTeacher(tmp_path / "export.jsonl")
    np.testing.assert_array_equal(teacher.label(pairs), [1.0, 1.0, 1.0, 1.0])  # last line wins
    again.close()
    with pytest.raises(BattleError, match="smaller than one query batch"):
        LabelStore(tmp_path / "b", 3, 2, segment=10, budget=100, batch_size=128)
    with pytest.raises(BattleError, match="shape"):
        LabelStore(tmp_path, 3, 2, segment=20, budget=10, batch_size=4)
    with pytest.raises(BattleError, match="smaller than one query batch"):
        pebble_preset("paper", max_feedback=100)


# --- segments and selection ---------------------------------------------------------------


def test_segments_are_cut_from_episodes(rng: np.random.Generator) -> None:
    store = filled_store(rng, episodes=3, length=20)
    seg = store.cut(50, 5, rng)
    assert seg.obs.shape == (50, 5, 3) and seg.act.shape == (50, 5, 2) and seg.rew.shape == (50, 5)
    assert (seg.ids[:, 1] <= 15).all()
    np.testing.assert_allclose(seg.rew, seg.obs[..., 0], atol=1e-6)  # rows stay aligned
    with pytest.raises(BattleError, match="no stored episode"):
        store.cut(1, 21, rng)
    with pytest.raises(BattleError, match="no completed episode"):
        EpisodeStore(3, 2).cut(1, 5, rng)


def _pair_keys(pairs: SegmentPairs) -> set[tuple[int, ...]]:
    """Unordered pair keys ``(episode, start, episode, start)``."""
    keys = set()
    for a, b in zip(pairs.first.ids.tolist(), pairs.second.ids.tolist(), strict=True):
        lo, hi = sorted([tuple(a), tuple(b)])
        keys.add((*lo, *hi))
    return keys


def test_selection_returns_unique_pairs_and_top_scores(rng: np.random.Generator) -> None:
    store = filled_store(rng)
    uniform = select_pairs(store, 64, 10, rng, "uniform")
    assert len(uniform) == 64 and len(_pair_keys(uniform)) == 64
    assert not np.all(uniform.first.ids == uniform.second.ids, axis=1).any()
    seen: list[SegmentPairs] = []

    def spread(pairs: SegmentPairs) -> np.ndarray:
        return (pairs.first.ids[:, 1] % 17) / 40.0  # a known number per pair, in [0, 0.4]

    def split(candidates: SegmentPairs) -> np.ndarray:  # members disagree by ± spread
        seen.append(candidates)
        s = spread(candidates)
        return np.stack([0.5 - s, 0.5 + s, np.full(len(candidates), 0.5)])

    picked = select_pairs(store, 8, 10, rng, "disagreement", split, oversample=10)
    cands = seen[-1]
    assert len(cands) == 80 and len(picked) == 8 and len(_pair_keys(picked)) == 8
    top = cands.take(np.argsort(-split(cands).std(axis=0), kind="stable")[:8])
    assert _pair_keys(picked) == _pair_keys(top)
    assert spread(picked).min() >= np.sort(spread(cands))[-8]

    def agree(candidates: SegmentPairs) -> np.ndarray:  # members agree on 0.5 + spread
        seen.append(candidates)
        return np.tile(0.5 + spread(candidates), (3, 1))

    picked = select_pairs(store, 8, 10, rng, "entropy", agree, oversample=10)
    assert len(picked) == 8 and spread(picked).max() <= np.sort(spread(seen[-1]))[7]
    with pytest.raises(BattleError, match="needs a reward model"):
        select_pairs(store, 8, 10, rng, "entropy")
    probs = np.array([[0.5, 0.1], [0.5, 0.9]])
    np.testing.assert_allclose(disagreement_scores(probs), [0, 0.4])
    np.testing.assert_allclose(entropy_scores(probs), [math.log(2)] * 2)
    assert entropy_scores(np.array([[0.0], [0.0]]))[0] == pytest.approx(0.0, abs=1e-9)


# --- reward model -------------------------------------------------------------------------


def test_reward_model_learns_a_synthetic_preference(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    torch.manual_seed(0)
    n, k, d = 400, 10, 3
    obs0, obs1 = rng.normal(size=(n, k, d)), rng.normal(size=(n, k, d))
    act0, act1 = rng.normal(size=(n, k, 1)), rng.normal(size=(n, k, 1))
    label = (obs1[..., 0].sum(1) > obs0[..., 0].sum(1)).astype(np.float32)  # r = first coord
    data = LabelledPairs(*(x.astype(np.float32) for x in (obs0, act0, obs1, act1)), label)
    config = RewardModelConfig(hidden=(32, 32), lr=1e-2, batch_size=64, max_epochs=100)
    model = RewardEnsemble(d, 1, config, torch.device("cpu"))
    metrics = model.train(data, rng)
    assert metrics["accuracy"] > 0.97 and metrics["epochs"] < 100  # stopped early
    test_obs, test_act = rng.normal(size=(2000, d)), rng.normal(size=(2000, 1))
    predicted = model.predict(test_obs, test_act)
    assert predicted.shape == (2000,) and np.abs(predicted).max() <= 1.0
    assert pearson(predicted, test_obs[:, 0]) > 0.9
    assert model.predict(test_obs[:6].reshape(2, 3, d), test_act[:6].reshape(2, 3, 1)).shape == (
        2,
        3,
    )
    probs = model.preference_probs(make_pairs(np.zeros((5, k)), np.zeros((5, k)), d, 1))
    assert probs.shape == (3, 5)
    # save / load round trip and relabelling
    model.save(tmp_path / "rm.safetensors")
    other = RewardEnsemble(d, 1, config, torch.device("cpu"))
    other.load(tmp_path / "rm.safetensors")
    np.testing.assert_allclose(other.predict(test_obs, test_act), predicted)
    buffer = ReplayBuffer(d, 1, capacity=50)
    for i in range(30):
        buffer.add(test_obs[i], test_act[i], 123.0, test_obs[i + 1], False)
    other.relabel(buffer)
    np.testing.assert_allclose(buffer.rew[:30], predicted[:30], rtol=1e-5)
    assert (buffer.rew[30:] == 0).all()
    with pytest.raises(BattleError):
        RewardEnsemble(4, 1, config, torch.device("cpu")).load(tmp_path / "rm.safetensors")


# --- state entropy ------------------------------------------------------------------------


def test_knn_state_entropy_on_a_point_cloud() -> None:
    line = torch.arange(10, dtype=torch.float64).reshape(-1, 1)
    # k=2: the 3rd smallest distance (the point itself is the 1st, at 0)
    d = knn_distance(line, line, k=2, chunk=3)
    torch.testing.assert_close(d, T([2, 1, 1, 1, 1, 1, 1, 1, 1, 2], dtype=torch.float64))
    torch.testing.assert_close(knn_distance(line, line, k=2, chunk=1000), d)
    gen = torch.Generator().manual_seed(0)
    cloud = torch.cat([torch.randn(200, 2, generator=gen) * 0.1, T([[5.0, 5.0]])])
    r = knn_distance(cloud, cloud, k=5)
    assert r[-1] > 10 * r[:-1].max()  # the lonely state is the most novel
    stats = RunningMeanStd()
    chunks = [torch.randn(n, generator=gen) * 3 + 1 for n in (5, 50, 500)]
    for c in chunks:
        stats.update(c)
    every = torch.cat(chunks).double()
    assert stats.mean == pytest.approx(every.mean().item(), rel=1e-3)
    assert stats.std == pytest.approx(every.std(unbiased=False).item(), rel=1e-3)


# --- the PEBBLE component and the intention run -------------------------------------------


def test_with_steps_keeps_the_replay_from_wrapping() -> None:
    demo = PEBBLE_PRESETS["demo"]
    assert demo.buffer_size == demo.total_steps
    longer = with_steps(demo, 150_000)
    assert (longer.total_steps, longer.buffer_size) == (150_000, 150_000)
    shorter = with_steps(demo, 20_000)
    assert (shorter.total_steps, shorter.buffer_size) == (20_000, 20_000)
    small = replace(demo, buffer_size=5000)  # deliberately smaller than the run: kept
    assert with_steps(small, 150_000).buffer_size == 5000
    assert with_steps(small, 3000).buffer_size == 3000
    with pytest.raises(BattleError, match="steps must be > 0"):
        with_steps(demo, 0)


def test_pebble_schedule_budget_and_uniform_first_round(tmp_path: Path) -> None:
    config = pebble_preset("tiny", max_feedback=20, queries_per_round=8)
    rng = np.random.default_rng(1)
    pebble = Pebble(3, 2, config, tmp_path, torch.device("cpu"), rng, first_query_step=50)

    def no_model(_: SegmentPairs) -> np.ndarray:
        raise AssertionError("the first round must be uniform")

    pebble.reward_model.preference_probs = no_model  # type: ignore[method-assign]
    changed = []
    for step in range(1, 300):
        obs = rng.normal(size=3)
        pebble.observe(obs, rng.normal(size=2), float(obs[0]), done=step % 25 == 0)
        if step == 51:
            pebble.reward_model.preference_probs = RewardEnsemble.preference_probs.__get__(
                pebble.reward_model
            )
        if pebble.maybe_query(step):
            changed.append(step)
    assert changed == [50, 110, 170]  # every 60 steps until 8 + 8 + 4 = 20 labels
    assert len(pebble.labels) == 20 and pebble.labels.remaining == 0 and pebble.has_reward
    assert pebble.last_metrics["feedback/answered_this_round"] == 4.0
    pebble.labels.close()


def test_presets_say_what_they_are() -> None:
    assert list(PEBBLE_PRESETS) == ["paper", "cpu", "demo", "tiny"]
    cpu, demo = PEBBLE_PRESETS["cpu"], PEBBLE_PRESETS["demo"]
    assert (cpu.total_steps, cpu.buffer_size, cpu.max_feedback) == (150_000, 150_000, 5000)
    assert (cpu.segment, cpu.queries_per_round, cpu.feedback_every) == (50, 200, 2000)
    assert cpu.updates_per_step == 3 and cpu.sac.critic_layer_norm
    assert cpu.sac.hidden == demo.sac.hidden == (128, 128)
    assert (demo.total_steps, demo.max_feedback, demo.segment) == (80_000, 4000, 10)
    assert not demo.sac.critic_layer_norm and demo.updates_per_step == 1
    with pytest.raises(BattleError, match="^preset 'long' is now called 'cpu'$"):
        pebble_preset("long")
    with pytest.raises(BattleError, match="unknown preset 'huge'; valid: paper, cpu, demo, tiny"):
        pebble_preset("huge")
    retired = {"late_labels", "late_from", "late_every", "explore_bonus", "explore_decay"}
    assert retired.isdisjoint(f.name for f in fields(PEBBLE_PRESETS["paper"]))


def test_postponed_round_and_checkpoint_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    config = pebble_preset("tiny")
    pebble = Pebble(3, 2, config, tmp_path, torch.device("cpu"), rng, first_query_step=5)
    ran = []
    for step in range(1, 41):
        obs = rng.normal(size=3)
        pebble.observe(obs, rng.normal(size=2), float(obs[0]), done=step % 20 == 0)
        if pebble.maybe_query(step):
            ran.append(step)
        if step == 5:
            assert pebble.pending  # no episode to cut from yet: the round waits
    assert ran == [20] and not pebble.pending  # next due at 65
    pebble.save(tmp_path / "ckpt")
    other = Pebble(3, 2, config, tmp_path, torch.device("cpu"), rng, first_query_step=5)
    assert other.episodes.completed == 1  # numbering continues after stored segments
    other.load(tmp_path / "ckpt")
    np.testing.assert_array_equal(other.episodes.returns(), pebble.episodes.returns())
    assert other.trained_on == pebble.trained_on == len(pebble.labels)
    x, a = rng.normal(size=(5, 3)), rng.normal(size=(5, 2))
    np.testing.assert_array_equal(other.reward(x, a), pebble.reward(x, a))
    pebble.labels.close()
    other.labels.close()


def test_a_resumed_pebble_replays_the_rounds_asked_after_its_checkpoint(tmp_path: Path) -> None:
    config = pebble_preset("tiny", max_feedback=32, queries_per_round=8)
    rng = np.random.default_rng(4)
    pebble = Pebble(3, 2, config, tmp_path, torch.device("cpu"), rng, first_query_step=50)

    def drive(p: Pebble, steps: range) -> list[tuple[int, int, bool]]:
        rounds = []
        for step in steps:
            obs = rng.normal(size=3)
            p.observe(obs, rng.normal(size=2), float(obs[0]), done=step % 25 == 0)
            before = len(p.labels)
            if p.query_due(step):
                changed = p.maybe_query(step)
                rounds.append((step, len(p.labels) - before, "feedback/replayed" in p.last_metrics))
                assert changed  # every round here has labels, so the reward retrains
        return rounds

    assert drive(pebble, range(1, 120)) == [(50, 8, False), (110, 8, False)]
    pebble.save(tmp_path / "ckpt")  # a checkpoint at step 119 has seen 16 queries
    assert drive(pebble, range(120, 240)) == [(170, 8, False), (230, 8, False)]
    assert pebble.labels.remaining == 0
    pebble.labels.close()

    # killed at 239, resumed from the checkpoint: the 16 queries asked after it come back at
    # the schedule's next two rounds instead of training at once, and the teacher is not asked
    again = Pebble(3, 2, config, tmp_path, torch.device("cpu"), rng, first_query_step=50)
    assert again.labels.stored == 32 and len(again.labels) == 0  # all hidden until loaded
    again.load(tmp_path / "ckpt")
    assert len(again.labels) == 16 and again.labels.hidden == 16
    assert again.labels.labelled().label.shape == (16,) and again.labels.remaining == 16
    again.teacher.label = None  # type: ignore[assignment,method-assign]  # must not be asked
    assert drive(again, range(120, 240)) == [(170, 8, True), (230, 8, True)]
    assert again.labels.hidden == 0 and again.labels.remaining == 0 and again.trained_on == 32
    assert again.last_metrics["feedback/round"] == 4.0
    with pytest.raises(BattleError, match="cannot show 33 queries"):
        again.labels.hide_after(33)
    again.labels.hide_after(24)
    with pytest.raises(BattleError, match="8 stored queries wait for replay"):
        pairs = select_pairs(again.episodes, 1, 10, rng)
        again.labels.append(pairs, np.ones(1), 300)
    again.labels.close()


def test_train_intention_tiny_run_and_resume(tmp_path: Path) -> None:
    scenario = make_scenario("opposite", "faucet-close")
    config = PEBBLE_PRESETS["tiny"]
    out = tmp_path / "run"
    first = train_intention(scenario, config, out)
    assert first["queries"] == config.max_feedback == 32 and first["rounds"] == 4
    assert first["resumed_from_step"] is None and first["labels_reloaded"] == 0
    for name in ("config.json", "meta.json", "metrics.jsonl", "labels.sqlite", "summary.json"):
        assert (out / name).is_file()
    rows = read_metrics(out / "metrics.jsonl")
    assert any("eval/reward_pearson" in r for r in rows)
    assert any(r.get("feedback/round") == 1.0 for r in rows)
    agent, _, loaded = load_intention(out)
    assert loaded == config
    assert agent.act(np.zeros(39), deterministic=True).shape == (4,)
    # the finished run keeps its final policy and reward model beside the checkpoint
    for name in KEPT_FILES:
        assert (out / KEPT_INTENTION / name).read_bytes() == (
            out / "checkpoint" / name
        ).read_bytes()
    # run again in the same folder: labels reloaded and counted, the budget continues; a
    # smaller buffer keeps the newest of the checkpointed transitions
    longer = replace(config, total_steps=400, max_feedback=48, buffer_size=250)
    second = train_intention(scenario, longer, out)
    replay = load_numpy(str(out / "checkpoint" / "replay.safetensors"))
    assert len(replay["obs"]) == 250
    assert second["resumed_from_step"] == 300 and second["labels_reloaded"] == 32
    assert second["wall_clock_s"] >= first["wall_clock_s"] - 0.1  # summed over invocations
    assert second["queries"] == 48 and second["rounds"] == 6
    assert json.loads((out / "summary.json").read_text())["queries"] == 48
    with pytest.raises(BattleError, match="config differs in \\['segment'\\]"):
        train_intention(scenario, replace(longer, segment=12), out)
    with pytest.raises(BattleError, match="already holds a run"):
        train_intention(scenario, longer, out, resume=False)


def test_a_crash_loses_no_label(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    scenario = make_scenario("opposite", "faucet-close")
    config = replace(PEBBLE_PRESETS["tiny"], eval_episodes=0)
    original, calls = RewardEnsemble.train, []

    def dies_in_third_training(self: RewardEnsemble, *args: Any) -> dict[str, float]:
        calls.append(1)
        if len(calls) == 3:  # round 3's labels are committed, the process dies training
            raise KeyboardInterrupt
        return original(self, *args)

    monkeypatch.setattr(RewardEnsemble, "train", dies_in_third_training)
    with pytest.raises(KeyboardInterrupt):
        train_intention(scenario, config, tmp_path)
    monkeypatch.setattr(RewardEnsemble, "train", original)
    summary = train_intention(scenario, config, tmp_path)
    # the checkpoint (step 200) saw 16 labels; the store kept all 24, round 3 replays on schedule
    assert summary["resumed_from_step"] == 200 and summary["labels_reloaded"] == 24
    assert summary["queries"] == 32 and summary["labelled"] == 32 and summary["rounds"] == 4
    state = json.loads((tmp_path / "checkpoint" / "pebble_state.json").read_text())
    assert state["trained_on"] == 32


@pytest.mark.parametrize("utd", [1, 3])
def test_updates_per_step_sets_the_update_to_data_ratio(tmp_path: Path, utd: int) -> None:
    from battle.preferences.learner import IntentionLearner

    config = replace(pebble_preset("tiny"), oracle=True, updates_per_step=utd)
    learner = IntentionLearner(
        4, 2, config, tmp_path, torch.device("cpu"), np.random.default_rng(0)
    )
    rng = np.random.default_rng(1)
    step = config.random_steps + 1  # past the random steps: pre-training updates
    for _ in range(config.sac.batch_size):
        obs, act = rng.normal(size=4), rng.uniform(-1, 1, 2)
        learner.observe(obs, act, 0.0, rng.normal(size=4), False, False)
    before = learner.agent.updates
    learner.learn(step)
    assert learner.agent.updates - before == utd
    with pytest.raises(BattleError, match="updates_per_step"):
        replace(config, updates_per_step=0)


# --- the reward ensemble's mean -----------------------------------------------------------


def test_predict_is_the_members_mean_and_relabel_fills_only_stored_slots(
    rng: np.random.Generator,
) -> None:
    config = RewardModelConfig(hidden=(8,), ensemble_size=3)
    model = RewardEnsemble(3, 1, config, torch.device("cpu"), torch.Generator().manual_seed(0))
    obs, act = rng.normal(size=(7, 3)), rng.normal(size=(7, 1))
    members = model.member_rewards(T(obs, dtype=torch.float32), T(act, dtype=torch.float32))
    mean = model.predict(obs, act)
    np.testing.assert_allclose(mean, members.detach().numpy().mean(0), rtol=1e-6)
    buffer = ReplayBuffer(3, 1, capacity=10)
    for i in range(6):
        buffer.add(obs[i], act[i], -5.0, obs[i + 1], False)
    model.relabel(buffer)
    np.testing.assert_allclose(buffer.rew[:6], mean[:6], rtol=1e-6)
    assert (buffer.rew[6:] == 0).all()  # slots not yet filled are left alone
