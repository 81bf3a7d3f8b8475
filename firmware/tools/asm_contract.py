#!/usr/bin/env python3
"""Check the contract between the firmware's hand-written assembly and SDCC (docs/firmware.md, "The assembly's
contract with SDCC").

usage: asm_contract.py FIRMWARE_DIR     (reads FIRMWARE_DIR/src/*.c and FIRMWARE_DIR/include/*.h)

SDCC compiles a function whose body is `__asm ... __endasm` without reading the assembly, so it cannot know
what the assembly calls or which registers it changes. What it assumes instead must be stated in the C:
1. an assembly body that calls a function (lcall/acall _name, or ljmp/ajmp _name as a tail call) makes its function a caller SDCC takes for
   one that calls none, whose parameters it overlays with those of the functions that do call none (the
   callee's among them): a function with parameters and such a body needs `#pragma nooverlay`, between
   `#pragma save` before it and `#pragma restore` after it (so it applies to that function only);
2. every function an assembly body calls is named in a `#pragma callee_saves` (the assembly keeps state in
   R registers across the call); the list has no spaces (SDCC 4.2 would read them as part of the names);
3. a `__naked` function named in `callee_saves` pushes every R register its assembly writes and pops them
   all (SDCC generates no saving code for a naked function);
4. a `__naked` function not named in `callee_saves` is not called from C in its own module: SDCC takes a
   function of the module whose register use it sees as none (an assembly body) to change no R register.
Prints one line per breach ("file:line: function: what") and exits 1; exits 0 when all hold, 2 when the
directory cannot be read.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

PRAGMA_CALLEE_SAVES = re.compile(r"^\s*#\s*pragma\s+callee_saves\s+(.*?)\s*$")
FUNCTION_HEAD = re.compile(r"^(?!\s)(?:static\s+)?[\w\s\*]*?\b(\w+)\s*\(([^)]*)\)\s*([^;{]*)$")
# a call, or a jump to another function (a tail call: the callee returns to this function's caller)
CALL = re.compile(r"^\s*(?:[\w$]+:\s*)?(?:[la]call|[la]jmp)\s+_(\w+)", re.I)
# R register written by an instruction: the destination operand rN (mov, inc, dec, djnz, pop into arN is a
# restore), the second operand of xch, or a direct write of bank 0 (0x00..0x07) or arN
DEST = re.compile(r"^\s*(?:[\w$]+:\s*)?(mov|inc|dec|djnz|movc|movx|xrl|orl|anl|add|addc|subb)\s+(r[0-7]|ar[0-7]|0x0[0-7])\b",
                  re.I)
XCH = re.compile(r"^\s*(?:[\w$]+:\s*)?xchd?\s+a\s*,\s*(r[0-7])\b", re.I)
PUSH_POP = re.compile(r"^\s*(?:[\w$]+:\s*)?(push|pop)\s+(ar[0-7]|0x0[0-7])\b", re.I)


def register_of(operand: str) -> int:
    operand = operand.lower()
    return int(operand[-1])


@dataclass
class AsmFunction:
    path: Path
    line: int
    name: str
    has_parameters: bool
    naked: bool
    body: list[str]
    pragmas_before: list[str]
    pragmas_after: list[str]
    calls: list[str] = field(default_factory=list)


def strip_comment(line: str) -> str:
    return line.split(";", 1)[0]


def asm_functions(path: Path, lines: list[str]) -> list[AsmFunction]:
    """Functions whose body holds an __asm block, with the pragma lines right before and after them."""
    found = []
    i = 0
    while i < len(lines):
        m = FUNCTION_HEAD.match(lines[i])
        if m and i + 1 < len(lines) and lines[i + 1].strip() == "{" and not lines[i].lstrip().startswith("#"):
            depth, j = 0, i + 1
            while j < len(lines):
                depth += lines[j].count("{") - lines[j].count("}")
                if depth == 0:
                    break
                j += 1
            body = lines[i + 2:j]
            if any("__asm" in b for b in body):
                before, k = [], i - 1
                while k >= 0 and (lines[k].lstrip().startswith("#pragma") or lines[k].lstrip().startswith("/*")
                                  or lines[k].lstrip().startswith("*")):
                    if lines[k].lstrip().startswith("#pragma"):
                        before.append(lines[k].strip())
                    k -= 1
                after, k = [], j + 1
                while k < len(lines) and lines[k].lstrip().startswith("#pragma"):
                    after.append(lines[k].strip())
                    k += 1
                params = m.group(2).strip()
                f = AsmFunction(path, i + 1, m.group(1), params not in ("", "void"), "__naked" in m.group(3),
                                body, before, after)
                in_asm = False
                for b in body:
                    if "__asm" in b:
                        in_asm = True
                    elif "__endasm" in b:
                        in_asm = False
                    elif in_asm:
                        c = CALL.match(strip_comment(b))
                        if c:
                            f.calls.append(c.group(1))
                found.append(f)
            i = j + 1
            continue
        i += 1
    return found


def callee_saves_names(files: dict[Path, list[str]]) -> tuple[set[str], list[str]]:
    names, problems = set(), []
    for path, lines in files.items():
        for n, line in enumerate(lines, 1):
            m = PRAGMA_CALLEE_SAVES.match(line)
            if not m:
                continue
            listed = m.group(1)
            if re.search(r"\s", listed) or "/*" in listed:
                problems.append(f"{path}:{n}: #pragma callee_saves {listed!r}: one comma-separated list without "
                                "spaces or comments (SDCC 4.2 reads them as part of the names)")
            names.update(x.strip() for x in listed.split(",") if x.strip())
    return names, problems


def sdcc_view(lines: list[str]) -> list[str]:
    """The lines SDCC compiles: the host branches of `#ifdef __SDCC` / `#ifndef __SDCC` blanked (line
    numbers kept)."""
    out, stack = [], []   # per open #if: None (not about __SDCC) or whether its current branch is SDCC's
    for line in lines:
        d = line.strip()
        if re.match(r"#\s*if(n?def|\b)", d):
            m = re.match(r"#\s*if(n?)def\s+__SDCC\b", d)
            stack.append(None if m is None else m.group(1) == "")
        elif re.match(r"#\s*else\b", d) and stack:
            if stack[-1] is not None:
                stack[-1] = not stack[-1]
        elif re.match(r"#\s*endif\b", d) and stack:
            stack.pop()
            out.append(line)
            continue
        out.append(line if all(b is not False for b in stack) else "")
    return out


def check(firmware: Path) -> list[str]:
    sources = sorted((firmware / "src").glob("*.c"))
    headers = sorted((firmware / "include").glob("*.h"))
    if not sources:
        raise OSError(f"{firmware / 'src'}: no C sources")
    files = {p: sdcc_view(p.read_text().splitlines()) for p in sources + headers}
    saves, problems = callee_saves_names(files)
    for path in sources:
        lines = files[path]
        functions = asm_functions(path, lines)
        for f in functions:
            where = f"{path}:{f.line}: {f.name}"
            if f.calls and f.has_parameters:
                if "#pragma nooverlay" not in f.pragmas_before:
                    problems.append(f"{where}: its assembly calls {', '.join(sorted(set(f.calls)))}: its parameters "
                                    "need #pragma nooverlay (SDCC would overlay them with the callee's)")
                elif "#pragma save" not in f.pragmas_before or "#pragma restore" not in f.pragmas_after:
                    problems.append(f"{where}: #pragma nooverlay without #pragma save before and #pragma restore "
                                    "after the function (it would reach the functions that follow)")
            for callee in sorted(set(f.calls)):
                if callee not in saves:
                    problems.append(f"{where}: its assembly calls {callee}, which no #pragma callee_saves names "
                                    "(the assembly keeps state in R registers across the call)")
            if f.naked and f.name in saves:
                written, pushed, popped = set(), [], []
                in_asm = False
                for b in f.body:
                    if "__asm" in b:
                        in_asm = True
                        continue
                    if "__endasm" in b:
                        in_asm = False
                    if not in_asm:
                        continue
                    code = strip_comment(b)
                    pp = PUSH_POP.match(code)
                    if pp:
                        (pushed if pp.group(1).lower() == "push" else popped).append(register_of(pp.group(2)))
                        continue
                    d = DEST.match(code) or XCH.match(code)
                    if d:
                        operand = d.group(d.lastindex)
                        if not operand.lower().startswith("@"):
                            written.add(register_of(operand))
                unsaved = sorted(written - set(pushed))
                if unsaved:
                    problems.append(f"{where}: callee_saves, but its assembly writes "
                                    f"{', '.join(f'R{r}' for r in unsaved)} without saving it")
                if sorted(pushed) != sorted(popped):
                    problems.append(f"{where}: callee_saves, but its pushes ({pushed}) and pops ({popped}) differ")
            if f.naked and f.name not in saves and "__interrupt" not in lines[f.line - 1]:
                call = re.compile(rf"\b{re.escape(f.name)}\s*\(")
                declaration = re.compile(rf"^(?:static\s+)?\w[\w\s\*]*\b{re.escape(f.name)}\s*\([^)]*\)\s*;")
                in_asm = False
                for n, line in enumerate(lines, 1):
                    if "__asm" in line:
                        in_asm = True
                    elif "__endasm" in line:
                        in_asm = False
                    elif not in_asm and n != f.line and call.search(line) and not declaration.match(line):
                        problems.append(f"{path}:{n}: {f.name} is __naked and called from C in its module, "
                                        "where SDCC takes it to change no R register: name it in "
                                        "#pragma callee_saves and save them")
    return problems


def main() -> int:
    if len(sys.argv) != 2:
        print("usage: asm_contract.py FIRMWARE_DIR", file=sys.stderr)
        return 2
    try:
        problems = check(Path(sys.argv[1]))
    except OSError as e:
        print(f"asm_contract: {e}", file=sys.stderr)
        return 2
    for p in problems:
        print(p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
