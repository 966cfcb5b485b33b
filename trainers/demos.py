"""Record scripted-expert demonstrations into a :class:`s2r.dataset.DemoDataset`, in parallel.

Each worker process builds its env once (creation costs seconds), then plays the seeds it is
handed; it writes every episode it keeps into a staging folder and reports back. Only the main
process touches the index, so the dataset has one writer and a kill at any moment loses at most
the episodes in flight. Seeds are consecutive from ``seed``; a resumed recording continues after
the largest seed already indexed, so no seed is played twice.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from s2r.dataset import DemoDataset, EpisodeInfo
from s2r.trainers.processes import worker_context


@dataclass
class DemoConfig:
    task: str = "PickCube"
    robot: str = "panda"
    cameras: str = "stereo"
    rand: str = "L0"
    n: int = 100                     # episodes to keep
    seed: int = 0                    # first seed; episodes use seed, seed+1, ...
    workers: int = 2
    image_size: tuple[int, int] = (128, 128)
    control_mode: str = "pd_ee_delta_pos"
    keep_failures: bool = False
    noise: float = 0.0               # DART-style: executed action = expert + N(0, noise); label = expert
    hold_steps: int = 0              # steps still recorded after success (the expert holds the goal state)
    max_attempts_factor: float = 3.0  # give up after n * factor attempts (a broken expert must not spin)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    ray: str = ""                    # a Ray address: the workers are Ray actors there (trainers.distributed)


def scene_fingerprint(task: str, robot: str = "panda") -> str:
    """Short hash of what draws the task's frames and labels its actions (its module, the shared
    base env, the camera rigs and their placement, the randomisation tables, the task's scripted
    expert, s2r's shader, the robot's URDF and meshes): a camera moved, a marker resized, a range
    changed, an expert changed or a robot re-meshed means recorded episodes no longer match what
    the env renders and the expert does, so such a dataset is refused, not reused."""
    import hashlib
    import inspect

    from s2r.domain_rand import levels
    from s2r.envs import TASKS, base, cameras
    from s2r.envs.experts import EXPERTS
    from s2r.envs.experts import base as expert_base

    from s2r.envs.shaders import FAST_DIR
    from s2r.robots import get_robot

    h = hashlib.sha1()
    # the expert labels the actions: a changed expert records other demonstrations
    for mod in (inspect.getmodule(TASKS.get(task)), base, cameras, levels, inspect.getmodule(EXPERTS.get(task)),
                expert_base):
        h.update(inspect.getsource(mod).encode())
    for src in sorted(FAST_DIR.iterdir()):  # the shader that draws the frames
        h.update(src.read_bytes())
    from s2r.envs import textures

    h.update(inspect.getsource(textures).encode())
    for src in sorted(cameras.RIG_DIR.glob("*.yaml")):  # the built-in rig files (a cell file: rig_token)
        h.update(src.read_bytes())
    urdf = Path(get_robot(robot).urdf_path)
    for src in [urdf, *sorted(p for p in (urdf.parent / "meshes").rglob("*") if p.is_file())]:
        h.update(src.read_bytes())
    return h.hexdigest()[:12]


def dataset_meta(cfg: DemoConfig, action_dim: int) -> dict[str, Any]:
    """``meta.json`` of a dataset recorded with ``cfg``, the layouts of its flat observation
    vectors included (``DemoDataset.layouts`` reads them back)."""
    from s2r.envs import observation_layouts

    layouts = observation_layouts(cfg.task, cfg.robot)
    return dict(task=cfg.task, robot=cfg.robot, cameras=cfg.cameras, rand=cfg.rand,
                control_mode=cfg.control_mode, image_size=list(cfg.image_size), action_dim=action_dim,
                scene=scene_fingerprint(cfg.task, cfg.robot), hold_steps=int(cfg.hold_steps),
                **{f"{kind}_layout": lay.to_json() for kind, lay in layouts.items()})


# ---------------------------------------------------------------------------- one episode
def to_numpy_tree(obs: Any) -> Any:
    if isinstance(obs, dict):
        return {k: to_numpy_tree(v) for k, v in obs.items()}
    return np.asarray(obs)


def stack_steps(steps: list[dict]) -> dict:
    first = steps[0]
    if isinstance(first, dict):
        return {k: stack_steps([s[k] for s in steps]) for k in first}
    return np.stack(steps)


def play_episode(env, expert, seed: int, noise: float = 0.0, hold_steps: int = 0) -> tuple[dict, dict]:
    """Run the expert from ``env.reset(seed)``; return (arrays per step, summary).

    The episode ends ``hold_steps`` steps after the expert first succeeds in its final phase
    (or at the time limit): an imitation policy that never saw the goal state held does not
    stay there, and success_at_end is judged at the last step."""
    rng = np.random.default_rng(seed + 7_919)
    obs, info = env.reset(seed=seed)
    expert.reset(env, obs, info)
    observations, actions, rewards, successes = [], [], [], []
    success_once, held = False, -1
    while True:
        label = np.asarray(expert.act(obs), dtype=np.float32)
        executed = label
        if noise > 0:
            executed = label + rng.normal(0.0, noise, size=label.shape).astype(np.float32)
            executed[-1] = label[-1]  # the gripper command stays clean
        observations.append(to_numpy_tree(obs))
        actions.append(label)
        obs, reward, terminated, truncated, info = env.step(executed)
        rewards.append(float(reward))
        s = bool(np.asarray(info.get("success", False)))
        successes.append(s)
        success_once |= s
        if truncated or (terminated and not s):
            break
        if held < 0 and s and expert.done():
            held = 0
        elif held >= 0:
            held += 1
        if held >= hold_steps:
            break
    arrays = {"obs": stack_steps(observations), "action": np.stack(actions),
              "reward": np.asarray(rewards, np.float32), "success": np.asarray(successes, bool)}
    summary = dict(seed=seed, success=success_once, length=len(actions),
                   instruction=str(info.get("instruction", "")), rand=info.get("rand", {}))
    return arrays, summary


def arrays_to_td(arrays: dict):
    import torch
    from tensordict import TensorDict

    def conv(x):
        return {k: conv(v) for k, v in x.items()} if isinstance(x, dict) else torch.from_numpy(np.ascontiguousarray(x))

    T = len(arrays["action"])
    return TensorDict(conv(arrays), batch_size=[T])


# ---------------------------------------------------------------------------- workers
class EpisodePlayer:
    """One worker's env and expert, built once, playing the seeds it is handed: the per-seed work
    of a local worker process (``_worker``) and of a Ray actor (``trainers.distributed.RayEpisodePlayers``)."""

    def __init__(self, cfg: DemoConfig) -> None:
        import torch

        from s2r.envs import make_env
        from s2r.envs.experts import make_expert

        torch.set_num_threads(1)
        self.cfg = cfg
        self.env = make_env(cfg.task, cfg.robot, cfg.cameras, cfg.rand, image_size=tuple(cfg.image_size),
                            control_mode=cfg.control_mode, **cfg.env_kwargs)
        self.expert = make_expert(cfg.task, cfg.robot)

    def action_dim(self) -> int:
        return int(self.env.action_space.shape[0])

    def play(self, seed: int) -> tuple[dict, dict | None]:
        """(summary, the episode's arrays, or None when it is not kept)."""
        arrays, summary = play_episode(self.env, self.expert, seed, self.cfg.noise, self.cfg.hold_steps)
        return summary, arrays if summary["success"] or self.cfg.keep_failures else None


class ProcessPlayers:
    """``n`` local worker processes (``_worker``) fed seeds through a queue; each stages the episodes
    it keeps under ``root`` itself. ``RayEpisodePlayers`` is the same interface on Ray actors."""

    def __init__(self, cfg: DemoConfig, root: Path, n: int) -> None:
        ctx = worker_context()
        self.jobs, self.results = ctx.Queue(), ctx.Queue()
        self.procs = [ctx.Process(target=_worker, args=(cfg, str(root), self.jobs, self.results, w), daemon=True)
                      for w in range(max(1, n))]
        for p in self.procs:
            p.start()

    @property
    def count(self) -> int:
        return len(self.procs)

    def start(self) -> int:
        """Wait for every worker's env; the action dimension."""
        dim = 0
        for _ in self.procs:
            dim = self._get("ready")[2]
        return int(dim)

    def submit(self, seed: int) -> None:
        self.jobs.put(seed)

    def next(self) -> tuple[dict, str | None]:
        """The next finished episode: (summary, its staged folder or None when not kept)."""
        _, _, summary, staged = self._get("episode")
        return summary, staged

    def _get(self, kind: str) -> tuple:
        msg = self.results.get()
        if msg[0] == "error":
            raise RuntimeError(f"demo worker {msg[1]} failed:\n{msg[2]}")
        return msg

    def close(self) -> None:
        for _ in self.procs:
            self.jobs.put(None)
        for p in self.procs:
            p.join(timeout=30)
            if p.is_alive():
                p.kill()


def _worker(cfg: DemoConfig, root: str, jobs: mp.Queue, results: mp.Queue, wid: int) -> None:
    try:
        player = EpisodePlayer(cfg)
        results.put(("ready", wid, player.action_dim()))
        ds_root = Path(root)
        while (seed := jobs.get()) is not None:
            summary, arrays = player.play(seed)
            staged = None
            if arrays is not None:
                staged = ds_root / "episodes" / f".tmp-w{wid}-{seed}"
                DemoDataset.write_episode(arrays_to_td(arrays), staged)
            results.put(("episode", wid, summary, str(staged) if staged else None))
        player.env.close()
    except Exception:
        results.put(("error", wid, traceback.format_exc()))


def _probe_action_dim(cfg: DemoConfig) -> int:
    from s2r.envs import make_env

    env = make_env(cfg.task, cfg.robot, cfg.cameras, cfg.rand, image_size=tuple(cfg.image_size),
                   control_mode=cfg.control_mode, **cfg.env_kwargs)
    try:
        return int(env.action_space.shape[0])
    finally:
        env.close()


class SeedOrder:
    """Finished episodes in seed order: workers finish in any order, and a recording that kept
    whichever success arrived first kept a different last episode each time (two recordings of
    the default demos differed by 24 frames); committing in seed order keeps the first successful
    seeds, the same dataset every time."""

    def __init__(self, first_seed: int) -> None:
        self.next = int(first_seed)
        self.pending: dict[int, Any] = {}

    def add(self, seed: int, item: Any) -> list[Any]:
        """Hold ``item`` of ``seed``; return every held item now next in seed order."""
        self.pending[int(seed)] = item
        ready = []
        while self.next in self.pending:
            ready.append(self.pending.pop(self.next))
            self.next += 1
        return ready


def record_demos(cfg: DemoConfig, out_dir: str | os.PathLike, progress: bool = True,
                 timings: dict | None = None) -> DemoDataset:
    """Record until ``cfg.n`` episodes are kept (appending to / resuming ``out_dir``).
    ``timings``, if given, receives ``ready_s`` (env creation) and ``record_s`` (playing)."""
    from tqdm import tqdm

    from s2r.envs.make import validate

    validate(cfg.task, cfg.robot, cfg.cameras, cfg.rand, cfg.control_mode)
    if cfg.hold_steps < 0:
        from s2r.errors import S2RError

        raise S2RError(f"hold steps must be 0 or more (steps recorded after success), got {cfg.hold_steps}.")
    out_dir = Path(out_dir)
    ds = DemoDataset.open(out_dir, append=True) if (out_dir / "meta.json").exists() else None
    if ds is not None:
        ds.require_compatible(dataset_meta(cfg, ds.meta["action_dim"]))
    if ds is not None and len(ds) >= cfg.n:
        return ds
    next_seed = max(ds.seeds(), default=cfg.seed - 1) + 1 if ds is not None else cfg.seed
    next_seed = max(next_seed, cfg.seed)

    n_workers = max(1, cfg.workers)
    out_dir.mkdir(parents=True, exist_ok=True)
    players = _players(cfg, out_dir, n_workers)
    kept = len(ds) if ds is not None else 0
    attempts, failures, in_flight = 0, 0, 0
    max_attempts = int(cfg.n * cfg.max_attempts_factor) + n_workers
    bar = tqdm(total=cfg.n, initial=kept, desc=f"demos {cfg.task}/{cfg.robot}/{cfg.rand}", unit="ep",
               disable=not progress, dynamic_ncols=True)
    t0 = time.time()
    try:
        action_dim = players.start()
        if ds is None:
            ds = DemoDataset.create(out_dir, dataset_meta(cfg, action_dim))
        t_ready = time.time()
        first_seed = next_seed
        for _ in range(2 * n_workers):  # two jobs queued per worker keeps both busy
            players.submit(next_seed); next_seed += 1; in_flight += 1
        order = SeedOrder(first_seed)
        while in_flight:
            summary, staged = players.next()
            in_flight -= 1
            for summary, staged in order.add(int(summary["seed"]), (summary, staged)):
                attempts += 1
                if staged is not None and kept < cfg.n:
                    ds.commit(Path(staged), EpisodeInfo(task=cfg.task, **summary))
                    kept += 1
                    bar.update(1)
                elif staged is not None:
                    import shutil
                    shutil.rmtree(staged, ignore_errors=True)
                failures += not summary["success"]
            if attempts:
                bar.set_postfix(success=f"{(attempts - failures) / attempts:.0%}",
                                eps_s=f"{attempts / (time.time() - t0):.2f}")
            waiting = in_flight + len(order.pending)
            if kept + waiting < cfg.n and attempts + waiting < max_attempts:
                players.submit(next_seed); next_seed += 1; in_flight += 1
        if timings is not None:
            timings.update(ready_s=t_ready - t0, record_s=time.time() - t_ready)
        if kept < cfg.n:
            raise RuntimeError(f"only {kept} of {cfg.n} episodes kept after {attempts} attempts "
                               f"({failures} failed): the expert for {cfg.task}/{cfg.robot} at {cfg.rand} "
                               "is not reliable enough")
    finally:
        bar.close()
        players.close()
    return DemoDataset.open(out_dir)


def _players(cfg: DemoConfig, root: Path, n: int):
    """The recording's workers: local processes, or Ray actors with ``cfg.ray``."""
    if not cfg.ray:
        return ProcessPlayers(cfg, root, n)
    from s2r.trainers import distributed

    distributed.connect(cfg.ray)
    return distributed.RayEpisodePlayers(cfg, root, n)


# ---------------------------------------------------------------------------- inspection
def dataset_summary(ds: DemoDataset) -> str:
    infos = ds.infos
    lengths = np.array([e["length"] for e in infos]) if infos else np.zeros(0)
    succ = np.array([e["success"] for e in infos]) if infos else np.zeros(0)
    m = ds.meta
    lines = [f"dataset   {ds.root}",
             f"task      {m['task']}   robot {m['robot']}   cameras {m['cameras']}   rand {m.get('rand', '?')}",
             f"control   {m['control_mode']} (action dim {m['action_dim']})   image {m.get('image_size')}",
             f"episodes  {len(ds)}   success {succ.mean():.1%}" if len(ds) else "episodes  0",
             ]
    if len(ds):
        lines.append(f"length    mean {lengths.mean():.1f}  min {lengths.min()}  max {lengths.max()}  "
                     f"steps {lengths.sum()}")
        lines.append(f"seeds     {min(ds.seeds())}..{max(ds.seeds())}")
        lines.append(f"instructions {len({e['instruction'] for e in infos})} unique")
    lines.append(f"size      {ds.size_bytes() / 2**20:.1f} MiB")
    return "\n".join(lines)


def episode_frames(ep) -> np.ndarray:
    """[T, H, W*N, 3] frames with every camera of the rig side by side."""
    cams = ep["obs", "cameras"]
    views = [np.asarray(cams[c, "rgb"]) for c in sorted(cams.keys())]
    return np.concatenate(views, axis=2)


def write_video(ds: DemoDataset, path: str, episodes: int = 3, fps: int = 20) -> None:
    import imageio.v2 as imageio

    from s2r.io import atomic_path

    with atomic_path(path, keep_suffix=True) as tmp:
        with imageio.get_writer(str(tmp), format="FFMPEG", fps=fps, codec="libx264",
                                macro_block_size=1) as w:
            for i in range(min(episodes, len(ds))):
                for f in episode_frames(ds.episode(i)):
                    w.append_data(f)


def _stats_worker(args) -> tuple[str, str, str, int, int]:
    task, robot, level, seeds = args
    import torch

    torch.set_num_threads(1)
    from s2r.envs import make_env
    from s2r.envs.experts import make_expert

    # state-free rig is enough: the expert reads simulator state, not pixels
    env = make_env(task, robot, "front", level, image_size=(64, 64))
    expert = make_expert(task, robot)
    ok = sum(play_episode(env, expert, s)[1]["success"] for s in seeds)
    env.close()
    return task, robot, level, ok, len(seeds)


def expert_success_table(tasks=None, robots=None, levels=("L0", "L3"), n: int = 20, workers: int = 2,
                         first_seed: int = 10_000) -> str:
    from tqdm import tqdm

    from s2r.envs import TASKS
    from s2r.robots import ROBOTS

    tasks = tasks or TASKS.names()
    robots = robots or ROBOTS.names()
    cells = [(t, r, lv, list(range(first_seed, first_seed + n))) for t in tasks for r in robots for lv in levels]
    ctx = worker_context()
    res = {}
    with ctx.Pool(workers) as pool:
        for t, r, lv, ok, tot in tqdm(pool.imap_unordered(_stats_worker, cells), total=len(cells),
                                      desc="expert success", unit="cell"):
            res[(t, r, lv)] = (ok, tot)
    header = "| task | robot | " + " | ".join(levels) + " |"
    lines = [header, "|" + "---|" * (2 + len(levels))]
    for t in tasks:
        for r in robots:
            row = [f"{res[(t, r, lv)][0] / res[(t, r, lv)][1]:.0%} ({res[(t, r, lv)][0]}/{res[(t, r, lv)][1]})"
                   for lv in levels]
            lines.append(f"| {t} | {r} | " + " | ".join(row) + " |")
    return "\n".join(lines)
