"""MCAP episode logs: s2r and ROS 2 layouts round-trip, and damaged or inconsistent logs are
clear errors (no env needed: synthetic episodes)."""
from __future__ import annotations

import numpy as np
import pytest

from s2r.errors import S2RError
from s2r.export.mcap_log import (CameraSpec, EpisodeInfo, EpisodeWriter, Ros2EpisodeWriter, TopicMap,
                                 load_episode, read_mcap)

JOINTS = [f"j{i}" for i in range(9)]
K = np.array([[90.0, 0, 32], [0, 90.0, 32], [0, 0, 1]])


def _info(cams=("front",), hw=(64, 64)) -> EpisodeInfo:
    T = np.eye(4)
    T[:3, 3] = [0.3, 0.0, 0.5]
    return EpisodeInfo("panda", "PickCube", "pd_ee_delta_pos", ["m", "m", "m", "1"], 20.0, JOINTS,
                       [CameraSpec(c, hw[1], hw[0], K, T) for c in cams], seed=3)


def write_log(path, steps=6, cams=("front",), hw=(64, 64), action_dim=4, fmt="png", ros2=False, times=None):
    rng = np.random.default_rng(0)
    info = _info(cams, hw)
    w = (Ros2EpisodeWriter if ros2 else EpisodeWriter)(path, info, image_format=fmt)
    t0 = 1_700_000_000_000_000_000
    times = times or [t0 + i * 50_000_000 for i in range(steps)]
    w.write_instruction(times[0], "pick the cube")
    imgs = []
    for i, t in enumerate(times):
        im = {c: rng.integers(0, 255, (*hw, 3), dtype=np.uint8) for c in cams}
        imgs.append(im)
        tcp = np.eye(4)
        tcp[:3, 3] = [0.1 * i, 0.0, 0.2]
        w.write_step(t, im, np.arange(9) * 0.1 + i, np.ones(9) * i, np.linspace(-1, 1, action_dim) * (i + 1),
                     tcp_pose=tcp, depth={c: np.full((*hw, 1), 0.5) for c in cams}, chunk_index=i % 2)
    w.close(True, {"object.xy": np.array([0.1, 0.2])}, "pick the cube")
    return imgs


def test_s2r_log_roundtrip_foxglove_schemas(tmp_path):
    p = tmp_path / "ep.mcap"
    imgs = write_log(p)
    raw = read_mcap(p)
    assert raw.topics["/cam/front/image"] == "foxglove.CompressedImage"
    assert raw.topics["/cam/front/depth"] == "foxglove.RawImage"
    assert raw.topics["/cam/front/calibration"] == "foxglove.CameraCalibration"
    assert raw.topics["/tf"] == "foxglove.FrameTransforms"
    assert raw.topics["/robot/joint_states"] == "sensor_msgs/msg/JointState"
    meta = raw.metadata["episode"]
    assert meta["robot"] == "panda" and meta["task"] == "PickCube" and meta["seed"] == "3"
    assert meta["success"] == "true" and '"object.xy": [0.1, 0.2]' in meta["rand"]
    depth = raw.series["/cam/front/depth"].msgs[0]
    assert depth.encoding == "16UC1" and np.frombuffer(depth.data, "<u2")[0] == 500  # mm

    from mcap.reader import make_reader

    with open(p, "rb") as f:
        att = {a.name: a for a in make_reader(f).iter_attachments()}
    assert att["camera_calibration.json"].media_type == "application/json"
    assert np.allclose(__import__("json").loads(att["camera_calibration.json"].data)["front"]["K"], K)

    ep = load_episode(p, TopicMap.s2r(["front"]))
    assert np.array_equal(ep.cameras["front"].frame(4), imgs[4]["front"])   # png is lossless
    assert np.allclose(ep.joint_pos[2], np.arange(9) * 0.1 + 2)
    assert ep.actions.shape == (6, 4) and ep.chunk_index == [0, 1, 0, 1, 0, 1]
    assert np.allclose(ep.tcp_pose[3][:3, 3], [0.3, 0.0, 0.2])
    assert np.allclose(ep.cameras["front"].K, K) and ep.instruction == "pick the cube"
    assert np.allclose(ep.cam_pose["front"][:3, 3], [0.3, 0.0, 0.5])


@pytest.mark.parametrize("fmt", ["raw", "jpeg"])
def test_s2r_log_raw_and_jpeg_images(tmp_path, fmt):
    p = tmp_path / "ep.mcap"
    imgs = write_log(p, fmt=fmt)
    assert read_mcap(p).topics["/cam/front/image"] == ("foxglove.RawImage" if fmt == "raw" else "foxglove.CompressedImage")
    got = load_episode(p, TopicMap.s2r(["front"])).cameras["front"].frame(1).astype(int)
    err = np.abs(got - imgs[1]["front"]).mean()
    assert err == 0 if fmt == "raw" else 0 < err < 60   # random noise is jpeg's worst case


def test_ros2_log_reads_with_topic_map(tmp_path):
    p = tmp_path / "ros.mcap"
    imgs = write_log(p, fmt="raw", ros2=True)
    raw = read_mcap(p)
    assert raw.topics["/camera/front/image_raw"] == "sensor_msgs/msg/Image"
    assert raw.topics["/camera/front/camera_info"] == "sensor_msgs/msg/CameraInfo"
    yaml_file = tmp_path / "topics.yaml"
    yaml_file.write_text("images: {front: /camera/front/image_raw}\ncalibration: {front: /camera/front/camera_info}\n"
                         "joint_states: /joint_states\naction: /action\n")
    tm = TopicMap.s2r(["front"]).update(["instruction=/instruction"], yaml_file)
    ep = load_episode(p, tm)
    assert np.array_equal(ep.cameras["front"].frame(2), imgs[2]["front"])
    assert ep.actions.shape == (6, 4) and ep.chunk_index == [None] * 6
    assert ep.instruction == "pick the cube" and np.allclose(ep.tcp_pose[1][:3, 3], [0.1, 0, 0.2])


def test_missing_topic_lists_what_the_log_has(tmp_path):
    p = tmp_path / "ep.mcap"
    write_log(p)
    with pytest.raises(S2RError, match=r"'/camera/color'.*Topics in the log: .*/cam/front/image"):
        load_episode(p, TopicMap.s2r(["front"]).update(["image.front=/camera/color"]))
    with pytest.raises(S2RError, match="Cameras in this log: front"):
        load_episode(p, TopicMap.s2r(["left"]))
    with pytest.raises(S2RError, match="Unknown topic-map key 'imge.front'"):
        TopicMap.s2r(["front"]).update(["imge.front=/x"])


def test_truncated_log_reports_what_was_read(tmp_path):
    p = tmp_path / "ep.mcap"
    write_log(p, steps=60)
    data = p.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(S2RError, match=r"truncated or corrupt.*messages could be read \(.*/robot/joint_states: \d+"):
        load_episode(cut, TopicMap.s2r(["front"]))
    # The readable prefix is usable on request, and says what happened.
    ep = load_episode(cut, TopicMap.s2r(["front"]), allow_partial=True)
    assert 0 < len(ep.actions) < 60 and "truncated" in ep.problem


def test_corrupt_log_is_an_error(tmp_path):
    p = tmp_path / "ep.mcap"
    write_log(p, steps=40)
    data = bytearray(p.read_bytes())
    mid = len(data) // 2
    data[mid: mid + 64] = bytes(64)  # zero a block inside a compressed chunk
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(S2RError, match="truncated or corrupt"):
        load_episode(bad, TopicMap.s2r(["front"]))
    notmcap = tmp_path / "x.mcap"
    notmcap.write_bytes(b"hello world, not an mcap file at all")
    with pytest.raises(S2RError, match="not an MCAP file"):
        read_mcap(notmcap)


def test_out_of_order_timestamps(tmp_path):
    p = tmp_path / "ep.mcap"
    t0 = 1_700_000_000_000_000_000
    times = [t0, t0 + 50_000_000, t0 + 20_000_000, t0 + 150_000_000]
    write_log(p, times=times)
    with pytest.raises(S2RError, match=r"out-of-order timestamps: message 2 .*earlier than message 1"):
        load_episode(p, TopicMap.s2r(["front"]))


def test_joint_names_must_match(tmp_path):
    p = tmp_path / "ep.mcap"
    write_log(p)
    with pytest.raises(S2RError, match=r"missing: \['panda_joint1'\]"):
        load_episode(p, TopicMap.s2r(["front"]), joint_names=["panda_joint1"] + JOINTS[1:])
