"""core.cli_support: the argparse types every command shares."""
from __future__ import annotations

import argparse

import pytest

from pvamvs.core.cli_support import image_size


def test_image_size_reads_wxh_and_enforces_its_rule():
    assert image_size()("640X480") == (640, 480)
    assert image_size(minimum=32, multiple=32)("160x128") == (160, 128)
    for text, kind, message in (("640", image_size(), "WxH"), ("6x4x2", image_size(), "WxH"), ("0x5", image_size(), "too small"),
                                ("4x4", image_size(minimum=8), "too small"), ("100x64", image_size(multiple=32), "multiples of 32")):
        with pytest.raises(argparse.ArgumentTypeError, match=message):
            kind(text)
