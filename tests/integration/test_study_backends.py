"""The study's Ray backend against a one-node Ray cluster on loopback (never skipped: the
``cluster`` extra is part of ``make install``)."""

from __future__ import annotations

import socket
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from ray_cluster import ray_cluster

UNIT = Path(__file__).resolve().parents[1] / "unit"
if str(UNIT) not in sys.path:
    sys.path.insert(0, str(UNIT))

import toy_tasks  # noqa: E402

from groundstation.study.backends import BackendError, StudyTaskError, run_tasks  # noqa: E402

pytestmark = pytest.mark.integration
#: The tests on the Ray head go with the drills: the head is a handful of busy processes,
#: and a drill beside it on 2 cores misses its slots. The address checks need no head.
RAY_HEAD = pytest.mark.xdist_group("drills")
TASKS = [(a, 10 * a + 1) for a in range(7)]


@pytest.fixture(scope="module")
def ray_address(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A loopback Ray head for this module, whose workers find toy_tasks; stopped (and
    checked gone) after it."""
    with ray_cluster(tmp_path_factory.mktemp("ray"), pythonpath=[UNIT]) as address:
        yield address


@RAY_HEAD
def test_results_over_the_cluster_match_a_direct_computation(ray_address: str) -> None:
    started = []
    got = list(run_tasks(toy_tasks.square_plus, TASKS, ray_address=ray_address,
                         on_start=started.append))
    assert sorted(i for i, _ in got) == list(range(len(TASKS)))
    assert dict(got) == {0: 1, 1: 12, 2: 25, 3: 40, 4: 57, 5: 76, 6: 97}  # a*a + 10a + 1
    assert started == [f"Ray cluster at {ray_address} (2 CPUs)"]


@RAY_HEAD
def test_a_raising_task_on_the_cluster_names_its_index(ray_address: str) -> None:
    with pytest.raises(StudyTaskError) as info:
        for _ in run_tasks(toy_tasks.fail_on, TASKS, ray_address=ray_address):
            pass
    assert info.value.index == 3
    assert str(info.value) == "study task 3 failed: ValueError: toy failure for a=3"


@RAY_HEAD
def test_the_driver_can_join_again_after_a_failure(ray_address: str) -> None:
    got = dict(run_tasks(toy_tasks.square_plus, [(5, 0)], ray_address=ray_address))
    assert got == {0: 25}


def test_an_address_where_nothing_listens_is_one_line() -> None:
    with socket.socket() as s:  # a port that was just free
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(BackendError) as info:
        list(run_tasks(toy_tasks.square_plus, TASKS, ray_address=f"127.0.0.1:{port}"))
    assert str(info.value).startswith(f"cannot reach the Ray cluster at 127.0.0.1:{port}: ")
    assert "\n" not in str(info.value)


def test_a_malformed_port_is_one_line() -> None:
    with pytest.raises(BackendError, match=r"^bad Ray address '127.0.0.1:x': the port is"):
        list(run_tasks(toy_tasks.square_plus, TASKS, ray_address="127.0.0.1:x"))


@RAY_HEAD
def test_a_study_on_the_cluster_gives_the_pool_s_table(ray_address: str, tmp_path: Path) -> None:
    """`groundstation study --ray ADDRESS` against the same study on the local pool."""
    import json
    import subprocess

    import pyarrow.parquet as pq
    from proc_helpers import console_script

    argv = [console_script("groundstation"), "study", "--size", "3+3", "--missions", "3",
            "--seed", "2", "--updates", "10", "--attacks", "jam,dos", "--no-team-optimal"]
    tables = {}
    for name, extra in (("pool", ["--workers", "2"]), ("ray", ["--ray", ray_address])):
        res = subprocess.run([*argv, *extra, "--out", str(tmp_path / name)], capture_output=True,
                             text=True, timeout=240)
        assert res.returncode == 0, res.stdout + res.stderr
        doc = json.loads((tmp_path / name / "study.json").read_text())
        assert doc["complete"] is True and doc["backend"].startswith(
            "ray" if name == "ray" else "2 local"), doc["backend"]
        rows = pq.read_table(tmp_path / name / "study.parquet").to_pylist()
        tables[name] = sorted(rows, key=lambda r: (r["mission"], r["attack"], r["mode"]))
    assert len(tables["pool"]) == 3 * 5
    for a, b in zip(tables["pool"], tables["ray"], strict=True):
        assert (a["name"], a["attack"], a["mode"], a.get("target")) == (
            b["name"], b["attack"], b["mode"], b.get("target"))
        assert b["lambda2"] == pytest.approx(a["lambda2"], rel=1e-3)  # the solver's accuracy
