from dataclasses import dataclass, field

import pytest

from s2r import config
from s2r.errors import S2RError


@dataclass
class Inner:
    lr: float = 1e-3
    steps: int = 10
    tasks: list[str] = field(default_factory=lambda: ["PickCube"])


@dataclass
class Outer:
    name: str = "run"
    flag: bool = False
    inner: Inner = field(default_factory=Inner)


def test_save_load_round_trip(tmp_path):
    cfg = config.apply_overrides(Outer(), ["inner.lr=3e-4", "flag=true", "inner.tasks=[PickCube,PushCube]"])
    assert cfg.inner.lr == pytest.approx(3e-4) and cfg.flag is True
    assert cfg.inner.tasks == ["PickCube", "PushCube"]
    config.save(cfg, tmp_path / "c.yaml")
    assert config.load(Outer, tmp_path / "c.yaml") == cfg


@pytest.mark.parametrize("bad, msg", [
    ("inner.nope=1", "no key 'nope'"),
    ("inner.steps=abc", "must be int"),
    ("nokey", "key=value"),
    ("zzz.lr=1", "no config section"),
])
def test_bad_overrides_are_clear(bad, msg):
    with pytest.raises(S2RError, match=msg):
        config.apply_overrides(Outer(), [bad])


def test_unknown_key_in_file(tmp_path):
    (tmp_path / "c.yaml").write_text("name: x\nbogus: 1\n")
    with pytest.raises(S2RError, match="Unknown key"):
        config.load(Outer, tmp_path / "c.yaml")
