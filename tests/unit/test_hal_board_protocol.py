"""The valve board's line framing: round trips, and garbage is always a BadReply."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

import hal
from hal.board_protocol import HOST_SEQS, checksum, frame, parse, parse_read
from hal.errors import BadReply

BOARD = Path(__file__).resolve().parents[2] / "examples" / "rigs" / "board.toml"
SIM = Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml"


def test_frame_and_parse_round_trip() -> None:
    line = frame(7, "SET", "10.0", "-5.5")
    assert line.endswith(b"\n") and b"*" in line
    assert parse(line) == (7, ["SET", "10.0", "-5.5"])
    body = b"7 SET 10.0 -5.5"
    assert line == body + b"*%02X\n" % checksum(body)
    assert frame(7, "SET1", "F1", "50.0") == b"7 SET1 F1 50.0*08\n"  # the example in docs/serial-protocol.md


@pytest.mark.parametrize(
    "line",
    [
        b"",
        b"garbage",
        b"7 OK*00",
        b"7 OK*ZZ",
        b"x OK*" + b"%02X" % checksum(b"x OK"),
        b"999 OK*" + b"%02X" % checksum(b"999 OK"),
        b"\xff\xfe*00",
    ],
)
def test_malformed_lines_are_bad_replies(line: bytes) -> None:
    with pytest.raises(BadReply):
        parse(line)


@given(st.binary(max_size=300))
def test_any_bytes_parse_or_raise_bad_reply(data: bytes) -> None:
    try:
        seq, words = parse(data)
    except BadReply:
        return
    assert 0 <= seq <= 255 and words


@given(
    st.integers(0, 255),
    st.lists(
        st.text("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789.-", min_size=1, max_size=8), min_size=1, max_size=10
    ),
    st.integers(0, 30),
)
def test_one_flipped_byte_is_caught(seq: int, words: list[str], where: int) -> None:
    line = bytearray(frame(seq, *words).rstrip(b"\n"))
    i = where % len(line)
    line[i] ^= 0x01
    try:
        got = parse(bytes(line))
    except BadReply:
        return
    # a flip that leaves the checksum valid is impossible for single-bit errors on the body
    pytest.fail(f"flipped byte {i} went unnoticed: {got}")


# -- the rules of docs/serial-protocol.md, each at both ends -------------------------------------------
def test_the_256_byte_limit_includes_the_line_end() -> None:
    body = "A" * (256 - len("1 X *00\n"))
    line = frame(1, "X", body)
    assert len(line) == 256 and parse(line)[1] == ["X", body]
    with pytest.raises(ValueError, match="longer than 256"):
        frame(1, "X", body + "A")
    with pytest.raises(BadReply, match="longer than 256"):
        parse(line[:-1] + b"A\n")


def test_checksums_are_read_in_either_case_and_sent_upper_case() -> None:
    body = b"3 OK"
    assert parse(body + b"*%02x" % checksum(body)) == (3, ["OK"])
    line = frame(12, "SET1", "F1", "10.0")
    assert line[-3:-1] == line[-3:-1].upper()


def test_words_are_printable_ascii_without_spaces_or_stars() -> None:
    for bad in ("two words", "a*b", "", "tab\there", "é"):
        with pytest.raises(ValueError):
            frame(1, "ERR", 3, bad)
    with pytest.raises(BadReply, match="empty word"):
        parse(b"1  OK*" + b"%02X" % checksum(b"1  OK"))


def test_read_fields_are_checked_one_by_one() -> None:
    good = ["P", "4294967295", *["-12.5"] * 9, "7"]
    assert parse_read(good, 9) == (4294967295, [-12.5] * 9, 7)
    for i, bad in [(1, "4294967296"), (1, "-1"), (-1, "256"), (-1, "x"), (2, "nan"), (3, "1e3"), (4, "inf")]:
        words = list(good)
        words[i] = bad
        with pytest.raises(BadReply):
            parse_read(words, 9)
    with pytest.raises(BadReply, match="expected P"):
        parse_read(["OK"], 9)


def test_the_host_never_uses_seq_0_and_wraps_from_255_to_1() -> None:
    from hal.serial_board import BoardLink

    link = BoardLink(hal.load_rig(BOARD))
    try:
        seqs = [link._next_seq() for _ in range(600)]
    finally:
        link.close()
    assert 0 not in seqs and set(seqs) == set(HOST_SEQS) and seqs[254:256] == [255, 1]


def test_replies_that_answer_another_request_are_not_accepted() -> None:
    from hal.serial_board import _OK, _expect

    assert _OK(["OK"]) == ["OK"]
    for reply in (["P", "1", "2"], ["OK", "extra"], ["PONG", "x", "1"]):
        with pytest.raises(BadReply):
            _OK(reply)
    assert _expect("PONG")(["PONG", "board", "2"])


# -- the simulated board follows the same rules ----------------------------------------------------
@pytest.fixture
def sim_board():
    from sim.board import BoardServer
    from sim.device import SimRigDevice
    from sim.twin import ManualClock

    clock = ManualClock(5_000_000_000)
    server = BoardServer(SimRigDevice(hal.load_rig(SIM), clock=clock))
    yield server, clock
    server.close()


def ask(server, *words: object, seq: int = 5) -> list[str]:
    got_seq, reply = parse(server.handle(frame(seq, *words).rstrip(b"\n")))
    assert got_seq == seq
    return reply


def test_sim_board_refuses_seq_0_and_unreadable_lines_with_seq_0(sim_board) -> None:
    server, _ = sim_board
    assert parse(server.handle(b"0 PING*" + b"%02X" % checksum(b"0 PING"))) == (
        0,
        ["ERR", "1", "seq-0-reserved"],
    )
    assert parse(server.handle(b"garbage")) == (0, ["ERR", "1", "bad-line"])
    assert parse(server.handle(b"5 PING*" + b"%02x" % checksum(b"5 PING")))[1][0] == "PONG"  # lower-case hex


def test_sim_board_read_counts_t_ms_from_power_up_and_reports_status_as_an_integer(sim_board) -> None:
    server, clock = sim_board
    first = ask(server, "READ")
    clock.advance(1.5)
    second = ask(server, "READ")
    t0, kpa, status = parse_read(first, 9)
    t1, _, _ = parse_read(second, 9)
    assert t0 == 0 and t1 == 1500 and len(kpa) == 9 and 0 <= status <= 255


def test_sim_board_refused_writes_do_not_feed_the_watchdog(sim_board) -> None:
    server, clock = sim_board
    dev = server.device
    assert ask(server, "WDOG", 100) == ["OK"]
    fed = dev.last_write_ns
    clock.advance(0.05)
    assert ask(server, "SET1", "F9", "10.0")[:2] == ["ERR", "3"]
    assert ask(server, "VENT", 2)[:2] == ["ERR", "3"]
    assert dev.last_write_ns == fed


def test_sim_board_while_tripped_holds_zero_until_clear(sim_board) -> None:
    server, clock = sim_board
    dev = server.device
    assert ask(server, "WDOG", 100) == ["OK"]
    clock.advance(0.2)
    assert parse_read(ask(server, "READ"), 9)[2] & 1, "tripped"
    assert ask(server, "SET1", "F1", "50.0") == ["OK"]  # accepted, held at 0 kPa
    assert dev.plant.setpoint[0] == 0.0
    assert ask(server, "VENT", 0) == ["OK"]
    assert dev.plant.vented, "VENT 0 while tripped leaves the channels vented"
    assert ask(server, "CLEAR") == ["OK"]
    assert not dev.tripped and not dev.plant.vented and dev.plant.setpoint[0] == 0.0


def test_sim_board_trig_takes_a_width_in_ms(sim_board) -> None:
    server, _ = sim_board
    assert ask(server, "TRIG") == ["OK"] and server.device.trigger_width_ms == 5.0
    assert ask(server, "TRIG", 12) == ["OK"] and server.device.trigger_width_ms == 12.0
    assert ask(server, "TRIG", 0)[:2] == ["ERR", "3"] and ask(server, "TRIG", 1001)[:2] == ["ERR", "3"]
