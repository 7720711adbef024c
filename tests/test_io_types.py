"""Frame keys: the one text form used in split files, frame lists and file names."""

import pytest

from denserradar.io.types import FrameKey


def test_frame_key_round_trip_and_bad_text():
    key = FrameKey("seq_10", 12)
    assert str(key) == "seq_10/00012" and FrameKey.parse(str(key)) == key
    assert FrameKey.parse(" a/b/00007 ") == FrameKey("a/b", 7)
    for bad in ("00012", "/00012", "seq/", "seq/12a"):
        with pytest.raises(ValueError, match="seq/00012"):
            FrameKey.parse(bad)
