"""The PTU dialect on exact byte strings."""

from __future__ import annotations

import pytest

from mmv.errors import HardwareError
from mmv.hardware import ptu_protocol as proto


def test_commands_are_space_terminated_ascii() -> None:
    assert proto.encode_command("PP1000") == b"PP1000 "
    assert proto.encode_command("TP-250") == b"TP-250 "
    assert proto.encode_command("A") == b"A "


@pytest.mark.parametrize("bad", ["PP 10", "pp", "PP1.5", "", "PPP"])
def test_encode_refuses_what_is_not_one_command(bad: str) -> None:
    with pytest.raises(ValueError, match="not a PTU command"):
        proto.encode_command(bad)


def test_command_builders() -> None:
    assert proto.position_command(proto.PAN) == "PP"
    assert proto.position_command(proto.TILT, -12) == "TP-12"
    assert proto.resolution_command(proto.TILT) == "TR"
    assert proto.limit_commands(proto.PAN) == ("PN", "PX")
    assert proto.limit_commands(proto.TILT) == ("TN", "TX")


def test_bare_success() -> None:
    assert proto.parse_reply(b"*\r\n") == proto.PtuReply(ok=True, text="")


def test_terse_query() -> None:
    reply = proto.parse_reply(b"* -500\r\n")
    assert reply == proto.PtuReply(ok=True, text="-500")
    assert proto.int_from_reply(reply) == -500


def test_verbose_query() -> None:
    reply = proto.parse_reply(b"* Current Pan position is 1000\r\n")
    assert proto.int_from_reply(reply) == 1000


def test_verbose_resolution() -> None:
    reply = proto.parse_reply(b"* 185.1428 seconds arc per Pan position\r\n")
    assert proto.float_from_reply(reply) == 185.1428


def test_echoed_command_before_the_reply_is_accepted_for_that_command() -> None:
    reply = proto.parse_reply(b"PP * Current Pan position is 22\r\n", "PP")
    assert proto.int_from_reply(reply) == 22
    assert proto.parse_reply(b"ED *\r\n", "ED") == proto.PtuReply(ok=True, text="")


def test_echo_of_another_command_is_garbage() -> None:
    with pytest.raises(proto.GarbledReply, match="unexpected 'TP' before the reply"):
        proto.parse_reply(b"TP * 22\r\n", "PP")
    with pytest.raises(proto.GarbledReply, match="unexpected 'PP'"):
        proto.parse_reply(b"PP * 22\r\n")


def test_error_reply() -> None:
    reply = proto.parse_reply(b"PP3200 ! Maximum allowable Pan position is 3090\r\n", "PP3200")
    assert reply == proto.PtuReply(ok=False, text="Maximum allowable Pan position is 3090")


def test_non_ascii_is_garbage() -> None:
    with pytest.raises(proto.GarbledReply, match="not ASCII"):
        proto.parse_reply(b"\x8fQ#\x02~\xfe\r\n")


def test_control_characters_are_garbage() -> None:
    with pytest.raises(proto.GarbledReply, match="control characters"):
        proto.parse_reply(b"*\x02 12\r\n")


def test_a_banner_is_garbage() -> None:
    with pytest.raises(proto.GarbledReply, match="neither"):
        proto.parse_reply(b"Pan-Tilt Controller v2.14.0, initializing\r\n")


def test_a_query_without_its_number_is_garbage() -> None:
    with pytest.raises(proto.GarbledReply, match="no integer"):
        proto.int_from_reply(proto.parse_reply(b"* 12.5\r\n"))
    with pytest.raises(proto.GarbledReply, match="no number"):
        proto.float_from_reply(proto.parse_reply(b"*\r\n"))


def test_garbled_is_a_hardware_error() -> None:
    assert issubclass(proto.GarbledReply, HardwareError)


def test_angles_are_counts_times_the_reported_resolution() -> None:
    # The reference platform: 129.6 arcsec = 0.036 deg per count; the paper's 10.008 deg moves.
    assert proto.deg_from_counts(278, 129.6) == pytest.approx(10.008, abs=1e-12)
    assert proto.deg_from_counts(-278, 129.6) == pytest.approx(-10.008, abs=1e-12)
    assert proto.counts_from_deg(10.008, 129.6) == 278
    assert proto.counts_from_deg(-10.0, 129.6) == -278
    assert proto.counts_from_deg(0.017, 129.6) == 0
