"""The generated Zenoh config: TLS section per role, and the ACL read back against the rules
of docs/security.md.

The decision is re-derived here from the JSON alone with Zenoh's documented semantics
(default deny; a message is allowed when one allow rule of the remote subject's policies
names its flow and message kind and has a key expression including the message's key,
``zenoh.KeyExpr.includes``), so the test checks the table, not the code that built it.
"""

from __future__ import annotations

import pytest
import zenoh

from groundstation.mission import load_mission
from groundstation.security import Scope, SecurityError, init_security_dir, zenoh_config_for
from groundstation.transport.zenoh_link import zenoh_config

ROLES = ("uav-planner", "ugv-planner", "uav-sim", "ugv-sim", "adversary", "insider", "drill")
PLANNERS_AND_DRILL = {"uav-planner", "ugv-planner", "drill"}
#: The case study: team uav (MAVLink, uav1..uav6) and team ugv (Zenoh, ugv1..ugv6).
MISSION = "missions/paper_case_study.toml"


@pytest.fixture(scope="module")
def sec(tmp_path_factory):
    d = tmp_path_factory.mktemp("acl") / "keys"
    init_security_dir(d)
    return d


@pytest.fixture(scope="module")
def acl(sec):
    scope = Scope.of(load_mission(MISSION).teams)
    return zenoh_config_for("ugv-sim", sec / "ugv-sim", scope)["access_control"]


@pytest.fixture(scope="module")
def acl_any(sec):
    """No mission known (the configuration files ``keys init`` writes for other tools)."""
    return zenoh_config_for("ugv-sim", sec / "ugv-sim")["access_control"]


def allowed(acl: dict, cn: str, flow: str, message: str, key: str) -> bool:
    if not acl["enabled"]:
        return True
    subjects = {s["id"] for s in acl["subjects"] if cn in s.get("cert_common_names", [])}
    rules = {r["id"]: r for r in acl["rules"]}
    verdict = acl["default_permission"] == "allow"
    for p in acl["policies"]:
        if not subjects & set(p["subjects"]):
            continue
        for rid in p["rules"]:
            r = rules[rid]
            if flow in r["flows"] and message in r["messages"] and any(
                    zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in r["key_exprs"]):
                if r["permission"] == "deny":
                    return False
                verdict = True
    return verdict


def who(acl: dict, flow: str, message: str, key: str) -> set[str]:
    return {r for r in (*ROLES, "stranger") if allowed(acl, r, flow, message, key)}


def test_acl_is_on_and_denies_by_default(acl):
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert {s["id"]: s["cert_common_names"] for s in acl["subjects"]} == {r: [r] for r in ROLES}


@pytest.mark.parametrize("key", ["swarm/ugv/ugv1/setpoint", "swarm/ugv/ugv6/cmd"])
def test_only_the_ugv_planner_may_command_a_ugv(acl, key):
    assert who(acl, "ingress", "put", key) == {"ugv-planner"}
    assert who(acl, "ingress", "delete", key) == set()


def test_only_the_ugv_simulator_may_put_state_and_declare_liveliness(acl):
    assert who(acl, "ingress", "put", "swarm/ugv/ugv3/state") == {"ugv-sim"}
    assert who(acl, "ingress", "liveliness_token", "swarm/ugv/ugv3") == {"ugv-sim"}
    assert who(acl, "egress", "liveliness_token", "swarm/ugv/ugv3") == {"ugv-planner", "drill"}


@pytest.mark.parametrize(("key", "owner"), [
    ("picture/ugv/plan", "ugv-planner"), ("picture/ugv/track/ugv2", "ugv-planner"),
    ("picture/uav/track/uav1", "uav-planner"), ("picture/uav/alert", "uav-planner")])
def test_each_planner_puts_only_its_own_teams_picture_and_planners_and_the_drill_read_it(
        acl, key, owner):
    readers = PLANNERS_AND_DRILL | ({"insider"} if key.endswith("/plan") else set())
    assert who(acl, "ingress", "put", key) == {owner}
    assert who(acl, "egress", "put", key) == readers  # samples sent to them only
    assert who(acl, "ingress", "declare_subscriber", key) == readers


def test_the_ugv_planner_commands_only_its_own_team(acl):
    assert who(acl, "ingress", "put", "swarm/uav/uav1/setpoint") == set()
    assert who(acl, "ingress", "put", "swarm/ugv/ugv1/setpoint") == {"ugv-planner"}


@pytest.mark.parametrize("vehicle", ["uav1", "uav6", "ugv1", "ugv6"])
def test_only_the_simulator_hosting_a_vehicle_puts_its_truth_and_beacon(acl, vehicle):
    host = "uav-sim" if vehicle.startswith("uav") else "ugv-sim"
    for channel in ("truth", "beacon"):
        assert who(acl, "ingress", "put", f"sim/{channel}/{vehicle}") == {host}
    for channel in ("gnss", "jam"):  # the simulators do not emit the adversary's signals
        assert who(acl, "ingress", "put", f"sim/{channel}/{vehicle}") == {"adversary", "insider"}


def test_without_a_mission_roles_are_still_apart(acl_any):
    assert who(acl_any, "ingress", "put", "sim/truth/anything") == {"uav-sim", "ugv-sim"}
    assert who(acl_any, "ingress", "put", "picture/any/plan") == {"uav-planner", "ugv-planner"}
    assert who(acl_any, "ingress", "put", "swarm/any/x/setpoint") == {"ugv-planner"}
    assert who(acl_any, "ingress", "put", "sim/gnss/x") == {"adversary", "insider"}


def test_the_adversary_emits_signals_and_never_rewrites_nature(acl):
    for key in ("sim/jam/jammer1", "sim/jam/a/b", "sim/gnss/uav4", "sim/adversary/spoofer1"):
        assert allowed(acl, "adversary", "ingress", "put", key)
        assert allowed(acl, "adversary", "egress", "put", key)
    for key in ("sim/truth/uav1", "sim/beacon/ugv3", "sim/other/x"):
        assert not allowed(acl, "adversary", "ingress", "put", key), key
    assert allowed(acl, "adversary", "ingress", "declare_subscriber", "sim/truth/*")
    for key in ("swarm/ugv/ugv1/setpoint", "swarm/ugv/ugv1/state", "picture/uav/plan",
                "other/thing"):
        for flow in ("ingress", "egress"):
            for message in ("put", "declare_subscriber", "query", "reply", "liveliness_token"):
                assert not allowed(acl, "adversary", flow, message, key), (flow, message, key)
    # a subscription to everything is refused whole: it is not within sim/**
    assert not allowed(acl, "adversary", "ingress", "declare_subscriber", "**")


def test_the_simulators_and_the_drill_take_the_adversarys_physics(acl):
    for reader in ("uav-sim", "ugv-sim", "drill"):
        assert allowed(acl, reader, "egress", "put", "sim/jam/jammer1")  # it reaches them
        assert allowed(acl, reader, "ingress", "declare_subscriber", "sim/jam/**")


def test_a_certificate_of_another_name_gets_nothing(acl):
    for flow in ("ingress", "egress"):
        for message in ("put", "declare_subscriber", "liveliness_token"):
            for key in ("sim/truth/ugv1", "picture/ugv/plan", "swarm/ugv/ugv1/setpoint"):
                assert not allowed(acl, "stranger", flow, message, key)


@pytest.mark.parametrize("role", ROLES)
def test_tls_section_uses_the_roles_certificate_with_mutual_tls(sec, role):
    tls = zenoh_config_for(role, sec / role)["transport/link/tls"]
    assert tls["enable_mtls"] is True
    assert tls["root_ca_certificate"] == str((sec / role / "ca.pem").resolve())
    for side in ("listen", "connect"):
        assert tls[f"{side}_certificate"] == str((sec / role / f"{role}.pem").resolve())
        assert tls[f"{side}_private_key"] == str((sec / role / f"{role}.key").resolve())


def test_zenoh_accepts_the_config_and_listens_on_tls_by_default(sec):
    cfg = zenoh_config(security=zenoh_config_for("drill", sec / "drill"))
    assert "tls/127.0.0.1:0" in cfg.get_json("listen/endpoints")
    assert '"deny"' in cfg.get_json("access_control/default_permission")
    user = zenoh_config(["tcp/127.0.0.1:7447"], security=zenoh_config_for("drill", sec / "drill"))
    assert "tcp/127.0.0.1:7447" in user.get_json("listen/endpoints")  # the user's scheme kept
    assert "tcp/127.0.0.1:0" in zenoh_config().get_json("listen/endpoints")


def test_an_unknown_role_is_one_line(sec):
    with pytest.raises(SecurityError, match="unknown security role 'pilot'"):
        zenoh_config_for("pilot", sec / "drill")


CHILDREN = ("uav-planner", "ugv-planner", "uav-sim", "ugv-sim", "adversary", "insider")


def test_only_the_insider_reads_the_plans_and_it_puts_what_the_adversary_puts(acl):
    assert who(acl, "egress", "put", "picture/uav/plan") == PLANNERS_AND_DRILL | {"insider"}
    for key in ("picture/uav/track/uav1", "picture/ugv/alert"):  # the rest of the picture: no
        assert who(acl, "egress", "put", key) == PLANNERS_AND_DRILL
    for key in ("sim/gnss/uav4", "sim/jam/j", "sim/truth/uav1", "picture/uav/plan"):
        assert allowed(acl, "insider", "ingress", "put", key) == allowed(
            acl, "adversary", "ingress", "put", key), key


def test_only_the_drill_publishes_the_clock_and_every_child_reads_it(acl):
    assert who(acl, "ingress", "put", "drill/clock") == {"drill"}  # an adversary's is refused
    assert who(acl, "egress", "put", "drill/clock") == set(CHILDREN)
    assert who(acl, "ingress", "declare_subscriber", "drill/clock") == set(CHILDREN)


@pytest.mark.parametrize("role", CHILDREN)
def test_each_child_declares_only_its_own_ready_token_and_only_the_drill_sees_it(acl, role):
    key = f"drill/ready/{role}/ugv"
    assert who(acl, "ingress", "liveliness_token", key) == {role}
    assert who(acl, "egress", "liveliness_token", key) == {"drill"}
    assert who(acl, "ingress", "declare_liveliness_subscriber", "drill/ready/*/*") == {"drill"}
    assert who(acl, "ingress", "put", key) == set()
