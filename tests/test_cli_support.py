"""core.cli_support and core.options: the argparse types and declared flags every command shares."""
from __future__ import annotations

import argparse
from dataclasses import MISSING, dataclass

import pytest

from pvamvs.core.cli_support import image_size
from pvamvs.core.options import CountsRule, SizeRule, add_option_flags, check_options, option, options_from_args


def test_image_size_reads_wxh_and_enforces_its_rule():
    assert image_size()("640X480") == (640, 480)
    assert image_size(minimum=32, multiple=32)("160x128") == (160, 128)
    for text, kind, message in (("640", image_size(), "WxH"), ("6x4x2", image_size(), "WxH"), ("0x5", image_size(), "too small"),
                                ("4x4", image_size(minimum=8), "too small"), ("100x64", image_size(multiple=32), "multiples of 32")):
        with pytest.raises(argparse.ArgumentTypeError, match=message):
            kind(text)


def test_size_and_counts_rules_check_library_values_as_they_parse_flags():
    rule = SizeRule(32, 32)
    rule.check("size", (160, 128))
    rule.check("size", None)
    for bad, message in (((100, 64), "multiples of 32"), ((0, 32), "too small"), ("160x128", "pair"), ((160.0, 128), "pair")):
        with pytest.raises(ValueError, match=message):
            rule.check("size", bad)
    counts = CountsRule(8)
    assert counts.parse("32,64,192") == (32, 64, 192)
    counts.check("depths", ())
    for bad in ((12,), (0,), ("32",)):
        with pytest.raises(ValueError, match="depths"):
            counts.check("depths", bad)
    for text in ("8,12", "8,x", "-8"):
        with pytest.raises(argparse.ArgumentTypeError):
            counts.parse(text)


@dataclass
class _Options:
    root: str = option(MISSING, "input folder")
    out: str = option("out", "output folder", flag=("-o", "--out"))
    augment: bool = option(True, "no augmentation")
    size: tuple[int, int] = option((64, 32), "crop WxH", SizeRule(32, 32))
    depths: tuple[int, ...] = option((), "plane counts (default: none)", CountsRule(8))

    def __post_init__(self):
        check_options(self)


def test_declared_fields_give_required_aliased_and_negated_flags():
    parser = argparse.ArgumentParser()
    add_option_flags(parser, _Options)
    args = parser.parse_args(["--root", "r", "-o", "x", "--no-augment", "--size", "96x64", "--depths", "8,16"])
    assert options_from_args(_Options, args) == _Options("r", "x", False, (96, 64), (8, 16))
    assert options_from_args(_Options, parser.parse_args(["--root", "r"])) == _Options("r")
    assert "(default 64x32)" in " ".join(parser.format_help().split())
    for argv in ([], ["--root", "r", "--size", "50x50"], ["--root", "r", "--depths", "9"]):
        with pytest.raises(SystemExit):
            parser.parse_args(argv)
    with pytest.raises(ValueError, match="multiples of 32"):
        _Options("r", size=(50, 64))
