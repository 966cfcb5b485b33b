"""Closed-loop evaluation in simulation: held-out seeds, receding-horizon chunk execution,
success_once / success_at_end per task and randomisation level, a few rollout mp4s.

Work is split into (task, level, seeds) jobs over worker processes (forked from the preloaded
forkserver of ``trainers.processes``, one torch thread each); a worker builds one env per (task,
level) and keeps it for all its seeds."""
from __future__ import annotations

import concurrent.futures as cf
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from s2r.trainers.processes import worker_context


@dataclass
class EvalJob:
    task: str
    level: str
    seeds: list[int]
    video_seeds: list[int]
    env: dict[str, Any]              # robot, cameras, image_size, control_mode
    policy_name: str
    policy_config: dict[str, Any]
    policy_state: dict[str, torch.Tensor]
    execute_steps: int
    video_dir: str
    tag: str
    compensate_latency: bool = False


def _instruction_lang(text: str) -> torch.Tensor:
    from s2r.language import embed_instructions

    return embed_instructions([text])[0]


@torch.no_grad()
def run_episode(env, policy, seed: int, execute_steps: int, record: bool = False,
                lang_fn: Callable[[str], torch.Tensor] = _instruction_lang,
                on_step: Callable[[dict], None] | None = None, compensate_latency: bool = False) -> dict[str, Any]:
    """One episode to the env's time limit (terminations on success are ignored, so
    success_at_end is the state at the last step). ``on_step`` sees every step's info.
    ``compensate_latency``: each chunk executes from the episode's action latency on
    (``executed_actions``; ``eval.compensate_latency``)."""
    from s2r.envs.wrappers import render_skipped
    from s2r.trainers.batching import executed_actions, obs_to_batch

    cfg = policy.config
    obs, info = env.reset(seed=seed)
    lang = lang_fn(info["instruction"])
    queue: list[np.ndarray] = []
    success_once, success, steps, ret = False, False, 0, 0.0
    frames = [_frame(obs, cfg.cameras)] if record else []
    while True:
        if not queue:
            batch = obs_to_batch(obs, cfg.cameras, lang, depth=cfg.use_depth, unbatched=True)
            latency = batch.get("action_latency") if compensate_latency else None
            queue = list(executed_actions(policy.act_chunk(batch), execute_steps, latency)[0].numpy())
        action = queue.pop(0)
        # the policy reads the next observation only when the chunk is spent (a video reads all)
        with render_skipped(env, skip=bool(queue) and not record):
            obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        ret += float(reward)
        success = bool(info["success"])
        success_once |= success
        if on_step is not None:
            on_step(info)
        if record:
            frames.append(_frame(obs, cfg.cameras))
        if truncated:
            break
    return {"seed": seed, "success_once": success_once, "success_at_end": success, "steps": steps,
            "return": ret, "instruction": info["instruction"], "frames": frames}


def _frame(obs: dict, cameras: list[str]) -> np.ndarray:
    return np.concatenate([obs["cameras"][c]["rgb"] for c in cameras], axis=1)


def write_mp4(frames: list[np.ndarray], path: Path, fps: int = 20) -> None:
    """Atomic: written beside ``path`` under a temporary .mp4 name (ffmpeg needs the suffix)."""
    import os

    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.partial.mp4")
    try:
        with imageio.get_writer(str(tmp), format="FFMPEG", fps=fps, codec="libx264",
                                macro_block_size=1) as w:
            for f in frames:
                w.append_data(f)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _run_job(job: EvalJob) -> list[dict[str, Any]]:
    """``play_job`` with its videos written here (a local worker shares the driver's disk)."""
    out = []
    for row, frames in play_job(job):
        save_video(job, row, frames)
        out.append(row)
    return out


def save_video(job: EvalJob, row: dict[str, Any], frames: list[np.ndarray]) -> None:
    if frames:
        ok = "success" if row["success_once"] else "fail"
        write_mp4(frames, Path(job.video_dir) / f"{job.tag}-{job.task}-{job.level}-seed{row['seed']}-{ok}.mp4")


def play_job(job: EvalJob) -> list[tuple[dict[str, Any], list[np.ndarray]]]:
    """The per-seed work of an evaluation worker, on the local and the Ray path alike: one env for
    the job's (task, level), each seed's episode; (result row, frames: empty but for video seeds)."""
    torch.set_num_threads(1)
    from s2r.domain_rand.transfer import split_condition, with_profile
    from s2r.envs import make_env
    from s2r.trainers.policies import build_policy

    policy = build_policy(job.policy_name, job.policy_config)
    policy.load_state_dict(job.policy_state)
    policy.eval()
    level, transfer = split_condition(job.level)  # "L2" or "L2+actuation": level + transfer groups
    transfer = with_profile(transfer, job.env.get("transfer_profile"))
    env = make_env(job.task, job.env["robot"], job.env["cameras"], level, transfer=transfer,
                   image_size=tuple(job.env["image_size"]), control_mode=job.env["control_mode"],
                   condition=job.env.get("condition") or None,  # a robustness condition (trainers/robustness.py)
                   backgrounds=job.env.get("backgrounds") or None)
    out = []
    try:
        for s in job.seeds:
            record = s in job.video_seeds
            r = run_episode(env, policy, s, job.execute_steps, record=record,
                            compensate_latency=job.compensate_latency)
            frames = r.pop("frames")
            out.append(({"task": job.task, "level": job.level, **r}, frames if record else []))
    finally:
        env.close()
    return out


def eval_seeds(n: int, offset: int) -> list[int]:
    """Held-out seeds: demos use small seeds (seed .. seed+attempts), evaluation starts at offset."""
    return [offset + i for i in range(n)]


def evaluate_policy(policy: torch.nn.Module, policy_name: str, *, tasks: list[str], levels: list[str],
                    episodes: int, env: dict[str, Any], seed_offset: int, workers: int,
                    execute_steps: int, video_dir: Path, videos: int, video_level: str, tag: str,
                    progress: bool = True, compensate_latency: bool = False,
                    on_level_done: Callable[[str, str, list[dict]], None] | None = None,
                    skip: set[tuple[str, str]] = frozenset(), ray: str = "") -> list[dict[str, Any]]:
    """Per-episode results for every (task, level) not in ``skip``. Each finished (task, level)
    is passed to ``on_level_done`` (the run saves it, so a killed evaluation resumes there).
    ``ray``: a Ray address (``trainers.distributed.connect``): the jobs run as Ray tasks there,
    the policy's weights shipped once through the object store; "" = local worker processes."""
    from s2r.config import to_dict
    from tqdm import tqdm

    seeds = eval_seeds(episodes, seed_offset)
    state = {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()}
    pcfg = to_dict(policy.config)
    n_split = max(1, workers)
    jobs = []
    for task in tasks:
        for level in levels:
            if (task, level) in skip:
                continue
            vids = seeds[:videos] if level == video_level else []
            for w in range(n_split):
                part = seeds[w::n_split]
                if part:
                    jobs.append(EvalJob(task, level, part, [s for s in vids if s in part], env, policy_name,
                                        pcfg, state, execute_steps, str(video_dir), tag, compensate_latency))
    results: list[dict[str, Any]] = []
    pending: dict[tuple[str, str], list[dict]] = {}
    remaining = {(j.task, j.level): 0 for j in jobs}
    for j in jobs:
        remaining[(j.task, j.level)] += 1
    bar = tqdm(total=sum(len(j.seeds) for j in jobs), desc=f"eval {tag}", unit="ep",
               disable=not progress, dynamic_ncols=True)
    for j, res in (_ray_jobs(jobs, ray) if ray else _local_jobs(jobs, n_split)):
        bar.update(len(res))
        key = (j.task, j.level)
        pending.setdefault(key, []).extend(res)
        remaining[key] -= 1
        if remaining[key] == 0:
            done = sorted(pending.pop(key), key=lambda r: r["seed"])
            results.extend(done)
            so = np.mean([r["success_once"] for r in done])
            bar.set_postfix_str(f"{j.task}/{j.level} success_once {so:.0%}")
            if on_level_done is not None:
                on_level_done(j.task, j.level, done)
    bar.close()
    return results


_POOL: dict[int, cf.ProcessPoolExecutor] = {}


def worker_pool(workers: int) -> cf.ProcessPoolExecutor:
    """The driver's pool of ``workers`` evaluation processes (``trainers.processes``), kept between evaluations.
    Why: a worker's start-up (importing torch and ManiSkill, ~4.5 CPU-s) is most of a small
    evaluation's cost, and a training run evaluates many times (imitation, every selection
    candidate at every validation level, PPO), so the workers are started once per run."""
    pool = _POOL.get(workers)
    if pool is None:
        for old in _POOL.values():
            old.shutdown(wait=False, cancel_futures=True)
        _POOL.clear()
        pool = _POOL[workers] = cf.ProcessPoolExecutor(max_workers=workers, mp_context=worker_context())
    return pool


def _local_jobs(jobs: list[EvalJob], workers: int):
    """(job, its results) as each finishes, on the driver's ``workers`` worker processes; jobs not
    yet started are cancelled if the caller stops early, and a pool whose worker died is replaced
    on the next call."""
    pool = worker_pool(workers)
    futs = {pool.submit(_run_job, j): j for j in jobs}
    try:
        for fut in cf.as_completed(futs):
            yield futs[fut], fut.result()
    except BrokenProcessPool:
        _POOL.pop(workers, None)
        raise
    finally:
        for fut in futs:
            fut.cancel()


def _ray_jobs(jobs: list[EvalJob], address: str):
    """(job, its results) as each finishes, as Ray tasks; videos are written here."""
    from s2r.trainers import distributed

    distributed.connect(address)
    shared = {"policy_state": jobs[0].policy_state} if jobs else {}
    for j, played in distributed.completed_tasks(play_job, jobs, shared):
        for row, frames in played:
            save_video(j, row, frames)
        yield j, [row for row, _ in played]


def pooled(results: list[dict[str, Any]]) -> dict[str, float]:
    """Episodes, success_once, success_at_end and mean return over all of ``results`` (0 when empty)."""
    def mean(key: str) -> float:
        return float(np.mean([float(r[key]) for r in results])) if results else 0.0

    return {"episodes": len(results), "success_once": mean("success_once"),
            "success_at_end": mean("success_at_end"), "return": mean("return")}


def summarize(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (stage, task, level): episodes, success_once, success_at_end, mean return."""
    rows: dict[tuple, list] = {}
    for r in results:
        rows.setdefault((r.get("stage", ""), r["task"], r["level"]), []).append(r)
    return [{"stage": stage, "task": task, "level": level, **pooled(rs)}
            for (stage, task, level), rs in sorted(rows.items())]


def table_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| stage | task | level | episodes | success_once | success_at_end | mean return |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['stage']} | {r['task']} | {r['level']} | {r['episodes']} | "
                     f"{r['success_once']:.1%} | {r['success_at_end']:.1%} | {r['return']:.2f} |")
    return "\n".join(lines) + "\n"


def paired_seeds(base: list[dict[str, Any]], new: list[dict[str, Any]], metric: str = "success_once") -> dict[str, Any]:
    """Episodes ``new`` against ``base`` on the seeds both ran: their count, each one's rate, how
    many ``new`` fixed (base failed, new succeeded) and broke, and the exact two-sided McNemar
    p-value (a binomial test on the discordant seeds)."""
    from scipy.stats import binomtest

    b = {int(r["seed"]): bool(r[metric]) for r in base}
    n_ = {int(r["seed"]): bool(r[metric]) for r in new}
    seeds = sorted(set(b) & set(n_))
    fixed = sum(1 for s in seeds if n_[s] and not b[s])
    broke = sum(1 for s in seeds if b[s] and not n_[s])
    return {"seeds": len(seeds), "base": float(np.mean([b[s] for s in seeds])) if seeds else float("nan"),
            "new": float(np.mean([n_[s] for s in seeds])) if seeds else float("nan"),
            "fixed": fixed, "broke": broke, "p": float(binomtest(fixed, fixed + broke).pvalue) if fixed + broke else 1.0}


def paired_rows(results: list[dict[str, Any]], base: str = "bc", new: str = "ppo",
                metric: str = "success_once") -> list[dict[str, Any]]:
    """``new`` against ``base`` (their ``stage`` tags) per (task, level), on the seeds both ran
    (``paired_seeds``). Why: at 97 % success, 400 seeds differ by a few episodes, and a table of
    two rates cannot tell a gain from noise."""
    by: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in results:
        by.setdefault((r["stage"], r["task"], r["level"]), []).append(r)
    out = []
    for (stage, task, level), eps in sorted(by.items()):
        if stage != base or (new, task, level) not in by:
            continue
        c = paired_seeds(eps, by[(new, task, level)], metric)
        out.append({"task": task, "level": level, "metric": metric, "seeds": c["seeds"], base: c["base"],
                    new: c["new"], "fixed": c["fixed"], "broke": c["broke"], "p": c["p"]})
    return out


def paired_markdown(rows: list[dict[str, Any]], base: str = "bc", new: str = "ppo") -> str:
    lines = [f"{new} against {base} on the same seeds (fixed: {base} failed, {new} succeeded; p: exact "
             "McNemar test)", "",
             f"| task | level | metric | seeds | {base} | {new} | fixed | broke | p |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['level']} | {r['metric']} | {r['seeds']} | {r[base]:.1%} | "
                     f"{r[new]:.1%} | {r['fixed']} | {r['broke']} | {r['p']:.2f} |")
    return "\n".join(lines) + "\n"


def table_csv(rows: list[dict[str, Any]]) -> str:
    keys = ["stage", "task", "level", "episodes", "success_once", "success_at_end", "return"]
    return "\n".join([",".join(keys)] + [",".join(str(r[k]) for k in keys) for r in rows]) + "\n"
