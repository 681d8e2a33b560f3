"""The planner's security file: the link's counters under "security", written whole; nothing
for a link that counts none of them or a planner without --out; a failed write is logged."""

from __future__ import annotations

import json

from groundstation.planner.security_counts import security_path, write_security_counts


class CountingLink:
    def security_counts(self) -> dict:
        return {"signing": True, "vehicles": {"uav1": {"accepted": 3, "unsigned": 1}},
                "forwards": [{"url": "udpout://127.0.0.1:14550", "refused_reflected": 2}]}


def test_the_counters_go_under_security_in_the_teams_file(tmp_path):
    path = write_security_counts(tmp_path, "uav", CountingLink())
    assert path == security_path(tmp_path, "uav") == tmp_path / "security_uav.json"
    assert json.loads(path.read_text()) == {"team": "uav", "security": CountingLink()
                                            .security_counts()}
    assert [p.name for p in tmp_path.iterdir()] == ["security_uav.json"]  # no temporary left


def test_nothing_is_written_without_counters_or_folder(tmp_path):
    assert write_security_counts(tmp_path, "ugv", object()) is None
    assert write_security_counts(None, "uav", CountingLink()) is None
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_is_logged_not_raised(tmp_path, caplog):
    assert write_security_counts(tmp_path / "gone", "uav", CountingLink()) is None
    assert "cannot write" in caplog.text
