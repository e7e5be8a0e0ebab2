"""Options declared once: a dataclass field carries its default, flag name, help and rule.

The library validates a dataclass with :func:`check_options`; a command adds the
same fields as flags with :func:`add_option_flags` and builds the dataclass with
:func:`options_from_args`, so a default, a name or a bound is never spelled twice::

    @dataclass
    class FusionOptions:
        min_views: int = option(3, "keep pixels consistent in >= this many sources", NONNEG_INT)

        def __post_init__(self):
            check_options(self)
"""
from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Iterable


@dataclass(frozen=True)
class Rule:
    """A number of ``kind`` (int or float), finite, optionally bounded below
    (``low``; strictly when ``strict``). ``None`` is allowed where the default is None."""

    kind: type = float
    low: float | None = None
    strict: bool = False

    def describe(self) -> str:
        if self.low is None:
            return "a finite number" if self.kind is float else "an integer"
        return f"{'>' if self.strict else '>='} {self.low:g}"

    def check(self, name: str, value: Any) -> None:
        """Raise ValueError naming ``name`` when ``value`` breaks the rule."""
        if value is None:
            return
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name} must be a number, got {value!r}")
        if self.kind is int and int(value) != value:
            raise ValueError(f"{name} must be an integer, got {value}")
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
        if self.low is not None and (value <= self.low if self.strict else value < self.low):
            raise ValueError(f"{name} must be {self.describe()}, got {value}")

    def parse(self, text: str) -> int | float:
        """argparse ``type=``: the text as a number that keeps the rule."""
        try:
            value = self.kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {'an integer' if self.kind is int else 'a number'}: {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text}")
        if self.low is not None and (value <= self.low if self.strict else value < self.low):
            raise argparse.ArgumentTypeError(f"must be {self.describe()}, got {text}")
        return value


@dataclass(frozen=True)
class SizeRule:
    """An image size ``(W, H)``, written ``WxH``: both sides >= ``minimum`` and
    multiples of ``multiple``. ``None`` is allowed where the default is None."""

    minimum: int = 1
    multiple: int = 1

    def _problem(self, w: int, h: int) -> str | None:
        if w < self.minimum or h < self.minimum:
            return f"size {w}x{h} is too small (sides >= {self.minimum})"
        if w % self.multiple or h % self.multiple:
            return f"size must be multiples of {self.multiple}, got {w}x{h}"
        return None

    def check(self, name: str, value: Any) -> None:
        if value is None:
            return
        if not isinstance(value, (tuple, list)) or len(value) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            raise ValueError(f"{name} must be a (width, height) pair of integers, got {value!r}")
        problem = self._problem(*value)
        if problem:
            raise ValueError(f"{name}: {problem}")

    def parse(self, text: str) -> tuple[int, int]:
        try:
            w, h = (int(v) for v in text.lower().split("x"))
        except ValueError:
            raise argparse.ArgumentTypeError(f"size must be WxH, e.g. 320x256, got {text!r}") from None
        problem = self._problem(w, h)
        if problem:
            raise argparse.ArgumentTypeError(problem)
        return w, h

    def format(self, value: Any) -> str:
        return f"{value[0]}x{value[1]}"


@dataclass(frozen=True)
class CountsRule:
    """A tuple of positive integers, each a multiple of ``multiple``, written ``32,64,192``."""

    multiple: int = 1

    def _problem(self, counts: tuple) -> str | None:
        if any(c <= 0 or c % self.multiple for c in counts):
            return f"must be positive multiples of {self.multiple}, got {','.join(map(str, counts))}"
        return None

    def check(self, name: str, value: Any) -> None:
        if not isinstance(value, (tuple, list)) or not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            raise ValueError(f"{name} must be a tuple of integers, got {value!r}")
        problem = self._problem(tuple(value))
        if problem:
            raise ValueError(f"{name} {problem}")

    def parse(self, text: str) -> tuple[int, ...]:
        try:
            counts = tuple(int(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be integers separated by commas, e.g. 32,64,192, got {text!r}") from None
        problem = self._problem(counts)
        if problem:
            raise argparse.ArgumentTypeError(problem)
        return counts

    def format(self, value: Any) -> str:
        return ",".join(map(str, value))


FINITE = Rule(float)
POSITIVE = Rule(float, 0.0, strict=True)
NONNEG = Rule(float, 0.0)
NONNEG_INT = Rule(int, 0)
POSITIVE_INT = Rule(int, 1)


def option(default: Any, help: str, rule: Any = None, *, flag: str | tuple[str, ...] | None = None, choices: Iterable[str] | None = None,
           metavar: str | None = None, cli: bool = True):
    """A dataclass field with what a command needs to offer it as a flag.

    ``rule``: a :class:`Rule`, :class:`SizeRule` or :class:`CountsRule` (its
    ``check`` validates the library's value, its ``parse`` the flag's text).
    ``flag`` defaults to ``--name-with-dashes`` (a tuple gives aliases, e.g.
    ``("-o", "--out")``); ``dataclasses.MISSING`` as the default makes the
    field and its flag required; a ``bool`` default of False makes a switch,
    True a ``--no-...`` switch that turns it off; ``cli=False`` keeps the field
    library-only.
    """
    meta = {"help": help, "rule": rule, "flag": flag, "choices": tuple(choices) if choices else None, "metavar": metavar, "cli": cli}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def check_options(obj: Any) -> None:
    """Apply every field's rule and choices; ValueError names the first field that breaks one."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        rule = f.metadata.get("rule")
        if rule is not None:
            rule.check(f.name, value)
        choices = f.metadata.get("choices")
        if choices and value is not None and value not in choices:
            raise ValueError(f"{f.name} must be one of {', '.join(choices)}, got {value!r}")


def flags_of(f: dataclasses.Field) -> tuple[str, ...]:
    flag = f.metadata.get("flag")
    if flag is None:
        stem = f.name.replace("_", "-")
        return (f"--no-{stem}",) if f.default is True else (f"--{stem}",)
    return (flag,) if isinstance(flag, str) else tuple(flag)


def flag_of(f: dataclasses.Field) -> str:
    """The field's long flag (the last of its flags)."""
    return flags_of(f)[-1]


def option_fields(cls: type, names: Iterable[str] | None = None) -> list[dataclasses.Field]:
    fields = {f.name: f for f in dataclasses.fields(cls) if "help" in f.metadata and f.metadata["cli"]}
    if names is None:
        return list(fields.values())
    return [fields[n] for n in names]


def add_option_flags(parser: argparse.ArgumentParser | argparse._ArgumentGroup, cls: type, names: Iterable[str] | None = None, help: dict[str, str] | None = None) -> None:
    """Add ``cls``'s declared fields (all, or ``names``) as flags, with the
    field's default and rule; ``help`` rewords a flag's help for one command."""
    for f in option_fields(cls, names):
        default = f.default
        kw: dict[str, Any] = {"dest": f.name}
        help_text = (help or {}).get(f.name, f.metadata["help"])
        if default is dataclasses.MISSING:
            kw["required"] = True
        else:
            kw["default"] = default
        if isinstance(default, bool):
            kw["action"] = "store_true" if not default else "store_false"
        else:
            rule = f.metadata["rule"]
            if rule is not None:
                kw["type"] = rule.parse
            if f.metadata["choices"]:
                kw["choices"] = f.metadata["choices"]
            if default not in (None, dataclasses.MISSING) and "default" not in help_text:
                shown = rule.format(default) if hasattr(rule, "format") else f"{default:g}" if isinstance(default, float) else str(default)
                help_text += f" (default {shown})"
            if not f.metadata["choices"]:  # argparse then lists the choices in the usage
                kw["metavar"] = f.metadata.get("metavar") or flag_of(f).lstrip("-").upper().replace("-", "_")
        parser.add_argument(*flags_of(f), help=help_text, **kw)


def options_from_args(cls: type, args: argparse.Namespace, names: Iterable[str] | None = None, **fixed: Any) -> Any:
    """``cls`` built from the parsed flags of its declared fields, plus ``fixed`` values."""
    values = {f.name: getattr(args, f.name) for f in option_fields(cls, names) if hasattr(args, f.name)}
    return cls(**{**values, **fixed})
