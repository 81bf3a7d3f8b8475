"""Small scenario files for the tests: one writer of the layout every test scenario shares.

The text is laid out as a user writes a scenario (name, world, robot, learning, run, expect), one key a line
and in a fixed order, so a test that names a line of it (`s.yaml:11` for learning.alpha) can rely on it.
Values are written as given (a str verbatim: ".nan", "[]", "EPISODES"), so a test can plant a bad one.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
IMAGE = ROOT / "firmware" / "robot.ihx"

# The learning block of the small test scenarios: the improved method at the paper's alpha, gamma and nu,
# a fixed seed. (Not the shipped defaults: the tests' expectations were measured with these.)
LEARNING = {"method": "improved", "alpha": 0.5, "gamma": 0.9, "temperature": 0.05, "mu": 0.05, "nu": 0.5,
            "seed": 5, "shaping": 0.3}
# The 4x3 world most tests run: one wall, the goal three moves right and two up.
SMALL_MAP = ("...G", ".#..", "S...")


def _scalar(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_scalar(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_scalar(v)}" for k, v in value.items()) + "}"
    return str(value)


def _block(key: str, fields: dict, indent: str = "  ") -> list[str]:
    lines = [f"{indent[2:]}{key}:"]
    for k, v in fields.items():
        if isinstance(v, dict) and k in ("battery",):
            lines += _block(k, v, indent + "  ")
        else:
            lines.append(f"{indent}{k}: {_scalar(v)}")
    return lines


def scenario_yaml(name: str, rows: tuple[str, ...] = SMALL_MAP, *, firmware: Path | str = IMAGE,
                  learning: dict | None = None, run: dict | None = None, expect: dict | None = None,
                  extra: str = "") -> str:
    """A scenario's text. `learning` overrides LEARNING key by key (None drops a key: `method` when the
    scenario names `methods`); `run` and `expect` are written in the order given; `extra` is appended as is."""
    merged = {**LEARNING, **(learning or {})}
    lines = [f"name: {name}", "world:", "  map: |", *(f"    {r}" for r in rows), "robot:", f"  firmware: {firmware}"]
    lines += _block("learning", {k: v for k, v in merged.items() if v is not None})
    if run:
        lines += _block("run", run)
    if expect:
        lines += _block("expect", expect)
    return "\n".join(lines) + "\n" + extra


def write_scenario(directory: Path, file: str = "s.yaml", name: str = "test", **fields) -> Path:
    """scenario_yaml(name, **fields) written to directory/file; its path."""
    path = directory / file
    path.write_text(scenario_yaml(name, **fields))
    return path
