"""PPO fine-tuning of an imitation policy with TorchRL.

* Collection: ``MultiSyncCollector`` over worker processes (one torch thread each), each running
  the TorchRL env of the task plus a ``UnaryTransform`` that adds the instruction embedding.
* Actor: ``ProbabilisticActor`` whose Normal mean is the first ``execute`` actions of the policy's
  predicted chunk (env units, concatenated) and whose std is a learned per-dimension parameter
  (normalised units, shared by the k actions). With the flow-matching head (``policy.head=flow``)
  the mean is its denoised chunk: deterministic Euler integration from zero noise, differentiable
  end to end ("Gaussian on the denoised chunk"; docs/policy-modules.md). Each env step executes those k actions in order
  (``ExecuteChunk``), so PPO fine-tunes the policy the way it is evaluated and deployed;
  ``gamma`` and ``lmbda`` stay per env step (raised to the power k per decision), and the frame
  budgets count env steps. The actor reads the collected TensorDict by name (``actor_inputs``).
* What PPO needs of the policy: ``config`` (cameras, use_depth, chunk, action_dim, proprio_dim,
  lang_dim), ``predict_chunk(batch)``, ``unnormalize_action``, ``action_std``,
  ``encoder_parameters()`` (frozen with ``ppo.freeze_encoder``), ``latency_parameters()`` (their
  own learning rate, ``ppo.latency_lr``) and ``reads_latency()`` (ChunkVLA documents them).
* Critic: ``ValueOperator`` on privileged simulator state + proprio + the instruction embedding
  (never deployed); several tasks share it with their privileged vectors zero-padded to the longest.
* Loss: ``ClipPPOLoss`` + ``GAE``, plus ``bc_coef * ||mean - mean_imitation||²`` (normalised
  action units) toward the frozen imitation policy, decaying linearly to 0 over ``bc_decay_frames``.
  The optimizer's parameter groups are named (``make_optimizer``: actor, critic, latency).
* Episodes run through success to the time limit (``through_success``, default): the success
  reward keeps coming while the goal state is held, so PPO learns to stay (success_at_end).
  With ``through_success=False`` success ends an episode and, for the value target, is treated
  like a time limit (bootstrap), so reaching success is not taught to lose future reward.
"""
from __future__ import annotations

import contextlib
import copy
import functools
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import torch
import torch.nn as nn
from tensordict import NestedKey, TensorDict
from tensordict.nn import TensorDictModule
from torch import Tensor

from s2r.io import load_torch, save_torch_atomic
from s2r.trainers.batching import executed_actions, obs_to_batch
from s2r.trainers.processes import use_worker_context_globally


class LangLookup:
    """instruction_id → MiniLM embedding row (picklable, for ``UnaryTransform``)."""

    def __init__(self, table: Tensor) -> None:
        self.table = table.float().clone()

    def __call__(self, ids: Tensor) -> Tensor:
        if ids.shape[-1:] == (1,):  # GymWrapper stores the scalar id as shape [1]
            ids = ids[..., 0]
        return self.table[ids.long().clamp(0, self.table.shape[0] - 1)]


class TimeLeft:
    """``step_count`` (decisions taken) → share of the episode's decisions still to come (picklable,
    for ``UnaryTransform``). Episodes run to a fixed time limit, so the value to go depends on the
    time left as much as on the state; a critic without it cannot fit (explained variance ~0)."""

    def __init__(self, decisions: int) -> None:
        self.decisions = max(1, int(decisions))

    def __call__(self, step_count: Tensor) -> Tensor:
        return 1.0 - step_count.float() / self.decisions


def instruction_table(task: str) -> Tensor:
    from s2r.envs import TASKS
    from s2r.language import embed_instructions

    return embed_instructions(list(TASKS.get(task).INSTRUCTIONS))


class PadTo:
    """Zero-pads the last dim to ``size`` (picklable, for ``UnaryTransform``): tasks with different
    privileged layouts then feed one critic."""

    def __init__(self, size: int) -> None:
        self.size = int(size)

    def __call__(self, x: Tensor) -> Tensor:
        pad = self.size - x.shape[-1]
        return torch.nn.functional.pad(x, (0, pad)) if pad > 0 else x


def make_ppo_env(task: str, env_kwargs: dict[str, Any], rand: str, lang_table: Tensor,
                 through_success: bool = True, privileged_dim: int = 0, execute: int = 1,
                 transfer_draw: bool = False, time_left: bool = False, reward_scale: float = 1.0):
    """One worker's env: the task's TorchRL env + the instruction embedding under ``lang``
    (+ ``privileged`` zero-padded to ``privileged_dim`` when tasks of different layouts share the
    critic). ``through_success``: episodes run to the time limit, so holding the goal is rewarded.
    ``env_kwargs["transfer"]``: transfer randomization groups (``parse_transfer``) for collection;
    ``env_kwargs["seed_pool"]`` / ``["replay_prob"]``: episode seeds to replay (``SeedReplay``);
    ``env_kwargs["reward_mode"]``: the reward PPO maximises (ManiSkill's reward modes);
    ``env_kwargs["seed_repeat"]``: each episode seed is played that many times (``ppo.group_size``).
    ``transfer_draw``: outputs carry the episode's transfer draw for the critic; ``time_left``: the
    share of the episode still to come (``TimeLeft``); ``reward_scale``: rewards times this
    (``RewardScaling``), so the critic's targets are O(1)."""
    torch.set_num_threads(1)
    from torchrl.envs.transforms import RewardScaling, UnaryTransform

    from s2r.envs import TASKS
    from s2r.envs.torchrl_env import make_torchrl_env
    from s2r.trainers.config import PPOSection

    env = make_torchrl_env(task, env_kwargs["robot"], env_kwargs["cameras"], rand,
                           image_size=tuple(env_kwargs["image_size"]),
                           control_mode=env_kwargs["control_mode"], transfer=env_kwargs.get("transfer"),
                           terminate_on_success=not through_success, execute_steps=execute,
                           seed_pool=env_kwargs.get("seed_pool"), replay_prob=env_kwargs.get("replay_prob", 0.0),
                           reward_mode=env_reward_mode(env_kwargs.get("reward_mode", PPOSection.reward)), transfer_draw=transfer_draw,
                           seed_repeat=int(env_kwargs.get("seed_repeat", 1)),
                           backgrounds=env_kwargs.get("backgrounds") or None)
    env = env.append_transform(UnaryTransform(in_keys=["instruction_id"], out_keys=["lang"],
                                              fn=LangLookup(lang_table)))
    if time_left:
        decisions = -(-TASKS.get(task).EPISODE_STEPS // max(1, int(execute)))
        env = env.append_transform(UnaryTransform(in_keys=["step_count"], out_keys=["time_left"],
                                                  fn=TimeLeft(decisions)))
    if reward_scale != 1.0:
        env = env.append_transform(RewardScaling(loc=0.0, scale=float(reward_scale)))
    own = int(env.observation_spec["privileged"].shape[-1])
    if privileged_dim > own:
        env = env.append_transform(UnaryTransform(in_keys=["privileged"], out_keys=["privileged"],
                                                  fn=PadTo(privileged_dim)))
    return env


CAMERA_FIELDS = ("rgb", "intrinsic", "extrinsic")  # each camera's entries in the collected TensorDict


def actor_inputs(policy: nn.Module, compensate: bool = False) -> dict[str, NestedKey]:
    """The actor's inputs, {argument name: collected TensorDict key}: each camera's tensors
    (``<camera>.<field>``), proprio, the instruction embedding and, when the policy is told the
    latency (``policy.reads_latency()``) or the executed actions start at it (``compensate``), the
    episode's ``action_latency``."""
    cfg = policy.config
    fields = CAMERA_FIELDS + (("depth",) if cfg.use_depth else ())
    inputs: dict[str, NestedKey] = {f"{c}.{f}": ("cameras", c, f) for c in cfg.cameras for f in fields}
    inputs.update(proprio="proprio", lang="lang")
    if compensate or policy.reads_latency():
        inputs["action_latency"] = "action_latency"
    return inputs


class ChunkActorMean(nn.Module):
    """The actor's observations by name (``actor_inputs``) → (loc, scale) in env units, plus
    ``loc_norm`` (normalised units)."""

    def __init__(self, policy: nn.Module, init_log_std: float, execute: int = 1, compensate: bool = False) -> None:
        super().__init__()
        self.policy = policy
        self.execute = int(execute)
        self.compensate = bool(compensate)  # execute each chunk from the told latency on (eval.compensate_latency)
        cfg = policy.config
        self.cameras, self.depth = list(cfg.cameras), bool(cfg.use_depth)
        self.log_std = nn.Parameter(torch.full((cfg.action_dim,), float(init_log_std)))
        self._seen: list[Tensor] | None = None

    @contextlib.contextmanager
    def recording(self):
        """Keep every ``loc_norm`` computed inside the block (with its graph), so the PPO update
        reuses the forward pass ClipPPOLoss made for the imitation term instead of running the
        actor a second time on the same minibatch."""
        self._seen = []
        try:
            yield self._seen
        finally:
            self._seen = None

    def batch_from(self, obs: dict[str, Tensor]) -> tuple[dict[str, Tensor], torch.Size]:
        """Named observations (any leading dims, or none) → the policy's batch dict (leading dims
        flattened; ``trainers.batching.obs_to_batch``) and those leading dims."""
        lead = obs["proprio"].shape[:-1]
        flat = {k: v.reshape(-1, *v.shape[len(lead):]) for k, v in obs.items()}
        nested: dict[str, Any] = {"cameras": {c: {} for c in self.cameras}, "proprio": flat["proprio"]}
        for name, x in flat.items():
            cam, _, field = name.partition(".")
            if field:
                nested["cameras"][cam][field] = x
        if "action_latency" in flat:
            nested["action_latency"] = flat["action_latency"].reshape(-1, 1)
        return obs_to_batch(nested, self.cameras, flat["lang"], depth=self.depth), lead

    def forward(self, **obs: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        b, lead = self.batch_from(obs)
        latency = b.get("action_latency") if self.compensate else None
        chunk = executed_actions(self.policy.predict_chunk(b), self.execute, latency)  # [B, k, A] normalised
        loc_norm = chunk.flatten(1)
        loc = self.policy.unnormalize_action(chunk).flatten(1)
        scale = (self.log_std.exp() * self.policy.action_std).repeat(self.execute).expand_as(loc)
        if self._seen is not None:
            self._seen.append(loc_norm)
        return tuple(x.reshape(*lead, x.shape[-1]) for x in (loc_norm, loc, scale))


def actor_mean_module(policy: nn.Module, init_log_std: float, execute: int = 1,
                      compensate: bool = False) -> TensorDictModule:
    """``ChunkActorMean`` reading the collected TensorDict by name, writing loc_norm, loc, scale."""
    return TensorDictModule(ChunkActorMean(policy, init_log_std, execute, compensate),
                            in_keys=actor_inputs(policy, compensate), out_keys=["loc_norm", "loc", "scale"])


def make_actor(policy: nn.Module, init_log_std: float, execute: int = 1, compensate: bool = False):
    """(ProbabilisticActor, its mean TensorDictModule); actions are ``execute`` chunk steps (from the
    told latency on with ``compensate``)."""
    from torchrl.modules import IndependentNormal, ProbabilisticActor

    module = actor_mean_module(policy, init_log_std, execute, compensate)
    actor = ProbabilisticActor(module, in_keys=["loc", "scale"], distribution_class=IndependentNormal,
                               return_log_prob=True)
    return actor, module


def make_critic(in_dim: int, hidden: int = 256, keys: tuple[str, ...] = ("privileged", "proprio", "lang")):
    """Value of ``keys``: privileged state, proprio, the instruction embedding (it tells the tasks
    apart when several share the critic), the time left (``ppo.critic_time``) and, with
    ``ppo.transfer``, the episode's transfer draw."""
    from torchrl.modules import MLP, ValueOperator

    mlp = MLP(in_features=in_dim, out_features=1, num_cells=[hidden, hidden], activation_class=nn.Tanh)
    return ValueOperator(mlp, in_keys=list(keys))


def critic_keys(cfg, transfer: Any, ckpt: dict | None, without_lang: int) -> tuple[str, ...]:
    """What the critic reads: a checkpoint's own list; a checkpoint from before the list was saved
    has no transfer draw, and its first layer's width says whether it reads the embedding.
    ``transfer``: the groups the workers collect under (``ppo.transfer``)."""
    if ckpt is not None and "critic_keys" in ckpt:
        return tuple(ckpt["critic_keys"])
    if ckpt is not None:
        first = next(v for k, v in ckpt["critic"].items() if k.endswith("weight"))
        return ("privileged", "proprio") + (("lang",) if int(first.shape[1]) != without_lang else ())
    from s2r.domain_rand.transfer import parse_transfer

    sees = cfg.critic_transfer and bool(parse_transfer(transfer).groups())
    return (("privileged", "proprio", "lang") + (("time_left",) if cfg.critic_time else ())
            + (("transfer_draw",) if sees else ()))


def env_reward_mode(reward: str) -> str:
    """The workers' ManiSkill reward mode for ``ppo.reward``: ``final`` is computed in the update
    from the collected success flags (``final_reward``), so its envs run the sparse one."""
    return "sparse" if reward == "final" else reward


def final_reward(data: TensorDict) -> Tensor:
    """1 at each episode's last step if it ends in success (success_at_end), else 0."""
    nxt = data.get("next")
    return (nxt.get("success").reshape(nxt.get("done").shape) & nxt.get("done")).to(nxt.get("reward").dtype)


def group_centered(adv: Tensor, seed: Tensor, step: Tensor) -> tuple[Tensor, float]:
    """Each decision's advantage minus the mean advantage of the same decision (``step``) in the
    other episodes of its seed (leave-one-out), for rows whose seed has other episodes in the
    batch; other rows keep theirs. Returns the advantages and the share of rows centred.

    Why: episodes of one seed share the scene, the transfer draw and the per-step noise, so they
    differ only by the exploration noise. The other episodes' advantages do not depend on this
    episode's action, so subtracting them keeps the policy gradient unbiased while removing what
    the seed decides (a 2-step latency halves success) and the critic did not predict (its
    explained variance stayed ~0.01): what is left is the effect of the action."""
    shape = adv.shape
    a = adv.reshape(-1).double()
    cell = torch.stack([seed.reshape(-1).long(), step.reshape(-1).long()], dim=1)
    _, idx = torch.unique(cell, dim=0, return_inverse=True)  # one index per (seed, decision)
    cells = int(idx.max()) + 1
    n = torch.zeros(cells, dtype=a.dtype).index_add_(0, idx, torch.ones_like(a))[idx]
    total = torch.zeros(cells, dtype=a.dtype).index_add_(0, idx, a)[idx]
    peers = n > 1
    out = torch.where(peers, a - (total - a) / (n - 1).clamp_min(1), a)
    return out.to(adv.dtype).reshape(shape), float(peers.double().mean())


def bc_weight(cfg, frames: int) -> float:
    if cfg.bc_decay_frames <= 0:
        return cfg.bc_coef
    return cfg.bc_coef * max(0.0, 1.0 - frames / cfg.bc_decay_frames)


def snapshot_interval(cfg) -> int:
    """Batches between policy snapshots: ``cfg.snapshots`` evenly spaced over PPO's batches, the
    last one a snapshot too (0: none)."""
    if cfg.snapshots <= 0:
        return 0
    from s2r.trainers.config import ppo_batches

    return -(-ppo_batches(cfg) // cfg.snapshots)


def lr_factor(cfg, frames: int) -> float:
    """The share of its configured rate each policy parameter group trains at after ``frames`` env
    steps (``ppo.lr_schedule``); a function of the frames done, so a resumed run continues it."""
    if cfg.lr_schedule == "linear":
        return max(0.0, 1.0 - frames / cfg.total_frames)
    return 1.0


def make_optimizer(cfg, policy: nn.Module, actor: nn.Module, critic: nn.Module) -> torch.optim.Optimizer:
    """AdamW over named parameter groups: ``actor`` (the policy's trainable parameters and the
    exploration std, at ``ppo.lr``), ``critic`` (``ppo.critic_lr``) and ``latency`` (the policy's
    latency input, ``policy.latency_parameters()``, zero after imitation: ``ppo.latency_lr``)."""
    latency = [p for p in policy.latency_parameters() if p.requires_grad]
    own = {id(p) for p in latency}
    groups = [{"name": "actor", "lr": cfg.lr,
               "params": [p for p in actor.parameters() if p.requires_grad and id(p) not in own]},
              {"name": "critic", "lr": cfg.critic_lr, "params": list(critic.parameters())}]
    if latency:
        groups.append({"name": "latency", "lr": cfg.latency_lr, "params": latency})
    return torch.optim.AdamW(groups, weight_decay=0.0)


def load_optimizer(opt: torch.optim.Optimizer, state: dict) -> None:
    """``opt``'s saved state; the group names are today's (a checkpoint from before groups were
    named holds them in the order ``make_optimizer`` makes them)."""
    names = [g["name"] for g in opt.param_groups]
    opt.load_state_dict(state)
    for g, name in zip(opt.param_groups, names):
        g["name"] = name


def param_group(opt: torch.optim.Optimizer, name: str) -> dict:
    """The optimizer's parameter group ``name`` (``make_optimizer``)."""
    return next(g for g in opt.param_groups if g["name"] == name)


def train_ppo(policy: nn.Module, cfg, env_cfg: dict[str, Any], tasks: list[str], rand: str,
              ckpt_path: Path, *, privileged_dim: int, log: Callable[[int, dict[str, float]], None],
              progress: bool = True, execute: int = 1,
              snapshot: Callable[[int, nn.Module], None] | None = None,
              compensate_latency: bool = False, ray: str = "") -> nn.Module:
    """Fine-tune ``policy`` (in place) with PPO; resumes from ``ckpt_path``. Returns the policy.
    ``execute``: chunk actions per decision (the evaluation's ``execute_steps`` for PPO).
    ``snapshot(batches, policy)`` is called every ``snapshot_interval(cfg)`` batches (never at 0) and
    after the last one, before that batch's checkpoint, so a resumed run never misses a snapshot.
    ``compensate_latency``: each decision's actions start at the told latency's index of the chunk,
    as the evaluation executes them (``eval.compensate_latency``). ``ray``: a Ray address; the
    workers are TorchRL ``RayCollector`` actors there (``trainers.distributed.ray_collector``)."""
    with warnings.catch_warnings():
        # TorchRL 0.15 defines its legacy weight updaters when torchrl.collectors is imported, and
        # each definition warns; s2r uses their successor (SharedMemWeightSyncScheme, below)
        warnings.filterwarnings("ignore", message=r"Creating \w+ which inherits from WeightUpdaterBase",
                                category=DeprecationWarning)
        from torchrl.collectors import MultiSyncCollector
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE
    from tqdm import tqdm

    torch.set_num_threads(cfg.threads)
    reference = copy.deepcopy(policy).eval()
    for p in reference.parameters():
        p.requires_grad_(False)
    # what PPO freezes, to give back after; parameters frozen by the policy itself (a pretrained
    # trunk, chunk_vla stereo.py) stay frozen
    frozen = [p for p in policy.encoder_parameters() if p.requires_grad] if cfg.freeze_encoder else []
    for p in frozen:
        p.requires_grad_(False)
    k = max(1, min(int(execute), policy.config.chunk))
    actor, actor_mean = make_actor(policy, cfg.init_log_std, k, compensate_latency)
    ck = load_torch(ckpt_path) if ckpt_path.is_file() else None
    from s2r.domain_rand.transfer import TRANSFER_DIM

    widths = {"privileged": privileged_dim, "proprio": policy.config.proprio_dim, "lang": policy.config.lang_dim,
              "time_left": 1, "transfer_draw": TRANSFER_DIM}
    ckeys = critic_keys(cfg, env_cfg.get("transfer"), ck, widths["privileged"] + widths["proprio"])
    critic = make_critic(sum(widths[key] for key in ckeys), keys=ckeys)
    loss_mod = ClipPPOLoss(actor, critic, clip_epsilon=cfg.clip, entropy_bonus=cfg.entropy_coef > 0,
                           entropy_coeff=cfg.entropy_coef or None, critic_coeff=1.0,
                           loss_critic_type="smooth_l1", normalize_advantage=True)
    # per-decision discounting of a k-step decision keeps the horizon in env steps
    gae = GAE(gamma=cfg.gamma ** k, lmbda=cfg.lmbda ** k, value_network=critic, average_gae=False)
    opt = make_optimizer(cfg, policy, actor, critic)
    base_lrs = {g["name"]: g["lr"] for g in opt.param_groups}  # ppo.lr_schedule scales these, all but the critic's
    frames, batches = 0, 0
    if ck is not None:
        actor.load_state_dict(ck["actor"])
        critic.load_state_dict(ck["critic"])
        load_optimizer(opt, ck["optimizer"])
        frames, batches = int(ck["frames"]), int(ck["batches"])
    if frames >= cfg.total_frames:
        return policy

    tables = {t: instruction_table(t) for t in tasks}
    # the reward PPO maximises and the seed repeats are PPO settings
    env_cfg = dict(env_cfg, reward_mode=cfg.reward, seed_repeat=cfg.group_size)
    env_fns = [functools.partial(make_ppo_env, tasks[i % len(tasks)], env_cfg, rand, tables[tasks[i % len(tasks)]],
                                 cfg.through_success, privileged_dim, k, "transfer_draw" in ckeys,
                                 "time_left" in ckeys, cfg.reward_scale)
               for i in range(cfg.workers)]
    remaining = cfg.total_frames - frames
    every = snapshot_interval(cfg)
    # the collector counts decisions; budgets are env steps (exact: episodes end on the time
    # limit, EPISODE_STEPS a multiple of k, unless a task's fail ends one inside a chunk)
    if ray:  # the same env factories and actor on TorchRL's RayCollector, seeded as the workers below
        from s2r.trainers import distributed

        distributed.connect(ray)
        collector = distributed.ray_collector(env_fns, actor, frames_per_batch=max(1, cfg.frames_per_batch // k),
                                              total_frames=-(-remaining // k))
    else:
        from torchrl.weight_update import SharedMemWeightSyncScheme

        # atomic: workers act with a private copy that changes only at update_policy_weights_()
        # TorchRL starts its workers with the global start method; forking this process (it runs
        # SAPIEN/OpenMP threads) deadlocks them, so they come from the preloaded forkserver.
        use_worker_context_globally()
        collector = MultiSyncCollector(env_fns, policy=actor, frames_per_batch=max(1, cfg.frames_per_batch // k),
                                       total_frames=-(-remaining // k), num_sub_threads=1, num_threads=cfg.threads,
                                       cat_results="stack",
                                       weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)})
    # seeded episodes, exploration noise and minibatch order: a rerun collects what the run did (a
    # resumed run reseeds with the frames done, so it differs from an uninterrupted one after that)
    collector.set_seed(cfg.seed + frames)
    torch.manual_seed(cfg.seed + frames)
    bar = tqdm(total=cfg.total_frames, initial=frames, desc="ppo", unit="frame", disable=not progress,
               dynamic_ncols=True)
    t_collect = time.time()
    try:
        for data in collector:
            collect_s = time.time() - t_collect
            n = data.numel() * k
            frames += n
            batches += 1
            if cfg.lr_schedule != "constant":
                for g in opt.param_groups:
                    g["lr"] = base_lrs[g["name"]] * (1.0 if g["name"] == "critic" else lr_factor(cfg, frames - n))
            stats = _update(data, actor_mean, critic, reference, loss_mod, gae, opt, cfg,
                            critic_only=batches <= cfg.critic_warmup_batches, bc_w=bc_weight(cfg, frames - n),
                            minibatch=max(1, cfg.minibatch // k), execute=k,
                            finite_horizon="time_left" in ckeys and cfg.through_success)
            stats["env_steps_per_s"] = n / max(collect_s, 1e-9)
            stats["lr_actor"] = float(param_group(opt, "actor")["lr"])
            collector.update_policy_weights_()
            log(frames, stats)
            bar.update(n)
            bar.set_postfix(reward=f"{stats['reward_mean']:.3f}", success=f"{stats['success_rate']:.2f}",
                            fps=f"{stats['env_steps_per_s']:.1f}")
            last = frames >= cfg.total_frames
            if snapshot is not None and every and (last or batches % every == 0):
                snapshot(batches, policy)
            if batches % cfg.ckpt_every == 0 or last:
                save_torch_atomic({"stage": "ppo", "frames": frames, "batches": batches,
                                   "actor": actor.state_dict(), "critic": critic.state_dict(),
                                   "critic_keys": list(ckeys),
                                   "optimizer": opt.state_dict()}, ckpt_path)
            t_collect = time.time()
    finally:
        bar.close()
        collector.shutdown()
    for p in frozen:
        p.requires_grad_(True)
    return policy


def _update(data: TensorDict, actor_mean, critic, reference, loss_mod, gae, opt, cfg, *, critic_only: bool,
            bc_w: float, minibatch: int, execute: int = 1, finite_horizon: bool = False) -> dict[str, float]:
    """One PPO update on a collected batch. ``finite_horizon``: the critic knows the time left and
    episodes end only at the time limit (or a task's fail), so an episode's end is final for GAE
    (nothing to bootstrap: the value there is 0); otherwise every end is bootstrapped through."""
    t0 = time.time()
    data = data.clone()
    if cfg.reward == "final":
        data.set(("next", "reward"), final_reward(data).reshape(data.get(("next", "reward")).shape))
    success = data.get(("next", "success")).float().reshape(-1)
    done = data.get(("next", "done")).reshape(-1)
    reward = data.get(("next", "reward")).reshape(-1)
    # Success is not a failure state: a time-blind critic bootstraps through every end (success,
    # time limit); a time-aware one treats the fixed time limit (or a task's fail) as final.
    ends = data.get(("next", "done")) if finite_horizon else torch.zeros_like(data.get(("next", "terminated")))
    data.set(("next", "terminated"), ends.clone())
    with torch.no_grad():
        gae(data)
        grouped = float("nan")
        if "episode_seed" in data.keys():
            adv, grouped = group_centered(data.get("advantage"), data.get("episode_seed"), data.get("step_count"))
            data.set("advantage", adv)  # value_target (GAE's) is unchanged: the critic fits returns
        flat = data.reshape(-1)
        # the imitation policy's actions, executed as the actor's are
        ref_mod = actor_mean_module(reference, 0.0, execute, actor_mean.module.compensate)
        ref = [ref_mod(flat[i:i + 100].select(*ref_mod.in_keys))["loc_norm"] for i in range(0, flat.numel(), 100)]
        flat.set("ref_loc_norm", torch.cat(ref))
    sums: dict[str, float] = {}
    critic_sums: dict[str, float] = {}  # the critic-only steps after the actor's KL stop
    n_mb, n_critic, stopped, kl_last = 0, 0, 0.0, 0.0
    params = [p for g in opt.param_groups for p in g["params"]]
    for _ in range(cfg.epochs):
        perm = torch.randperm(flat.numel())
        for i in range(0, flat.numel(), minibatch):
            mb = flat[perm[i:i + minibatch]]
            if stopped and cfg.critic_full_epochs:
                _critic_step(loss_mod, mb, opt, params, cfg.max_grad_norm, critic_sums)
                n_critic += 1
                continue
            if stopped:
                break
            with actor_mean.module.recording() as seen:
                out = loss_mod(mb)
            loss = out["loss_critic"]
            if not critic_only:
                loss = loss + out["loss_objective"] + out.get("loss_entropy", torch.zeros(()))
                if bc_w > 0:
                    # the loss's own forward pass on this minibatch (one, in row order); else a new one
                    loc_norm = (seen[0] if len(seen) == 1 and seen[0].shape[0] == mb.numel()
                                else actor_mean(mb.select(*actor_mean.in_keys))["loc_norm"])
                    bc = ((loc_norm - mb["ref_loc_norm"]) ** 2).mean()
                    loss = loss + bc_w * bc
                    sums["bc_term"] = sums.get("bc_term", 0.0) + float(bc.detach())
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            opt.step()
            for k in ("loss_objective", "loss_critic", "loss_entropy", "kl_approx", "clip_fraction",
                      "explained_variance"):
                if k in out.keys():
                    sums[k] = sums.get(k, 0.0) + float(out[k].detach().mean())
            n_mb += 1
            kl_last = float(out["kl_approx"].detach().mean())
            if not critic_only and kl_last > cfg.target_kl:
                stopped = 1.0  # early stop (as in CleanRL's target_kl): the policy moved enough
    stats = {k: v / max(n_mb, 1) for k, v in sums.items()}
    stats.update({f"{k}_after_stop": v / n_critic for k, v in critic_sums.items()})
    stats.update(reward_mean=float(reward.mean()) / execute / cfg.reward_scale, success_step_frac=float(success.mean()),
                 success_rate=float(success[done].mean()) if done.any() else float("nan"),
                 episodes_done=float(done.sum()), bc_weight=bc_w, update_s=time.time() - t0,
                 log_std=float(actor_mean.module.log_std.detach().mean()),
                 critic_only=float(critic_only), kl_stop=stopped, minibatches=float(n_mb),
                 critic_minibatches=float(n_mb + n_critic), kl_last=kl_last, grouped_frac=grouped)
    return stats


def _critic_step(loss_mod, mb: TensorDict, opt, params: list, max_grad_norm: float, sums: dict[str, float]) -> None:
    """One critic-only step (``ClipPPOLoss.loss_critic``) after the actor's KL stop: the stop bounds
    how far the policy moves per batch, not how well the value fits, and an unfitted critic makes
    the advantages noise. Only the critic's parameters get gradients here."""
    loss, _, ev = loss_mod.loss_critic(mb)
    opt.zero_grad(set_to_none=True)
    loss.mean().backward()
    torch.nn.utils.clip_grad_norm_(params, max_grad_norm)
    opt.step()
    sums["loss_critic"] = sums.get("loss_critic", 0.0) + float(loss.detach().mean())
    if ev is not None:
        sums["explained_variance"] = sums.get("explained_variance", 0.0) + float(ev.detach().mean())
