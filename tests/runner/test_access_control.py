"""The run's users and access-control list (cpod_common.runner.access_control), no router: what Zenoh reads back, the
deployment's file, and who may declare which liveliness token."""

import json

import zenoh

from cpod_common.runner import access_control
from cpod_common.wire import roster
from cpod_common.world import scenarios

SCENARIO = scenarios.load("t_junction")


def without_nones(v):
    if isinstance(v, dict):
        return {k: without_nones(x) for k, x in v.items() if x is not None}
    if isinstance(v, list):
        return [without_nones(x) for x in v]
    return v


def test_the_deployment_file_is_the_generated_one():
    """deploy/zenoh/router.json5 is written by `python -m cpod_common.runner.access_control`: never edited apart."""
    assert access_control.DEPLOY_FILE.read_text() == access_control.render_json5(SCENARIO), (
        "deploy/zenoh/router.json5 differs from cpod_common/runner/access_control.py: run "
        "`python -m cpod_common.runner.access_control`")
    conf = zenoh.Config.from_file(str(access_control.DEPLOY_FILE))
    assert without_nones(json.loads(conf.get_json("access_control"))) == access_control.access_control(SCENARIO)


def test_a_run_of_its_own_has_rules_for_that_run_only(tmp_path):
    conf = access_control.router_config(SCENARIO, ["tcp/127.0.0.1:1"], str(tmp_path / "credentials.txt"),
                                        ns="cpod/run7")
    keys = [k for r in conf["access_control"]["rules"] for k in r["key_exprs"]]
    assert keys and all(k.startswith("cpod/run7/") for k in keys)
    path = tmp_path / "router.json5"
    path.write_text(json.dumps(conf))
    zenoh.Config.from_file(str(path))  # Zenoh takes it


def test_each_service_may_declare_only_its_own_token():
    acl = access_control.access_control(SCENARIO)
    rules = {r["id"]: r for r in acl["rules"]}
    for policy in acl["policies"]:
        tokens = [k for rid in policy["rules"] for k in rules[rid]["key_exprs"]
                  if "liveliness_token" in rules[rid]["messages"] and rules[rid]["flows"] == ["ingress"]]
        if policy["id"] == "every vehicle":
            assert tokens == []
            continue
        (m,) = [m for m in roster.members(SCENARIO) if policy["id"] in (m.id, f"vehicle {m.id}")]
        assert tokens == [f"cpod/*/alive/{m.service}/{m.id}/*"]
    users = {u for s in acl["subjects"] for u in s["usernames"]}
    assert users == set(access_control.users(SCENARIO)) == {"world", "v2v_bridge", "ego", "iov", "hidden"}


def test_credentials_are_private_and_one_per_user(tmp_path):
    passwords = {u: access_control.new_password() for u in access_control.users(SCENARIO)}
    dictionary = access_control.write_credentials(tmp_path, passwords)
    lines = dictionary.read_text().splitlines()
    assert lines == [f"{u}:{pw}" for u, pw in passwords.items()] and len(set(passwords.values())) == 5
    for user, pw in passwords.items():
        path = access_control.password_file(tmp_path, user)
        assert path.read_text() == pw + "\n" and path.stat().st_mode & 0o077 == 0
    assert dictionary.stat().st_mode & 0o077 == 0
