from dataclasses import dataclass, field

import pytest

from scenarios._common import ConfigError, ScenarioContext, load_config, map_trials, scenario_main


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


def test_config_errors_name_the_key_or_file_and_exit_2(tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"'inner.kk' \(valid under 'inner': k\)"):
        load_config(_Cfg, data="inner: {kk: 2}\n")
    with pytest.raises(ConfigError, match=r"'bogus' \(valid: n, name, inner\)"):
        load_config(_Cfg, data="bogus: 1\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(_Cfg, data="n: [1,\n")
    with pytest.raises(ConfigError, match="does not fit"):
        load_config(_Cfg, data="n: five\n")
    bad = tmp_path / "bad.yaml"
    bad.write_text("inner: {kk: 2}\n")
    for argv, needle in ((["--config", str(bad)], "'inner.kk'"), (["--config", str(tmp_path / "none.yaml")], "none.yaml"),
                         (["--trials", "0"], "--trials")):
        with pytest.raises(SystemExit) as exit_info:
            scenario_main("x", _Cfg, lambda c, ctx: {"summary": {}}, "test", argv + ["--out", str(tmp_path / "o")])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert needle in err[-1] and "Traceback" not in "\n".join(err)


def test_trials_and_pool(tmp_path):
    ctx = ScenarioContext(name="x", out_dir=tmp_path, quick=True)
    assert ctx.trials_or(25, 2) == 2
    ctx.trials = 7
    assert ctx.trials_or(25, 2) == 7
    assert map_trials(_square, range(5), jobs=1) == [0, 1, 4, 9, 16]
    assert map_trials(_square, [], jobs=1) == []
    assert map_trials(_square, range(4), jobs=2) == [0, 1, 4, 9]


def _scenario_configs():
    import dataclasses
    import importlib
    import pkgutil

    import scenarios

    for info in pkgutil.iter_modules(scenarios.__path__):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"scenarios.{info.name}")
        for name, obj in vars(module).items():
            if (isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == module.__name__
                    and name.endswith("Config")):
                yield pytest.param(obj, id=f"{info.name}.{name}")


@pytest.mark.parametrize("config_type", list(_scenario_configs()))
def test_every_scenario_config_round_trips_through_yaml(config_type):
    """``--config FILE`` must work for every field, nested ones included.  (``from __future__ import annotations`` in
    a module defining a config dataclass breaks ``yaml_load_typed`` for nested dataclasses: it needs real types.)"""
    from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

    default = config_type()
    text = yaml_dump_typed(default)
    assert yaml_load_typed(schema=config_type, data=text) == default
