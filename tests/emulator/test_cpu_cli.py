"""`python -m emulator run|disasm|trace`: the JSON state contract and one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import intelhex
import pytest

from emulator import cli
from tests.support.cpu_asm import assemble

ROOT = Path(__file__).resolve().parents[2]
PROGRAM = """
    MOV SP,#40h
    MOV DPTR,#1234h
    MOV A,#5Ah
    MOVX @DPTR,A
    MOV R7,#3
loop: INC 30h
    DJNZ R7,loop
    LCALL sub
    SJMP $
sub: MOV B,#77h
    RET
"""


def write_hex(path: Path, image: bytes) -> Path:
    ih = intelhex.IntelHex()
    ih.frombytes(image, offset=0)
    ih.write_hex_file(str(path))
    return path


@pytest.fixture
def program(tmp_path) -> Path:
    return write_hex(tmp_path / "prog.ihx", assemble(PROGRAM))


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_run_writes_state_json(program, tmp_path, capsys):
    out_json = tmp_path / "state.json"
    code, _, err = run_cli(capsys, "run", program, "--max-instructions", 14, "--state-json", out_json,
                           "--clear-ram")
    assert code == 0, err
    state = json.loads(out_json.read_text())
    assert {"pc", "instructions", "cycles", "iram", "sfr", "xram"} <= set(state)
    iram, sfr, xram = (bytes.fromhex(state[k]) for k in ("iram", "sfr", "xram"))
    assert (len(iram), len(sfr), len(xram)) == (256, 128, 0x8000)
    assert state["instructions"] == 14
    # MOV SP 2, MOV DPTR 2, MOV A 1, MOVX 2, MOV R7 1, 3 x (INC 1 + DJNZ 2), LCALL 2, MOV B 2, RET 2
    assert state["cycles"] == 2 + 2 + 1 + 2 + 1 + 3 * 3 + 2 + 2 + 2
    assert state["pc"] == 0x12                     # back from sub, at SJMP $
    assert xram[0x1234] == 0x5A and iram[0x30] == 3 and sfr[0xF0 - 0x80] == 0x77
    assert (iram[0x41], iram[0x42]) == (0x12, 0x00)   # return address pushed low byte first


def test_run_seed_fills_ram_and_clear_ram_zeroes_it(program, tmp_path, capsys):
    states = []
    for extra in (["--seed", 1], ["--seed", 1], ["--seed", 2], ["--clear-ram"]):
        out_json = tmp_path / "s.json"
        assert run_cli(capsys, "run", program, "--max-instructions", 1, "--state-json", out_json, *extra)[0] == 0
        states.append(json.loads(out_json.read_text()))
    assert states[0]["xram"] == states[1]["xram"] != states[2]["xram"]
    assert set(bytes.fromhex(states[3]["xram"])) == {0}


def test_disasm_and_trace(program, capsys):
    code, out, _ = run_cli(capsys, "disasm", program)
    assert code == 0
    assert out.splitlines()[0].split()[:4] == ["0000", "75", "81", "40"] and "MOV   SP,#40h" in out
    code, out, _ = run_cli(capsys, "trace", program, "--max-instructions", 6, "--clear-ram")
    lines = out.splitlines()
    assert code == 0 and len(lines) == 6
    assert lines[0].startswith("0000") and "SP=07" in lines[0] and "MOVX" in lines[3]
    assert "DPTR=1234" in lines[4] and "A=5A" in lines[4] and "cyc=8" in lines[5]


def _one_line_error(capsys, *argv) -> str:
    code, out, err = run_cli(capsys, *argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_errors_are_one_line_exit_2(tmp_path, capsys):
    missing = tmp_path / "missing.ihx"
    assert "no such file" in _one_line_error(capsys, "run", missing, "--max-instructions", 1)
    bad_sum = tmp_path / "badsum.ihx"
    bad_sum.write_text(":0300000002003077\n:00000001FF\n")
    assert "checksum" in _one_line_error(capsys, "run", bad_sum, "--max-instructions", 1).lower()
    bad_rec = tmp_path / "badrec.ihx"
    bad_rec.write_text("this is not hex\n")
    assert "malformed" in _one_line_error(capsys, "disasm", bad_rec)
    big = write_hex(tmp_path / "big.ihx", bytes(8193))
    assert "8192" in _one_line_error(capsys, "run", big, "--max-instructions", 1)
    undefined = write_hex(tmp_path / "a5.ihx", bytes([0x00, 0x00, 0xA5]))
    msg = _one_line_error(capsys, "run", undefined, "--max-instructions", 10)
    assert "0xA5" in msg and "PC=0x0002" in msg


def test_module_entry_point_subprocess(program, tmp_path):
    out_json = tmp_path / "state.json"
    proc = subprocess.run([sys.executable, "-m", "emulator", "run", str(program), "--max-instructions", "3",
                           "--state-json", str(out_json)], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(out_json.read_text())["instructions"] == 3
    proc = subprocess.run([sys.executable, "-m", "emulator", "run", str(tmp_path / "nope.ihx"),
                           "--max-instructions", "3"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_serve_subcommand_is_delegated(capsys):
    serve = pytest.importorskip("emulator.serve")
    assert hasattr(serve, "add_arguments") and hasattr(serve, "main")
    with pytest.raises(SystemExit) as exc:
        cli.main(["serve", "--help"])
    assert exc.value.code == 0
    assert "usage" in capsys.readouterr().out.lower()
