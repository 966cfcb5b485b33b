"""s2r sysid: known-answer recovery on logs of s2r's own simulated arm, the message layouts real
stacks publish (parsing only, on tiny logs written with mcap_ros2's writer), the missing-topic
error, transfer profiles and --transfer-profile reaching the env's draws."""
from __future__ import annotations

import argparse

import numpy as np
import pytest

from s2r.domain_rand import joint_log as jl
from s2r.domain_rand.profile import TransferProfile, load_profile, profile_from_fit, save_profile
from s2r.errors import S2RError

ARM = ["joint1", "joint2", "joint3"]


def _write_states(w: jl.JointLogWriter, seconds: float = 1.0, names=ARM, extra: bool = False) -> None:
    for k in range(int(seconds * 100)):
        q = [0.01 * k + i for i in range(len(names))]
        w.state(1_000_000_000 + k * 10_000_000, names + (["camera_pan"] if extra else []),
                q + ([9.0] if extra else []), [0.1] * (len(names) + extra))


@pytest.mark.parametrize("command_type", [jl.JOINT_STATE, jl.FLOAT64_ARRAY, jl.TRAJECTORY])
@pytest.mark.parametrize("form", ["ros2", "ros1"])
def test_command_types_and_schema_forms(tmp_path, command_type, form):
    path = tmp_path / "log.mcap"
    w = jl.JointLogWriter(path, command_type=command_type, schema_form=form)
    _write_states(w, extra=True)
    for m in range(10):  # 10 Hz commands beside 100 Hz states
        w.command(1_000_000_000 + m * 100_000_000, ARM, [0.5 * m, -0.5 * m, m])
    w.close()
    log = jl.read_joint_log(path, ARM)
    assert set(log.states) == set(ARM) and set(log.commands) == set(ARM)  # camera_pan is not s2r's
    assert log.states["joint2"].t.size == 100 and log.commands["joint1"].t.size == 10
    np.testing.assert_allclose(log.commands["joint2"].q, -0.5 * np.arange(10))
    np.testing.assert_allclose(np.diff(log.commands["joint1"].t), 0.1, atol=1e-9)
    np.testing.assert_allclose(log.states["joint1"].v, 0.1)
    assert all(s == jl.short_name(s) for s in log.topics.values())


def _vendor_log(path, extra_joint: bool = True) -> None:
    """A vendor command message (names + encoder ticks) and per-joint std_msgs/Float64 topics."""
    from mcap_ros2.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        js = w.register_msgdef("sensor_msgs/msg/JointState", jl.msgdef(jl.JOINT_STATE))
        vendor = w.register_msgdef("acme_msgs/msg/ServoTargets", "string[] servo_names\nint32[] ticks\n")
        f64 = w.register_msgdef("std_msgs/msg/Float64", "float64 data\n")
        for k in range(100):
            t = 1_000_000_000 + k * 10_000_000
            w.write_message("/acme/servo_states", js, {
                "header": {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": ""}, "name": ["s1", "s2", "s9"],
                "position": [0.1, 0.2, 0.3], "velocity": [], "effort": []}, log_time=t, publish_time=t)
            if k % 10 == 0:
                names = ["s1", "s2"] + (["s9"] if extra_joint else [])
                w.write_message("/acme/servo_targets", vendor, {"servo_names": names,
                                "ticks": [4096, -2048, 7][:len(names)]}, log_time=t, publish_time=t)
                w.write_message("/acme/gripper_cmd", f64, {"data": 0.02}, log_time=t, publish_time=t)
        w.finish()


def test_vendor_message_map_ticks_and_per_joint_topics(tmp_path):
    path = tmp_path / "vendor.mcap"
    _vendor_log(path)
    (tmp_path / "map.yaml").write_text(
        "commands:\n"
        "  - {topic: /acme/servo_targets, names_field: servo_names, values_field: ticks, scale: 651.8986}\n"
        "  - {topic: /acme/gripper_cmd, values_field: data, names: [finger]}\n"
        "states: {topic: /acme/servo_states}\n"
        "joint_names: {s1: joint1, s2: joint2, finger: joint7}\n")
    log = jl.read_joint_log(path, ARM + ["joint7"], jl.load_map(tmp_path / "map.yaml"))
    np.testing.assert_allclose(log.commands["joint1"].q[0], 4096 / 651.8986)  # ticks -> rad
    np.testing.assert_allclose(log.commands["joint2"].q[0], -2048 / 651.8986)
    np.testing.assert_allclose(log.commands["joint7"].q, 0.02)
    assert set(log.commands) == {"joint1", "joint2", "joint7"} and set(log.states) == {"joint1", "joint2"}


def test_unknown_vendor_schema_asks_for_the_fields(tmp_path):
    path = tmp_path / "vendor.mcap"
    _vendor_log(path)
    jmap = jl.parse_map({"commands": "/acme/servo_targets", "states": "/acme/servo_states"})
    with pytest.raises(S2RError, match="values_field"):
        jl.read_joint_log(path, ARM, jmap)


def test_bad_maps_are_refused():
    with pytest.raises(S2RError, match="unknown keys"):
        jl.parse_map({"topics": {}})
    with pytest.raises(S2RError, match="scale"):
        jl.parse_map({"commands": {"topic": "/c", "scale": 0}})


def test_missing_topics_error_lists_the_log(tmp_path):
    path = tmp_path / "states_only.mcap"
    w = jl.JointLogWriter(path)
    _write_states(w)
    w.close()
    with pytest.raises(S2RError) as e:
        jl.read_joint_log(path, ARM)
    msg = str(e.value)
    assert "no joint command topic" in msg and "/joint_states (sensor_msgs/JointState)" in msg and "--map" in msg
    assert "\n" not in msg


def test_a_log_cut_short_is_read_up_to_the_damage(tmp_path, capsys):
    path = tmp_path / "full.mcap"
    w = jl.JointLogWriter(path, chunk_size=4096)
    for k in range(400):  # in time order, as a recorder writes
        t = 1_000_000_000 + k * 10_000_000
        if k % 10 == 0:
            w.command(t, ARM, [0.01 * k] * 3)
        w.state(t, ARM, [0.01 * k] * 3)
    w.close()
    cut = tmp_path / "cut.mcap"  # a recorder killed mid-write: no summary, a torn last chunk
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.7)])
    log = jl.read_joint_log(cut, ARM)
    assert 100 < log.states["joint1"].t.size < 400 and log.commands["joint1"].t.size > 0
    assert "damaged at its end" in capsys.readouterr().err


def test_gaps_split_segments():
    from s2r.domain_rand.sysid import split_segments

    t = np.r_[np.arange(0, 2, 0.01), np.arange(3, 4, 0.01)]  # a 1 s dropout (driver restart)
    segs = split_segments(t, 0.25)
    assert len(segs) == 2 and segs[0][1] < 2 and segs[1][0] == pytest.approx(3.0)


def test_known_answer_recovery(tmp_path):
    """An 8 s log of s2r's simulated PIPER with 2 control steps of latency, stiffness x0.7, damping
    x1.3 and 1 mrad noise (10 Hz commands, 100 Hz states): sysid gets the latency within one
    control step and the gains within 20 %, and tracks far better than the nominal arm. (The
    damping/stiffness ratio is what any log pins down; the absolute level needs a log rich in
    force-limited steps, and some short logs fit as well with both scaled up: docs/sysid.md.)"""
    from s2r.domain_rand import sysid

    truth = sysid.Truth(latency_steps=2, stiffness_scale=0.7, damping_scale=1.3, noise=0.001)
    path = sysid.record_known_log(tmp_path / "piper.mcap", "piper", truth, seconds=8.0, seed=3)
    res, model, best = sysid.identify([path], "piper", window_s=4.0, max_latency_s=0.3, bootstrap=2)
    arm = res.arm_mask()
    assert res.gripper == ["joint7"]
    assert np.all(np.abs(res.latency_s - truth.latency_steps * 0.05) < 0.05)
    assert np.all(np.abs(res.stiffness_scale[arm] / truth.stiffness_scale - 1) < 0.2)
    assert np.all(np.abs(res.damping_scale[arm] / truth.damping_scale - 1) < 0.2)
    ratio = res.damping_scale[arm] / res.stiffness_scale[arm]
    assert np.all(np.abs(ratio / (truth.damping_scale / truth.stiffness_scale) - 1) < 0.1)
    assert np.all(res.rms_after < res.rms_before / 5)
    # the gain level that fits as well brackets the truth, and the profile's ranges cover it
    assert np.all(res.level_low[arm] <= 1.0) and np.all(res.level_high[arm] >= 1.0)
    assert np.all(res.stiffness_scale[arm] * res.level_low[arm] <= truth.stiffness_scale * 1.05)
    assert np.all(res.stiffness_scale[arm] * res.level_high[arm] >= truth.stiffness_scale * 0.95)
    prof = profile_from_fit(res)
    k_lo, k_hi = prof.ranges["transfer.stiffness_scale"]
    assert k_lo <= truth.stiffness_scale <= k_hi
    lo, hi = prof.ranges["transfer.action_latency"]
    assert lo <= truth.latency_steps <= hi
    png = sysid.plot(model, best, tmp_path / "fit.png")
    assert png.stat().st_size > 10_000


def _profile(tmp_path, latency=(5, 6)) -> str:
    prof = TransferProfile({"transfer.action_latency": latency, "transfer.stiffness_scale": (0.5, 0.6),
                            "transfer.damping_scale": (1.5, 1.6)}, "piper", {"action_latency_steps": 5})
    return str(save_profile(prof, tmp_path / "fitted.yaml"))


def test_profile_round_trip_and_validation(tmp_path):
    path = _profile(tmp_path)
    back = load_profile(path)
    assert back.ranges["transfer.action_latency"] == (5, 6) and back.robot == "piper"
    assert back.range_of("transfer.action_latency").kind == "randint"
    (tmp_path / "bad.yaml").write_text("s2r_transfer_profile: 1\nranges: {transfer.action_latency: [1.5, 3]}\n")
    with pytest.raises(S2RError, match="whole numbers"):
        load_profile(tmp_path / "bad.yaml")
    (tmp_path / "bad2.yaml").write_text("s2r_transfer_profile: 1\nranges: {transfer.latency: [1, 3]}\n")
    with pytest.raises(S2RError, match="not a transfer value"):
        load_profile(tmp_path / "bad2.yaml")


def test_transfer_profile_changes_the_drawn_ranges(tmp_path):
    from s2r.domain_rand.transfer import TransferState, parse_transfer, with_profile

    path = _profile(tmp_path)
    nominal, fitted = TransferState(parse_transfer("actuation,physics")), TransferState(
        with_profile("actuation,physics", path))
    lat_n, lat_f, ks_f = set(), set(), []
    for seed in range(30):
        d_n, d_f = {}, {}
        nominal.begin_episode(d_n, seed)
        fitted.begin_episode(d_f, seed)
        lat_n.add(d_n["transfer.action_latency"])
        lat_f.add(d_f["transfer.action_latency"])
        ks_f.append(d_f["transfer.stiffness_scale"])
        assert d_f["transfer.mass_scale"] == d_n["transfer.mass_scale"]  # keys the profile leaves alone
    assert lat_n <= {0, 1, 2} and lat_f == {5, 6}
    assert 0.5 <= min(ks_f) and max(ks_f) <= 0.6
    with pytest.raises(S2RError, match="does not exist"):
        with_profile("actuation", str(tmp_path / "missing.yaml"))


def test_transfer_profile_flags_reach_the_run_config(tmp_path):
    from s2r.commands import train
    from s2r.trainers.eval_cache import env_kwargs

    path = _profile(tmp_path)
    parser = argparse.ArgumentParser()
    train.register(parser.add_subparsers())
    args = parser.parse_args(["train", "--env", "PickCube", "--transfer-profile", path])
    cfg = train.config_from_args(args)
    assert cfg.env.transfer_profile == str(tmp_path.resolve() / "fitted.yaml")
    assert env_kwargs(cfg)["transfer_profile"] == cfg.env.transfer_profile  # what eval and PPO workers get
    (tmp_path / "bad.yaml").write_text("ranges: {}\n")
    with pytest.raises(S2RError, match="env.transfer_profile"):
        train.config_from_args(parser.parse_args(["train", "--env", "PickCube", "--transfer-profile",
                                                  str(tmp_path / "bad.yaml")]))


def test_cli_refuses_a_log_without_commands(tmp_path, capsys):
    from s2r.cli import main

    path = tmp_path / "states_only.mcap"
    w = jl.JointLogWriter(path)
    _write_states(w)
    w.close()
    out = tmp_path / "out"
    assert main(["sysid", str(path), "--robot", "piper", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "/joint_states (sensor_msgs/JointState)" in err and not out.exists()
    assert main(["sysid", str(path), "--robot", "ur5"]) == 2
    assert "Unknown robot" in capsys.readouterr().err


def test_env_draws_from_the_profile(tmp_path):
    """The task env itself (what PPO's workers and every evaluation condition build): a profile's
    latency and gains in the episode's draw, the told latency and the joints' drives."""
    from s2r.domain_rand.transfer import with_profile
    from s2r.envs import make_env

    env = make_env("PickCube", "piper", "front", "L0", image_size=(32, 32), obs_mode="state_dict",
                   transfer=with_profile("actuation,physics", _profile(tmp_path)))
    try:
        for seed in range(3):
            obs, info = env.reset(seed=seed)
            assert info["rand"]["transfer.action_latency"] in (5, 6)
            assert float(obs["action_latency"][0]) == info["rand"]["transfer.action_latency"]
            ks = info["rand"]["transfer.stiffness_scale"]
            assert 0.5 <= ks <= 0.6
            j = env.unwrapped.agent.robot.active_joints[0]._objs[0]
            assert j.stiffness == pytest.approx(4e3 * ks, rel=1e-5)  # PIPER's nominal arm stiffness
    finally:
        env.close()
