"""keys init writes a whole Zenoh configuration per role, owner-only, that Zenoh accepts."""

import json
import stat

import zenoh

from groundstation import cli
from groundstation.security import ROLES


def test_keys_init_writes_a_zenoh_configuration_per_role(tmp_path, capsys):
    folder = tmp_path / "sec"
    assert cli.main(["keys", "init", str(folder)]) == 0
    assert "zenoh-ugv-planner.json5" in capsys.readouterr().out
    for role in ROLES:
        path = folder / role / f"zenoh-{role}.json5"
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, role
        doc = json.loads(path.read_text())
        tls = doc["transport"]["link"]["tls"]
        assert tls["enable_mtls"] is True
        assert tls["connect_certificate"] == str((folder / role / f"{role}.pem").resolve())
        assert tls["root_ca_certificate"] == str((folder / role / "ca.pem").resolve())
        assert doc["access_control"]["enabled"] is True
        assert doc["access_control"]["default_permission"] == "deny"
        assert doc["scouting"]["multicast"]["enabled"] is False
        zenoh.Config.from_file(str(path))  # Zenoh's own parser takes it
    assert cli.main(["keys", "init", str(folder)]) == 0  # reused, written again the same
