"""--report and --signing-state files: written whole and atomically, at most once a second
unless forced, never raising; the generic counters of any simulator process; the flags."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from groundstation.mission import load_mission
from sim_vehicles import ugv
from sim_vehicles.config import SimConfigError
from sim_vehicles.process import SimProcess
from sim_vehicles.report import JsonFile, read_json
from sim_vehicles.uav import sim as uav

CASE_STUDY = Path(__file__).resolve().parents[3] / "missions" / "paper_case_study.toml"


class Wall:
    def __init__(self) -> None:
        self.s = 100.0

    def __call__(self) -> float:
        return self.s


def test_writes_are_throttled_to_one_a_second_unless_forced(tmp_path):
    wall = Wall()
    f = JsonFile(tmp_path / "r.json", wall=wall)
    assert f.write({"n": 1})
    wall.s += 0.5
    assert not f.write({"n": 2}) and read_json(f.path) == {"n": 1}
    assert f.write({"n": 3}, force=True) and read_json(f.path) == {"n": 3}
    wall.s += 1.0
    assert f.due() and f.write({"n": 4}) and read_json(f.path) == {"n": 4}
    assert f.writes == 3 and sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_a_failed_write_is_counted_never_raised(tmp_path):
    f = JsonFile(tmp_path / "gone" / "r.json")
    assert not f.write({"n": 1}, force=True)
    assert not f.write({"bad": object()}, force=True)  # not JSON either
    assert f.failures == 2 and f.writes == 0
    ok = JsonFile(tmp_path / "r.json")
    assert ok.write({"n": 1}, force=True)
    assert not ok.write({"bad": object()}, force=True)  # half written: the old one stays
    assert read_json(ok.path) == {"n": 1} and list(tmp_path.iterdir()) == [ok.path]


def test_read_json_of_no_file_bad_text_and_a_document(tmp_path):
    assert read_json(tmp_path / "none.json") is None
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="bad.json: not JSON"):
        read_json(tmp_path / "bad.json")
    (tmp_path / "ok.json").write_text('{"a": 1}')
    assert read_json(tmp_path / "ok.json") == {"a": 1}


def test_any_simulator_process_counts_and_reports(tmp_path):
    path = tmp_path / "ugv.json"
    config = ugv.UgvConfig.from_args(ugv.parser().parse_args(
        [str(CASE_STUDY), "--report", str(path)]))
    assert config.report == path
    proc = SimProcess(config)
    proc.count("dropped_samples")
    proc.count("dropped_samples", 4)
    proc.write_report(force=True)
    assert json.loads(path.read_text()) == {"security": {"dropped_samples": 5}}
    proc.count("dropped_samples")
    proc.write_report()  # within a second of the last: not yet
    assert json.loads(path.read_text())["security"]["dropped_samples"] == 5


def test_the_uav_report_sums_its_vehicles_refusals(tmp_path):
    path = tmp_path / "uav.json"
    config = uav.UavSimConfig.from_args(uav.parser().parse_args(
        [str(CASE_STUDY), "--no-signing", "--report", str(path)]))
    sim = uav.UavSim(config)
    sim.count("extra")
    sim.write_report(force=True)  # before the links exist: every counter, all zero
    assert json.loads(path.read_text()) == {"security": {
        "bad_signature": 0, "extra": 1, "foreign_sysid": 0, "malformed": 0, "replayed": 0,
        "stale_stream": 0, "unsigned": 0}}


def test_report_and_state_flags_need_an_existing_folder(tmp_path):
    mission = load_mission(CASE_STUDY)
    with pytest.raises(SimConfigError, match="--report"):
        ugv.UgvConfig(mission=mission, team="ugv", report=tmp_path / "no" / "r.json")
    args = [str(CASE_STUDY), "--no-signing", "--signing-state", str(tmp_path / "no" / "s.json")]
    with pytest.raises(SimConfigError, match="--signing-state"):
        uav.UavSimConfig.from_args(uav.parser().parse_args(args))


@pytest.mark.parametrize("text", ["[]", '{"signing_timestamps": {"uav1": -1}}',
                                  '{"signing_timestamps": {"uav1": 1.5}}', "{nope"])
def test_a_bad_signing_state_file_is_one_line_naming_the_flag(tmp_path, text):
    state = tmp_path / "s.json"
    state.write_text(text)
    args = [str(CASE_STUDY), "--no-signing", "--signing-state", str(state)]
    with pytest.raises(SimConfigError, match="^--signing-state") as exc:
        uav.UavSimConfig.from_args(uav.parser().parse_args(args))
    assert "\n" not in str(exc.value)


def test_gcs_sysids_may_not_name_a_vehicle():
    base = [str(CASE_STUDY), "--no-signing", "--gcs-sysid"]
    assert uav.UavSimConfig.from_args(uav.parser().parse_args([*base, "255,245"])).gcs_sysids \
        == frozenset({255, 245})
    with pytest.raises(SimConfigError, match="--gcs-sysid: ids 1..6"):
        uav.UavSimConfig.from_args(uav.parser().parse_args([*base, "255,3"]))
