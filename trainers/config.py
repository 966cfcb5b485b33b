"""``TrainConfig``: everything ``s2r train`` does, saved as ``config.yaml`` in the run directory.

Sections: env, demos, policy, bc, ppo, eval. ``preset("quick")`` shrinks every budget so the
whole pipeline runs in minutes; ``--set a.b=value`` overrides any field (s2r.config)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from s2r.config import apply_overrides
from s2r.errors import S2RError


@dataclass
class EnvSection:
    tasks: list[str] = field(default_factory=lambda: ["PickCube"])
    robot: str = "panda"
    cameras: str = "stereo"
    rand: str = "L2"                     # randomisation level used for demos and PPO
    image_size: list[int] = field(default_factory=lambda: [128, 128])
    control_mode: str = "pd_ee_delta_pos"


@dataclass
class DemosSection:
    episodes: int = 400                  # per task (distinct scenes matter more than frames)
    workers: int = 2
    seed: int = 0                        # demo seeds are seed .. seed+n (eval seeds are disjoint)
    noise: float = 0.005                 # DART: executed = expert + N(0, noise) (labels stay clean)
    hold_steps: int = 10                 # steps recorded after success, holding it (success_at_end)
    dir: str = ""                        # "" = <runs root>/demos/<task>-<robot>-<rig>-<rand>-<HxW> (shared)


def _default_policy() -> dict[str, Any]:
    from s2r.config import to_dict
    from s2r.trainers.policies.chunk_vla.configuration import ChunkVLAConfig

    d = to_dict(ChunkVLAConfig())
    for k in ("cameras", "image_size", "proprio_dim", "action_dim", "privileged_dim"):
        d.pop(k)  # filled from the dataset
    return {"name": "chunk_vla", **d}


@dataclass
class BCSection:
    steps: int = 4000
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 200
    ema_decay: float = 0.995             # evaluation/PPO start from the EMA weights
    augment: bool = True
    shift_px: int = 6                    # random shift (pad + crop) in pixels
    color_jitter: float = 0.2            # brightness/contrast/saturation amplitude
    ckpt_every: int = 500
    log_every: int = 25
    threads: int = 1                     # >1 oversubscribes a shared CPU (OpenMP spin-waits)


@dataclass
class PPOSection:
    enabled: bool = True
    total_frames: int = 576000           # env steps: 144 batches of 4000, with a snapshot every 48 chosen on
                                         # validation: from one checkpoint 192k tied imitation and 576k raised
                                         # L2+actuation 80.0 -> 85.4 % (L2 97.0 -> 94.0 %); in the next default run the
                                         # later snapshots fell below imitation and b0048 shipped (docs/training.md)
    transfer: str = "actuation"          # transfer randomization while collecting (none, all, or a comma list
                                         # of physics, actuation, sensor): PPO sees what the demos lack. Under
                                         # actuation (0-2 steps of latency) one run raised L2+actuation 78.6 ->
                                         # 83.6 %, its repeat ended at 76.8 %, others tied (docs/training.md)
    critic_transfer: bool = True         # with transfer on, the critic also reads the episode's draw (latency,
                                         # noise, masses): an unobserved 2-step latency halves success, and a
                                         # critic blind to it credits that to the actions
    replay_probe: int = 0                # before PPO, run the imitation policy on this many training seeds;
                                         # PPO then replays the seeds it failed on (0 = off)
    replay_prob: float = 0.5             # share of PPO episodes that replay a failed seed
    replay_seed_offset: int = 2_000_000  # probe seeds: offset + i (disjoint from demo and eval seeds)
    group_size: int = 4                  # > 1: each worker plays every episode seed this many times in a row and
                                         # each decision's advantage is centred on the same decision of the
                                         # seed's other episodes (same scene, draw and noise: they differ only
                                         # by the exploration noise); 1 = plain GAE advantages. Whole groups per
                                         # batch need frames_per_batch / workers to be a multiple of group_size x
                                         # episode steps (4000 / 2 = 5 x 4 x 100 for PickCube); otherwise a split
                                         # group is centred on the episodes in the batch (grouped_frac shows it)
    reward: str = "final"                # what PPO maximises: 1 at an episode's last step if it ends in success
                                         # (success_at_end; with seed groups it raised L2+actuation 79.6 -> 83.2 %
                                         # in two runs, docs/training.md "Seed groups and the final reward"), or
                                         # "sparse": 1 per step in success (ties with imitation in every run), or
                                         # "normalized_dense" (ManiSkill's shaped reward / 5: PPO traded success
                                         # for speed with it, 97.6 -> 95.2 % at L2; docs/training.md)
    through_success: bool = True         # episodes run to the time limit: holding success is rewarded
    frames_per_batch: int = 4000         # 40 episodes per update: advantages normalised over 4 episodes made
                                         # PPO a random walk (docs/training.md, "Larger PPO batches"); 12000
                                         # (480k frames) tied imitation too, at +28 min wall and +2.1 GiB RSS
    workers: int = 2                     # collector worker processes (1 torch thread each)
    seed: int = 0                        # seeds the collector's episodes, the exploration noise and the
                                         # minibatch order; repeat a run with another seed to see PPO's spread
                                         # (two unseeded runs of one setting ended 6.8 points apart)
    epochs: int = 4
    minibatch: int = 1000
    lr: float = 3e-5                     # actor (fine-tuning: small)
    critic_lr: float = 1e-3
    latency_lr: float = 3e-3             # the policy's latency input (policy.latency_levels), zero after
                                         # imitation: at 3e-4 its rows reached norm 0.06 in a run, at 3e-3 0.4-0.6
    critic_warmup_batches: int = 2       # first batches train the critic only
    gamma: float = 0.99                  # per env step: the value spans the 100-step episode (0.95 discounted
    lmbda: float = 0.95                  # a drop 20 steps ahead to a third, and PPO broke 14 of 500 seeds)
    clip: float = 0.2
    entropy_coef: float = 0.0
    init_log_std: float = -2.0           # log std of the exploration noise, in normalised action units
                                         # (at -1.0 the training episodes of a 97.6 % policy succeeded 77-80 %,
                                         # at -2.0 97 %: PPO sees the states it is evaluated in; docs/training.md)
    target_kl: float = 0.05              # stop the actor's epochs of a batch once approx. KL exceeds this
    adaptive_lr: bool = False            # True: after each batch the actor's lr is divided by 1.5 if the batch
                                         # moved KL above 2 x target_kl, multiplied by 1.5 below half of it
                                         # (off: it tied imitation, runs R1 and R2 in docs/training.md)
    lr_schedule: str = "linear"          # the policy's learning rates (actor, latency, points; not the critic's)
                                         # fall linearly to 0 at total_frames, so late batches move the policy less.
                                         # From one imitation checkpoint the three snapshots scored 78.5 / 79.5 /
                                         # 81.5 % on validation (constant: 80.0 / 75.0 / 67.5 %) and L2+actuation rose
                                         # 75.0 -> 79.2 % on held-out seeds (p = 0.02; constant 76.6 %, p = 0.37); the
                                         # next default run raised it 75.8 -> 83.4 % (p = 1e-5) and held L2 at 97.0 %.
                                         # "constant" keeps ppo.lr throughout (docs/training.md)
    lr_min: float = 1e-7                 # bounds of the adaptive actor lr
    lr_max: float = 3e-4
    critic_time: bool = False            # True: the critic reads the share of the episode left and an episode's
                                         # end is final for GAE (its explained variance 0.84 against ~0.001)
    reward_scale: float = 1.0            # rewards x this for PPO (RewardScaling; 0.01 makes returns O(1))
    critic_full_epochs: bool = False     # True: the critic still fits all epochs after the actor's KL stop.
                                         # The three off: from one checkpoint, on they lowered L2+actuation
                                         # (82.2 -> 78.8 % at_end), off it tied (81.6 %); off, from another,
                                         # one run raised it and its repeat did not (docs/training.md)
    bc_coef: float = 1.0                 # weight of ||actor - frozen imitation policy||², decays linearly
    bc_decay_frames: int = 48000         # ... to 0 over this many frames (at 12k, PPO once drifted from a
                                         # 95 % imitation policy to 86 % at L2; docs/training.md)
    points_coef: float = 0.0             # > 0: the object-point losses (simulator labels of every rollout frame)
                                         # keep training the policy's perception during PPO, at points_lr
    points_lr: float = 1e-4
    max_grad_norm: float = 0.5
    freeze_encoder: bool = True          # fine-tune fusion + head only (CPU budget)
    ckpt_every: int = 1                  # batches
    snapshots: int = 3                   # > 0: keep this many policy snapshots, evenly spaced over PPO's batches (the
                                         # last batch's among them), and the select stage makes the one best on
                                         # validation seeds PPO's result; 0 = the last batch's policy. Three over 144
                                         # batches scored 79.5 / 88.0 / 80.0 % on validation and the pick held on
                                         # held-out seeds; six over 48 tied imitation in two runs (docs/training.md)
    threads: int = 1                     # >1 oversubscribes a shared CPU (OpenMP spin-waits)


@dataclass
class EvalSection:
    # levels, and conditions with transfer randomization: L2+actuation is where PPO (ppo.transfer) adds most
    levels: list[str] = field(default_factory=lambda: ["L0", "L1", "L2", "L3", "L2+actuation"])
    episodes: int = 100                  # per level
    seed_offset: int = 1_000_000         # held-out seeds: seed_offset + i, disjoint from demo seeds
    workers: int = 2
    execute_steps: int = 4               # PPO policy: actions executed per chunk, in PPO training too (each
                                         # PPO decision is that many chunk actions; 1 = re-plan every step)
    compensate_latency: bool = False     # PPO policy: with the episode's action latency L known (obs
                                         # action_latency; s2r export --latency), each chunk executes from
                                         # its L-th action, in PPO training too. Off: it raised success_once
                                         # but, from 2 of 3 imitation checkpoints, lowered success_at_end
                                         # below imitation's (docs/training.md, "told and compensated")
    bc_compensate_latency: bool = False  # imitation policy: the same; off, as the demos have no latency and
                                         # it cut one imitation policy's success_at_end by 22 points
    bc_execute_steps: int = 4            # imitation policy: commit to this many actions of each chunk
    # (as ACT executes chunks: re-planning every step, the first action at the cube stays "open"
    # and the arm stalls; 20 L2 seeds: 0 % success at 1, 55 % at 4, 40 % at 8, 45 % at 16)
    select_episodes: int = 200           # validation seeds per task choosing the shipped policy (and PPO's
                                         # snapshot, ppo.snapshots); 0 = no selection: PPO if it ran
    select_levels: list[str] = field(default_factory=list)  # conditions the selection validates in, weighed
                                         # alike; [] = PPO's condition and the training level (L2+actuation, L2):
                                         # a pick on L2+actuation alone raised it 80.0 -> 85.4 % and lowered L2
                                         # 97.0 -> 94.0 % on held-out seeds (docs/training.md)
    select_seed_offset: int = 3_000_000  # validation seeds: offset + i (disjoint from demo, eval, probe seeds)
    videos: int = 3                      # rollout mp4s per evaluated stage (at the training level)
    stages: list[str] = field(default_factory=lambda: ["bc", "ppo"])

    def execute_for(self, stage: str) -> int:
        """Actions executed per chunk by a checkpoint of ``stage`` ("bc" or "ppo")."""
        return self.bc_execute_steps if stage == "bc" else self.execute_steps

    def compensate_for(self, stage: str) -> bool:
        """Whether a checkpoint of ``stage`` ("bc" or "ppo") executes each chunk from the episode's
        action latency on."""
        return self.bc_compensate_latency if stage == "bc" else self.compensate_latency


@dataclass
class TrainConfig:
    env: EnvSection = field(default_factory=EnvSection)
    demos: DemosSection = field(default_factory=DemosSection)
    policy: dict[str, Any] = field(default_factory=_default_policy)
    bc: BCSection = field(default_factory=BCSection)
    ppo: PPOSection = field(default_factory=PPOSection)
    eval: EvalSection = field(default_factory=EvalSection)
    seed: int = 0
    preset: str = "default"


QUICK = [
    "demos.episodes=6", "bc.steps=150", "bc.batch_size=16", "bc.warmup_steps=20", "bc.ckpt_every=50",
    "bc.log_every=10", "ppo.total_frames=200", "ppo.frames_per_batch=100", "ppo.minibatch=20",
    "ppo.epochs=2", "ppo.critic_warmup_batches=1", "ppo.bc_decay_frames=200",
    "ppo.group_size=1",  # a 100-frame batch holds no whole episode to compare
    "eval.episodes=4", "eval.videos=1", "eval.select_episodes=4",
]
PRESETS = {"default": [], "quick": QUICK}
PPO_REWARDS = ("normalized_dense", "sparse", "final")
LR_SCHEDULES = ("constant", "linear")


def ppo_batches(ppo: PPOSection) -> int:
    """PPO's updates: ``total_frames`` in batches of ``frames_per_batch`` (the last may be short)."""
    return -(-ppo.total_frames // ppo.frames_per_batch)


def migrate_run_config(data: dict[str, Any]) -> dict[str, Any]:
    """The config of a run made by an older version, in today's keys: ``ppo.snapshot_every`` (batches
    between snapshots, before code that counts them as ``ppo.snapshots``) becomes that count."""
    ppo = dict(data.get("ppo") or {})
    if "snapshot_every" in ppo:
        every = int(ppo.pop("snapshot_every"))
        budget = {k: int(ppo[k]) for k in ("total_frames", "frames_per_batch") if k in ppo}
        batches = ppo_batches(dataclasses.replace(PPOSection(), **budget))
        ppo["snapshots"] = -(-batches // every) if every > 0 else 0
        data = {**data, "ppo": ppo}
    return data


def make_config(preset: str = "default", overrides: list[str] | None = None, **env: Any) -> TrainConfig:
    """Preset, then env fields (from CLI flags), then ``a.b=value`` overrides."""
    if preset not in PRESETS:
        from s2r.errors import unknown_name

        raise unknown_name("preset", preset, PRESETS)
    cfg = apply_overrides(TrainConfig(preset=preset), PRESETS[preset])
    env_fields = {k: v for k, v in env.items() if v is not None}
    if env_fields:
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, **env_fields))
    cfg = apply_overrides(cfg, list(overrides or []))
    if cfg.preset == "quick" and not any(o.startswith("eval.levels") for o in overrides or []):
        cfg.eval.levels = [cfg.env.rand]
    validate(cfg)
    return cfg


def _check_seed_ranges(cfg: TrainConfig) -> None:
    """Held-out evaluation, PPO's replay probe and the validation seeds must not share a seed:
    PPO would train on held-out episodes, or the shipped policy be chosen on them."""
    ranges = {"eval.seed_offset": (cfg.eval.seed_offset, cfg.eval.episodes),
              "ppo.replay_seed_offset": (cfg.ppo.replay_seed_offset, cfg.ppo.replay_probe),
              "eval.select_seed_offset": (cfg.eval.select_seed_offset, cfg.eval.select_episodes)}
    names = [k for k, (_, n) in ranges.items() if n > 0]
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            (sa, na), (sb, nb) = ranges[a], ranges[b]
            if sa < sb + nb and sb < sa + na:
                raise S2RError(f"{a} ({sa}, {na} seeds) overlaps {b} ({sb}, {nb} seeds): held-out evaluation, "
                               "PPO's replay probe and the validation seeds that choose the shipped policy "
                               "must use disjoint seeds; move one offset.")


def validate(cfg: TrainConfig) -> None:
    if not cfg.env.tasks:
        raise S2RError("No task given: pass --env TASK (e.g. --env PickCube).")
    for s in cfg.eval.stages:
        if s not in ("bc", "ppo"):
            raise S2RError(f"eval.stages: unknown stage {s!r}; accepted: bc, ppo.")
    from s2r.domain_rand.transfer import parse_transfer, split_condition

    parse_transfer(cfg.ppo.transfer)
    if cfg.ppo.reward not in PPO_REWARDS:
        raise S2RError(f"ppo.reward: unknown reward {cfg.ppo.reward!r}; accepted: {', '.join(PPO_REWARDS)} "
                       "(normalized_dense: ManiSkill's shaped reward divided by its maximum; sparse: 1 per step "
                       "in success, -1 per step in a failure state; final: 1 at an episode's last step if it ends in success, "
                       "which is success_at_end).")
    for lv in cfg.eval.levels + cfg.eval.select_levels:
        split_condition(lv)
    if not 0.0 <= cfg.ppo.replay_prob <= 1.0 or cfg.ppo.replay_probe < 0:
        raise S2RError(f"ppo.replay_prob must lie in [0, 1] and ppo.replay_probe be >= 0, got "
                       f"{cfg.ppo.replay_prob} and {cfg.ppo.replay_probe}.")
    _check_seed_ranges(cfg)
    if not cfg.ppo.reward_scale > 0:
        raise S2RError(f"ppo.reward_scale must be > 0 (it scales PPO's rewards for the critic), got "
                       f"{cfg.ppo.reward_scale}.")
    if not 0 < cfg.ppo.lr_min <= cfg.ppo.lr_max:
        raise S2RError(f"ppo.lr_min and ppo.lr_max bound the adaptive actor learning rate and need "
                       f"0 < lr_min <= lr_max, got {cfg.ppo.lr_min} and {cfg.ppo.lr_max}.")
    if cfg.ppo.lr_schedule not in LR_SCHEDULES:
        raise S2RError(f"ppo.lr_schedule: unknown schedule {cfg.ppo.lr_schedule!r}; accepted: "
                       f"{', '.join(LR_SCHEDULES)} (constant: the configured rates throughout; linear: the "
                       "policy's rates fall linearly to 0 at ppo.total_frames).")
    if cfg.ppo.lr_schedule != "constant" and cfg.ppo.adaptive_lr:
        raise S2RError("ppo.adaptive_lr and ppo.lr_schedule both set the actor's learning rate; use one "
                       "(ppo.adaptive_lr=false, or ppo.lr_schedule=constant).")
    if cfg.ppo.snapshots < 0:
        raise S2RError(f"ppo.snapshots counts the policy snapshots PPO keeps for the select stage and must be "
                       f">= 0 (0 = keep only the last batch's policy), got {cfg.ppo.snapshots}.")
    if cfg.ppo.group_size < 1:
        raise S2RError(f"ppo.group_size must be >= 1 (1 = off), got {cfg.ppo.group_size}.")
    if cfg.ppo.frames_per_batch % cfg.ppo.minibatch:
        raise S2RError("ppo.frames_per_batch must be a multiple of ppo.minibatch.")
    for name in ("execute_steps", "bc_execute_steps"):
        if not 1 <= getattr(cfg.eval, name) <= int(cfg.policy.get("chunk", 16)):
            raise S2RError(f"eval.{name} must be between 1 and policy.chunk ({cfg.policy.get('chunk', 16)}), "
                           f"got {getattr(cfg.eval, name)}.")
    k = cfg.eval.execute_steps  # PPO decides every k env steps; its budgets are in env steps
    if cfg.ppo.enabled and (cfg.ppo.frames_per_batch % k or cfg.ppo.minibatch % k):
        raise S2RError(f"ppo.frames_per_batch ({cfg.ppo.frames_per_batch}) and ppo.minibatch "
                       f"({cfg.ppo.minibatch}) count env steps and must be multiples of eval.execute_steps "
                       f"({k}, the chunk actions of each PPO decision).")
