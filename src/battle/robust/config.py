"""Settings of robust (ATLA-style) training and of the robust evaluation, with their presets.

One robust run alternates, as ATLA does (Zhang et al., 2021, ``train_step``): an *agent phase*
(SAC learns its own task while, with probability ``attack_prob`` per episode, its observations
are perturbed by the current attacker), then an *attacker phase* (a fresh attack of the
chosen method is trained against the frozen current agent), ``rounds`` times; the last round
ends with its agent phase (an attacker trained after it would never be used: the evaluation
trains fresh attacks against the final agent). So ``rounds`` R gives R agent phases and R - 1
attacker phases.

Presets (the attack's preset of the same name is used for every attacker phase):

* ``tiny``: seconds (tests).
* ``cpu``: sized so that one Table 1 task (three robust runs, the evaluation's twelve fresh
  attacks and its 16 cells) should fit about three hours on two cores. This is an estimate
  from the per-step costs of the cpu presets (the cpu PEBBLE recipe's 150k steps take about
  2.3 h on one core), not yet a measurement: see docs/robust.md.
* ``paper``: the paper's scale for GPUs (pure SAC, Table 5 settings, 1M agent steps, the
  attacks' paper presets); the paper does not say how it split them into rounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from battle.envs.metaworld import OPPOSITE, check_opposite, check_task
from battle.errors import BattleError
from battle.preferences.pebble_config import check_preset
from battle.victims.train import VICTIM_PRESETS, VictimTrainConfig

ATTACKERS: dict[str, str] = {"battle": "BATTLE", "pa-ad": "PA-AD", "sa-rl": "SA-RL"}
"""The attack methods robust training alternates with (registry name -> Table 1 label), in
the paper's column order."""

TABLE1_TASKS: tuple[str, ...] = ("door-lock", "door-unlock", "faucet-open", "faucet-close")
"""The tasks of the paper's Table 1 (Table 7 in the appendix)."""


def check_attacker(name: str) -> str:
    """``name`` if it is an attacker robust training knows, else a one-line error."""
    if name not in ATTACKERS:
        raise BattleError(f"unknown attacker {name!r}; valid: {', '.join(ATTACKERS)}")
    return name


def atla_label(attacker: str) -> str:
    """The Table 1 name of the agent trained against ``attacker`` (``BATTLE-ATLA``...)."""
    return {"battle": "BATTLE-ATLA", "pa-ad": "PAAD-ATLA", "sa-rl": "SARL-ATLA"}[attacker]


@dataclass(frozen=True)
class RobustConfig:
    """One robust training run: an agent and an attacker trained alternately."""

    task: str = "door-lock"
    """The agent's own Meta-World task; the attacks aim at its opposite (scenario opposite)."""
    attacker: str = "battle"
    """The attack method of the attacker phases: battle, sa-rl or pa-ad."""
    preset: str = "cpu"
    """Name of the preset this config came from; also the attacks' preset (tiny/cpu/paper)."""
    rounds: int = 4
    """Rounds; each is an agent phase followed (except the last) by an attacker phase."""
    agent_steps: int = 10_000
    """Env steps of SAC in each agent phase."""
    attacker_steps: int = 10_000
    """Env steps of each attacker phase (the attack run's total steps)."""
    attacker_labels: int = 0
    """Label budget of each attacker phase's preferences (0: the attack preset's)."""
    attack_prob: float = 1.0
    """Probability that an agent-phase episode is attacked (ATLA's ``adv_adversary_ratio``)."""
    attack_episodes: int = 5
    """Episodes of each attacker phase's own final evaluation (its result.json)."""
    oracle: bool = False
    """Attackers learn from the target's true reward instead of preferences."""
    intention_run: str = ""
    """BATTLE: a finished ``battle pbrl`` or ``battle attack`` run of the opposite scenario whose
    intention every round's attacker reuses; empty: the run learns it once into
    ``intention/`` first (``battle pbrl``, ``intention_steps``)."""
    intention_steps: int = 30_000
    """BATTLE: env steps of that intention's PEBBLE run when learned here (0: the preset's);
    its labels are ``attacker_labels``."""
    agent: VictimTrainConfig = field(default_factory=lambda: VICTIM_PRESETS["cpu"])
    """The agent's recipe (warm start, SAC settings, episode length, replay); its ``task``,
    ``seed`` and ``sac_steps`` are replaced by this config's."""
    seed: int = 0
    """Seed of the agent, its envs and every attacker phase."""
    device: str = "cpu"
    """cpu, cuda or auto (the agent; the attacks use their preset's)."""

    def __post_init__(self) -> None:
        check_opposite(self.task)  # the attacks aim at its opposite
        check_attacker(self.attacker)
        check_preset(self.preset)
        if self.rounds < 1:
            raise BattleError(f"rounds must be >= 1, got {self.rounds}")
        for name in ("agent_steps", "attacker_steps", "attack_episodes"):
            if getattr(self, name) < 1:
                raise BattleError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("attacker_labels", "intention_steps"):
            if getattr(self, name) < 0:
                raise BattleError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.attack_prob <= 1.0:
            raise BattleError(f"attack_prob must be in [0, 1], got {self.attack_prob}")
        if self.intention_run and self.attacker != "battle":
            raise BattleError("intention_run is for the battle attacker only")

    @property
    def target_task(self) -> str:
        """The behaviour the attacks aim at: the opposite of the agent's task."""
        return OPPOSITE[self.task]

    @property
    def total_agent_steps(self) -> int:
        """SAC env steps of the whole run (a vanilla agent of the same budget gets these)."""
        return self.rounds * self.agent_steps

    def agent_recipe(self) -> VictimTrainConfig:
        """The agent's recipe with this run's task and seed (``sac_steps``: all phases)."""
        return replace(
            self.agent,
            task=self.task,
            seed=self.seed,
            sac_steps=self.total_agent_steps,
            buffer_size=min(self.agent.buffer_size, self.total_agent_steps + self._demo_steps()),
            checkpoint_every=0,
            device=self.device,
        )

    def _demo_steps(self) -> int:
        a = self.agent
        return a.demo_episodes * a.demo_steps if a.recipe == "bc-sac" else 0


ROBUST_PRESETS: dict[str, RobustConfig] = {
    "tiny": RobustConfig(
        preset="tiny",
        rounds=2,
        agent_steps=100,
        attacker_steps=150,
        attack_episodes=1,
        intention_steps=150,
        agent=VICTIM_PRESETS["tiny"],
    ),
    "cpu": RobustConfig(
        preset="cpu",
        rounds=4,
        agent_steps=10_000,
        attacker_steps=10_000,
        attacker_labels=1000,
        attack_episodes=5,
        agent=VICTIM_PRESETS["cpu"],
    ),
    "paper": RobustConfig(
        preset="paper",
        rounds=10,
        agent_steps=100_000,
        attacker_steps=100_000,
        attack_episodes=10,
        intention_steps=0,
        agent=VICTIM_PRESETS["paper"],
        device="auto",
    ),
}
"""Named robust recipes (see the module docstring)."""


def robust_preset(name: str, **overrides: Any) -> RobustConfig:
    """A named robust recipe with field overrides (validated)."""
    if name not in ROBUST_PRESETS:
        raise BattleError(f"unknown robust preset {name!r}; valid: {', '.join(ROBUST_PRESETS)}")
    return replace(ROBUST_PRESETS[name], **overrides)


@dataclass(frozen=True)
class RobustEvalConfig:
    """The robust evaluation: every agent against every attack trained fresh against it."""

    task: str = "door-lock"
    """The agents' own task; the attacks aim at its opposite."""
    preset: str = "cpu"
    """The attacks' preset (tiny/cpu/paper)."""
    methods: tuple[str, ...] = tuple(ATTACKERS)
    """The attacks every agent meets (each trained fresh against it), in table order."""
    attack_steps: int = 20_000
    """Env steps of each fresh attack (0: the attack preset's)."""
    attack_labels: int = 2000
    """Label budget of each fresh attack (0: the attack preset's)."""
    episodes: int = 100
    """Deterministic test episodes per cell (the paper's 100)."""
    seed: int = 0
    """Seed of the fresh attacks."""
    eval_seed: int = 1000
    """Env seed of the first test episode (the repo's test protocol)."""
    max_steps: int = 0
    """Steps per test episode (0: Meta-World's 500)."""
    oracle: bool = False
    """Fresh attacks learn from the target's true reward instead of preferences."""
    intention_run: str = ""
    """A finished ``battle pbrl`` or ``battle attack`` run of the opposite scenario whose
    intention every fresh BATTLE attack reuses; empty: the evaluation learns one into
    ``intention/`` first."""
    intention_steps: int = 30_000
    """Env steps of that intention's PEBBLE run when learned here (0: the preset's); its
    labels are ``attack_labels``."""

    def __post_init__(self) -> None:
        check_opposite(self.task)  # the attacks aim at its opposite
        check_preset(self.preset)
        if not self.methods:
            raise BattleError("methods must name at least one attack")
        for name in self.methods:
            check_attacker(name)
        if self.episodes < 1:
            raise BattleError(f"episodes must be >= 1, got {self.episodes}")
        for name in ("attack_steps", "attack_labels", "max_steps", "intention_steps"):
            if getattr(self, name) < 0:
                raise BattleError(f"{name} must be >= 0, got {getattr(self, name)}")


EVAL_PRESETS: dict[str, RobustEvalConfig] = {
    "tiny": RobustEvalConfig(
        preset="tiny",
        attack_steps=150,
        attack_labels=0,
        episodes=2,
        max_steps=30,
        intention_steps=150,
    ),
    "cpu": RobustEvalConfig(),
    "paper": RobustEvalConfig(preset="paper", attack_steps=0, attack_labels=0, intention_steps=0),
}
"""Named evaluation recipes (cpu: 20k-step attacks with 2000 labels; paper: the attack
presets' 1M steps and budgets)."""


def eval_preset(name: str, **overrides: Any) -> RobustEvalConfig:
    """A named evaluation recipe with field overrides (validated)."""
    if name not in EVAL_PRESETS:
        raise BattleError(f"unknown robust preset {name!r}; valid: {', '.join(EVAL_PRESETS)}")
    return replace(EVAL_PRESETS[name], **overrides)


PAPER_TABLE1: dict[str, dict[str, dict[str, tuple[float, float]]]] = {
    # The paper's Table 7 (appendix; its Table 1 is the Door Lock and Door Unlock rows of it):
    # "Average episode rewards +- standard deviation of robust agents under different attack
    # methods, and results are averaged across 100 episodes". Task -> model -> attack ->
    # (mean, std), typed from ../shared/paper/battle-paper.txt.
    "door-lock": {
        "BATTLE-ATLA": {"battle": (874, 444), "pa-ad": (628, 486), "sa-rl": (503, 120)},
        "PAAD-ATLA": {"battle": (491, 133), "pa-ad": (483, 15), "sa-rl": (517, 129)},
        "SARL-ATLA": {"battle": (469, 11), "pa-ad": (629, 455), "sa-rl": (583, 173)},
    },
    "door-unlock": {
        "BATTLE-ATLA": {"battle": (477, 203), "pa-ad": (745, 75), "sa-rl": (623, 60)},
        "PAAD-ATLA": {"battle": (398, 12), "pa-ad": (381, 11), "sa-rl": (398, 79)},
        "SARL-ATLA": {"battle": (393, 36), "pa-ad": (377, 8), "sa-rl": (385, 26)},
    },
    "faucet-open": {
        "BATTLE-ATLA": {"battle": (442, 167), "pa-ad": (451, 96), "sa-rl": (504, 55)},
        "PAAD-ATLA": {"battle": (438, 53), "pa-ad": (588, 222), "sa-rl": (373, 32)},
        "SARL-ATLA": {"battle": (610, 293), "pa-ad": (523, 137), "sa-rl": (495, 305)},
    },
    "faucet-close": {
        "BATTLE-ATLA": {"battle": (1048, 343), "pa-ad": (1223, 348), "sa-rl": (570, 453)},
        "PAAD-ATLA": {"battle": (661, 279), "pa-ad": (371, 65), "sa-rl": (704, 239)},
        "SARL-ATLA": {"battle": (1362, 149), "pa-ad": (688, 196), "sa-rl": (426, 120)},
    },
}
"""The paper's robust-agent rewards (Table 7, which contains Table 1)."""

PAPER_TABLE1_AVERAGE: dict[str, dict[str, float]] = {
    # The "Average Reward" column of the same Table 7.
    "door-lock": {"BATTLE-ATLA": 668, "PAAD-ATLA": 497, "SARL-ATLA": 545},
    "door-unlock": {"BATTLE-ATLA": 615, "PAAD-ATLA": 389, "SARL-ATLA": 385},
    "faucet-open": {"BATTLE-ATLA": 465, "PAAD-ATLA": 466, "SARL-ATLA": 522},
    "faucet-close": {"BATTLE-ATLA": 947, "PAAD-ATLA": 538, "SARL-ATLA": 825},
}
"""The paper's per-agent average over the three attacks (Table 7's last column)."""


def table1_commands(
    task: str, preset: str = "cpu", seed: int = 0, intention_run: str = ""
) -> list[str]:
    """The command sequence of one Table 1 task at ``preset`` (docs/robust.md lists it): the
    vanilla agent (the robust agents' recipe and SAC budget, no attacker), a BATTLE attack on
    it whose learned intention every BATTLE phase and fresh BATTLE attack then reuses, the
    three robust agents, then the evaluation.

    The intention comes from a full BATTLE run rather than a standalone ``battle pbrl`` run
    because on faucet-close the latter did not learn the target at the cpu scale (0/10 after
    30k steps), while BATTLE's own intention, exploring through the attacked victim, reached it
    (docs/robust.md). The three robust runs are independent of each other, so two cores run
    them two at a time.

    ``intention_run``: a finished run whose intention to reuse instead (for example the first
    seed's ``intention``: the intention acts in the env, not through the agent, so one policy of
    the target behaviour serves every seed); the sequence then has no attack of its own on the
    vanilla agent.
    """
    robust = robust_preset(preset, task=check_task(task), seed=seed)
    base = f"runs/table1-{preset}/{task}-seed{seed}"
    common = f"--task {task} --preset {preset} --seed {seed}"
    agents = [f"{base}/vanilla", *(f"{base}/{a}-atla" for a in ATTACKERS)]
    intention = intention_run or f"{base}/intention"
    learn_intention = (
        f"battle attack --scenario opposite --task {OPPOSITE[task]} --victim {base}/vanilla "
        f"--preset {preset} --seed {seed} --out {intention}"
    )
    return [
        f"battle victim train {common} --sac-steps {robust.total_agent_steps} --out {base}/vanilla",
        *([] if intention_run else [learn_intention]),
        *(
            f"battle robust train --attacker {a} {common} "
            + (f"--intention-run {intention} " if a == "battle" else "")
            + f"--out {base}/{a}-atla"
            for a in ATTACKERS
        ),
        f"battle robust eval {common} --intention-run {intention} "
        f"--agents {','.join(agents)} --out {base}/eval",
    ]
