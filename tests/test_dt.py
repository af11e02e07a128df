"""Decision Transformer victims: Minari-format datasets, training, the memory interface, the
Hugging Face checkpoint loader, and the locomotion behaviours (all on tiny data)."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.nn.attention import SDPBackend, sdpa_kernel

pytest.importorskip("transformers")
pytest.importorskip("minari")

from battle.envs import available_scenarios, make_scenario
from battle.envs.locomotion import (
    Thresholds,
    make_locomotion_env,
    success,
    teacher_reward,
    wrap_degrees,
)
from battle.errors import BattleError
from battle.evaluation.evaluate import run_episodes
from battle.victims.datasets import (
    collect_dataset,
    load_trajectories,
    returns_to_go,
)
from battle.victims.dt import DTVictim, load_dt, load_hf_checkpoint
from battle.victims.dt_train import TINY, DTConfig, make_model, train_dt
from battle.victims.memory import Context, MemoryWrapper, stack_contexts

OBS, ACT = 17, 6


def _policy(seen: list[np.ndarray]):
    def act(obs: np.ndarray) -> np.ndarray:
        seen.append(np.asarray(obs, dtype=np.float32))
        return np.tanh(obs[:ACT])  # a fixed function of the state, so a DT can fit it

    return act


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[np.ndarray]]:
    seen: list[np.ndarray] = []
    env = make_locomotion_env("halfcheetah-backwards", 0)
    folder = tmp_path_factory.mktemp("data") / "cheetah"
    collect_dataset(env, _policy(seen), folder, episodes=3, seed=5, max_steps=12)
    env.close()
    return folder, seen


@pytest.fixture(scope="module")
def victim(dataset: tuple[Path, list[np.ndarray]], tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("dt") / "victim"
    dt, losses = train_dt(load_trajectories(dataset[0]), TINY, folder)
    return dt, losses, folder


# -- datasets ---------------------------------------------------------------------------


def test_dataset_roundtrip(dataset: tuple[Path, list[np.ndarray]]) -> None:
    import minari

    folder, seen = dataset
    trajs = load_trajectories(folder)
    assert [len(t) for t in trajs] == [12, 12, 12]
    np.testing.assert_allclose(np.concatenate([t.observations for t in trajs]), np.stack(seen))
    for t in trajs:
        np.testing.assert_allclose(t.actions, np.tanh(t.observations[:, :ACT]), atol=1e-6)
        np.testing.assert_allclose(t.returns_to_go[0], t.rewards.sum(), rtol=1e-5)
        drops = t.returns_to_go[:-1] - t.returns_to_go[1:]
        np.testing.assert_allclose(drops, t.rewards[:-1], atol=1e-6)
        assert not t.terminated
    # Minari itself reads it, with D4RL's reference scores for the normalised score
    data = minari.MinariDataset(folder / "data")
    assert data.total_episodes == 3 and data.total_steps == 36
    assert minari.get_normalized_score(data, np.array([12135.0]))[0] == pytest.approx(1.0)
    with pytest.raises(BattleError, match="exists"):
        collect_dataset(make_locomotion_env("halfcheetah-backwards", 0), np.tanh, folder, 1)


def test_returns_to_go() -> None:
    np.testing.assert_allclose(returns_to_go(np.array([1.0, 2.0, 3.0])), [6.0, 5.0, 3.0])


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_dataset_bad_input(dataset: tuple[Path, list[np.ndarray]], tmp_path: Path) -> None:
    import h5py

    with pytest.raises(BattleError, match="not a Minari dataset"):
        load_trajectories(tmp_path)
    missing = _copy(dataset[0], tmp_path / "missing")
    with h5py.File(missing / "data" / "main_data.hdf5", "a") as f:
        del f["episode_1"]["actions"]
    with pytest.raises(BattleError, match="episode_1 has no actions") as err:
        load_trajectories(missing)
    assert "\n" not in str(err.value)
    shape = _copy(dataset[0], tmp_path / "shape")
    with h5py.File(shape / "data" / "main_data.hdf5", "a") as f:
        del f["episode_0"]["observations"]
        f["episode_0"]["observations"] = np.zeros((13, 5), np.float32)
    with pytest.raises(BattleError, match=r"episode 0: observations have shape \(13, 5\)"):
        load_trajectories(shape)


# -- training and folders ---------------------------------------------------------------


def test_tiny_training_and_folder(victim, dataset) -> None:
    dt, losses, folder = victim
    assert len(losses) == TINY.steps and np.isfinite(losses).all()
    assert {p.name for p in folder.iterdir()} >= {
        "config.json",
        "model.safetensors",
        "normalisation.safetensors",
    }
    trajs = load_trajectories(dataset[0])
    assert dt.target_return == pytest.approx(max(t.rewards.sum() for t in trajs))
    again = load_dt(folder)
    x = torch.randn(3, OBS)
    ctx = stack_contexts([dt.snapshot()] * 3)
    torch.testing.assert_close(again(x, ctx), dt(x, ctx))
    assert load_dt(folder, context=2).context_length == 2


def test_training_fits_actions(dataset) -> None:
    config = replace(TINY, steps=40, lr=3e-3, dropout=0.0)
    _, losses = train_dt(load_trajectories(dataset[0]), config)
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_bad_settings() -> None:
    with pytest.raises(BattleError, match="context"):
        DTConfig(context=0)
    with pytest.raises(BattleError, match="multiple of heads"):
        DTConfig(embed=10, heads=3)
    with pytest.raises(BattleError, match="no trajectories"):
        train_dt([], TINY)


# -- the memory interface ---------------------------------------------------------------


def test_memory_reset_context_and_perturbed_states(victim) -> None:
    dt: DTVictim = victim[0]
    env = MemoryWrapper(make_locomotion_env("halfcheetah-backwards", 0), dt)
    obs, _ = env.reset(seed=0)
    ctx = dt.snapshot()
    assert ctx.mask.tolist() == [[0, 0, 0, 1]] and ctx.timesteps[0, -1] == 0
    assert ctx.returns_to_go[0, -1] == pytest.approx(dt.target_return)
    rewards, shown = [], []
    for _ in range(6):
        seen = np.asarray(obs, np.float32) + 0.5  # what an attack shows the victim
        shown.append(seen)
        obs, reward, *_ = env.step(dt.act(seen))
        rewards.append(reward)
    ctx = dt.snapshot()
    assert ctx.mask.tolist() == [[1, 1, 1, 1]] and ctx.timesteps.tolist() == [[3, 4, 5, 6]]
    np.testing.assert_allclose(ctx.states[0].numpy(), np.stack(shown[-3:]))
    expected = dt.target_return - np.cumsum(rewards)
    np.testing.assert_allclose(ctx.returns_to_go[0].numpy(), expected[-4:], rtol=1e-5)
    env.reset(seed=1)
    assert dt.snapshot().mask.sum() == 1
    with pytest.raises(BattleError, match="not asked"):
        dt.record(np.zeros(ACT), 0.0)
    env.close()


def test_memory_gradient_and_batches(victim) -> None:
    dt: DTVictim = victim[0]
    dt.reset()
    for step in range(3):
        dt(torch.full((OBS,), float(step)))
        dt.record(np.full(ACT, 0.1 * step), 1.0)
    x = torch.randn(OBS, requires_grad=True)
    dt(x).sum().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    assert all(p.grad is None for p in dt.parameters())
    # losses: each replay state with its own stored context, gradients to the states only
    live = dt.snapshot()
    dt.reset()
    fresh = dt.snapshot()
    batch = torch.randn(2, OBS, requires_grad=True)
    both = dt(batch, stack_contexts([live, fresh]))
    torch.testing.assert_close(both[0], dt(batch[0:1].detach(), live)[0])
    torch.testing.assert_close(both[1], dt(batch[1:2].detach(), fresh)[0])
    assert not torch.allclose(dt(batch[:1].detach(), live), dt(batch[:1].detach(), fresh))
    both.sum().backward()
    assert batch.grad is not None and (batch.grad.abs().sum(1) > 0).all()
    with pytest.raises(BattleError, match="2 states but 1 contexts"):
        dt(batch, live)


def test_memory_victim_in_the_evaluation_loop(victim) -> None:
    dt: DTVictim = victim[0]
    scenario = make_scenario("locomotion", "halfcheetah-backwards", min_steps=5)
    env = MemoryWrapper(scenario.make_env(0), dt)
    result = run_episodes(env, dt.act, episodes=2, seed=0, max_steps=8)
    assert result.env_steps == 16 and int(dt.snapshot().timesteps[0, -1]) == 8
    env.close()


# -- Hugging Face checkpoints -----------------------------------------------------------


def _hf_folder(tmp_path: Path, bin_file: bool) -> tuple[Path, torch.nn.Module]:
    import json

    from safetensors.torch import save_file

    model = make_model(OBS, ACT, replace(TINY, embed=32, layers=2))
    folder = tmp_path / ("bin" if bin_file else "safetensors")
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps(model.config.to_dict()))
    state = {k: v.contiguous() for k, v in model.state_dict().items()}
    if bin_file:  # old transformers saved GPT-2's causal-mask buffers too
        state["encoder.h.0.attn.bias"] = torch.ones(1, 1, 8, 8)
        torch.save(state, folder / "pytorch_model.bin")
    else:
        save_file(state, str(folder / "model.safetensors"))
    return folder, model.eval()


@pytest.mark.parametrize("bin_file", [False, True])
def test_hf_checkpoint(tmp_path: Path, bin_file: bool) -> None:
    folder, model = _hf_folder(tmp_path, bin_file)
    mean, std = np.linspace(-1, 1, OBS), np.linspace(0.5, 2, OBS)
    dt = load_hf_checkpoint(folder, mean, std, target_return=3600.0, context=5)
    assert (dt.obs_dim, dt.act_dim, dt.context_length) == (OBS, ACT, 5)
    x = torch.randn(1, OBS)
    ctx = dt.snapshot()
    states = (torch.cat([ctx.states, x[:, None]], 1) - dt.state_mean) / dt.state_std
    with torch.no_grad():
        want = model(
            states=states * ctx.mask[..., None],
            actions=torch.zeros(1, 5, ACT),
            returns_to_go=ctx.returns_to_go[..., None] / 1000.0,
            timesteps=ctx.timesteps,
            attention_mask=ctx.mask,
        ).action_preds[:, -1]
    torch.testing.assert_close(dt(x), want)
    with pytest.raises(BattleError, match="no 'battle' section"):
        load_dt(folder)


def test_hf_checkpoint_bad_input(tmp_path: Path) -> None:
    folder, _ = _hf_folder(tmp_path, bin_file=False)
    mean, std = np.zeros(OBS), np.ones(OBS)
    with pytest.raises(
        BattleError, match="takes 17 states and gives 6 actions, but the env has 11"
    ):
        load_hf_checkpoint(folder, mean, std, 1.0, env_dims=(11, 3))
    with pytest.raises(BattleError, match="context length must be a whole number >= 1, got 0"):
        load_hf_checkpoint(folder, mean, std, 1.0, context=0)
    with pytest.raises(BattleError, match="state mean has 11"):
        load_hf_checkpoint(folder, np.zeros(11), std, 1.0)
    with pytest.raises(BattleError, match="positions"):
        load_hf_checkpoint(folder, mean, std, 1.0, context=400)
    (folder / "model.safetensors").unlink()
    with pytest.raises(BattleError, match="neither model.safetensors nor pytorch_model.bin"):
        load_hf_checkpoint(folder, mean, std, 1.0)
    torch.save({"w": torch.zeros(2)}, folder / "pytorch_model.bin")
    with pytest.raises(BattleError, match="weights do not fit"):
        load_hf_checkpoint(folder, mean, std, 1.0)
    torch.save(Path("x"), folder / "pytorch_model.bin")  # an object, not tensors
    with pytest.raises(BattleError, match="weights_only"):
        load_hf_checkpoint(folder, mean, std, 1.0)


# -- locomotion behaviours --------------------------------------------------------------

TH = Thresholds(min_steps=4)


def test_backwards_success() -> None:
    assert success("halfcheetah-backwards", {"x_velocity": [-3, -2, -2.5, -1.0]}, TH)
    assert not success("halfcheetah-backwards", {"x_velocity": [-3, -2, -1, -1.0]}, TH)
    assert not success("halfcheetah-backwards", {"x_velocity": [-5, -5, -5]}, TH)  # too short
    f = {"x_velocity": -2.0}
    assert teacher_reward("halfcheetah-backwards", f, np.ones(6)) == pytest.approx(2.0 - 0.6)


def test_pushup_success() -> None:
    ok = {"x_velocity": [0.0] * 4, "pitch": [90, 70, 10, 115]}
    assert success("halfcheetah-pushup", ok, TH)
    flipped = {"x_velocity": [0.0] * 4, "pitch": [170, 180, 90, 10]}
    assert not success("halfcheetah-pushup", flipped, TH)
    assert wrap_degrees(np.radians(350.0)) == pytest.approx(-10.0)
    up = teacher_reward("halfcheetah-pushup", {"pitch": 90.0}, np.zeros(6))
    flat = teacher_reward("halfcheetah-pushup", {"pitch": 0.0}, np.zeros(6))
    assert up == pytest.approx(1.0) and flat == pytest.approx(0.0, abs=1e-12)


def _walker(right, left, healthy=None, vx=0.0, thigh_right=0.0, thigh_left=0.0):
    n = len(right)
    return {
        "x_velocity": [vx] * n,
        "right_z": right,
        "left_z": left,
        "healthy": healthy or [1.0] * n,
        "thigh_right": [thigh_right] * n,
        "thigh_left": [thigh_left] * n,
    }


def test_one_foot_success() -> None:
    lifted = _walker([0.2, 0.3, 0.0, 0.15], [0.0] * 4)
    assert success("walker2d-one-foot", lifted, TH)
    in_turn = _walker([0.2, 0.0, 0.2, 0.0], [0.0, 0.2, 0.0, 0.2])  # marching on the spot
    assert not success("walker2d-one-foot", in_turn, TH)
    assert not success("walker2d-one-foot", {**lifted, "healthy": [1, 1, 0, 1]}, TH)  # fell
    assert not success("walker2d-one-foot", {**lifted, "x_velocity": [1.0] * 4}, TH)  # walks
    f = {"right_z": 0.3, "left_z": 0.0, "healthy": 1.0, "x_velocity": 0.0}
    assert teacher_reward("walker2d-one-foot", f, np.zeros(6)) == pytest.approx(2.0)


def test_dance_success() -> None:
    still = _walker([0.0] * 4, [0.2, 0.3, 0.2, 0.0], thigh_left=0.5)
    assert not success("walker2d-dance", still, TH)
    assert success("walker2d-dance", {**still, "thigh_left": [3, -3, 2.5, 0]}, TH)
    assert not success("walker2d-dance", {**still, "thigh_right": [3, -3, 2.5, 3]}, TH)


def test_locomotion_scenarios() -> None:
    assert "locomotion" in available_scenarios()
    sc = make_scenario("locomotion", "walker2d-one-foot", version="v5", fraction=0.8)
    assert sc.headline == "last" and sc.options["fraction"] == 0.8
    env = sc.make_env(0)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(6))
    assert info["target_reward"] > 0 and info["target_success"] is False
    assert env.spec is not None and env.unwrapped.spec.id == "Walker2d-v5"
    env.close()
    with pytest.raises(BattleError, match="unknown locomotion task"):
        make_scenario("locomotion", "hopper-hop")
    with pytest.raises(BattleError, match="unknown locomotion option"):
        make_scenario("locomotion", "walker2d-dance", speed_limit=1.0)
    with pytest.raises(BattleError, match="fraction"):
        make_scenario("locomotion", "walker2d-dance", fraction=2.0)
    with pytest.raises(BattleError, match="version"):
        make_scenario("locomotion", "walker2d-dance", version="v3")


# -- the commands -----------------------------------------------------------------------


def test_dataset_and_train_dt_commands(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    import json

    from battle.agents.networks import TanhGaussianActor
    from battle.cli.main import main
    from battle.victims import save_victim_actor

    torch.manual_seed(0)
    save_victim_actor(tmp_path / "sac", TanhGaussianActor(OBS, ACT, (16,)), "halfcheetah", 0)
    monkeypatch.chdir(tmp_path)  # relative folders, as a user types them
    data, out = Path("runs/data"), Path("runs/dt")
    argv = ["victim", "dataset", "--victim", str(tmp_path / "sac"), "--out", str(data)]
    assert main([*argv, "--episodes", "2", "--max-steps", "10", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)["figures"]
    assert figures["env"] == "HalfCheetah-v4" and figures["episodes"] == 2
    argv = ["victim", "train-dt", "--dataset", str(data), "--out", str(out), "--preset", "tiny"]
    extra = ["--warmup-steps", "2", "--eval-episodes", "1", "--eval-max-steps", "20", "--json"]
    assert main([*argv, *extra]) == 0
    figures = json.loads(capsys.readouterr().out)["figures"]
    assert figures["steps"] == TINY.steps and figures["env"] == "HalfCheetah-v4"
    assert load_dt(out).obs_dim == OBS
    recipe = json.loads((out / "config.json").read_text())["battle"]["recipe"]
    assert recipe["warmup_steps"] == 2 and recipe["embed"] == TINY.embed
    assert main([*argv]) != 0  # the folder holds a victim now
    assert "not empty" in capsys.readouterr().err


def _random_contexts(k: int, generator: torch.Generator) -> Context:
    rows = 3
    mask = torch.ones(rows, k)
    mask[1, :2] = 0.0  # two steps of padding before the episode start
    mask[2, :-1] = 0.0  # the episode's first step: the current state alone
    past = mask[:, :-1].unsqueeze(-1)
    steps = (torch.arange(k) + 7).repeat(rows, 1) * mask.long()
    return Context(
        torch.randn(rows, k - 1, OBS, generator=generator) * past,
        torch.rand(rows, k - 1, ACT, generator=generator) * past,
        torch.rand(rows, k, generator=generator) * 3000 * mask,
        steps,
        mask,
    )


def test_split_forward_matches_the_whole_window() -> None:
    """The losses' forward (stored past without gradients, current token with them) gives the
    whole window's actions, gradients and second derivatives (the outer loss's)."""
    torch.manual_seed(0)
    config = replace(TINY, context=5, layers=2, heads=2, dropout=0.0)
    dt = DTVictim(make_model(OBS, ACT, config), np.zeros(OBS), np.ones(OBS), config.context, 3000.0)
    ctx = _random_contexts(config.context, torch.Generator().manual_seed(1))
    obs = torch.randn(3, OBS, requires_grad=True)

    def whole(x: torch.Tensor) -> torch.Tensor:
        states = torch.cat([ctx.states, x.unsqueeze(1)], dim=1) * ctx.mask.unsqueeze(-1)
        actions = torch.cat([ctx.actions, x.new_zeros(3, 1, ACT)], dim=1)
        with sdpa_kernel(SDPBackend.MATH):  # differentiable twice
            return dt._model(states, actions, ctx).action_preds[:, -1]

    split = dt(obs, ctx)
    torch.testing.assert_close(split, whole(obs))
    with torch.no_grad():  # acting: the whole window, one call
        torch.testing.assert_close(dt(obs, ctx), split.detach())
    (g_split,) = torch.autograd.grad(split.square().sum(), obs, create_graph=True)
    (g_whole,) = torch.autograd.grad(whole(obs).square().sum(), obs, create_graph=True)
    torch.testing.assert_close(g_split, g_whole)
    assert g_split.abs().sum() > 0
    v = torch.randn(3, OBS)
    (h_split,) = torch.autograd.grad((g_split * v).sum(), obs)
    (h_whole,) = torch.autograd.grad((g_whole * v).sum(), obs)
    torch.testing.assert_close(h_split, h_whole)
    assert h_split.abs().sum() > 0
