import pytest

from stimuli.config import DEFAULT_CONFIG, Config, load_config
from stimuli.configfile import ConfigError


def write(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_default_config_loads_and_matches_dataclass_defaults():
    cfg = load_config()
    assert cfg.source == str(DEFAULT_CONFIG)
    assert cfg.quantize.eps == (3.0, 6.0, 9.0, 12.0, 15.0, 18.0)
    assert cfg.materials.size == 64 and len(cfg.materials.names) == 8
    assert cfg.materials == Config().materials


def test_partial_config_keeps_defaults(tmp_path):
    cfg = load_config(write(tmp_path, "[materials]\nsize = 16\n"))
    assert cfg.materials.size == 16 and cfg.quantize.eta == 0.8
    assert isinstance(load_config(write(tmp_path, "[quantize]\neps = [1, 2.5]\n")).quantize.eps[0],
                      float)


@pytest.mark.parametrize("text, pattern", [
    ("[materials]\nsizee = 3\n", r"c\.toml: materials\.sizee: unknown key .*size"),
    ("[nonsense]\n", r"c\.toml: nonsense: unknown key"),
    ("[materials]\nsize = 0\n", r"materials\.size: expected an integer >= 1.*got 0"),
    ("[materials]\nsize = 'big'\n", r"materials\.size: expected an integer, got 'big'"),
    ("[materials]\nsize = 3.5\n", r"materials\.size: expected an integer"),
    ("[materials]\nsize = true\n", r"materials\.size: expected an integer"),
    ("[quantize]\neps = [3, -3]\n", r"quantize\.eps\[1\]: expected a number >= 0.0, got -3"),
    ("[quantize]\neps = []\n", r"quantize\.eps: expected a non-empty list"),
    ("[quantize]\neps = 3\n", r"quantize\.eps: expected a list of numbers"),
    ("[quantize]\neta = 2.5\n", r"quantize\.eta: .*<= 2.0"),
    ("[quantize]\neta = nan\n", r"quantize\.eta"),
    ("[materials]\ndtype = 'int8'\n", r"materials\.dtype: expected one of 'float32', 'float16'"),
    ("materials = 3\n", r"materials: expected a table"),
    ("[materials\n", r"not valid TOML"),
])
def test_bad_values_name_file_key_and_expectation(tmp_path, text, pattern):
    with pytest.raises(ConfigError, match=pattern):
        load_config(write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "absent.toml")


def test_a_key_that_moved_elsewhere_is_refused_with_where_it_went(tmp_path):
    """configfile's ``moved`` metadata: a setting that now lives in another file is named as such."""
    from dataclasses import dataclass, field
    from stimuli.configfile import ConfigError, load_toml

    @dataclass(frozen=True)
    class Inner:
        x: int = 1

    @dataclass(frozen=True)
    class Outer:
        y: int = 0
        inner: Inner = field(default=Inner(), metadata={"internal": True, "moved": "set in other.toml now"})

    p = tmp_path / "c.toml"
    p.write_text("y = 2\n[inner]\nx = 3\n")
    with pytest.raises(ConfigError, match=r"c\.toml: inner: set in other\.toml now"):
        load_toml(Outer, p)
    p.write_text("y = 2\nz = 1\n")
    with pytest.raises(ConfigError, match=r"z: unknown key \(expected one of: y\)"):
        load_toml(Outer, p)
