"""A study's missions.jsonl after a kill: the cut line is skipped, the next one is whole."""

from __future__ import annotations

from groundstation.study.run import open_sink, read_finished


def test_a_line_cut_by_a_kill_is_skipped_and_not_glued_to_the_next(tmp_path):
    path = tmp_path / "missions.jsonl"
    path.write_text('{"index": 0, "rows": []}\n{"index": 1, "ro')  # killed mid-write
    done, damaged = read_finished(path)
    assert [m["index"] for m in done] == [0] and damaged == 1
    with open_sink(path) as sink:
        sink.write('{"index": 1, "rows": []}\n')
    done, damaged = read_finished(path)
    assert [m["index"] for m in done] == [0, 1] and damaged == 1
