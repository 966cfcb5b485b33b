"""TrainConfig: presets, CLI-style overrides, YAML round trip, errors."""
from __future__ import annotations

import pytest

from s2r.config import load, save
from s2r.errors import S2RError
from s2r.trainers.config import TrainConfig, make_config


def test_defaults_match_the_issue():
    cfg = make_config()
    assert cfg.env.tasks == ["PickCube"] and cfg.env.robot == "panda" and cfg.env.cameras == "stereo"
    # L0-L3, and L2 under the actuation randomization PPO collects in
    assert cfg.eval.levels == ["L0", "L1", "L2", "L3", "L2+actuation"] and cfg.eval.episodes >= 100
    from s2r.trainers.run import ppo_condition

    assert cfg.ppo.transfer == "actuation" and ppo_condition(cfg) == "L2+actuation"
    assert ppo_condition(make_config("default", ["ppo.transfer=none"])) == "L2"
    assert cfg.policy["name"] == "chunk_vla"


def test_quick_preset_and_overrides_and_round_trip(tmp_path):
    cfg = make_config("quick", ["bc.steps=7", "policy.chunk=8", "env.tasks=[PickCube,PushCube]"], rand="L1")
    assert cfg.bc.steps == 7 and cfg.policy["chunk"] == 8 and cfg.env.rand == "L1"
    assert cfg.env.tasks == ["PickCube", "PushCube"]
    assert cfg.eval.levels == ["L1"]           # quick evaluates the training level only
    assert cfg.demos.episodes < make_config().demos.episodes
    save(cfg, tmp_path / "config.yaml")
    assert load(TrainConfig, tmp_path / "config.yaml") == cfg


def test_bad_overrides_are_user_errors():
    with pytest.raises(S2RError, match="no key"):
        make_config("default", ["bc.stepz=3"])
    with pytest.raises(S2RError, match="int"):
        make_config("default", ["bc.steps=many"])
    with pytest.raises(S2RError, match="preset"):
        make_config("fast")
    with pytest.raises(S2RError, match="execute_steps"):
        make_config("default", ["eval.execute_steps=99"])
    with pytest.raises(S2RError, match="transfer randomization group"):
        make_config("default", ["ppo.transfer=latency"])
    with pytest.raises(S2RError, match="randomization level"):
        make_config("default", ["eval.levels=[L2,L5+actuation]"])
    assert make_config("default", ["eval.levels=[L2,L2+actuation]"]).eval.levels == ["L2", "L2+actuation"]
    with pytest.raises(S2RError, match="replay_prob"):
        make_config("default", ["ppo.replay_probe=100", "ppo.replay_prob=1.5"])
    with pytest.raises(S2RError, match="held-out"):
        make_config("default", ["ppo.replay_probe=100", "ppo.replay_seed_offset=1000050"])
    with pytest.raises(S2RError, match="ppo.reward: unknown reward 'success'; accepted: normalized_dense, sparse, final"):
        make_config("default", ["ppo.reward=success"])
    assert make_config("default", ["ppo.reward=sparse"]).ppo.reward == "sparse"
    with pytest.raises(S2RError, match="lr_min <= lr_max"):
        make_config("default", ["ppo.lr_min=1e-3", "ppo.lr_max=1e-4"])
    with pytest.raises(S2RError, match="ppo.snapshots counts the policy snapshots .* got -1"):
        make_config("default", ["ppo.snapshots=-1"])
    assert make_config("default", ["ppo.snapshots=0"]).ppo.snapshots == 0
    assert make_config("default").ppo.group_size == 4 and make_config("quick").ppo.group_size == 1
    with pytest.raises(S2RError, match="ppo.group_size must be >= 1"):
        make_config("default", ["ppo.group_size=0"])


def test_imitation_and_ppo_execute_chunks():
    cfg = make_config("default")
    assert cfg.eval.bc_execute_steps == 4 and cfg.eval.execute_steps == 4
    with pytest.raises(S2RError, match="bc_execute_steps"):
        make_config("default", ["eval.bc_execute_steps=0"])
    with pytest.raises(S2RError, match=r"ppo.minibatch \(50\) count env steps and must be multiples of eval.execute_steps \(4"):
        make_config("default", ["ppo.minibatch=50", "ppo.frames_per_batch=400"])
    assert make_config("default", ["ppo.minibatch=50", "eval.execute_steps=2"]).ppo.minibatch == 50


def test_shared_demo_folder_is_named_by_what_the_frames_depend_on(tmp_path):
    """After an upgrade that changes what the env renders, `s2r train` records fresh demos into a
    new folder instead of failing on (or silently reusing) the old ones."""
    from s2r.trainers.demos import scene_fingerprint
    from s2r.trainers.run import demo_dir

    cfg = make_config()
    d = demo_dir(cfg, "PickCube", tmp_path)
    assert d.parent == tmp_path / "demos"
    assert d.name.endswith(f"-hold{cfg.demos.hold_steps}-scene{scene_fingerprint('PickCube', 'panda')}")
    other = make_config(robot="piper")
    assert demo_dir(other, "PickCube", tmp_path) != d
    explicit = make_config(overrides=[f"demos.dir={tmp_path / 'mine'}"])
    assert demo_dir(explicit, "PickCube", tmp_path) == tmp_path / "mine"


def test_commanded_goal_replaces_the_goal_estimate_only_where_it_is_not_an_object():
    """PickCube: the policy estimates the cube and is told the goal (proprio goal_pos);
    StackCube, whose goal is cube B in view, still estimates both cubes."""
    from s2r.envs import TASKS, layout_offset, proprio_layout
    from s2r.trainers.run import _geometry

    layout = proprio_layout(9)
    pd = sum(n for _, n in layout)
    for task, points in (("PickCube", [0]), ("PlaceCube", [0]), ("PushCube", [0]), ("StackCube", [0, 7])):
        priv = sum(n for _, n in TASKS.get(task).PRIVILEGED_LAYOUT)
        geo = _geometry(make_config(overrides=[f"env.tasks=[{task}]"]), pd, priv)
        assert geo["object_points"] == points, task
        assert geo["goal_command"] == layout_offset(layout, "goal_pos") == 22 and geo["proprio_tcp"] == 18


def test_checkpoint_from_before_the_goal_command_is_refused_clearly(tmp_path):
    """A policy trained on the 2 x joints + 4 proprio of older runs cannot run on today's envs:
    loading it names the cause instead of failing inside torch later."""
    from s2r.trainers.policies import build_policy
    from s2r.trainers.run import load_policy_file, save_policy

    small = dict(cameras=["left", "right"], image_size=[32, 32], action_dim=4, chunk=4, encoder_input=32,
                 encoder_channels=[8, 16], token_grid=2, d_model=32, head_layers=1)
    save_policy(tmp_path / "old.pt", build_policy("chunk_vla", dict(small, proprio_dim=22)), "chunk_vla", "bc")
    with pytest.raises(S2RError, match=r"takes 22 proprio values.*must be trained again"):
        load_policy_file(tmp_path / "old.pt")
    save_policy(tmp_path / "new.pt", build_policy("chunk_vla", dict(small, proprio_dim=25)), "chunk_vla", "bc")
    assert load_policy_file(tmp_path / "new.pt")[0].config.proprio_dim == 25


def test_snapshots_follow_the_ppo_budget_and_old_run_configs_load(tmp_path):
    """ppo.snapshots spreads its count over whatever budget PPO has (a snapshot interval in batches
    left a 48-batch run one snapshot), and a run config from before it, with ppo.snapshot_every,
    loads as the same snapshots."""
    import yaml

    from s2r.config import to_dict
    from s2r.trainers.ppo import snapshot_interval
    from s2r.trainers.run import load_run_config

    cfg = make_config("default")
    assert cfg.ppo.snapshots == 3 and snapshot_interval(cfg.ppo) == 48                 # 144 batches
    assert snapshot_interval(make_config("default", ["ppo.total_frames=192000"]).ppo) == 16
    assert snapshot_interval(make_config("default", ["ppo.total_frames=190000"]).ppo) == 16   # 48 batches, last short
    assert snapshot_interval(make_config("default", ["ppo.snapshots=0"]).ppo) == 0
    assert snapshot_interval(make_config("quick").ppo) == 1                             # 2 batches: both kept

    for every, frames, snaps in ((48, 576000, 3), (8, 192000, 6), (0, 576000, 0), (48, 192000, 1)):
        old = to_dict(make_config("default", [f"ppo.total_frames={frames}"]))
        old["ppo"].pop("snapshots")
        old["ppo"]["snapshot_every"] = every
        run = tmp_path / f"run-{every}-{frames}"
        run.mkdir()
        (run / "config.yaml").write_text(yaml.safe_dump(old))
        assert load_run_config(run).ppo.snapshots == snaps
