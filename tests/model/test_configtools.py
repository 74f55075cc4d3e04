"""The config layer's checks, called directly: keys, types, lists and TOML files."""

import dataclasses

import pytest

from vaisdc_mj.model.configtools import (
    from_mapping,
    load_toml,
    replace_checked,
    split_choices,
    split_list,
    to_plain,
)
from vaisdc_mj.model.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class Inner:
    gain: float = 1.0


@dataclasses.dataclass(frozen=True)
class Outer:
    name: str = "a"
    steps: int = 3
    weights: tuple[float, ...] = (1.0,)
    inner: Inner = dataclasses.field(default_factory=Inner)
    limit: float | None = None


def test_a_mapping_becomes_its_dataclass_with_types_coerced():
    got = from_mapping(Outer, {"steps": 5, "weights": [1, 2.5], "inner": {"gain": 2}}, "x")
    assert got == Outer(steps=5, weights=(1.0, 2.5), inner=Inner(gain=2.0))
    assert isinstance(got.weights[0], float) and isinstance(got.inner.gain, float)
    assert from_mapping(Outer, None, "x") == Outer()
    assert from_mapping(Outer, {"limit": None}, "x").limit is None


@pytest.mark.parametrize(
    "data, words",
    [
        ({"stepz": 1}, "unknown setting x.stepz; allowed: inner, limit, name, steps, weights"),
        ({"steps": 2.5}, "x.steps=2.5 has the wrong type; expected an integer"),
        ({"steps": True}, "x.steps=True has the wrong type; expected an integer"),
        ({"name": 3}, "x.name=3 has the wrong type; expected a string"),
        ({"weights": 1.0}, "x.weights=1.0 has the wrong type; expected a list"),
        ({"weights": [1.0, "b"]}, "x.weights[1]='b' has the wrong type; expected a number"),
        ({"inner": {"gian": 1}}, "unknown setting x.inner.gian; allowed: gain"),
        ({"inner": 4}, "x.inner=4 has the wrong type; expected a table"),
        ({"limit": "big"}, "x.limit='big' has the wrong type; expected a number"),
    ],
)
def test_a_bad_mapping_is_one_line_naming_the_key(data, words):
    with pytest.raises(ConfigError) as e:
        from_mapping(Outer, data, "x")
    assert str(e.value) == words


def test_replace_checked_checks_as_from_mapping_does():
    assert replace_checked(Outer(), "x", steps=7).steps == 7
    with pytest.raises(ConfigError, match="unknown setting x.nope"):
        replace_checked(Outer(), "x", nope=1)
    with pytest.raises(ConfigError, match="x.steps='7' has the wrong type"):
        replace_checked(Outer(), "x", steps="7")


def test_comma_lists_refuse_empty_and_repeated_entries():
    assert split_list("--c", " lqr ,mpc") == ("lqr", "mpc")
    assert split_list("--c", " , ") == ()
    for text, words in (("lqr,,mpc", "empty entry"), ("lqr,lqr", "names 'lqr' twice")):
        with pytest.raises(ConfigError, match=words):
            split_list("--c", text)
    with pytest.raises(ConfigError, match="names none of: a, b"):
        split_choices("--k", "", ("a", "b"))
    with pytest.raises(ConfigError, match="--k"):
        split_choices("--k", "a,c", ("a", "b"))


def test_a_toml_file_that_cannot_be_a_config_is_one_line(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text("[plant]\nsegments = 3\n")
    assert load_toml(good) == {"plant": {"segments": 3}}
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\n")
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"a = '\xff'\n")
    for path, words in (
        (tmp_path / "none.toml", "does not exist"),
        (bad, "is not valid TOML"),
        (binary, "is not UTF-8 text"),
        (tmp_path, "is a directory"),
    ):
        with pytest.raises(ConfigError, match=words) as e:
            load_toml(path)
        assert "\n" not in str(e.value)


def test_to_plain_gives_what_json_can_write():
    import json

    plain = to_plain(Outer(weights=(1.0, 2.0)))
    assert json.loads(json.dumps(plain)) == plain
    assert plain["inner"] == {"gain": 1.0} and plain["weights"] == [1.0, 2.0]
