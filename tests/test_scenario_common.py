from dataclasses import dataclass, field

import pytest

from scenarios._common import ScenarioContext, load_config, map_trials


@dataclass
class _Inner:
    k: float = 1.0


@dataclass
class _Cfg:
    n: int = 3
    name: str = "a"
    inner: _Inner = field(default_factory=_Inner)


def _square(x):
    return x * x


def test_load_config_typed_overrides(tmp_path):
    cfg = load_config(_Cfg, data="n: 5\ninner: {k: 2.5}\n")
    assert cfg.n == 5 and cfg.name == "a" and cfg.inner.k == 2.5
    with pytest.raises(Exception):
        load_config(_Cfg, data="n: five\n")
    with pytest.raises(ValueError, match="--config"):
        load_config(_Cfg, config_file=str(tmp_path / "missing.yaml"))


def test_trials_and_pool(tmp_path):
    ctx = ScenarioContext(name="x", out_dir=tmp_path, quick=True)
    assert ctx.trials_or(25, 2) == 2
    ctx.trials = 7
    assert ctx.trials_or(25, 2) == 7
    assert map_trials(_square, range(5), jobs=1) == [0, 1, 4, 9, 16]
    assert map_trials(_square, range(4), jobs=2) == [0, 1, 4, 9]
