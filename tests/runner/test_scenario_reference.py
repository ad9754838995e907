"""docs/scenarios.md is generated from the schema the loader reads every key through, and cannot drift."""

import dataclasses
import tomllib
from pathlib import Path

import pytest

from cpod_common.runner import scenario_reference
from cpod_common.world import scenarios
from cpod_common.world.scenarios import SCHEMA, Field, ScenarioError, SchemaError

ROOT = Path(__file__).resolve().parents[2]
GOOD = scenarios.resolve("t_junction").read_text()


def test_docs_scenarios_md_is_the_generated_reference():
    assert (ROOT / "docs" / "scenarios.md").read_text() == scenario_reference.render(), (
        "docs/scenarios.md is stale: run python -m cpod_common.runner.scenario_reference --write")


def test_a_field_added_to_the_schema_appears_in_the_reference(monkeypatch):
    spec = SCHEMA["v2v"]
    extra = Field("jitter_ms", "number", "a new key of the link model", "ms", 0.0, lo=0.0, hi=1000.0)
    monkeypatch.setitem(SCHEMA, "v2v", dataclasses.replace(spec, fields=spec.fields + (extra,)))
    text = scenario_reference.render()
    assert "| `jitter_ms` | number | ms | `0` | [0, 1000] | a new key of the link model |" in text


def test_the_loader_takes_ranges_and_defaults_from_the_schema(monkeypatch, tmp_path):
    path = tmp_path / "tj.toml"
    path.write_text(GOOD)
    assert scenarios.load(path).sim.dt == 0.1
    spec = SCHEMA["sim"]
    narrow = tuple(dataclasses.replace(f, hi=0.05) if f.key == "dt_s" else f for f in spec.fields)
    monkeypatch.setitem(SCHEMA, "sim", dataclasses.replace(spec, fields=narrow))
    with pytest.raises(ScenarioError, match=r"sim.dt_s: 0.1 is out of range \[0.001, 0.05\]"):
        scenarios.load(path)


def test_a_key_read_without_a_declaration_is_a_bug_not_a_silent_field():
    table = scenarios._Table("x.toml", "sim", {"dt_s": 0.1}, SCHEMA["sim"])
    with pytest.raises(SchemaError, match="sim.frame_rate"):
        table.num("frame_rate")


def _keys(data, path=""):
    """(schema path, key) of every key in a parsed scenario file."""
    for key, value in data.items():
        yield path, key
        sub = f"{path}.{key}" if path else key
        if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for item in value:
                yield from _keys(item, f"{sub}[]")
        elif isinstance(value, dict) and not (set(value) == {"uniform"}) and not path.startswith("planner") \
                and sub != "planner":
            yield from _keys(value, sub)


@pytest.mark.parametrize("name", sorted(scenarios.available()))
def test_every_key_of_a_shipped_scenario_is_in_the_reference(name):
    text = scenario_reference.render()
    for path, key in _keys(tomllib.loads(scenarios.resolve(name).read_text())):
        assert f"| `{key}` |" in text, f"{name}: {path}.{key} is not in docs/scenarios.md"


@pytest.mark.parametrize("old, new, message", [
    ("speed_limit_mps = 10.0", "speed_limt_mps = 10.0",
     "lanes[0]: unknown key 'speed_limt_mps'; did you mean 'speed_limit_mps'?"),
    ("priority = 1", "priorty = 1", "lanes[0]: unknown key 'priorty'; did you mean 'priority'?"),
    ("goal_margin_m = 20.0", "goal_margin = 20.0", "sim: unknown key 'goal_margin'; did you mean 'goal_margin_m'?"),
    ('role = "ego"', 'rol = "ego"', "vehicles[0]: unknown key 'rol'; did you mean 'role'?"),
])
def test_a_typo_names_the_unknown_key_and_the_one_meant(tmp_path, old, new, message):
    assert old in GOOD
    path = tmp_path / "typo.toml"
    path.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(ScenarioError) as err:
        scenarios.load(path)
    assert str(err.value) == f"{path}: {message}"


def test_an_unknown_key_with_no_close_match_names_no_guess(tmp_path):
    path = tmp_path / "x.toml"
    path.write_text(GOOD.replace("[sensor]", "[sensor]\nbanana = 3", 1))
    with pytest.raises(ScenarioError) as err:
        scenarios.load(path)
    assert str(err.value).endswith("sensor: unknown key 'banana'")
