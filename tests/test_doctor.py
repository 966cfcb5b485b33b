"""s2r doctor: success path renders a frame; a broken Vulkan ICD gives the apt fix and exit 1."""
import os
import re
import subprocess
import sys


def doctor(env_extra=None):
    env = dict(os.environ)
    env.update(env_extra or {})
    return subprocess.run([sys.executable, "-m", "s2r", "doctor"], capture_output=True, text=True,
                          env=env, timeout=600)


def test_doctor_success_reports_versions_device_and_frame_time():
    r = doctor()
    assert r.returncode == 0, r.stdout + r.stderr
    for pkg in ("torch", "mani_skill", "sapien", "torchrl"):
        assert re.search(rf"^\s*{pkg}: \d", r.stdout, re.M), pkg
    assert re.search(r"vulkan device: \S+", r.stdout)
    m = re.search(r"render 128x128: ([\d.]+) ms/frame", r.stdout)
    assert m and 0 < float(m.group(1)) < 10_000


def test_doctor_missing_icd_fails_with_fix():
    r = doctor({"VK_ICD_FILENAMES": "/nonexistent/lvp_icd.json"})
    assert r.returncode == 1
    assert "/nonexistent/lvp_icd.json" in r.stderr
    assert "apt-get install -y -t bookworm-backports mesa-vulkan-drivers" in r.stderr
