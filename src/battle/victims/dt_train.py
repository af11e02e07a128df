"""Training a Decision Transformer victim on a Minari-format dataset.

The recipe (:class:`DTConfig`) defaults to the original gym settings of Chen et al. 2021:
context 20, embedding 128, 3 layers, 1 head, AdamW lr 1e-4 and weight decay 1e-4, 10k
warm-up steps, batch 64, 100k steps, gradient clip 0.25, returns-to-go divided by 1000.
Batches are random length-``K`` windows of the trajectories (chosen in proportion to their
length), left-padded; the loss is the mean squared error of the predicted actions on real
steps. Needs the ``dt`` extra (``pip install 'battle[dt]'``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from battle.errors import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, BattleError, check_fields
from battle.utils.logging import progress
from battle.victims.datasets import Trajectory, state_stats
from battle.victims.dt import DTVictim, check_context, require_transformers, save_dt


@dataclass(frozen=True)
class DTConfig:
    """Decision Transformer recipe; the defaults are the original gym settings."""

    context: int = 20
    """``K``: steps (return-to-go, state, action) the transformer sees, the current included."""
    embed: int = 128
    """Width of the token embeddings and of the transformer."""
    layers: int = 3
    """Transformer blocks."""
    heads: int = 1
    """Attention heads."""
    dropout: float = 0.1
    """Dropout of embeddings, attention and residuals (training only)."""
    lr: float = 1e-4
    """AdamW learning rate."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    warmup_steps: int = 10_000
    """Steps of linear learning-rate warm-up from 0."""
    steps: int = 100_000
    """Gradient steps."""
    batch_size: int = 64
    """Sub-trajectories per step."""
    grad_clip: float = 0.25
    """Gradient-norm clip."""
    rtg_scale: float = 1000.0
    """Returns-to-go are divided by this before the model sees them."""
    max_ep_len: int = 1000
    """Size of the time-step embedding (episode steps beyond it use the last embedding)."""
    target_return: float | None = None
    """Return the victim is asked for at the start of an episode (None: the best episode
    return in the training data)."""
    fixed_std: float = 0.1
    """Std of the Gaussian around the deterministic action where an attack loss needs a
    distribution (the DT has none)."""
    seed: int = 0
    """Seed of initialisation and batch sampling."""

    def __post_init__(self) -> None:
        check_fields(
            self,
            "DTConfig.",
            context=AT_LEAST_ONE,
            embed=AT_LEAST_ONE,
            layers=AT_LEAST_ONE,
            heads=AT_LEAST_ONE,
            steps=AT_LEAST_ONE,
            batch_size=AT_LEAST_ONE,
            max_ep_len=AT_LEAST_ONE,
            lr=POSITIVE,
            rtg_scale=POSITIVE,
            fixed_std=POSITIVE,
            grad_clip=POSITIVE,
            weight_decay=NON_NEGATIVE,
            warmup_steps=NON_NEGATIVE,
        )
        check_context(self.context)
        if self.embed % self.heads:
            raise BattleError(f"DTConfig.embed {self.embed} is not a multiple of heads")


CPU = DTConfig(steps=10_000, warmup_steps=1_000)
"""The original architecture, optimiser and batch for a tenth of the steps (and a tenth of the
warm-up): 70 minutes measured on one CPU core beside another job, where the original's 100k
steps take about 13 h."""

TINY = DTConfig(
    context=4, embed=16, layers=1, heads=1, steps=3, batch_size=4, warmup_steps=1, max_ep_len=64
)
"""Settings for tests (seconds, learns nothing)."""


def make_model(obs_dim: int, act_dim: int, config: DTConfig) -> torch.nn.Module:
    """A fresh ``DecisionTransformerModel`` of ``config``'s sizes (tanh actions, ReLU MLPs)."""
    tf = require_transformers()
    hf = tf.DecisionTransformerConfig(
        state_dim=obs_dim,
        act_dim=act_dim,
        hidden_size=config.embed,
        n_layer=config.layers,
        n_head=config.heads,
        n_inner=4 * config.embed,
        activation_function="relu",
        max_ep_len=config.max_ep_len,
        n_positions=max(1024, 3 * config.context),
        resid_pdrop=config.dropout,
        embd_pdrop=config.dropout,
        attn_pdrop=config.dropout,
        action_tanh=True,
        bos_token_id=None,
        eos_token_id=None,
    )
    return tf.DecisionTransformerModel(hf)


def _batch(
    trajs: list[Trajectory],
    p: np.ndarray,
    config: DTConfig,
    mean: np.ndarray,
    std: np.ndarray,
    rng: np.random.Generator,
) -> dict[str, torch.Tensor]:
    """``batch_size`` random length-``K`` windows, left-padded, as the original trainer."""
    k, rows = config.context, []
    for i in rng.choice(len(trajs), size=config.batch_size, p=p):
        tr = trajs[i]
        start = int(rng.integers(len(tr)))
        end = min(start + k, len(tr))
        pad = k - (end - start)
        s = np.zeros((k, tr.observations.shape[1]), np.float32)
        s[pad:] = (tr.observations[start:end] - mean) / std
        a = np.full((k, tr.actions.shape[1]), -10.0, np.float32)
        a[pad:] = tr.actions[start:end]
        g = np.zeros(k, np.float32)
        g[pad:] = tr.returns_to_go[start:end] / config.rtg_scale
        ts = np.zeros(k, np.int64)
        ts[pad:] = np.minimum(np.arange(start, end), config.max_ep_len - 1)
        m = np.zeros(k, np.float32)
        m[pad:] = 1.0
        rows.append((s, a, g[:, None], ts, m))
    names = ("states", "actions", "returns_to_go", "timesteps", "attention_mask")
    columns = zip(*rows, strict=True)
    return {n: torch.as_tensor(np.stack(c)) for n, c in zip(names, columns, strict=True)}


def train_dt(
    trajectories: list[Trajectory],
    config: DTConfig = DTConfig(),
    folder: Path | None = None,
    show_progress: bool = False,
) -> tuple[DTVictim, list[float]]:
    """Train a DT to predict the dataset's actions (MSE on real steps); returns the victim
    and the loss of each step, and writes the DT folder when ``folder`` is given
    (``show_progress``: a bar with the running loss on stderr)."""
    if not trajectories:
        raise BattleError("no trajectories to train on")
    obs_dim, act_dim = trajectories[0].observations.shape[1], trajectories[0].actions.shape[1]
    for i, tr in enumerate(trajectories):
        if tr.observations.shape[1:] != (obs_dim,) or tr.actions.shape[1:] != (act_dim,):
            raise BattleError(f"trajectory {i} has other state/action sizes than trajectory 0")
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    mean, std = state_stats(trajectories)
    lengths = np.asarray([len(t) for t in trajectories], dtype=np.float64)
    model = make_model(obs_dim, act_dim, config)
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    warm = max(config.warmup_steps, 1)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min((s + 1) / warm, 1.0))
    model.train()
    losses: list[float] = []
    bar = progress(config.steps, "dt", enabled=show_progress)
    for _ in range(config.steps):
        b = _batch(trajectories, lengths / lengths.sum(), config, mean, std, rng)
        out = model(**b, return_dict=True)
        real = b["attention_mask"] > 0
        loss = ((out.action_preds - b["actions"]) ** 2)[real].mean()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        opt.step()
        sched.step()
        losses.append(loss.detach().item())
        bar.update()
        if len(losses) % 100 == 0:
            bar.set_postfix(loss=f"{np.mean(losses[-100:]):.4f}")
    bar.close()
    opt.zero_grad(set_to_none=True)  # a frozen victim carries no stale gradients
    model.eval()
    best = max(float(t.rewards.sum()) for t in trajectories)
    target = best if config.target_return is None else config.target_return
    victim = DTVictim(model, mean, std, config.context, target, config.rtg_scale, config.fixed_std)
    if folder is not None:
        save_dt(folder, victim, extra={"recipe": asdict(config), "final_loss": losses[-1]})
    return victim, losses
