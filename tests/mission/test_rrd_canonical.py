"""Canonical recording files: the rewrite keeps what a recording holds and is accepted
by rerun's own readers; its checksum is xxh32."""

import contextlib
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rerun.chunk import RrdReader
from typer.testing import CliRunner

import mission.rrd_canonical as canonical
from mission.cli import app
from mission.replay_command import fingerprint
from mission.rrd_canonical import (
    RecordingFormatError,
    canonical_bytes,
    canonicalise,
    whole_messages_end,
    xxh32,
)

ROOT = Path(__file__).parents[2]
SMALL = ROOT / "tests" / "plans" / "small-room.yaml"
runner = CliRunner()


@pytest.fixture(scope="module")
def raw_and_canonical(tmp_path_factory):
    """The same seeded run as rerun wrote it and as trackpilot leaves it."""
    base = tmp_path_factory.mktemp("canon")
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(canonical, "canonicalise", lambda path: None)
        result = runner.invoke(app, ["run", str(SMALL), "--seed", "3", "--out", str(base / "raw")])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["run", str(SMALL), "--seed", "3", "--out", str(base / "canon")])
    assert result.exit_code == 0, result.output
    return base / "raw" / "recording.rrd", base / "canon" / "recording.rrd"


def test_xxh32_reference_values():
    # From the xxHash specification's reference implementation (python-xxhash 4.1.0).
    assert xxh32(b"") == 0x02CC5D05
    assert xxh32(b"a") == 0x550D7456
    assert xxh32(b"abc") == 0x32D153FF
    assert xxh32(b"Nobody inspects the spammish repetition") == 0xE2293B2F
    assert xxh32(b"Nobody inspects the spammish repetition", 7850921) == 0x27C3A6AF
    assert xxh32(b"x" * 100, 7850921) == 0x0F930E09


@settings(max_examples=60, deadline=None)
@given(st.binary(min_size=1, max_size=80), st.integers(0, 2**32 - 1), st.data())
def test_every_byte_counts_in_xxh32(data, seed, draw):
    # Stripes of 16 bytes, words of 4 and the tail bytes are three code paths: a bit
    # flipped in any of them changes the hash (a collision here has odds of 2^-32).
    at = draw.draw(st.integers(0, len(data) - 1))
    flipped = bytearray(data)
    flipped[at] ^= 1 << draw.draw(st.integers(0, 7))
    assert xxh32(bytes(flipped), seed) != xxh32(data, seed)


def test_rerun_writes_different_files_trackpilot_the_same(raw_and_canonical, tmp_path):
    raw, canon = raw_and_canonical
    assert raw.read_bytes() != canon.read_bytes()  # row ids, hash orders: rerun's bytes
    assert canonical_bytes(raw.read_bytes()) == canon.read_bytes()
    again = tmp_path / "again.rrd"  # and rewritten in place, over rerun's file
    again.write_bytes(raw.read_bytes())
    canonicalise(again)
    assert again.read_bytes() == canon.read_bytes()


def test_the_rewrite_keeps_every_value(raw_and_canonical):
    raw, canon = raw_and_canonical
    assert fingerprint(canon) == fingerprint(raw)
    a, b = RrdReader(raw), RrdReader(canon)
    assert [s.kind for s in a.recordings()] == [s.kind for s in b.recordings()]
    assert len(b.blueprints()) == 1
    rows = [sum(c.num_rows for c in r.stream().to_chunks()) for r in (a, b)]
    assert rows[0] == rows[1] > 0


def test_the_rewrite_is_its_own_fixed_point(raw_and_canonical):
    _, canon = raw_and_canonical
    data = canon.read_bytes()
    assert canonical_bytes(data) == data


def test_rerun_accepts_the_footer(raw_and_canonical):
    _, canon = raw_and_canonical
    # store() reads the footer's manifest; RrdReader checks its checksum.
    store = RrdReader(canon).store()
    assert store is not None
    viewer = Path(sys.executable).with_name("rerun")
    if not viewer.exists():
        pytest.skip("the rerun binary is not beside this interpreter")
    done = subprocess.run(
        [str(viewer), "rrd", "verify", str(canon)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert "verified without error" in done.stdout + done.stderr


def test_a_wrong_checksum_is_what_rerun_refuses(raw_and_canonical, tmp_path):
    # The other side of the test above: the checksum is checked, so it is right.
    _, canon = raw_and_canonical
    data = bytearray(canon.read_bytes())
    data[-13] ^= 1  # the checksum's last byte
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(bytes(data))
    with pytest.raises(RuntimeError, match="CRC"):
        RrdReader(bad)


def test_ids_and_blueprint_are_numbered(raw_and_canonical):
    _, canon = raw_and_canonical
    reader = RrdReader(canon)
    chunk = next(iter(reader.stream().to_chunks()))
    row_ids = chunk.to_record_batch().column("rerun.controls.RowId").to_pylist()
    assert int.from_bytes(row_ids[0][:8], "big") == canonical.EPOCH_NS
    blueprint = reader.blueprints()[0]
    entities = {c.entity_path for c in reader.stream(store=blueprint).to_chunks()}
    assert any(e.startswith("/view/") for e in entities)
    # uuid5 (version 5) ids derived from each view's place, not rerun's uuid4s.
    assert all(e.split("/")[2][14] == "5" for e in entities if e.startswith("/view/"))


def test_a_file_without_its_footer_is_left_alone(raw_and_canonical, tmp_path):
    _, canon = raw_and_canonical
    torn = tmp_path / "torn.rrd"
    data = canon.read_bytes()
    torn.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingFormatError, match=r"cut short|no footer"):
        canonicalise(torn)
    assert torn.read_bytes() == data[: len(data) // 2]
    other = tmp_path / "other.rrd"
    other.write_bytes(b"not a recording at all")
    with pytest.raises(RecordingFormatError, match="not an RRD"):
        canonicalise(other)


def test_a_run_whose_file_cannot_be_rewritten_says_so(tmp_path, monkeypatch):
    def refuse(path):
        raise RecordingFormatError("the stream footer is not rerun 0.41's")

    monkeypatch.setattr(canonical, "canonicalise", refuse)
    out = tmp_path / "r"
    result = runner.invoke(app, ["run", str(SMALL), "--seed", "3", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "warning: recording left as rerun wrote it" in result.output
    assert RrdReader(out / "recording.rrd").recordings()  # and the file is there, whole


def test_stopped_and_resumed_runs_leave_canonical_files(tmp_path):
    out = tmp_path / "r"
    first = runner.invoke(app, ["run", str(SMALL), "--out", str(out), "--fail-station", "C"])
    assert first.exit_code == 1  # the robot failed: the run stopped, its file closed
    second = runner.invoke(app, ["run", str(SMALL), "--resume", str(out)])
    assert second.exit_code == 0, second.output
    files = sorted(out.glob("*.rrd"))
    assert {f.name for f in files} == {"recording.rrd", "recording.resume-1.rrd"}
    for path in files:
        data = path.read_bytes()
        assert canonical_bytes(data) == data


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_damaged_files_are_rewritten_or_refused_never_crash(raw_and_canonical, data):
    # Bytes changed anywhere (a header, a length, a payload, the footer): the rewrite
    # either succeeds or says what it cannot read; it never fails any other way.
    _, canon = raw_and_canonical
    damaged = bytearray(canon.read_bytes())
    headers, off = [], 12  # where each message's 16-byte header is: the framing
    while off + 16 <= len(damaged):
        headers.append(off)
        kind, size = struct.unpack_from("<QQ", damaged, off)
        off += 16 + size
        if kind == 0:
            break
    for _ in range(data.draw(st.integers(1, 4))):
        where = data.draw(st.sampled_from(["anywhere", "header", "footer"]))
        if where == "header":
            at = data.draw(st.sampled_from(headers)) + data.draw(st.integers(0, 15))
        elif where == "footer":
            at = data.draw(st.integers(headers[-1], len(damaged) - 1))
        else:
            at = data.draw(st.integers(0, len(damaged) - 1))
        damaged[at] = data.draw(st.integers(0, 255))
    with contextlib.suppress(RecordingFormatError):
        canonical_bytes(bytes(damaged))


def test_a_damaged_footer_is_refused_not_made_valid(raw_and_canonical):
    # The rewrite recomputes the checksum; it must not bless a footer that was damaged.
    _, canon = raw_and_canonical
    data = bytearray(canon.read_bytes())
    data[-100] ^= 0x40  # inside the footer's manifest
    with pytest.raises(RecordingFormatError, match="checksum does not match"):
        canonical_bytes(bytes(data))


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a torn file has none
def test_a_torn_file_is_cut_back_to_its_whole_messages(raw_and_canonical, tmp_path):
    _, canon = raw_and_canonical
    data = canon.read_bytes()
    assert whole_messages_end(data) == len(data)  # a finished file: nothing to drop
    for fraction in (0.3, 0.6, 0.9):
        torn = data[: int(len(data) * fraction)]
        whole = whole_messages_end(torn)
        assert 12 < whole < len(torn)
        cut = tmp_path / f"cut-{fraction}.rrd"
        cut.write_bytes(torn[:whole])
        assert RrdReader(cut).stream().to_chunks()  # rerun reads what is left
