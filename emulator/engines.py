"""The emulator's engines by name: the one rule for the engine a caller names (`Core(engine=)`, `--engine` of
`python -m emulator run|trace|serve` and of `rig run` / `rig bench`, the EMULATOR_ENGINE variable, the emu://
URL's `engine=` parameter). Plain Python, no numpy: the rig's command line checks the name with it.
"""

from __future__ import annotations

import argparse
import os

ENGINES = ("interp", "native")
DEFAULT_ENGINE = "native"          # the fastest, where a C compiler is (emulator/core.py falls back, saying so)
ENGINE_ENV = "EMULATOR_ENGINE"     # interp | native: the engine when the caller names none
ENGINE_HELP = ("interp: the compiled interpreter; native: the image translated to C (emulator/native.py). "
               f"Default: ${ENGINE_ENV}, else native where a C compiler is")


def engine_problem(name: str) -> str | None:
    """What is wrong with an engine's name (the caller says where it came from), or None."""
    return None if name in ENGINES else f"the engine must be one of {', '.join(ENGINES)}"


def engine_name(text: str) -> str:
    """An --engine option's argument type: argparse's one-line error (exit 2) for another name."""
    problem = engine_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(f"{text!r}: {problem}")
    return text


def add_engine_option(parser, what: str = "") -> None:
    """The --engine option (the emulator's commands; the rig's, for its emulated board: `what`)."""
    parser.add_argument("--engine", type=engine_name, default=None, metavar="{" + ",".join(ENGINES) + "}",
                        help=f"{what}{ENGINE_HELP}")


def default_engine() -> str:
    """EMULATOR_ENGINE when set, else the fastest engine: native."""
    chosen = os.environ.get(ENGINE_ENV)
    if chosen:
        problem = engine_problem(chosen)
        if problem:
            raise ValueError(f"{ENGINE_ENV}={chosen!r}: {problem}")
        return chosen
    return DEFAULT_ENGINE
