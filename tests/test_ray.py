"""s2r's simulator work on a real Ray cluster started here (a head bound to 127.0.0.1 with two
worker CPUs, shared by the module): evaluation and demonstrations give the same per-seed episodes
as the local worker processes, a local evaluation never imports Ray, a worker process killed
mid-evaluation or mid-recording leaves a complete result with every seed exactly once, and PPO
collects and trains as locally. One file, so one cluster at a time runs on the machine."""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

from s2r.trainers.distributed import DEMO_ACTOR_NAME, EVAL_TASK_NAME

pytestmark = pytest.mark.timeout(600)

EPISODES = 4          # evaluation seeds: two jobs of two seeds each, one per worker
DEMOS = 3             # kept demonstrations
ENV = dict(robot="panda", cameras="front", image_size=[32, 32], control_mode="pd_ee_delta_pos")

# A local evaluation in a fresh interpreter (so Ray's absence from sys.modules means something):
# a tiny untrained policy, seeded, on EPISODES held-out seeds; prints the results as JSON.
LOCAL_EVAL = """
import json, sys
from pathlib import Path
sys.path.insert(0, {tests!r})
from test_ray import eval_kwargs, tiny_policy
from s2r.trainers.evaluate import evaluate_policy

if __name__ == "__main__":
    rows = evaluate_policy(tiny_policy(), "chunk_vla", **eval_kwargs(Path({videos!r})))
    print(json.dumps({{"ray_imported": "ray" in sys.modules, "rows": rows}}))
"""


def tiny_policy():
    import torch

    from s2r.envs import observation_layouts
    from s2r.trainers.policies import build_policy

    proprio = observation_layouts("PickCube", "panda")["proprio"]
    torch.manual_seed(0)
    return build_policy("chunk_vla", {"cameras": ["front"], "image_size": ENV["image_size"], "proprio_dim": proprio.dim,
                                      "proprio_layout": proprio.to_json(), "action_dim": 4, "chunk": 4,
                                      "encoder_channels": [8, 16], "d_model": 32, "head_layers": 1}).eval()


def eval_kwargs(video_dir: Path) -> dict:
    return dict(tasks=["PickCube"], levels=["L0"], episodes=EPISODES, env=ENV, seed_offset=1_000_000, workers=2,
                execute_steps=4, video_dir=video_dir, videos=1, video_level="L0", tag="t", progress=False)


def demo_config(**kw):
    from s2r.trainers.demos import DemoConfig

    return DemoConfig(task="PickCube", robot="panda", cameras="front", rand="L0", n=DEMOS, seed=0, workers=2,
                      image_size=(32, 32), **kw)


@pytest.fixture(scope="module")
def cluster():
    """A Ray head on 127.0.0.1 with two worker CPUs; its address, as `--ray ADDRESS` takes it."""
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
             _node_ip_address="127.0.0.1")
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def local_eval(tmp_path_factory):
    videos = tmp_path_factory.mktemp("local-videos")
    code = LOCAL_EVAL.format(tests=str(Path(__file__).parent), videos=str(videos))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=400)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1]), videos


@pytest.fixture(scope="module")
def local_demos(tmp_path_factory):
    from s2r.trainers.demos import record_demos

    return record_demos(demo_config(), tmp_path_factory.mktemp("local-demos") / "ds", progress=False)


def per_seed(rows: list[dict]) -> list[tuple]:
    return [(r["seed"], r["success_once"], r["success_at_end"], r["return"], r["steps"]) for r in rows]


class Killer(threading.Thread):
    """Kills (SIGKILL) a Ray worker process ``after_s`` seconds into running ``title`` (Ray titles a
    worker ``ray::<task name>`` or ``ray::<actor class>.<method>`` while it runs one), checking the
    title again just before the kill: the work it names is in flight when the worker dies."""

    def __init__(self, title: str, after_s: float) -> None:
        super().__init__(daemon=True)
        self.title, self.after_s, self.killed, self.stop = f"ray::{title}", after_s, None, threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            for p in psutil.process_iter():
                if not self._running(p):
                    continue
                time.sleep(self.after_s)
                if self._running(p):
                    os.kill(p.pid, signal.SIGKILL)
                    self.killed = p.pid
                    return
            time.sleep(0.2)

    def _running(self, p: psutil.Process) -> bool:
        try:
            return " ".join(p.cmdline()).startswith(self.title)
        except psutil.Error:
            return False


def test_local_evaluation_does_not_import_ray(local_eval):
    result, _ = local_eval
    assert result["ray_imported"] is False
    assert [r["seed"] for r in result["rows"]] == [1_000_000 + i for i in range(EPISODES)]


def test_ray_evaluation_gives_the_local_episodes(cluster, local_eval, tmp_path):
    from s2r.trainers.evaluate import evaluate_policy

    (local, local_videos) = local_eval
    rows = evaluate_policy(tiny_policy(), "chunk_vla", ray=cluster, **eval_kwargs(tmp_path))
    assert per_seed(rows) == per_seed(local["rows"])
    # the video of the first seed is written by the driver, named as the local worker names it
    assert sorted(p.name for p in tmp_path.glob("*.mp4")) == sorted(p.name for p in local_videos.glob("*.mp4"))
    assert len(list(tmp_path.glob("*.mp4"))) == 1


def test_a_worker_killed_mid_evaluation_is_retried_each_seed_once(cluster, local_eval, tmp_path):
    from s2r.trainers.evaluate import evaluate_policy

    killer = Killer(EVAL_TASK_NAME, after_s=1.0)
    killer.start()
    try:
        rows = evaluate_policy(tiny_policy(), "chunk_vla", ray=cluster, **eval_kwargs(tmp_path))
    finally:
        killer.stop.set()
    assert killer.killed is not None and not psutil.pid_exists(killer.killed)
    assert [r["seed"] for r in rows] == [1_000_000 + i for i in range(EPISODES)]   # each seed once
    assert per_seed(rows) == per_seed(local_eval[0]["rows"])


def _index(ds) -> list[dict]:
    return json.loads((Path(ds.root) / "index.json").read_text())["episodes"]


def test_ray_demos_are_the_local_demos(cluster, local_demos, tmp_path):
    """Through the CLI: a second driver joins the running cluster by its address."""
    from s2r.dataset import DemoDataset

    out = subprocess.run([sys.executable, "-m", "s2r.cli", "demos", "--env", "PickCube", "--robot", "panda",
                          "--cameras", "front", "--rand", "L0", "-n", str(DEMOS), "--seed", "0", "--workers", "2",
                          "--size", "32", "--out", str(tmp_path / "ds"), "--ray", cluster],
                         capture_output=True, text=True, timeout=400)
    assert out.returncode == 0, out.stderr[-3000:]
    ds = DemoDataset.open(tmp_path / "ds")
    assert len(ds) == DEMOS
    assert _index(ds) == _index(local_demos)   # seeds, lengths, success and every file's checksum


def test_a_demo_actor_killed_mid_recording_is_restarted_each_seed_once(cluster, local_demos, tmp_path):
    from s2r.trainers.demos import record_demos

    killer = Killer(f"{DEMO_ACTOR_NAME}.play", after_s=0.05)
    killer.start()
    try:
        ds = record_demos(demo_config(ray=cluster), tmp_path / "ds", progress=False)
    finally:
        killer.stop.set()
    assert killer.killed is not None and not psutil.pid_exists(killer.killed)
    seeds = [e["seed"] for e in _index(ds)]
    assert len(seeds) == len(set(seeds)) == DEMOS
    assert not list((Path(ds.root) / "episodes").glob(".tmp-*"))   # nothing staged left behind
    assert _index(ds) == _index(local_demos)   # a restarted actor re-records its seeds exactly


def test_ray_flag_values_are_checked():
    import argparse

    from s2r.cli_checks import ray_address
    from s2r.errors import S2RError
    from s2r.trainers.config import make_config

    assert [ray_address(a) for a in ("local", "auto", "10.0.0.5:6379", "ray://head:10001")] == \
        ["local", "auto", "10.0.0.5:6379", "ray://head:10001"]
    for bad in ("", "head", "head:port", "head:70000", "a b:1"):
        with pytest.raises(argparse.ArgumentTypeError):
            ray_address(bad)
    assert make_config("quick", ["ray=auto"]).ray == "auto"
    with pytest.raises(S2RError, match="ray: expected local, auto"):
        make_config("quick", ["ray=nowhere"])


# ---------------------------------------------------------------------------- PPO collection
PPO_ENV = dict(robot="panda", cameras="front", image_size=[32, 32], control_mode="pd_ee_delta_pos", transfer="actuation")
PPO_STATS = ("reward_mean", "loss_critic", "loss_objective", "kl_approx", "log_std", "explained_variance")


def tiny_ppo_policy():
    import torch

    from s2r.trainers.policies import build_policy

    torch.manual_seed(0)
    pol = build_policy("chunk_vla", dict(cameras=["front"], image_size=[32, 32], proprio_dim=25, action_dim=4,
                                         privileged_dim=20, chunk=4, encoder_input=32, encoder_channels=[8, 16],
                                         token_grid=2, d_model=32, head_layers=1))
    pol.set_normalizer({"mean": torch.zeros(4), "std": torch.tensor([0.02, 0.02, 0.02, 1.0])},
                       {"mean": torch.zeros(25), "std": torch.ones(25)})
    return pol.eval()


def train_ppo_batches(tmp_path, ray: str) -> tuple[list, "torch.Tensor"]:
    """Two PPO batches of 20 env steps on two workers, the first one already updating the actor
    (so the second is collected with weights sent to the workers)."""
    import torch

    from s2r.trainers.config import PPOSection
    from s2r.trainers.ppo import train_ppo

    cfg = dataclasses.replace(PPOSection(), total_frames=40, frames_per_batch=20, minibatch=10, epochs=1,
                              critic_warmup_batches=0, bc_decay_frames=40, threads=1, target_kl=10.0, workers=2,
                              group_size=1, seed=3)
    logged = []
    pol = tiny_ppo_policy()
    train_ppo(pol, cfg, PPO_ENV, ["PickCube"], "L0", tmp_path / f"ppo-{ray or 'local'}.pt", privileged_dim=20,
              progress=False, execute=2, ray=ray,
              log=lambda frames, v: logged.append((frames, {k: v[k] for k in PPO_STATS if k in v})))
    return logged, pol.state_dict()["head.out.weight"].clone()


def test_ray_collection_trains_as_the_local_collector(cluster, tmp_path):
    """PPO collection through TorchRL's RayCollector: the same seed gives the same training as the
    local MultiSyncCollector, batch by batch (the episodes' seeds chained over the workers, the
    exploration noise seeded per worker, and the weights the second batch is collected with sent
    by TorchRL's RayWeightSyncScheme)."""
    import torch

    local_log, local_head = train_ppo_batches(tmp_path, "")
    ray_log, ray_head = train_ppo_batches(tmp_path, cluster)
    assert [f for f, _ in ray_log] == [f for f, _ in local_log] == [20, 40]
    assert ray_log == local_log
    assert torch.equal(ray_head, local_head)
    assert local_log[1][1]["loss_objective"] != 0.0   # the actor did learn: the sync carried real weights
