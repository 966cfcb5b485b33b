"""``s2r serve``: s2r's simulator as the robot, driven through PolicyClient against a server on
127.0.0.1, runs the same episodes as the exported artifact in-process (same seeds, same actions,
same success and return), both through the closed loop ``s2r eval`` runs (``run_episode``);
mismatched observations, a dead port, a restarted server, a slow server, concurrent clients and
the command line's refusals and Ctrl-C."""
from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from s2r.cli import main
from s2r.errors import S2RError
from s2r.export import closed_loop
from s2r.export.client import PolicyClient
from s2r.export.closed_loop import ArtifactPolicy, in_process
from s2r.export.protocol import PROTOCOL, pack, unpack
from s2r.export.runtime import ExportedPolicy
from s2r.export.serve import PolicyServer

SEEDS = [0, 1, 2]
STEPS = 16          # episode length (the env's time limit here): 4 policy calls of 4 actions
HW = 64


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    from s2r.envs.make import make_env
    from s2r.export.from_run import export_for_env
    from s2r.export.record import interface
    from s2r.trainers.policies import build_policy

    root = tmp_path_factory.mktemp("serve")
    env = make_env("PickCube", "panda", "front", "L0", image_size=(HW, HW), max_episode_steps=STEPS)
    obs, info = env.reset(seed=0)
    torch.manual_seed(0)
    pcfg = {"cameras": ["front"], "image_size": [HW, HW],
            "proprio_layout": env.unwrapped.observation_layouts()["proprio"].to_json(), "action_dim": 4, "chunk": 8,
            "encoder_channels": [8, 16, 16, 16], "d_model": 32, "head_layers": 1}
    export_for_env(build_policy("chunk_vla", pcfg).eval(), pcfg, interface(env, obs), root / "export", 4,
                   ("torchscript",), log=lambda s: None)
    # an RGB-D policy returning 2 actions per call: another interface (the front rig has depth)
    dcfg = dict(pcfg, use_depth=True)
    export_for_env(build_policy("chunk_vla", dcfg).eval(), dcfg, interface(env, obs), root / "export_d", 2,
                   ("torchscript",), log=lambda s: None)
    path = root / "export" / "policy.pt"
    policy = ExportedPolicy(path)
    lines: list[str] = []
    server = PolicyServer(policy, port=0, log=lines.append).start()
    yield SimpleNamespace(root=root, env=env, path=path, policy=policy, server=server, lines=lines,
                          obs=wire_obs(obs, policy.cameras, info["instruction"]), env_obs=obs,
                          depth_policy=ExportedPolicy(root / "export_d" / "policy.pt"))
    server.shutdown()
    env.close()


def wire_obs(env_obs: dict, cameras: list[str], instruction: str) -> dict:
    """What a robot sends, from a simulator observation."""
    cams = env_obs["cameras"]
    return {"images": {c: cams[c]["rgb"] for c in cameras}, "proprio": env_obs["proprio"],
            "instruction": instruction,
            "intrinsic": {c: cams[c]["intrinsic"] for c in cameras},
            "extrinsic": {c: cams[c]["extrinsic"] for c in cameras}}


def through(client: PolicyClient, cameras: list[str]):
    def check(chunk):
        assert chunk.units == ["m", "m", "m", "normalised (+1 open, -1 closed)"] and chunk.actions.shape == (4, 4)
    return closed_loop.through(client, cameras, check)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_served_policy_runs_the_same_episodes_as_in_process(served):
    from s2r.trainers.evaluate import run_episode

    cams, n_exec = served.policy.cameras, int(served.policy.sidecar["action"]["n_execute"])
    before = served.server.requests
    with PolicyClient(port=served.server.port, timeout=10) as client:
        assert client.spec.cameras == cams and client.spec.camera_hw == (HW, HW)
        for seed in SEEDS:
            local, remote = ArtifactPolicy(in_process(served.policy), cams), ArtifactPolicy(through(client, cams), cams)
            a = run_episode(served.env, local, seed, n_exec, lang_fn=local.lang)
            b = run_episode(served.env, remote, seed, n_exec, lang_fn=remote.lang)
            assert a["steps"] == b["steps"] == STEPS and len(remote.chunks) == STEPS // n_exec
            assert (a["success_once"], a["success_at_end"]) == (b["success_once"], b["success_at_end"])
            assert a["return"] == pytest.approx(b["return"], abs=1e-6)
            np.testing.assert_allclose(np.stack(remote.chunks), np.stack(local.chunks), atol=1e-6, rtol=0)
            if seed == SEEDS[0]:
                first = local.chunks
    assert served.server.requests - before == len(SEEDS) * STEPS // n_exec
    # the policy answers what it sees: another seed's episode gets other actions
    assert np.abs(np.stack(first) - np.stack(local.chunks)).max() > 1e-4


def test_client_refuses_a_mismatched_observation_before_sending(served):
    obs, n = served.obs, served.server.requests
    bad = {"cameras": {**obs, "images": {"left": obs["images"]["front"]}},
           "size": {**obs, "images": {"front": obs["images"]["front"][:32]}},
           "proprio": {**obs, "proprio": obs["proprio"][:-1]},
           "instruction": {**obs, "instruction": "pick up the blue cube"}}
    expect = {"cameras": r"has cameras \['left'\], the served policy takes \['front'\]",
              "size": r"image is uint8 \[32, 64, 3\], the served policy takes uint8 RGB \[64, 64, 3\]",
              "proprio": r"obs\['proprio'\] has shape \[\d+\], the served policy takes \d+ values \(joint_pos",
              "instruction": r"'pick up the blue cube' is not baked into the served policy"}
    with PolicyClient(port=served.server.port) as client:
        for key, o in bad.items():
            with pytest.raises(S2RError, match=expect[key]):
                client.infer(o)
        assert served.server.requests == n          # nothing was sent
        # proprio by field name is the same observation
        fields = client.spec.proprio.split(obs["proprio"])
        np.testing.assert_array_equal(client.infer({**obs, "proprio": fields}).actions, client.infer(obs).actions)


def test_server_refuses_a_mismatched_observation_with_its_reason(served):
    from websockets.sync.client import connect

    obs = served.obs
    with connect(served.server.url, compression=None, proxy=None) as ws:
        hello = unpack(ws.recv(timeout=10))
        assert hello["type"] == "hello" and hello["protocol"] == PROTOCOL
        assert hello["sidecar"]["proprio_layout"] == served.policy.sidecar["proprio_layout"]
        ws.send(pack({"type": "infer", "id": 7, "obs": {**obs, "images": {"front": obs["images"]["front"][..., :1]}}}))
        r = unpack(ws.recv(timeout=10))
        assert r["type"] == "error" and r["id"] == 7 and "the served policy takes uint8 RGB [64, 64, 3]" in r["message"]
        ws.send(b"\xc1 not msgpack")
        assert "Bad request" in unpack(ws.recv(timeout=10))["message"]
        ws.send(pack({"type": "infer", "id": 8, "obs": obs}))       # the connection is still usable
        r = unpack(ws.recv(timeout=10))
        assert r["type"] == "action" and r["id"] == 8 and r["actions"].shape == (4, 4) and r["infer_ms"] > 0


def test_client_against_a_dead_port_fails_after_its_retries():
    port = free_port()
    t0 = time.monotonic()
    with pytest.raises(S2RError, match=rf"Could not reach the policy server at ws://127.0.0.1:{port} after 3 "
                       r"attempts .*ConnectionRefused.* Is `s2r serve POLICY` running"):
        PolicyClient(port=port, timeout=2, retries=2, backoff=0.05)
    assert time.monotonic() - t0 < 5


def test_restarted_server_is_reconnected_and_a_slow_one_times_out(served):
    port = free_port()
    first = PolicyServer(served.policy, port=port, log=lambda s: None).start()
    client = PolicyClient(port=port, timeout=10, retries=8, backoff=0.05, max_backoff=0.5)
    want = client.infer(served.obs).actions
    first.shutdown()
    holder = {}
    restart = threading.Timer(0.3, lambda: holder.setdefault(
        "server", PolicyServer(served.policy, port=port, delay_ms=300, log=lambda s: None).start()))
    restart.start()
    try:
        got = client.infer(served.obs)           # sent while the server is down: reconnects, then answers
        assert client.reconnects == 1
        np.testing.assert_array_equal(got.actions, want)
        assert got.server_ms >= 300 and got.round_trip_ms >= 300   # the restarted server's added delay
        client.timeout = 0.1
        with pytest.raises(S2RError, match=r"did not reply within 0.1 s"):
            client.infer(served.obs)
        client.timeout = 10
        np.testing.assert_array_equal(client.infer(served.obs).actions, want)   # a fresh connection
    finally:
        restart.join()
        client.close()
        holder["server"].shutdown()


def test_concurrent_clients_get_their_own_answers(served):
    rng = np.random.default_rng(0)
    obs = [{**served.obs, "images": {"front": rng.integers(0, 256, (HW, HW, 3), dtype=np.uint8)}} for _ in range(2)]
    with PolicyClient(port=served.server.port) as c:
        want = [c.infer(o).actions for o in obs]
    got: list[list[np.ndarray]] = [[], []]

    def worker(i: int) -> None:
        with PolicyClient(port=served.server.port, timeout=20) as c:
            got[i] = [c.infer(obs[i]).actions for _ in range(4)]

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(2):
        assert len(got[i]) == 4 and all(np.array_equal(g, want[i]) for g in got[i])
    assert not np.allclose(want[0], want[1])
    assert sum("connected" in line for line in served.lines) >= 3   # the server says who connects


def test_cli_refuses_bad_inputs(served, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["serve", str(tmp_path / "missing.pt")])
    assert e.value.code == 2 and "no file" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["serve", str(served.path), "--port", "70000"])
    assert e.value.code == 2 and "expected a TCP port from 0 to 65535" in capsys.readouterr().err
    corrupt = tmp_path / "policy.pt"
    corrupt.write_bytes(b"not a torchscript file")
    assert main(["serve", str(corrupt), "--port", "0"]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "s2r serve: error:" in err and "is not a TorchScript policy" in err
    assert main(["serve", str(served.path), "--port", str(served.server.port)]) == 2
    assert "the port is in use" in " ".join(capsys.readouterr().err.split())
    assert main(["serve", str(served.path), "--host", "no-such-host.invalid", "--port", "0"]) == 2
    assert "is not a known name or address" in " ".join(capsys.readouterr().err.split())


def test_cli_serves_until_ctrl_c(served):
    """Also when its parent ignores SIGINT (inherited across exec, as from a pytest worker)."""
    proc = subprocess.Popen([sys.executable, "-m", "s2r", "serve", str(served.path), "--port", "0", "--threads", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        line = proc.stdout.readline()
        assert line.startswith("serving ") and "Ctrl-C stops" in line, line + proc.stderr.read()
        port = int(line.split("ws://127.0.0.1:")[1].split(";")[0])
        with PolicyClient(port=port, timeout=20) as client, PolicyClient(port=served.server.port) as ref:
            np.testing.assert_allclose(client.infer(served.obs).actions, ref.infer(served.obs).actions, atol=1e-6)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill() if proc.poll() is None else None
    assert proc.returncode == 0, err
    assert "stopped: 1 requests over 1 connections" in out


def test_robot_side_needs_no_torch(served):
    """The client, connected and answered, in a process that never imports torch."""
    code = ("import sys, numpy as np\n"
            "from s2r.export.client import PolicyClient\n"
            f"c = PolicyClient(port={served.server.port}, timeout=20)\n"
            "h, w = c.spec.camera_hw\n"
            "obs = {'images': {k: np.zeros((h, w, 3), np.uint8) for k in c.spec.cameras},\n"
            "       'proprio': np.zeros(c.spec.proprio_dim), 'instruction': c.spec.instructions[0]}\n"
            "print(c.infer(obs).actions.shape, 'torch' in sys.modules)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["(4,", "4)", "False"]


def test_depth_policy_is_served_and_a_changed_interface_is_refused(served):
    """A depth policy gets depth by camera name; a client whose server comes back serving another
    interface (here: depth input, 2 actions per call) is told so instead of switching silently."""
    dpol, port = served.depth_policy, free_port()
    client = PolicyClient(port=port, timeout=10, retries=8, backoff=0.05, max_backoff=0.5, connect=False)
    with PolicyServer(dpol, port=port, log=lambda s: None).start():
        obs = {**served.obs, "depth": {"front": served.env_obs["cameras"]["front"]["depth"]}}
        with pytest.raises(S2RError, match=r"depth is float32 \[32, 64, 1\], the served policy takes float metres"):
            client.infer({**obs, "depth": {"front": obs["depth"]["front"][:32]}})
        got = client.infer(obs).actions
        cam = served.env_obs["cameras"]["front"]
        want = dpol(cam["rgb"][None, None], served.env_obs["proprio"][None],
                    np.asarray([dpol.instruction_index(obs["instruction"])]), cam["intrinsic"][None, None],
                    cam["extrinsic"][None, None], cam["depth"][None, None])[0]
        np.testing.assert_allclose(got, want, atol=1e-6)
        assert got.shape == (2, 4)
    with PolicyServer(served.policy, port=port, log=lambda s: None).start():
        with pytest.raises(S2RError, match=r"came back serving a different interface .*'use_depth': False"):
            client.infer(obs)
    client.close()
