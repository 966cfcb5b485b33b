"""Parallel demo recording: a real dataset, `s2r demos info`, and resume after kill -9."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from s2r.dataset import DemoDataset
from s2r.trainers.demos import DemoConfig, record_demos

CLI = [sys.executable, "-m", "s2r"]


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos") / "pick"
    cfg = DemoConfig(task="PickCube", robot="panda", cameras="stereo", rand="L1", n=3, workers=2,
                     image_size=(32, 32))
    return record_demos(cfg, out, progress=False)


def test_recorded_dataset_contents(small_dataset):
    ds = DemoDataset.open(small_dataset.root, verify=True)
    assert len(ds) == 3 and all(e["success"] for e in ds.infos)
    ep = ds.episode(0)
    T = ep.batch_size[0]
    assert ep["obs", "cameras", "left", "rgb"].shape == (T, 32, 32, 3)
    assert ep["obs", "cameras", "right", "intrinsic"].shape == (T, 3, 3)
    assert ep["action"].shape == (T, 4) and ep["success"][-1]
    assert ds.infos[0]["instruction"] and ds.infos[0]["rand"]
    assert len(ds.seeds()) == 3


def test_demos_info_cli(small_dataset, tmp_path):
    video = tmp_path / "v.mp4"
    r = subprocess.run(CLI + ["demos", "info", str(small_dataset.root), "--verify", "--video", str(video)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "episodes  3   success 100.0%" in r.stdout
    assert "MiB" in r.stdout
    assert video.stat().st_size > 1000


def test_info_on_damaged_dataset_is_clear(small_dataset, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(small_dataset.root, bad)
    f = bad / "episodes" / "000001" / "action.memmap"
    f.write_bytes(f.read_bytes()[:7])
    r = subprocess.run(CLI + ["demos", "info", str(bad)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "damaged" in r.stderr and "000001" in r.stderr


N_RESUME = 24  # enough that the kill lands mid-recording: 6 short episodes could all finish between polls


def test_killed_recording_resumes(tmp_path):
    out = tmp_path / "ds"
    cmd = CLI + ["demos", "--env", "PickCube", "--robot", "panda", "--cameras", "front", "--rand", "L0",
                 "-n", str(N_RESUME), "--size", "32", "--out", str(out)]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 240
    while time.time() < deadline:
        idx = out / "index.json"
        if idx.exists() and len(json.loads(idx.read_text())["episodes"]) >= 2:
            break
        time.sleep(0.5)
    else:
        p.kill()
        pytest.fail("recording produced no episodes in time")
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    before = DemoDataset.open(out, verify=True)
    n_before, seeds_before = len(before), before.seeds()
    assert 2 <= n_before < N_RESUME
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stderr[-2000:]
    after = DemoDataset.open(out, verify=True)
    assert len(after) == N_RESUME
    assert seeds_before <= after.seeds() and len(after.seeds()) == N_RESUME
    assert not [p for p in (out / "episodes").iterdir() if p.name.startswith(".tmp")]


def test_episodes_are_committed_in_seed_order_whatever_order_workers_finish():
    """A recording keeps the first successful seeds: episodes finishing early wait for the seeds
    before them, so the kept set does not depend on which worker was faster."""
    from s2r.trainers.demos import SeedOrder

    order = SeedOrder(10)
    assert order.add(12, "c") == [] and order.add(11, "b") == []
    assert order.add(10, "a") == ["a", "b", "c"] and not order.pending
    assert order.add(14, "e") == [] and order.add(13, "d") == ["d", "e"]


def test_a_recording_that_kept_nothing_leaves_no_dataset(small_dataset, tmp_path):
    """`s2r demos` into a new folder that fails before its first episode removes the folder it
    made (an empty dataset, or one whose metadata was not yet written); finished episodes stay."""
    import shutil

    from s2r.commands.demos import _remove_if_empty

    new = tmp_path / "new"
    DemoDataset.create(new, {k: v for k, v in small_dataset.meta.items() if k != "format_version"})
    _remove_if_empty(new)
    assert not new.exists()
    half = tmp_path / "half"
    (half / "episodes").mkdir(parents=True)
    _remove_if_empty(half)
    assert not half.exists()
    kept = shutil.copytree(small_dataset.root, tmp_path / "kept")
    _remove_if_empty(kept)
    assert len(DemoDataset.open(kept, verify=True)) == 3


def _flat(tree, prefix=""):
    if isinstance(tree, dict):
        for k in sorted(tree):
            yield from _flat(tree[k], f"{prefix}/{k}")
    else:
        yield prefix, tree


def test_an_episode_does_not_depend_on_what_the_env_played_before():
    """A seed records the same episode on a fresh env and on one that has just played it (the
    grasp flag at reset once read the previous episode's contacts): what lets a worker restarted
    after a crash re-record its seeds exactly."""
    import numpy as np

    from s2r.trainers.demos import EpisodePlayer

    player = EpisodePlayer(DemoConfig(task="PickCube", robot="panda", cameras="front", rand="L0", n=1,
                                      image_size=(16, 16)))
    try:
        first, again = dict(_flat(player.play(0)[1])), dict(_flat(player.play(0)[1]))
    finally:
        player.env.close()
    assert first.keys() == again.keys()
    for key in first:
        np.testing.assert_array_equal(first[key], again[key], err_msg=key)
