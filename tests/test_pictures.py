"""chitrakar.output.pictures: the contact sheet's layout (its cards and its footer inside it)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import ImageFont

from chitrakar.output.pictures import (
    SHEET_FONT_PX,
    SHEET_GAP_PX,
    SHEET_LINE_PX,
    contact_sheet,
    wrap_text,
)
from chitrakar.output.score import RANKED_BY

FRAME = (200, 200, 200)  # the grey of a card's frame
THUMB = 360
#: the label variants.make_variants gives the sheet, with the longest of the legends
LABEL = "drawn as a 0.5 mm pen draws it, 150 mm long side; likeness: " + max(
    (meaning for _, meaning in RANKED_BY.values()), key=len
)


def _ring(width: int, height: int) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    return np.column_stack([width * (0.5 + 0.4 * np.cos(t)), height * (0.5 + 0.4 * np.sin(t))])


def _lines(mask: np.ndarray, length: int) -> list[int]:
    """The indices along axis 1 of ``mask``'s runs at least ``length`` long (frame edges)."""
    return [int(k) for k in np.nonzero(mask.sum(axis=0) >= length)[0]]


@pytest.mark.parametrize("count", range(1, 9))
@pytest.mark.parametrize("aspect", [0.8, 0.5, 1.5])
def test_every_card_and_the_footer_fit_the_sheet(count: int, aspect: float) -> None:
    # the footer ended "...(above 0.5: the same perso" with 3 variants, and a narrow photo's
    # card titles ran into the next card and off the sheet
    width, height = round(100 * aspect), 100
    sheet = contact_sheet(
        [_ring(width, height)] * count,
        width,
        height,
        [{"value": 0.6123}] * count,
        thumb_height=THUMB,
        label=LABEL,
        styles=["outlined"] * count,  # the longest style's name
    )
    px = np.asarray(sheet)
    frame = (px == FRAME).all(axis=2)
    columns = min(count, 4 if count > 6 else count)
    rows = -(-count // columns)
    # every frame whole and inside the sheet: two edges a card each way, none on the border
    left_right = _lines(frame, THUMB)
    top_bottom = _lines(frame.T, round(THUMB * aspect))
    assert len(left_right) == 2 * columns and len(top_bottom) == 2 * rows
    assert 0 < min(left_right) and max(left_right) < sheet.width - 1
    assert 0 < min(top_bottom) and max(top_bottom) < sheet.height - 1
    # no card's title crosses the gap into the next card or off the sheet
    ink = (px < 160).any(axis=2)
    lefts = left_right[::2]
    pitch = lefts[1] - lefts[0] if columns > 1 else sheet.width - SHEET_GAP_PX
    for row in range(rows):
        y = SHEET_GAP_PX + row * (THUMB + SHEET_LINE_PX + SHEET_GAP_PX)
        band = ink[y : y + SHEET_LINE_PX - 2]
        for left in [*lefts[1:], lefts[-1] + pitch]:
            assert not band[:, left - SHEET_GAP_PX + 2 : left].any(), (row, left)
    # the footer: every line within the margins, and all of the label's words in it
    font = ImageFont.load_default(size=SHEET_FONT_PX)
    room = sheet.width - 2 * SHEET_GAP_PX
    lines = wrap_text(LABEL, room, font.getlength)
    assert all(font.getlength(line) <= room for line in lines)
    assert " ".join(lines).replace(";", " ").split() == LABEL.replace(";", " ").split()
    below = max(top_bottom) + 1  # the last row's frames end here
    assert sheet.height == below - 1 + SHEET_GAP_PX + SHEET_LINE_PX * len(lines)
    drawn = np.nonzero(ink[below:].any(axis=0))[0]
    assert drawn.min() >= SHEET_GAP_PX - 1 and drawn.max() <= sheet.width - SHEET_GAP_PX


def test_a_word_wider_than_the_sheet_is_cut_between_characters() -> None:
    assert wrap_text("a /very/long/path/to/a/photo.jpg here", 10, len) == [
        "a",
        "/very/long",
        "/path/to/a",
        "/photo.jpg",
        "here",
    ]
    assert wrap_text("fits", 10, len) == ["fits"]
