"""Argument types of the flags that carry a board setting: checked by the same rule as a scenario's
``robot:`` field or an emu:// URL's parameter (rig/board/settings.py), as argparse errors (one line, exit 2)."""

from __future__ import annotations

import argparse

from rig.board import settings


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def baud(text: str) -> int:
    v = _integer(text)
    if settings.baud_problem(v):
        raise argparse.ArgumentTypeError(settings.baud_problem(v))
    return v


def seed(text: str) -> int:
    v = _integer(text)
    if settings.seed_problem(v):
        raise argparse.ArgumentTypeError(settings.seed_problem(v))
    return v
