"""Journal and capture directory: append-only records, torn tails, orphans."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rig.errors import DataError
from rig.journal import CaptureDir, Journal, sha256_file, write_json_atomic


def test_append_and_reopen(tmp_path: Path) -> None:
    j = Journal.open(tmp_path / "journal.jsonl")
    j.append("moved", position="az000", target={"azimuth": 0.0})
    j.append("saved", position="az000", index=0, files=[])
    again = Journal.open(tmp_path / "journal.jsonl")
    assert [r["kind"] for r in again.records] == ["moved", "saved"]
    assert [r["seq"] for r in again.records] == [0, 1]
    assert not again.torn_tail


def test_torn_last_line_is_dropped_and_cut(tmp_path: Path) -> None:
    path = tmp_path / "journal.jsonl"
    j = Journal.open(path)
    j.append("moved", position="a", target={})
    with path.open("a") as f:
        f.write('{"kind": "saved", "posit')  # the crash happened mid-write
    again = Journal.open(path)
    assert again.torn_tail
    assert [r["kind"] for r in again.records] == ["moved"]
    again.append("moved", position="b", target={})
    lines = path.read_text().splitlines()
    assert [json.loads(x)["position"] for x in lines] == ["a", "b"]


def test_complete_last_record_without_newline_is_kept(tmp_path: Path) -> None:
    path = tmp_path / "journal.jsonl"
    path.write_text('{"kind": "moved", "position": "a", "seq": 0}')
    j = Journal.open(path)
    assert [r["position"] for r in j.records] == ["a"]
    j.append("moved", position="b", target={})
    assert len(Journal.open(path).records) == 2


def test_damage_in_the_middle_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "journal.jsonl"
    path.write_text('{"kind": "moved", "seq": 0}\ngarbage\n{"kind": "moved", "seq": 2}\n')
    with pytest.raises(DataError, match="line 2"):
        Journal.open(path)


def test_sweep_removes_temporaries_and_keeps_orphans(tmp_path: Path) -> None:
    d = CaptureDir(tmp_path / "s")
    d.create({"plan": {"name": "bracket"}})
    good = d.frame_path("here", 0, ".dng")
    good.parent.mkdir(parents=True)
    good.write_bytes(b"vouched")
    tmp = good.with_name("1.dng.part")
    tmp.write_bytes(b"half")
    orphan = d.frame_path("here", 1, ".dng")
    orphan.write_bytes(b"complete but never journaled")
    removed, orphaned = d.sweep({good.resolve()})
    assert removed == [tmp]
    assert good.exists() and not tmp.exists() and not orphan.exists()
    assert len(orphaned) == 1 and orphaned[0].read_bytes() == b"complete but never journaled"
    assert "orphans" in orphaned[0].parts


def test_create_refuses_an_existing_session(tmp_path: Path) -> None:
    d = CaptureDir(tmp_path / "s")
    d.create({"plan": {}})
    with pytest.raises(DataError, match="rig resume"):
        d.create({"plan": {}})


def test_read_session_errors(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not an hdrig session"):
        CaptureDir(tmp_path).read_session()
    (tmp_path / "session.json").write_text("{")
    with pytest.raises(DataError, match="not valid JSON"):
        CaptureDir(tmp_path).read_session()


def test_atomic_json_and_hash(tmp_path: Path) -> None:
    p = tmp_path / "x.json"
    write_json_atomic(p, {"a": 1})
    assert json.loads(p.read_text()) == {"a": 1}
    assert not (tmp_path / "x.json.part").exists()
    assert len(sha256_file(p)) == 64
