"""Property-based tests of bad input: every malformed config, override or path is a one-line
:class:`ConfigError` naming the field (or the file), and through the command line exit code 2,
one ``jsph: error:`` line on stderr and nothing written.

The fields and their allowed ranges come from the dataclass metadata of :mod:`jsph.config`,
so a new field is covered without touching this file.
"""
import dataclasses
import datetime
import json
import math
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jsph import config

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = (ROOT / "configs" / "dam_break.toml").read_text()
FIELDS = [(name, f) for name, cls in config.tables() if name != "probes[]"
          for f in dataclasses.fields(cls)]  # [[probes]] entries: tests/test_probes.py
SECTIONS = {name for name, _ in config.tables()} - {"probes[]"}
FAST = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])

# strings TOML can hold in a basic string (no surrogates, no DEL)
TEXT = st.text(st.characters(exclude_categories=("Cs",), exclude_characters="\x7f"), max_size=12)
KEY = TEXT.filter(bool)


def toml_string(s: str) -> str:
    """``s`` as a TOML basic string (JSON escapes are TOML escapes for these characters)."""
    return json.dumps(s, ensure_ascii=False)


def toml_value(v) -> str:
    """``v`` written as a TOML value (arrays, inline tables, dates, nan and inf included)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)  # nan, inf and -inf are TOML floats
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, datetime.date):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{toml_string(k)} = {toml_value(x)}" for k, x in v.items()) + "}"


def _below(lo, is_open):
    """Numbers not allowed by a lower bound ``lo`` (``is_open``: lo itself is not allowed)."""
    bad = (lambda v: v <= lo) if is_open else (lambda v: v < lo)
    floor = math.floor(lo)
    return st.one_of(st.floats(max_value=lo, allow_nan=False), st.integers(max_value=floor),
                     st.just(-10 ** 400)).filter(bad)


def _above(hi, is_open):
    bad = (lambda v: v >= hi) if is_open else (lambda v: v > hi)
    return st.one_of(st.floats(min_value=hi, allow_nan=False), st.integers(min_value=math.ceil(hi)),
                     st.just(10 ** 400)).filter(bad)


def out_of_range(f):
    """Values of the right type outside the field's ``lo``/``hi`` metadata."""
    meta = f.metadata
    found = []
    if meta["lo"] is not None:
        found.append(_below(meta["lo"], meta["lo_open"]))
    if meta["hi"] is not None:
        found.append(_above(meta["hi"], meta["hi_open"]))
    if config.field_type(f) == "int":
        found = [s.filter(lambda v: isinstance(v, int)) for s in found]
    return found


OTHER = st.one_of(TEXT, st.dates(), st.lists(st.integers(), max_size=3),
                  st.dictionaries(KEY, st.integers(), max_size=2))
NUMBER = st.one_of(st.integers(), st.floats())


def bad_values(f):
    """A strategy of values the field must reject: wrong types and values out of range."""
    kind = config.field_type(f)
    if kind == "bool":
        return st.one_of(NUMBER, OTHER)
    if kind == "str":
        return st.one_of(NUMBER, st.booleans(), TEXT.filter(lambda s: s not in f.metadata["choices"]),
                         st.lists(TEXT, max_size=2))
    if kind == "tuple":
        bad_item = st.one_of(_below(0.0, False), st.sampled_from([math.nan, math.inf, 10 ** 400]),
                             TEXT, st.booleans(), st.lists(st.floats(0, 1), max_size=2))
        good = st.lists(st.floats(0, 10), max_size=4)
        return st.one_of(NUMBER, TEXT, st.booleans(), st.builds(
            lambda xs, x, i: xs[:i] + [x] + xs[i:], good, bad_item, st.integers(0, 4)))
    if kind == "dict":  # {param = [lo, hi]} (bounds) or {param = value} (values)
        param = st.sampled_from(sorted(config.PARAM_KEYS))
        unfinished = st.sampled_from([math.nan, math.inf, 10 ** 400])
        if f.metadata["shape"] == "bounds":
            bad_item = st.one_of(
                NUMBER, TEXT, st.booleans(), st.lists(st.floats(0, 1), max_size=1),
                st.lists(st.floats(0, 1), min_size=3, max_size=4),
                st.tuples(st.floats(-10, 10), st.floats(-10, 10)).filter(
                    lambda t: t[0] >= t[1]).map(list),
                st.tuples(st.floats(0, 1), unfinished).map(list))
        else:
            bad_item = st.one_of(TEXT, st.booleans(), unfinished, st.lists(st.floats(0, 1)))
        return st.one_of(NUMBER, TEXT, st.booleans(), st.lists(st.integers(), max_size=2),
                         st.dictionaries(KEY.filter(lambda k: k not in config.PARAM_KEYS),
                                         st.integers(), min_size=1, max_size=2),
                         st.dictionaries(param, bad_item, min_size=1, max_size=2))
    wrong = [OTHER, st.booleans(), st.sampled_from([math.nan, math.inf, -math.inf])]
    if kind == "int":
        wrong.append(st.floats())
    return st.one_of(*wrong, *out_of_range(f))


def rejection(text, overrides=()) -> str:
    """The ConfigError message for ``text`` (asserting it is raised and one line)."""
    with pytest.raises(config.ConfigError) as err:
        config.loads(text, overrides)
    message = str(err.value)
    assert message and "\n" not in message and "\r" not in message, message
    return message


def _named(name: str) -> tuple:
    return (name, repr(name))


@pytest.mark.parametrize("section, f", FIELDS, ids=[f"{s}.{f.name}" for s, f in FIELDS])
@settings(FAST, max_examples=40)
@given(data=st.data())
def test_bad_value_of_every_field_is_one_line_naming_it(section, f, data):
    value = data.draw(bad_values(f), label="value")
    name = f"{section}.{f.name}"
    assert name in rejection(f"[{section}]\n{f.name} = {toml_value(value)}\n")
    assert name in rejection("", [f"{name}={toml_value(value)}"])


@settings(FAST, max_examples=100)
@given(section=KEY.filter(lambda s: s not in SECTIONS and s != "probes"), key=KEY)
def test_unknown_section_is_named(section, key):
    message = rejection(f"[{toml_string(section)}]\n{toml_string(key)} = 1\n")
    assert message.startswith(_named(section)) and "unknown section" in message


@settings(FAST, max_examples=100)
@given(section=st.sampled_from(sorted(SECTIONS)), key=KEY)
def test_unknown_key_is_named(section, key):
    allowed = {f.name for s, f in FIELDS if s == section}
    if key in allowed:
        return
    message = rejection(f"[{section}]\n{toml_string(key)} = 1\n")
    assert message.startswith(tuple(f"{section}.{k}" for k in _named(key))), message
    assert "unknown key" in message


def _mutated(text, position, removed, inserted):
    position %= len(text) + 1
    return text[:position] + inserted + text[position + removed:]


@settings(FAST, max_examples=300)
@given(text=st.one_of(st.text(max_size=80),
                      st.builds(_mutated, st.just(SHIPPED), st.integers(0, len(SHIPPED)),
                                st.integers(0, 4), st.text(max_size=4))))
def test_malformed_toml_is_a_config_error(text):
    """Random text and random edits of the shipped config: a Config or a one-line ConfigError,
    never another exception; text that is not TOML says so."""
    try:
        tomllib.loads(text)
        is_toml = True
    except ValueError:
        is_toml = False
    try:
        config.loads(text)
    except config.ConfigError:
        message = rejection(text)
        assert is_toml or "malformed TOML" in message
    else:
        assert is_toml


OVERRIDE_SYNTAX = st.one_of(
    TEXT.filter(lambda s: "=" not in s),                                    # no '='
    st.builds("{}={}".format, st.lists(TEXT.filter(lambda s: "=" not in s), max_size=4).map(".".join)
              .filter(lambda k: len(k.strip().split(".")) != 2 or not all(k.strip().split("."))),
              st.just("1")),                                                # not section.key
    st.builds("{}.{}=".format, KEY, KEY),                                   # no value
    st.builds("physics.beta={}{}".format, st.sampled_from(["[1,", "{", "'x", '"', "1 2", "@"]),
              TEXT),                                                        # not TOML
    st.builds("physics.beta=1\n{}=2".format, KEY.map(toml_string)),          # two values
)


@settings(FAST, max_examples=200)
@given(override=OVERRIDE_SYNTAX)
def test_bad_override_syntax_is_one_line(override):
    rejection("", [override])


def test_missing_directory_and_binary_config_files(tmp_path):
    with pytest.raises(config.ConfigError, match="nope.toml': not found"):
        config.load(tmp_path / "nope.toml")
    with pytest.raises(config.ConfigError, match="is a directory"):
        config.load(tmp_path)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe[scene]\x00")
    with pytest.raises(config.ConfigError, match="not UTF-8"):
        config.load(binary)


def test_integer_beyond_the_digit_limit_is_malformed_toml():
    """tomllib raises a bare ValueError for integers over Python's 4300-digit limit."""
    assert "malformed TOML" in rejection("[scene]\ndx = 1" + "0" * 5000)
    assert "scene.dx" in rejection("", ["scene.dx=1" + "0" * 5000])


def _bad_file_case():
    """(config text or None for a missing file, overrides): input the CLI must reject."""
    field_case = st.sampled_from(FIELDS).flatmap(lambda sf: st.tuples(
        st.just(f"{sf[0]}.{sf[1].name}"), bad_values(sf[1]).map(toml_value)))
    return st.one_of(
        field_case.map(lambda kv: (f"[{kv[0].split('.')[0]}]\n{kv[0].split('.')[1]} = {kv[1]}\n", [])),
        field_case.map(lambda kv: (SHIPPED, [f"{kv[0]}={kv[1]}"])),
        OVERRIDE_SYNTAX.map(lambda o: (SHIPPED, [o])),
        st.builds(lambda s: (s + "\n[[\n", []), st.text(max_size=40)),
        st.just((None, [])),
        st.builds(lambda k: (SHIPPED, ["--resume", k]), st.just("somewhere")),
    )


@settings(FAST, max_examples=100)
@given(case=_bad_file_case())
def test_cli_rejects_bad_input_cleanly(jsph_run, case):
    text, extra = case
    with tempfile.TemporaryDirectory() as tmp:
        path, out = Path(tmp) / "case.toml", Path(tmp) / "out"
        if text is not None:
            path.write_text(text)
        args = [str(path), "--out", str(out), "--no-progress"]
        args += extra if extra[:1] == ["--resume"] else [a for o in extra for a in ("--set", o)]
        code, stderr = jsph_run(*args)
        lines = stderr.splitlines()
        assert code == 2
        assert len(lines) == 1 and lines[0].startswith("jsph: error:"), lines
        assert not out.exists()


def test_cli_subprocess_malformed_toml_and_bad_arguments(tmp_path):
    """The real command: malformed TOML and an argument error, each one line, no traceback."""
    bad = tmp_path / "bad.toml"
    bad.write_text("[physics\nbeta = 0.9\n")
    for args in (["run", str(bad), "--out", str(tmp_path / "out")], ["run", "--bogus"]):
        res = subprocess.run([sys.executable, "-m", "jsph.cli", *args], cwd=tmp_path,
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 2, res.stderr
        assert res.stderr.startswith("jsph: error:") and res.stderr.count("\n") == 1, res.stderr
        assert "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists()
