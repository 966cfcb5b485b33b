"""A trained run's exported policy served by ``s2r serve`` (its own process, on 127.0.0.1) against the
same artifact called in-process, in ``s2r eval``'s closed loop on the run's held-out seeds, with
s2r's simulator as the robot; and both against the run's own ``s2r eval`` results for those
seeds (the eager policy the artifact was exported from).

    python bench/serve_closed_loop.py RUN [-n 20] [--level L2] [--stage best]

Prints per seed whether the served and the in-process episodes are the same (success, return,
steps, every action within 1e-5), their largest action difference, and the largest difference
between the served answer and the in-process one to the same observation (each call of the served
episode: a closed loop of 100 steps grows a float-rounding difference into a different contact);
then the success rates of the three and their agreement seed by seed.
The artifact is exported into a temporary folder (TorchScript only) unless ``--policy`` names one.
"""
from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(policy: Path, port: int, threads: int) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "s2r.cli", "serve", str(policy), "--port", str(port),
                             "--threads", str(threads)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    for line in proc.stdout:  # its first line says it is listening
        if line.startswith("serving "):
            return proc
    raise RuntimeError(f"s2r serve exited with {proc.wait()} before serving")


def checked(served: Callable, local: Callable, diffs: list[float]) -> Callable:
    """The served call, with the in-process artifact's answer to the same observation compared
    (what separates the server's numerics from a closed loop's growth of tiny differences)."""
    def call(batch: dict, text: str) -> np.ndarray:
        a = served(batch, text)
        diffs.append(float(np.abs(np.asarray(a) - np.asarray(local(batch, text))).max()))
        return a
    return call


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="run directory made by `s2r train`")
    ap.add_argument("-n", type=int, default=20, help="held-out seeds (default 20: the run's first ones)")
    ap.add_argument("--level", default="L2", help="randomisation level (default L2; the run evaluated it)")
    ap.add_argument("--stage", default="best", choices=["best", "bc", "ppo"])
    ap.add_argument("--policy", type=Path, default=None, help="an exported policy.pt of this run (default: export)")
    ap.add_argument("--server-threads", type=int, default=1,
                    help="the server's torch threads (default 1, as the in-process artifact: another count sums "
                    "in another order and rounds differently)")
    a = ap.parse_args()

    from s2r.envs.make import make_env
    from s2r.export.client import PolicyClient
    from s2r.export.closed_loop import ArtifactPolicy, in_process, through
    from s2r.export.from_run import export_run
    from s2r.export.runtime import ExportedPolicy
    from s2r.trainers.checkpoints import finished_stage
    from s2r.trainers.evaluate import eval_seeds, run_episode
    from s2r.trainers.rundir import RunDir

    run = RunDir(a.run)
    cfg = run.load_config()
    task = cfg.env.tasks[0]
    trained = finished_stage(run, a.stage)
    with tempfile.TemporaryDirectory() as tmp:
        path = a.policy
        if path is None:
            export_run(a.run, Path(tmp) / "export", formats=("torchscript",), stage=a.stage, log=lambda s: None)
            path = Path(tmp) / "export" / "policy.pt"
        artifact = ExportedPolicy(path)
        cams, n_exec = artifact.cameras, int(artifact.sidecar["action"]["n_execute"])
        # one env per side, each playing the seeds in the same order: an episode's physics can
        # depend on what its env played before (PhysX keeps contact state over a reset), so the
        # two sides are compared on envs with the same history
        envs = [make_env(task, cfg.env.robot, cfg.env.cameras, a.level, image_size=tuple(cfg.env.image_size),
                         control_mode=cfg.env.control_mode) for _ in range(2)]
        port = free_port()
        server = start_server(path, port, a.server_threads)
        seeds = eval_seeds(a.n, cfg.eval.seed_offset)
        evaluated = run.eval_results(trained, task, a.level)
        eager = {r["seed"]: r for r in json.loads(evaluated.read_text())["results"]} if evaluated.is_file() else {}
        same, rows, call_diff = 0, [], 0.0
        print(f"{task}/{cfg.env.robot}/{cfg.env.cameras} {a.level}, {trained} policy ({path.name}, "
              f"{n_exec} actions per call), seeds {seeds[0]}..{seeds[-1]}")
        print("| seed | in-process success_at_end | served | `s2r eval` (eager) | same episode | max action diff, "
              "the two episodes | max action diff, same observation |")
        print("|---|---|---|---|---|---|---|")
        try:
            with PolicyClient(port=port, timeout=30) as client:
                for seed in seeds:
                    diffs: list[float] = []
                    local = ArtifactPolicy(in_process(artifact), cams)
                    remote = ArtifactPolicy(checked(through(client, cams), in_process(artifact), diffs), cams)
                    x = run_episode(envs[0], local, seed, n_exec, lang_fn=local.lang)
                    y = run_episode(envs[1], remote, seed, n_exec, lang_fn=remote.lang)
                    n = min(len(local.chunks), len(remote.chunks))
                    diff = float(np.abs(np.stack(local.chunks[:n]) - np.stack(remote.chunks[:n])).max())
                    ok = (len(local.chunks) == len(remote.chunks) and diff <= 1e-5 and x["steps"] == y["steps"]
                          and x["success_at_end"] == y["success_at_end"] and abs(x["return"] - y["return"]) <= 1e-4)
                    same += ok
                    call_diff = max(call_diff, max(diffs))
                    e = eager.get(seed, {}).get("success_at_end", "-")
                    rows.append((x["success_at_end"], y["success_at_end"], e))
                    print(f"| {seed} | {x['success_at_end']} | {y['success_at_end']} | {e} | {ok} | {diff:.1e} | "
                          f"{max(diffs):.1e} |", flush=True)
        finally:
            server.terminate()
            server.wait(timeout=30)
            for env in envs:
                env.close()
    def rate(i: int) -> float:
        known = [r[i] for r in rows if r[i] != "-"]
        return float(np.mean(known)) if known else float("nan")

    agree = sum(r[1] == r[2] for r in rows if r[2] != "-")
    print(f"same episodes served vs in-process: {same} of {len(rows)}; served vs in-process on the same "
          f"observation (every call of the served episodes): max action diff {call_diff:.1e}")
    print(f"success_at_end: in-process {rate(0):.0%}, served {rate(1):.0%}, s2r eval (eager) {rate(2):.0%}; "
          f"served agrees with s2r eval on {agree} of {sum(r[2] != '-' for r in rows)} seeds")


if __name__ == "__main__":
    main()
