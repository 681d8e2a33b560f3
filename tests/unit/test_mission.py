"""Mission files: the contract, and one clear line for each kind of bad input."""

from pathlib import Path

import pytest

from groundstation.mission import MissionError, load_mission, parse_mission

ROOT = Path(__file__).resolve().parents[2]
CASE = (ROOT / "missions" / "paper_case_study.toml").read_text()


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "missions").glob("*.toml")))
def test_shipped_missions_load(name):
    m = load_mission(ROOT / "missions" / name)
    assert m.vehicle_ids[:2] == ("uav1", "uav2")
    assert m.positions_enu_m.shape == (len(m.vehicle_ids), 3)


def test_case_study_has_the_paper_parameters():
    m = parse_mission(CASE, "case.toml")
    assert len(m.team("uav").positions_enu_m) == 6 and len(m.team("ugv").positions_enu_m) == 6
    assert (m.links.same_team.rho1_m, m.links.same_team.rho2_m, m.links.same_team.alpha) == (1, 3, 5)
    assert (m.links.cross_team.rho1_m, m.links.cross_team.rho2_m, m.links.cross_team.alpha) == (1.5, 5, 4)
    assert m.team("uav").min_separation_m ** 2 == pytest.approx(0.4, abs=1e-4)
    assert min(p[2] for p in m.team("uav").positions_enu_m) > max(
        p[2] for p in m.team("ugv").positions_enu_m)


def bad(text, *match):
    with pytest.raises(MissionError) as info:
        parse_mission(text, "bad.toml")
    msg = str(info.value)
    assert msg.startswith("bad.toml: ") and "\n" not in msg
    for m in match:
        assert m in msg, msg
    return msg


def test_unknown_key():
    bad(CASE.replace("slot_s = 2.0", "slot_s = 2.0\nspeed = 3"), "game.speed", "unknown key")


def test_missing_key():
    bad(CASE.replace("tolerance = 1e-3\n", ""), "game.tolerance", "missing")


def test_rho1_not_below_rho2():
    bad(CASE.replace("rho1_m = 1.0", "rho1_m = 3.0", 1), "links.same_team.rho1_m", "< rho2_m")


@pytest.mark.parametrize("alpha", ["-5.0", "0.0"])  # 0: a step law, a quality tells no range
def test_alpha_not_positive(alpha):
    bad(CASE.replace("alpha = 5.0", f"alpha = {alpha}"), "links.same_team.alpha", "> 0")


@pytest.mark.parametrize("text, key", [
    ("[radio]\nquality_noise = 0.3\n", "radio.quality_noise"),
    ("[radio]\nquality_noise = 1e200\n", "radio.quality_noise"),
])
def test_a_radio_noise_that_blinds_detection_is_refused(text, key):
    bad(CASE + "\n" + text, key, "<= 0.25")


def test_a_gnss_noise_that_blinds_detection_is_refused():
    bad(CASE.replace("[[teams]]\nname = \"ugv\"", "[[teams]]\nname = \"ugv\"\ngnss_noise_m = 11.0", 1),
        "gnss_noise_m", "<= 10")


def test_robots_too_close():
    bad(CASE.replace("[2.0, 0.6, 3.4]", "[0.3, 0.0, 3.0]"), "uav1 and uav2", "min_separation_m")


def test_position_outside_altitude_band():
    bad(CASE.replace("[4.0, 0.0, 2.6]", "[4.0, 0.0, 5.0]"), "positions[2]", "altitude_m")


def test_attack_on_unknown_vehicle():
    text = CASE + '\n[[attacks]]\nkind = "dos"\nstart_update = 3\ntarget = "uav9"\n'
    bad(text, "attacks[0].target", "unknown vehicle 'uav9'")


def test_jam_target_must_be_a_pair():
    text = CASE + '\n[[attacks]]\nkind = "jam"\nstart_update = 3\ntarget = "uav1"\n'
    bad(text, "attacks[0].target", "two vehicle ids")


def test_unknown_attack_kind():
    bad(CASE + '\n[[attacks]]\nkind = "emp"\nstart_update = 3\n', "attacks[0].kind")


def test_malformed_toml():
    bad(CASE.replace("[game]", "[game"), "malformed TOML")


def test_wrong_type():
    bad(CASE.replace("updates = 20", 'updates = "twenty"'), "game.updates", "integer")


def test_teams_in_the_same_slot():
    bad(CASE.replace("offset = 1", "offset = 0"), "both play in update 1")


def test_missing_file_names_it(tmp_path):
    with pytest.raises(MissionError, match="nope.toml: cannot read"):
        load_mission(tmp_path / "nope.toml")


def test_flags_dataclasses_are_frozen():
    m = parse_mission(CASE)
    with pytest.raises(AttributeError):
        m.game.updates = 3


def test_lmi_subspace_must_be_a_non_negative_integer():
    bad(CASE.replace("tolerance = 1e-3", "tolerance = 1e-3\nlmi_subspace = -1"), "game.lmi_subspace")
    assert parse_mission(CASE.replace("tolerance = 1e-3", "tolerance = 1e-3\nlmi_subspace = 6")
                         ).game.lmi_subspace == 6


def test_game_spec_names_resolved_to_indices():
    text = CASE + '\n[[attacks]]\nkind = "jam"\nstart_update = 3\ntarget = ["uav2", "ugv1"]\n'
    m = parse_mission(text, "case.toml")
    spec = m.game_spec()
    assert spec.vehicle_ids[:2] == ("uav1", "uav2") and len(spec.vehicle_ids) == 12
    assert spec.team_names == ("uav", "ugv") and spec.team_index == (0,) * 6 + (1,) * 6
    (attack,) = spec.attacks
    assert attack.kind == "jam" and attack.target == (1, 6) and attack.duration_updates is None
    assert [spec.playing_team(k) for k in (1, 2, 3)] == [0, 1, 0]
    assert spec.limits.altitude_m[1] == (0.0, 0.0)
