"""Loading, overriding, inheriting, validating and dumping YAML configs onto test dataclasses."""

from __future__ import annotations

import dataclasses
import pickle
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from distpatrol.config.errors import ConfigError, Invalid
from distpatrol.config.fields import param
from distpatrol.config.load import config_to_dict, dump_config, load_config, with_overrides


@dataclass(frozen=True)
class Env:
    """A test environment section."""

    tau: float = param(0.01, gt=0.0, le=1.0)
    n_agents: int = param(4, ge=1)
    kappa: str = param("graph", choices=("graph", "euclidean"))
    mode: Literal["fast", "slow"] = "fast"
    dynamic: bool = False
    seed: int | None = None
    weight: Optional[float] = None
    start_positions: tuple[tuple[int, int], ...] = ()
    names: tuple[str, ...] = param(("a",), min_len=1, max_len=3)
    origin: tuple[float, float] = (0.0, 0.0)
    d_safe: float = param(1.0, ge=0.0)
    max_distance: float = 10.0

    def check(self) -> None:
        """Cross-field rule."""
        if self.d_safe > self.max_distance:
            raise Invalid("d_safe", f"must not exceed max_distance = {self.max_distance}")


@dataclass(frozen=True)
class Sensor:
    """A nested section two levels down."""

    radius: float = param(1.0, gt=0.0)


@dataclass(frozen=True)
class Run:
    """A second section."""

    name: str = "default"
    lr: float = param(1e-3, gt=0.0)
    sensor: Sensor = field(default_factory=Sensor)


@dataclass(frozen=True)
class Cfg:
    """The test schema."""

    env: Env = field(default_factory=Env)
    run: Run = Run(name="preset")


@dataclass(frozen=True)
class Needs:
    """A section with a required key."""

    path: str


@dataclass(frozen=True)
class Required:
    """A schema whose only section has no defaults."""

    data: Needs


@pytest.fixture
def write(tmp_path):
    """Write YAML text to a file under tmp_path and return its path."""

    def _write(text: str, name: str = "x.yaml") -> Path:
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        return path

    return _write


def _error(schema, path=None, overrides=()) -> ConfigError:
    with pytest.raises(ConfigError) as caught:
        load_config(schema, path, overrides)
    return caught.value


def test_defaults_without_a_file():
    cfg = load_config(Cfg)
    assert cfg == Cfg()
    assert cfg.run.name == "preset"


def test_file_values_are_converted_and_nested_tuples_become_tuples(write):
    path = write("env:\n  tau: 1\n  start_positions:\n    - [1, 2]\n    - [3, 4]\nrun:\n  sensor:\n    radius: 3\n")
    cfg = load_config(Cfg, path)
    assert cfg.env.tau == 1.0 and isinstance(cfg.env.tau, float)
    assert cfg.env.start_positions == ((1, 2), (3, 4))
    assert cfg.run.sensor.radius == 3.0
    assert cfg.run.name == "preset"
    assert cfg.env.n_agents == 4


def test_result_is_frozen():
    cfg = load_config(Cfg)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.env.tau = 0.5


@pytest.mark.parametrize("text", ["", "# only a comment\n", "env:\n", "env:\nrun:\n  sensor:\n"])
def test_empty_file_and_empty_sections_keep_defaults(write, text):
    assert load_config(Cfg, write(text)) == Cfg()


def test_optional_and_scientific_float(write):
    cfg = load_config(Cfg, write("env:\n  seed: 3\n  weight: 2\nrun:\n  lr: 1e-4\n"))
    assert cfg.env.seed == 3 and cfg.env.weight == 2.0 and cfg.run.lr == 1e-4
    assert load_config(Cfg, write("env:\n  seed: null\n  weight: ~\n")).env.seed is None


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("env:\n  tau: -0.1\n", "env.tau: must be in (0, 1], got -0.1 ({path}, line 2)"),
        ("env:\n  n_agents: 0\n", "env.n_agents: must be >= 1, got 0 ({path}, line 2)"),
        ("run:\n  lr: 0\n", "run.lr: must be > 0, got 0.0 ({path}, line 2)"),
        ("env:\n  tau: 0.1\n  n_agent: 4\n", "env.n_agent: unknown key; did you mean 'n_agents'? ({path}, line 3)"),
        ("env:\n  zzz: 4\n", "env.zzz: unknown key; known keys: tau, n_agents, kappa, mode, dynamic, seed, weight, "
         "start_positions, names, origin, d_safe, max_distance ({path}, line 2)"),
        ("evn:\n  tau: 0.1\n", "evn: unknown section; did you mean 'env'? ({path}, line 1)"),
        ("bsae: a.yaml\n", "bsae: unknown section; did you mean 'base'? ({path}, line 1)"),
        ("env:\n  base: a.yaml\n", "env.base: unknown key; known keys: tau, n_agents, kappa, mode, dynamic, seed, "
         "weight, start_positions, names, origin, d_safe, max_distance ({path}, line 2)"),
        ("env:\n  n_agents: four\n", "env.n_agents: expected int, got str 'four' ({path}, line 2)"),
        ("env:\n  n_agents: true\n", "env.n_agents: expected int, got bool True ({path}, line 2)"),
        ("env:\n  n_agents: 4.0\n", "env.n_agents: expected int, got float 4.0 ({path}, line 2)"),
        ("env:\n  tau: false\n", "env.tau: expected float, got bool False ({path}, line 2)"),
        ("env:\n  dynamic: 1\n", "env.dynamic: expected bool, got int 1 ({path}, line 2)"),
        ("env:\n  dynamic: 'true'\n", "env.dynamic: expected bool, got str 'true' ({path}, line 2)"),
        ("run:\n  name: 2024\n", "run.name: expected str, got int 2024; quote it to make it a string ({path}, line 2)"),
        ("env:\n  seed: x\n", "env.seed: expected int, got str 'x' ({path}, line 2)"),
        ("env:\n  kappa: manhattan\n",
         "env.kappa: must be one of 'graph', 'euclidean', got 'manhattan' ({path}, line 2)"),
        ("env:\n  mode: medium\n", "env.mode: must be one of 'fast', 'slow', got 'medium' ({path}, line 2)"),
        ("env:\n  origin: [1, 2, 3]\n",
         "env.origin: expected 2 items for tuple[float, float], got 3 ({path}, line 2)"),
        ("env:\n  origin: 1\n", "env.origin: expected tuple[float, float] (a list), got int 1 ({path}, line 2)"),
        ("env:\n  start_positions:\n    - [1, 2]\n    - [3]\n",
         "env.start_positions[1]: expected 2 items for tuple[int, int], got 1 ({path}, line 2)"),
        ("env:\n  start_positions: [[1, a]]\n",
         "env.start_positions[0][1]: expected int, got str 'a' ({path}, line 2)"),
        ("env:\n  names: []\n", "env.names: must have length in [1, 3], got 0 ({path}, line 2)"),
        ("env:\n  names: [a, b, c, d]\n", "env.names: must have length in [1, 3], got 4 ({path}, line 2)"),
        ("env: 3\n", "env: expected a mapping of Env keys, got int 3 ({path}, line 1)"),
        ("run:\n  sensor: [1]\n", "run.sensor: expected a mapping of Sensor keys, got list [1] ({path}, line 2)"),
        ("run:\n  sensor:\n    radius: 0\n", "run.sensor.radius: must be > 0, got 0.0 ({path}, line 3)"),
        ("env:\n  tau: 0.1\n  n_agents: 2\n  tau: 0.2\n",
         "env.tau: duplicate key; first set at line 2 ({path}, line 4)"),
        ("env:\n  tau: 0.1\nrun: {}\nenv:\n  n_agents: 2\n",
         "env: duplicate key; first set at line 1 ({path}, line 4)"),
        ("env:\n  tau: [1, 2\n", "invalid YAML: expected ',' or ']', but got '<stream end>' ({path}, line 3)"),
        ("env:\n  tau: 1\n   x: 2\n", "invalid YAML: mapping values are not allowed here ({path}, line 3)"),
        ("- 1\n- 2\n", "top level must be a mapping of sections, got a sequence ({path}, line 1)"),
        ("hello\n", "top level must be a mapping of sections, got a scalar ({path}, line 1)"),
        ("env:\n  [a]: 1\n", "env: keys must be plain names ({path}, line 2)"),
        ("env:\n  d_safe: 20\n", "env.d_safe: must not exceed max_distance = 10.0 ({path}, line 2)"),
    ],
)
def test_file_errors_name_key_file_and_line(write, text, expected):
    path = write(text)
    assert str(_error(Cfg, path)) == expected.format(path=path)


def test_error_attributes_and_pickling(write):
    path = write("env:\n  tau: 2\n")
    error = _error(Cfg, path)
    assert (error.key, error.source) == ("env.tau", f"{path}, line 2")
    assert error.message == "must be in (0, 1], got 2.0"
    assert str(pickle.loads(pickle.dumps(error))) == str(error)
    assert isinstance(error, ValueError)


def test_unsafe_yaml_tags_are_refused(write):
    path = write("env:\n  tau: !!python/object/apply:os.system [echo unsafe]\n")
    error = _error(Cfg, path)
    assert error.key == "env.tau"
    assert "invalid YAML: could not determine a constructor" in str(error)
    assert str(error).endswith(f"({path}, line 2)")


def test_missing_file():
    assert str(_error(Cfg, "/nonexistent/x.yaml")) == "config file not found: /nonexistent/x.yaml"


def test_check_error_from_default_names_default():
    error = _error(Cfg, None, ["env.max_distance=0.5"])
    assert str(error) == "env.d_safe: must not exceed max_distance = 0.5 (default)"


def test_check_error_from_override_names_override(write):
    path = write("env:\n  max_distance: 2\n")
    error = _error(Cfg, path, ["env.d_safe=3"])
    assert str(error) == "env.d_safe: must not exceed max_distance = 2.0 (override 'env.d_safe=3')"


def test_type_errors_come_before_checks(write):
    error = _error(Cfg, write("env:\n  d_safe: 20\nrun:\n  lr: -1\n"))
    assert error.key == "run.lr"


def test_required_key():
    assert str(_error(Required)) == "data.path: required key is missing (it has no default)"
    assert load_config(Required, None, ["data.path=x"]).data.path == "x"


@pytest.mark.parametrize(
    ("override", "get", "expected"),
    [
        ("env.tau=0.5", lambda c: c.env.tau, 0.5),
        ("env.tau=1", lambda c: c.env.tau, 1.0),
        ("env.n_agents=8", lambda c: c.env.n_agents, 8),
        ("env.kappa=euclidean", lambda c: c.env.kappa, "euclidean"),
        ("env.mode=slow", lambda c: c.env.mode, "slow"),
        ("env.dynamic=true", lambda c: c.env.dynamic, True),
        ("env.seed=7", lambda c: c.env.seed, 7),
        ("env.seed=null", lambda c: c.env.seed, None),
        ("env.seed=", lambda c: c.env.seed, None),
        ("env.weight=3", lambda c: c.env.weight, 3.0),
        ("env.start_positions=[[1,2],[3,4]]", lambda c: c.env.start_positions, ((1, 2), (3, 4))),
        ("env.start_positions=[]", lambda c: c.env.start_positions, ()),
        ("env.names=[x, y]", lambda c: c.env.names, ("x", "y")),
        ("env.origin=[1, 2.5]", lambda c: c.env.origin, (1.0, 2.5)),
        ("run.name=hello world", lambda c: c.run.name, "hello world"),
        ("run.name='2024'", lambda c: c.run.name, "2024"),
        ("run.name=a=b", lambda c: c.run.name, "a=b"),
        ("run.lr=3e-4", lambda c: c.run.lr, 3e-4),
        (" run.sensor.radius = 2", lambda c: c.run.sensor.radius, 2.0),
        ("run.sensor={radius: 5}", lambda c: c.run.sensor.radius, 5.0),
        ("run={name: x, sensor: {radius: 4}}", lambda c: (c.run.name, c.run.sensor.radius), ("x", 4.0)),
    ],
)
def test_overrides_of_every_type(override, get, expected):
    assert get(load_config(Cfg, None, [override])) == expected


def test_overrides_win_over_file_and_last_override_wins(write):
    path = write("env:\n  tau: 0.3\n  n_agents: 2\n")
    cfg = load_config(Cfg, path, ["env.tau=0.4", "env.tau=0.5"])
    assert (cfg.env.tau, cfg.env.n_agents) == (0.5, 2)


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("env.tau", "env.tau: override must look like KEY=VALUE (override 'env.tau')"),
        ("=3", "override must look like KEY=VALUE (override '=3')"),
        ("env.n_agent=4", "env.n_agent: unknown key; did you mean 'n_agents'? (override 'env.n_agent=4')"),
        ("evn.tau=0.1", "evn: unknown section; did you mean 'env'? (override 'evn.tau=0.1')"),
        ("env.tau.x=1", "env.tau.x: unknown key; 'tau' is a float, not a section (override 'env.tau.x=1')"),
        ("env.tau=-1", "env.tau: must be in (0, 1], got -1.0 (override 'env.tau=-1')"),
        ("env.n_agents=four", "env.n_agents: expected int, got str 'four' (override 'env.n_agents=four')"),
        ("run.sensor={radius: 1, x: 2}", "run.sensor.x: unknown key; known keys: radius "
         "(override 'run.sensor={radius: 1, x: 2}')"),
        ("run.sensor=3", "run.sensor: expected a mapping of Sensor keys, got int 3 (override 'run.sensor=3')"),
        ("env.tau=[1", "env.tau: invalid YAML: expected ',' or ']', but got '<stream end>' (override 'env.tau=[1')"),
    ],
)
def test_override_errors_name_the_override(override, expected):
    assert str(_error(Cfg, None, [override])) == expected


def test_base_inheritance_is_recursive_and_relative(write):
    write("env:\n  tau: 0.2\n  n_agents: 2\nrun:\n  name: common\n", "common/root.yaml")
    write("base: ../common/root.yaml\nenv:\n  n_agents: 3\n", "presets/mid.yaml")
    child = write("env:\n  kappa: euclidean\nbase: mid.yaml\n", "presets/child.yaml")
    cfg = load_config(Cfg, child, ["run.lr=0.5"])
    assert (cfg.env.tau, cfg.env.n_agents, cfg.env.kappa) == (0.2, 3, "euclidean")
    assert (cfg.run.name, cfg.run.lr) == ("common", 0.5)


def test_error_in_base_file_names_base_file(write):
    base = write("env:\n  n_agents: 2\n  tau: 5\n", "base.yaml")
    child = write("base: base.yaml\n", "child.yaml")
    assert str(_error(Cfg, child)) == f"env.tau: must be in (0, 1], got 5.0 ({base}, line 3)"


def test_overridden_base_value_is_not_validated(write):
    write("env:\n  tau: 5\n", "base.yaml")
    assert load_config(Cfg, write("base: base.yaml\nenv:\n  tau: 0.5\n", "child.yaml")).env.tau == 0.5


def test_base_cycle(write):
    a = write("base: b.yaml\n", "a.yaml")
    b = write("env:\n  tau: 0.1\nbase: a.yaml\n", "b.yaml")
    assert str(_error(Cfg, a)) == f"base: inheritance cycle: {a} -> {b} -> {a} ({b}, line 3)"


def test_base_self_cycle(write):
    a = write("base: ./a.yaml\n", "a.yaml")
    assert str(_error(Cfg, a)) == f"base: inheritance cycle: {a} -> {a.parent / './a.yaml'} ({a}, line 1)"


def test_base_missing_file_and_bad_value(write):
    child = write("base: nope.yaml\n")
    assert str(_error(Cfg, child)) == f"base: config file not found: {child.parent / 'nope.yaml'} ({child}, line 1)"
    child = write("base: 3\n")
    assert str(_error(Cfg, child)) == f"base: expected a file path, got int 3 ({child}, line 1)"


def test_config_to_dict_nests_and_lists():
    cfg = load_config(Cfg, None, ["env.start_positions=[[1, 2]]"])
    plain = config_to_dict(cfg)
    assert list(plain) == ["env", "run"]
    assert plain["env"]["start_positions"] == [[1, 2]]
    assert plain["run"] == {"name": "preset", "lr": 1e-3, "sensor": {"radius": 1.0}}


def test_dump_keeps_schema_order_and_round_trips(write):
    cfg = load_config(Cfg, None, ["env.start_positions=[[1,2],[3,4]]", "run.name='yes'", "env.seed=3"])
    text = dump_config(cfg)
    assert text.index("env:") < text.index("run:")
    assert text.index("tau:") < text.index("n_agents:") < text.index("max_distance:")
    assert "start_positions: [[1, 2], [3, 4]]" in text
    assert load_config(Cfg, write(text)) == cfg
    odd = Cfg(run=Run(name="a\x85b\u2028c: #d"))
    assert load_config(Cfg, write(dump_config(odd), "odd.yaml")) == odd


def test_with_overrides():
    cfg = load_config(Cfg, None, ["env.tau=0.3"])
    changed = with_overrides(cfg, ["env.n_agents=6", "run.sensor.radius=2"])
    assert (changed.env.tau, changed.env.n_agents, changed.run.sensor.radius) == (0.3, 6, 2.0)
    assert cfg.env.n_agents == 4
    with pytest.raises(ConfigError) as caught:
        with_overrides(cfg, ["env.max_distance=0.5"])
    assert str(caught.value) == "env.d_safe: must not exceed max_distance = 0.5 (given config)"


_names = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12)
_env = st.builds(
    Env,
    tau=st.floats(0.0, 1.0, exclude_min=True),
    n_agents=st.integers(1, 2**40),
    kappa=st.sampled_from(["graph", "euclidean"]),
    mode=st.sampled_from(["fast", "slow"]),
    dynamic=st.booleans(),
    seed=st.none() | st.integers(-(2**31), 2**31),
    weight=st.none() | st.floats(allow_nan=False),
    start_positions=st.lists(st.tuples(st.integers(0, 999), st.integers(0, 999)), max_size=4).map(tuple),
    names=st.lists(_names, min_size=1, max_size=3).map(tuple),
    origin=st.tuples(st.floats(allow_nan=False), st.floats(allow_nan=False)),
    d_safe=st.just(1.0),
    max_distance=st.floats(1.0, 1e6),
)


@settings(max_examples=60, deadline=None)
@given(env=_env, name=_names)
def test_round_trip_property(env, name):
    cfg = Cfg(env=env, run=Run(name=name))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "dump.yaml"
        path.write_text(dump_config(cfg), encoding="utf-8")
        assert load_config(Cfg, path) == cfg
