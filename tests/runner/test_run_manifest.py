"""The run manifest, without Zenoh: what it holds, what a difference says, and that layout does not count."""

import argparse

from cpod_common.world import scenarios
from cpod_common.wire.messages import RunManifest, decode_as, encode
from cpod_common.runner.run_manifest import describe, differences, manifest_of, scenario_digest


def args(**kw):
    return argparse.Namespace(**{"run_id": "r1", "seed": 0, "clock": "lockstep", **kw})


def test_a_manifest_round_trips_and_names_what_the_run_is():
    sc = scenarios.load("t_junction")
    m = manifest_of("iov", "hidden", args(), sc)
    assert decode_as(encode(m), RunManifest) == m
    assert (m.scenario, m.seed, m.clock, m.dt_s) == ("t_junction", 0, "lockstep", 0.1)
    assert set(m.versions) == {"cpod", "messages", "eclipse-zenoh"} and m.versions["eclipse-zenoh"] == "1.10.2"


def test_who_sends_it_is_no_difference_but_the_trial_is():
    sc = scenarios.load("t_junction")
    world = manifest_of("world", "world", args(), sc)
    assert differences(world, manifest_of("iov", "iov", args(), sc)) == []
    other = manifest_of("ego", "ego", args(seed=3, clock="realtime"), sc)
    diffs = differences(world, other)
    assert [d[0] for d in diffs] == ["seed", "clock"]
    assert describe(diffs, "world", "here") == "seed: world 0, here 3; clock: world lockstep, here realtime"


def test_the_digest_is_of_the_content_not_the_layout(tmp_path):
    text = scenarios.resolve("t_junction").read_text()
    a, b, c = tmp_path / "a.toml", tmp_path / "b.toml", tmp_path / "c.toml"
    a.write_text(text)
    b.write_text("# another comment\n" + text.replace("dt_s = 0.1 ", "dt_s = 0.10"))
    c.write_text(text.replace("max_time_s = 40.0", "max_time_s = 41.0"))
    da, db, dc = (scenario_digest(scenarios.load(p)) for p in (a, b, c))
    assert da == db != dc and len(da) == 64


def test_a_version_difference_names_the_part():
    sc = scenarios.load("t_junction")
    world = manifest_of("world", "world", args(), sc)
    old = RunManifest(**{**{f: getattr(world, f) for f in RunManifest.__dataclass_fields__},
                         "versions": {**world.versions, "cpod": "0.0.9"}})
    assert describe(differences(world, old), "world", "here") == \
        f"versions.cpod: world {world.versions['cpod']}, here 0.0.9"
