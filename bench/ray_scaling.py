"""Evaluation on local worker processes against Ray tasks, 1 and 2 workers each (the same jobs, seeds
and per-seed work function, ``evaluate.play_job``), plus the time to ship a policy to a Ray worker
and the peak memory of a worker.

    python bench/ray_scaling.py [-n 8] [--rounds 1] [--cameras front] [--size 64] [--ray local]

Figures: episodes/s seen by the driver on warm workers (a warm-up job per worker first, as a
run's evaluations reuse their workers: env creation, the episodes, results back), the job time
and CPU time inside the workers (CPU s per episode and the cores the workers kept busy: one worker
busier than one core cannot double on a machine of two), Ray's overhead per episode against the
local run with as many workers, the 2-worker speed-up, ``ray.put`` of the policy's weights and
their first use on a warm worker (fetch + load_state_dict), and the peak RSS per worker.
"""
from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path

import torch

from s2r.envs import observation_layouts
from s2r.trainers.evaluate import EvalJob, play_job
from s2r.trainers.policies import build_policy

RIG_CAMERAS = {"front": ["front"], "stereo": ["left", "right"]}


def make_policy(cameras: str, size: int) -> torch.nn.Module:
    """chunk_vla at its default size (what a run ships), for ``cameras`` at ``size`` pixels."""
    proprio = observation_layouts("PickCube", "panda")["proprio"]
    torch.manual_seed(0)
    return build_policy("chunk_vla", {"cameras": RIG_CAMERAS[cameras], "image_size": [size, size],
                                      "proprio_dim": proprio.dim, "proprio_layout": proprio.to_json(),
                                      "action_dim": 4}).eval()


def jobs_for(policy: torch.nn.Module, episodes: int, workers: int, cameras: str, size: int) -> list[EvalJob]:
    """The jobs ``evaluate_policy`` makes for one (task, level): the seeds dealt over the workers."""
    from s2r.config import to_dict

    seeds = [1_000_000 + i for i in range(episodes)]
    env = dict(robot="panda", cameras=cameras, image_size=[size, size], control_mode="pd_ee_delta_pos")
    state = {k: v.detach().clone() for k, v in policy.state_dict().items()}
    return [EvalJob("PickCube", "L0", seeds[w::workers], [], env, "chunk_vla", to_dict(policy.config), state,
                    4, "", "bench") for w in range(workers)]


def measured_job(job: EvalJob) -> dict:
    """``play_job`` with its wall time, the CPU time of the worker's process (every thread: the
    simulator's, the renderer's, torch's) and the worker's peak RSS (MiB)."""
    t0, c0 = time.time(), time.process_time()
    rows = [r for r, _ in play_job(job)]
    return {"rows": rows, "job_s": time.time() - t0, "cpu_s": time.process_time() - c0,
            "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def run_local(jobs: list[EvalJob]) -> tuple[float, list[dict]]:
    """On the pool ``evaluate_policy`` uses (kept between evaluations, so warm after the first)."""
    from s2r.trainers.evaluate import worker_pool

    t0 = time.time()
    out = list(worker_pool(len(jobs)).map(measured_job, jobs))
    return time.time() - t0, out


def run_ray(jobs: list[EvalJob]) -> tuple[float, list[dict]]:
    from s2r.trainers import distributed

    t0 = time.time()
    out = [r for _, r in distributed.completed_tasks(measured_job, jobs, {"policy_state": jobs[0].policy_state})]
    return time.time() - t0, out


def ship_policy(policy: torch.nn.Module) -> dict:
    """``ray.put`` of the weights, then their first use by a task on a worker that has already
    imported s2r: the round trip of a task that builds the policy and loads the weights, less the
    same task's without weights (fetch + load_state_dict); MiB shipped."""
    import ray

    from s2r.config import to_dict

    cfg, state = to_dict(policy.config), {k: v.detach().clone() for k, v in policy.state_dict().items()}

    @ray.remote(num_cpus=1)
    def load(cfg: dict, weights: dict | None) -> None:
        from s2r.trainers.policies import build_policy as build

        p = build("chunk_vla", cfg)
        if weights is not None:
            p.load_state_dict(weights)

    ray.get(load.remote(cfg, None))  # warm: s2r imported, a policy built once
    t0 = time.time()
    ray.get(load.remote(cfg, None))
    bare = time.time() - t0
    t0 = time.time()
    ref = ray.put(state)
    put = time.time() - t0
    t0 = time.time()
    ray.get(load.remote(cfg, ref))
    mb = sum(v.numel() * v.element_size() for v in state.values()) / 2**20
    return {"mb": mb, "put_s": put, "first_use_s": time.time() - t0 - bare}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=8, help="episodes per run (default 8)")
    ap.add_argument("--rounds", type=int, default=1,
                    help="rounds over the four settings, in turn (each setting's median is printed; a shared "
                    "machine's load then falls on all of them alike)")
    ap.add_argument("--cameras", default="front", choices=sorted(RIG_CAMERAS))
    ap.add_argument("--size", type=int, default=64, help="image side (default 64)")
    ap.add_argument("--ray", default="local", help="Ray address (default: a local instance, as --ray local)")
    a = ap.parse_args()

    from s2r.trainers import distributed

    policy = make_policy(a.cameras, a.size)
    t0 = time.time()
    distributed.connect(a.ray)
    print(f"Ray connect ({a.ray}): {time.time() - t0:.1f} s; cluster CPUs {distributed.cluster_cpus()}")
    print(f"PickCube/panda/{a.cameras} {a.size}px L0, chunk_vla "
          f"{sum(p.numel() for p in policy.parameters()) / 1e6:.2f}M parameters, {a.n} episodes per run, "
          f"4 actions per chunk")
    import statistics

    backends = (("local", run_local), ("ray", run_ray))
    runs: dict[tuple[str, int], list[tuple[float, float, float, float]]] = {}
    results = {}
    for workers in (1, 2):  # the local pool keeps one size at a time: all of a size's runs together
        for backend, run in backends:  # warm-up, not counted: worker start and imports, as once per run
            run(jobs_for(policy, workers, workers, a.cameras, a.size))
        for _ in range(max(1, a.rounds)):
            for backend, run in backends:
                wall, out = run(jobs_for(policy, a.n, workers, a.cameras, a.size))
                results[backend, workers] = sorted((r["seed"], r["success_once"], r["return"])
                                                   for o in out for r in o["rows"])
                runs.setdefault((backend, workers), []).append(
                    (wall, max(o["job_s"] for o in out), sum(o["cpu_s"] for o in out), max(o["rss_mb"] for o in out)))
    med = statistics.median
    rows = [(b, w, med(r[0] for r in rs), med(r[1] for r in rs), med(r[2] for r in rs), max(r[3] for r in rs))
            for (b, w), rs in runs.items()]
    print("| backend | workers | wall s | episodes/s | slowest job s (in the worker) | worker CPU s per episode | "
          "cores busy in workers | peak RSS per worker MiB |")
    print("|---|---|---|---|---|---|---|---|")
    for backend, workers, wall, job_s, cpu_s, rss in rows:
        print(f"| {backend} | {workers} | {wall:.1f} | {a.n / wall:.3f} | {job_s:.1f} | {cpu_s / a.n:.2f} | "
              f"{cpu_s / wall:.2f} | {rss:.0f} |")
    by = {(b, w): wall for b, w, wall, _, _, _ in rows}
    for w in (1, 2):
        print(f"Ray overhead, {w} worker(s): {(by['ray', w] - by['local', w]) / a.n:+.2f} s per episode "
              f"({by['ray', w] / by['local', w] - 1:+.1%} wall)")
    for b in ("local", "ray"):
        print(f"{b}: 2 workers {by[b, 1] / by[b, 2]:.2f}x one")
    print("same per-seed results on every backend and worker count:",
          all(r == results["local", 1] for r in results.values()))
    ship = ship_policy(policy)
    print(f"ship the policy ({ship['mb']:.1f} MiB of weights): ray.put {ship['put_s'] * 1e3:.0f} ms, "
          f"first use on a warm worker (fetch + load_state_dict) {ship['first_use_s'] * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
