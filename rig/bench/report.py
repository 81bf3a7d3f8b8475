"""The report of a sweep (`rig bench`): statistics over seeds, summary.json and table1.md (the figures of
the summary: rig/bench/figures.py).

The statistics (non-converged runs as +inf, seeded percentile bootstraps, independent or paired resampling,
Wilson's interval) are docs/paper-reproduction.md, "Statistics"; rows with an error are left out and
counted apart.
"""

from __future__ import annotations

import json
import math
import zlib
from collections import defaultdict
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np

BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 20_110_311
CONFIDENCE = 0.95
Z95 = 1.959963984540054
METRICS = (("learning_steps", "steps"), ("episode", "episodes"), ("robot_time_s", "robot time (s)"))
# The paper's Table 1 (seconds to the shortest path on its robot), by the scenarios that model its examples.
PAPER_EXAMPLE = {"table1-8x8-empty": 1, "paper-8x8-empty": 1,
                 "table1-10x10-four-obstacles": 2, "paper-10x10-four-obstacles": 2}
PAPER_TIME_S = {("simplified", 1): 58.0, ("simplified", 2): 99.0, ("improved", 1): 50.0, ("improved", 2): 82.0}


# ---- statistics ------------------------------------------------------------------------------------------

def _rng(label: str) -> np.random.Generator:
    return np.random.default_rng([BOOTSTRAP_SEED, zlib.crc32(label.encode())])


def _medians(a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    idx = rng.integers(0, len(a), size=(BOOTSTRAP_RESAMPLES, len(a)))
    return np.median(a[idx], axis=1)


def _interval(samples: np.ndarray) -> tuple[float, float] | None:
    s = samples[~np.isnan(samples)]
    if len(s) < BOOTSTRAP_RESAMPLES // 2:  # undefined (inf/inf) in most resamples
        return None
    lo, hi = np.quantile(s, [(1 - CONFIDENCE) / 2, (1 + CONFIDENCE) / 2], method="inverted_cdf")
    return float(lo), float(hi)


def median_ci(values: list[float], label: str) -> dict[str, Any]:
    a = np.asarray(values, dtype=float)
    if len(a) == 0:
        return {"median": None, "ci": None}
    return {"median": float(np.median(a)), "ci": _interval(_medians(a, _rng(label)))}


def ratio_ci(num: list[float], den: list[float], label: str) -> dict[str, Any]:
    a, b = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    if len(a) == 0 or len(b) == 0:
        return {"ratio": None, "ci": None}
    rng = _rng(label)
    with np.errstate(invalid="ignore", divide="ignore"):
        point = float(np.median(a) / np.median(b))
        samples = _medians(a, rng) / _medians(b, rng)
    if not (math.isfinite(np.median(a)) and math.isfinite(np.median(b))):
        return {"ratio": None, "ci": None}  # a median not reached: no ratio
    return {"ratio": point, "ci": _interval(samples)}


def paired_difference_ci(new: list[float], old: list[float], label: str) -> dict[str, Any]:
    """median(new) - median(old) for runs paired by seed (new[i] and old[i] share a seed): the resamples draw
    seeds, so two images that learn identically differ by exactly 0."""
    a, b = np.asarray(new, dtype=float), np.asarray(old, dtype=float)
    if len(a) == 0 or len(a) != len(b):
        return {"difference": None, "ci": None}
    idx = _rng(label).integers(0, len(a), size=(BOOTSTRAP_RESAMPLES, len(a)))
    with np.errstate(invalid="ignore"):
        point = float(np.median(a) - np.median(b))
        samples = np.median(a[idx], axis=1) - np.median(b[idx], axis=1)
    return {"difference": None if math.isnan(point) else point, "ci": _interval(samples)}


def wilson(k: int, n: int) -> tuple[float, float] | None:
    if n == 0:
        return None
    p = k / n
    d = 1 + Z95 ** 2 / n
    c = (p + Z95 ** 2 / (2 * n)) / d
    h = Z95 * math.sqrt(p * (1 - p) / n + Z95 ** 2 / (4 * n * n)) / d
    return (0.0 if k == 0 else max(0.0, c - h)), (1.0 if k == n else min(1.0, c + h))


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else x


def _jsonable(v: Any) -> Any:
    if isinstance(v, float):
        return _finite(v)
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    return v


# ---- cells: one scenario x method x variant x firmware over its seeds ---------------------------------------

def _value(row: dict[str, str], metric: str) -> float:
    return float(row[metric]) if row["converged"] == "true" else math.inf


def cells(rows: list[dict[str, str]]) -> dict[tuple, list[dict[str, str]]]:
    out: dict[tuple, list[dict[str, str]]] = defaultdict(list)
    for r in rows:
        out[(r["scenario"], r["method"], r["variant"], r["firmware"])].append(r)
    return out


def cell_stats(key: tuple, rows: list[dict[str, str]]) -> dict[str, Any]:
    ok = [r for r in rows if not r["error"]]
    conv = sum(r["converged"] == "true" for r in ok)
    label = "/".join(key)
    out = {"scenario": key[0], "method": key[1], "variant": key[2], "firmware": key[3], "runs": len(ok),
           "errors": len(rows) - len(ok), "converged": conv,
           "success_rate": conv / len(ok) if ok else None, "success_ci": wilson(conv, len(ok)),
           "seeds": [int(r["seed"]) for r in ok],
           "max_step_cycles": max((int(r["max_step_cycles"]) for r in ok), default=None),
           "failed_expectations": sorted({f for r in ok for f in r["failed"].split(";") if f})}
    for metric, _ in METRICS:
        out[metric] = median_ci([_value(r, metric) for r in ok], f"{label}/{metric}")
    return out


def _values(rows: list[dict[str, str]], metric: str) -> list[float]:
    return [_value(r, metric) for r in rows if not r["error"]]


def tuning_scores(by_cell: dict[tuple, list[dict[str, str]]], variants: list[str], methods: list[str],
                  scenarios: list[str], firmware: str) -> dict[str, Any]:
    """Per method, the variants ranked by the mean over scenarios of log(median steps to convergence); a
    variant whose median is not reached on some scenario (fewer than half its runs converged) ranks last."""
    out = {}
    for m in methods:
        ranked = []
        for v in variants:
            meds = {}
            for s in scenarios:
                vals = _values(by_cell.get((s, m, v, firmware), []), "learning_steps")
                meds[s] = float(np.median(vals)) if vals else math.inf
            score = float(np.mean([math.log(x) if math.isfinite(x) else math.inf for x in meds.values()]))
            ranked.append({"variant": v, "score": score, "median_steps": meds})
        ranked.sort(key=lambda d: (d["score"], variants.index(d["variant"])))
        out[m] = {"best": ranked[0]["variant"], "ranking": ranked}
    return out


# ---- the report ------------------------------------------------------------------------------------------

def report(sweep, rows: list[dict[str, str]], episodes: list[dict[str, str]], out: Path, wall_s: float,
           runs_this_call: int, engine: str) -> dict[str, Any]:
    import hashlib

    by_cell = cells(rows)
    variants = [v.name for v in sweep.variants]
    firmwares = [f for f, _ in sweep.firmwares]
    scenarios = list(sweep.scenario_names)
    methods = list(sweep.methods)
    stats = {k: cell_stats(k, v) for k, v in by_cell.items()}
    ratios = []
    if "simplified" in methods and "improved" in methods:
        for s, v, f in product(scenarios, variants, firmwares):
            imp, sim = by_cell.get((s, "improved", v, f), []), by_cell.get((s, "simplified", v, f), [])
            for metric, _ in METRICS:
                r = ratio_ci(_values(imp, metric), _values(sim, metric), f"ratio/{s}/{v}/{f}/{metric}")
                ratios.append({"scenario": s, "variant": v, "firmware": f, "metric": metric, **r})
    variant_effects = []
    if len(variants) > 1:
        ref = variants[0]
        for s, m, f, v in product(scenarios, methods, firmwares, variants[1:]):
            r = ratio_ci(_values(by_cell.get((s, m, v, f), []), "learning_steps"),
                         _values(by_cell.get((s, m, ref, f), []), "learning_steps"), f"variant/{s}/{m}/{v}/{f}")
            variant_effects.append({"scenario": s, "method": m, "firmware": f, "variant": v,
                                    "against": ref, "metric": "learning_steps", **r})
    firmware_diffs = []
    if len(firmwares) > 1:
        ref = firmwares[0]
        for s, m, v, f in product(scenarios, methods, variants, firmwares[1:]):
            old = {r["seed"]: r for r in by_cell.get((s, m, v, ref), []) if not r["error"]}
            new = {r["seed"]: r for r in by_cell.get((s, m, v, f), []) if not r["error"]}
            seeds = [x for x in new if x in old]
            for metric, _ in METRICS:
                d = paired_difference_ci([_value(new[x], metric) for x in seeds],
                                         [_value(old[x], metric) for x in seeds], f"firmware/{s}/{m}/{v}/{f}/{metric}")
                firmware_diffs.append({"scenario": s, "method": m, "variant": v, "firmware": f,
                                       "against": ref, "metric": metric, **d})
    images = {}
    for name, path in sweep.firmwares:
        if path is not None:
            images[name] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        else:
            for sc in sweep.loaded:
                images[f"{name}:{sc.path.name}"] = hashlib.sha256(sc.robot.firmware.read_bytes()).hexdigest()
    summary = {
        "sweep": str(sweep.path), "sweep_sha256": hashlib.sha256(sweep.text.encode()).hexdigest(),
        "firmware_sha256": images,
        "scenarios": scenarios, "methods": methods, "variants": variants, "firmwares": firmwares,
        "seeds": list(sweep.seeds), "runs": len(rows), "errors": sum(bool(r["error"]) for r in rows),
        "runs_this_call": runs_this_call, "engine": engine, "wall_s": round(wall_s, 1),
        "run_wall_s_sum": round(sum(float(r["wall_s"] or 0) for r in rows), 1),
        "statistics": {"bootstrap_resamples": BOOTSTRAP_RESAMPLES, "bootstrap_seed": BOOTSTRAP_SEED,
                       "confidence": CONFIDENCE, "not_converged": "+inf (median needs half converged)"},
        "cells": [stats[k] for k in sorted(stats, key=lambda k: _order(k, scenarios, methods, variants, firmwares))],
        "ratios_improved_over_simplified": ratios, "variant_effects": variant_effects,
        "firmware_differences": firmware_diffs,
        "tuning": tuning_scores(by_cell, variants, methods, scenarios, firmwares[0]) if len(variants) > 1 else None,
    }
    summary = _jsonable(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "table1.md").write_text(table1_markdown(summary))
    return summary


def _order(k: tuple, scenarios, methods, variants, firmwares) -> tuple:
    return (scenarios.index(k[0]), methods.index(k[1]), variants.index(k[2]), firmwares.index(k[3]))


# ---- table1.md -------------------------------------------------------------------------------------------

def _num(x: float | None, digits: int = 0) -> str:
    if x is None:
        return "not reached"
    return f"{x:.{digits}f}"


def _mci(d: dict[str, Any], digits: int = 0, unit: str = "") -> str:
    m, ci = d.get("median", d.get("ratio", d.get("difference"))), d.get("ci")
    if m is None:
        return "not reached"
    text = f"{m:.{digits}f}{unit}"
    if ci is not None:
        lo, hi = ci
        text += f" [{_num(lo, digits)}-{_num(hi, digits)}]"
    else:
        text += " [interval undefined]"
    return text


def _summary_cell(summary: dict, s: str, m: str, v: str, f: str) -> dict | None:
    """The statistics of one cell of the sweep (scenario, method, variant, firmware), or None."""
    return next((c for c in summary["cells"] if (c["scenario"], c["method"], c["variant"], c["firmware"])
                 == (s, m, v, f)), None)


def _ratio(summary: dict, s: str, v: str, f: str, metric: str) -> dict | None:
    return next((r for r in summary["ratios_improved_over_simplified"]
                 if (r["scenario"], r["variant"], r["firmware"], r["metric"]) == (s, v, f, metric)), None)


def _seeds_text(seeds: list[int]) -> str:
    if seeds and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    return ", ".join(map(str, seeds))


def _geo(score: float | None) -> str:
    return "not reached" if score is None else f"{math.exp(score):.0f}"


def table1_markdown(summary: dict) -> str:
    sc, ms, vs, fs = summary["scenarios"], summary["methods"], summary["variants"], summary["firmwares"]
    lines = [f"# Table 1 from `{summary['sweep']}`", "",
             f"{len(summary['seeds'])} seeds ({_seeds_text(summary['seeds'])}) per cell; {summary['runs']} runs, "
             f"{summary['errors']} with an error (left out). Median over seeds, [95 % bootstrap interval], "
             "success = runs that converged (a greedy evaluation on the shortest path). A run that did not "
             "converge counts as slower than every run that did. Robot time = emulated seconds to the "
             "evaluation that made convergence; the paper's times are its own robot's (seconds).", ""]
    for v in vs:
        for f in fs:
            head = "## Table 1 (the paper's layout)" + (f": variant `{v}`" if len(vs) > 1 else "") + \
                   (f", firmware `{f}`" if len(fs) > 1 else "")
            lines += [head, "", "| Q-learning method | " + " | ".join(f"{s}: time" for s in sc) + " |",
                      "|---|" + "---|" * len(sc)]
            for m in ms:
                if any(PAPER_EXAMPLE.get(s) for s in sc):
                    lines.append(f"| {m.capitalize()} (paper) | " + " | ".join(
                        f"{PAPER_TIME_S[(m, PAPER_EXAMPLE[s])]:.0f} s" if s in PAPER_EXAMPLE else "-" for s in sc) + " |")
                row = []
                for s in sc:
                    c = _summary_cell(summary, s, m, v, f)
                    row.append("-" if c is None else
                               f"{_mci(c['robot_time_s'], 0, ' s')}, {c['converged']}/{c['runs']} converged")
                lines.append(f"| {m.capitalize()} (rig) | " + " | ".join(row) + " |")
            if "simplified" in ms and "improved" in ms:
                if any(PAPER_EXAMPLE.get(s) for s in sc):
                    lines.append("| Improved / simplified (paper) | " + " | ".join(
                        f"{PAPER_TIME_S[('improved', PAPER_EXAMPLE[s])] / PAPER_TIME_S[('simplified', PAPER_EXAMPLE[s])]:.2f}"
                        if s in PAPER_EXAMPLE else "-" for s in sc) + " |")
                for metric, what in METRICS:
                    lines.append(f"| Improved / simplified (rig, {what}) | " + " | ".join(
                        _mci(_ratio(summary, s, v, f, metric) or {}, 2) for s in sc) + " |")
            lines.append("")
    lines += ["## Every cell", "",
              "| scenario | method | variant | firmware | runs | converged (95 % interval) | episodes | steps | "
              "robot time (s) | worst step (cycles) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for c in summary["cells"]:
        lo_hi = c["success_ci"]
        succ = f"{c['converged']}/{c['runs']}" + (f" ({lo_hi[0]:.2f}-{lo_hi[1]:.2f})" if lo_hi else "")
        err = f" ({c['errors']} errors)" if c["errors"] else ""
        lines.append(f"| {c['scenario']} | {c['method']} | {c['variant']} | {c['firmware']} | {c['runs']}{err} | "
                     f"{succ} | {_mci(c['episode'])} | {_mci(c['learning_steps'])} | "
                     f"{_mci(c['robot_time_s'], 0)} | {c['max_step_cycles'] if c['max_step_cycles'] is not None else '-'} |")
    lines.append("")
    if summary["variant_effects"]:
        ref = summary["variants"][0]
        lines += [f"## Variants against `{ref}`: median steps to convergence, variant / {ref}", "",
                  "| scenario | method | firmware | variant | ratio [95 %] |", "|---|---|---|---|---|"]
        for e in summary["variant_effects"]:
            lines.append(f"| {e['scenario']} | {e['method']} | {e['firmware']} | {e['variant']} | {_mci(e, 2)} |")
        lines.append("")
    if summary["firmware_differences"]:
        ref = summary["firmwares"][0]
        lines += [f"## Firmwares against `{ref}`: difference of medians (firmware - {ref})", "",
                  "| scenario | method | variant | firmware | metric | difference [95 %] |",
                  "|---|---|---|---|---|---|"]
        for d in summary["firmware_differences"]:
            lines.append(f"| {d['scenario']} | {d['method']} | {d['variant']} | {d['firmware']} | {d['metric']} | "
                         f"{_mci(d, 1)} |")
        lines.append("")
    if summary["tuning"]:
        lines += ["## Tuning: variants ranked per method (mean over scenarios of log median steps; "
                  "not reached ranks last)", ""]
        for m, t in summary["tuning"].items():
            ranked = ", ".join(f"{r['variant']} ({_geo(r['score'])})" for r in t["ranking"])
            lines.append(f"- {m}: best `{t['best']}`; geometric mean of median steps: {ranked}")
        lines.append("")
    return "\n".join(lines)
