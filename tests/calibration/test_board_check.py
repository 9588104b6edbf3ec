"""The board-size check names a board found too rarely, or at implausible distances."""

from __future__ import annotations

from mmv.calibration.board_check import board_warnings
from mmv.calibration.boards import Board

BOARD = Board((9, 6), 26.2)


def test_a_right_board_gives_no_warning():
    assert board_warnings(BOARD, 21, [600.0] * 21) == []
    assert board_warnings(BOARD, 21, [600.0] * 7) == []  # exactly a third is enough


def test_a_board_found_in_under_a_third_names_the_inner_corner_count():
    (warning,) = board_warnings(BOARD, 21, [600.0] * 6)
    assert warning.startswith("board: the 9x6 chessboard, 26.2 mm squares was found in only 6 "
                              "of 21 images")
    assert "inner corners, not squares (a board of 10x7 squares has 9x6 inner corners)" in warning


def test_a_charuco_board_found_rarely_names_its_markers():
    board = Board.charuco((5, 7), 30.0, 22.0, "DICT_5X5_100")
    (warning,) = board_warnings(board, 12, [])
    assert "found in only 0 of 12 images" in warning and "marker_mm and dictionary" in warning


def test_a_square_in_metres_is_named_with_the_fix():
    board = Board((9, 6), 0.0262)
    (warning,) = board_warnings(board, 8, [0.6, 0.55, 0.7])
    assert warning == ("board.square_mm: 0.0262 puts the board 0.6 mm from the camera (median "
                       "over 3 views), implausible for a hand-eye rig; square_mm is in "
                       "millimetres: if 0.0262 was in metres, square_mm 26.2 puts it at 600 mm")


def test_a_square_in_inches_and_one_far_too_big():
    (inches,) = board_warnings(Board((9, 6), 1.03), 3, [24.0, 24.0, 24.0])
    assert "if 1.03 was in inches, square_mm 26.162 puts it at 610 mm" in inches
    (micro,) = board_warnings(Board((9, 6), 26200.0), 3, [6e5, 6e5, 6e5])
    assert "puts the board 600.00 m" in micro and "in micrometres, square_mm 26.2" in micro


def test_too_few_images_to_judge():
    assert board_warnings(BOARD, 2, []) == []
