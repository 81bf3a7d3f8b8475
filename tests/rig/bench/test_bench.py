"""`rig bench`: sweep files validated like scenarios, every run equal to `rig run --seed`, the same
results.csv from the local pool and a Dask cluster, resume, error rows, and a deterministic report.
Runs use a 4x3 maze that converges in a few episodes."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import pytest

from rig import log as L
from rig.bench import figures as F
from rig.bench import report as R
from rig.bench.sweep import load_sweep
from rig.cli import main
from rig.log import channels as M
from tests.support.scenarios import IMAGE, write_scenario

pytestmark = pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")



def write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def tiny(tmp: Path, episodes: int = 40, stop: bool = True, name: str = "tiny.yaml") -> Path:
    return write_scenario(tmp, name, "tiny",
                          learning={"method": None, "methods": ["simplified", "improved"],
                                    "simplified": {"temperature": 0.3}},
                          run={"episodes": episodes, "step_limit": 40, "evaluate_every": 2, "stop_on_convergence": stop},
                          expect={"eval_path": "shortest"})


def rows_of(path: Path, drop=("wall_s",)) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


# ---- sweep files: errors name file, line and field; exit code 2 ---------------------------------------

@pytest.mark.parametrize("body, line, field, problem", [
    ("scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: 1..2\ncolour: red\n", 4, "colour", "unknown field"),
    ("scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: 3..1\n", 3, "seeds", "first seed is larger"),
    ("scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1, two]\n", 3, "seeds[1]", "expected an integer"),
    ("scenarios: [tiny.yaml]\nmethods: [improved, clever]\nseeds: [1]\n", 2, "methods[1]", "'clever' is not one of"),
    ("scenarios: [tiny.yaml, nowhere.yaml]\nmethods: [improved]\nseeds: [1]\n", 1, "scenarios[1]",
     "no such scenario file"),
    ("scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1]\nvariants:\n  base: {}\n  cold:\n"
     "    temperature: -1\n", 6, "variants.cold", "learning.temperature: -1 is outside"),
    ("scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1]\nvariants:\n  base: {mu: 0.1}\n", 5,
     "variants.base", "no overrides"),
    ("scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1]\nvariants:\n  hot:\n    simplified: {temperature: 1}\n",
     6, "variants.hot.simplified", "which this sweep does not run"),
    ("scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1]\nvariants:\n  lucky: {seed: 7}\n", 5,
     "variants.lucky.seed", "unknown field"),
    ("scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1]\nfirmwares:\n  mine: build/none.ihx\n", 5,
     "firmwares.mine", "firmware image not found"),
    ("scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1]\nepisodes: 0\n", 4, "episodes", "outside"),
])
def test_bad_sweep_is_one_line_with_file_line_field_and_exit_2(tmp_path, capsys, body, line, field, problem):
    tiny(tmp_path)
    sweep = write(tmp_path, "sweep.yaml", body)
    assert main(["bench", str(sweep), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"{sweep}:{line}: {field}: "), err
    assert problem in err
    assert not (tmp_path / "out").exists()  # nothing is created for a bad sweep


def test_sweep_expands_scenario_method_variant_firmware_seed_in_order(tmp_path):
    tiny(tmp_path)
    shutil.copy(IMAGE, tmp_path / "copy.ihx")
    sweep = load_sweep(write(tmp_path, "sweep.yaml", f"""\
scenarios: [tiny.yaml]
methods: [simplified, improved]
variants: {{base: {{}}, warm: {{temperature: 0.5, improved: {{mu: 0.1}}}}}}
firmwares: {{main: {IMAGE}, copy: copy.ihx}}
seeds: 1..3
"""))
    jobs = sweep.jobs()
    assert len(jobs) == 1 * 2 * 2 * 2 * 3
    assert [j.key.seed for j in jobs[:3]] == [1, 2, 3]
    assert (jobs[0].key.method, jobs[0].key.variant, jobs[0].key.firmware) == ("simplified", "base", "main")
    warm = {j.key.method: j.overrides for j in jobs if j.key.variant == "warm"}
    assert warm == {"simplified": {"temperature": 0.5}, "improved": {"temperature": 0.5, "mu": 0.1}}
    sc = next(j for j in jobs if j.key.variant == "warm" and j.key.method == "improved").scenario()
    lw = sc.learning.for_method("improved")
    assert (sc.learning.methods, lw.temperature, lw.mu, lw.shaping) == (("improved",), 0.5, 0.1, 0.3)
    # the simplified method's own override comes from the scenario, the variant's goes on top
    sim = next(j for j in jobs if j.key.variant == "base" and j.key.method == "simplified").scenario()
    assert sim.learning.for_method("simplified").temperature == 0.3


# ---- every run is `rig run SCENARIO --seed S` --------------------------------------------------------------

def run_summary(log: Path) -> dict:
    return L.read_log(log).data(M.RUN_SUMMARY.topic)[-1]


def test_each_row_equals_rig_run_with_that_seed_and_variant(tmp_path):
    sc = tiny(tmp_path)
    # a variant's override is what every method runs with: it beats the scenario's per-method block
    warm = write(tmp_path, "tiny-warm.yaml", sc.read_text().replace("temperature: 0.05", "temperature: 0.1")
                 .replace("{temperature: 0.3}", "{temperature: 0.1}"))
    sweep = write(tmp_path, "sweep.yaml", "scenarios: [tiny.yaml]\nmethods: [simplified, improved]\n"
                  "variants: {base: {}, warm: {temperature: 0.1}}\nseeds: [3]\n")
    assert main(["bench", str(sweep), "--out", str(tmp_path / "out"), "--workers", "2", "--logs"]) == 0
    rows = {(r["method"], r["variant"]): r for r in rows_of(tmp_path / "out" / "results.csv")}
    assert main(["run", str(sc), "--seed", "3", "--out", str(tmp_path / "rr" / "base.mcap")]) == 0
    main(["run", str(warm), "--seed", "3", "--out", str(tmp_path / "rr" / "warm.mcap")])  # may not converge
    for method in ("simplified", "improved"):
        for variant in ("base", "warm"):
            logs = sorted((tmp_path / "rr").glob(f"{variant}*-{method}.mcap"))  # a failed run: .failed.mcap
            want = run_summary(logs[0])
            got = rows[(method, variant)]
            conv = want["converged_episode"] is not None
            assert conv or variant == "warm"
            assert (got["converged"], int(got["episode"]), int(got["learning_steps"]), float(got["robot_time_s"]),
                    int(got["collisions"]), int(got["eval_path"]), int(got["max_step_cycles"])) == \
                   ("true" if conv else "false", want["converged_episode"] if conv else want["episodes"],
                    want["converged_steps"] if conv else want["steps"],
                    want["converged_time_s"] if conv else want["robot_time_s"],
                    want["learning_collisions"], want["eval_path_length"], want["max_step_cycles"]), (method, variant)
            kept = tmp_path / "out" / "logs" / f"tiny-{method}-{variant}-scenario-s3.mcap"
            assert run_summary(kept)["converged_steps"] == want["converged_steps"]  # --logs keeps each MCAP
    # per-episode curves are the runs' own episode summaries
    eps = [e for e in csv.DictReader(open(tmp_path / "out" / "episodes.csv"))
           if (e["method"], e["variant"]) == ("improved", "base")]
    logged = L.read_log(tmp_path / "rr" / "base-improved.mcap").data(M.EPISODE_SUMMARY.topic)
    assert [(int(e["episode"]), int(e["steps"]), int(e["reward_sum"])) for e in eps] == \
           [(s["episode"], s["steps"], s["reward_sum"]) for s in logged]
    table = (tmp_path / "out" / "table1.md").read_text()
    assert "Improved / simplified (rig, steps)" in table and "## Variants against `base`" in table
    for png in (F.FIG8, F.FIG47, F.ABLATION):
        assert (tmp_path / "out" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_episode_cap_cuts_runs_short_without_changing_one_that_converges_before_it(tmp_path):
    tiny(tmp_path)
    full = write(tmp_path, "full.yaml", "scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1, 2]\n")
    capped = write(tmp_path, "capped.yaml", "scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1, 2]\n"
                   "episodes: 2\n")
    assert main(["bench", str(full), "--out", str(tmp_path / "full"), "--workers", "1"]) == 0
    assert main(["bench", str(capped), "--out", str(tmp_path / "capped"), "--workers", "1"]) == 0
    for f, c in zip(rows_of(tmp_path / "full" / "results.csv"), rows_of(tmp_path / "capped" / "results.csv"),
                    strict=True):
        if f["converged"] == "true" and int(f["episode"]) <= 2:
            assert c == f
        else:
            assert c["converged"] == "false" and int(c["episode"]) == 2


# ---- engines: local pool and Dask give the same results.csv; resume; errors are rows ------------------------

def test_dask_local_cluster_gives_the_same_results_as_the_local_pool_and_resume_reruns_only_missing(tmp_path):
    distributed = pytest.importorskip("distributed")
    tiny(tmp_path)
    shutil.copy(IMAGE, tmp_path / "copy.ihx")
    sweep = write(tmp_path, "sweep.yaml", f"scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: 1..2\n"
                  f"firmwares: {{main: {IMAGE}, copy: copy.ihx}}\n")
    local, dask = tmp_path / "local", tmp_path / "dask"
    assert main(["bench", str(sweep), "--out", str(local), "--workers", "2"]) == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        assert main(["bench", str(sweep), "--out", str(dask), "--scheduler", cluster.scheduler_address]) == 0
    want = rows_of(local / "results.csv")
    assert len(want) == 4 and all(r["error"] == "" for r in want)
    assert rows_of(dask / "results.csv") == want
    assert (dask / "episodes.csv").read_text() == (local / "episodes.csv").read_text()
    # the same image under two names: the firmware difference is zero
    s = json.loads((local / "summary.json").read_text())
    d = next(x for x in s["firmware_differences"] if x["metric"] == "learning_steps")
    assert (d["firmware"], d["against"], d["difference"], d["ci"]) == ("copy", "main", 0.0, [0.0, 0.0])
    # an existing results.csv is never overwritten without --resume
    before = (local / "results.csv").read_text()
    assert main(["bench", str(sweep), "--out", str(local)]) == 2
    assert (local / "results.csv").read_text() == before
    # resume: drop one finished row and mark another as an error; only those two run again
    lines = before.splitlines()
    broken = lines[2].split(",")
    broken[-1] = "RuntimeError: lost"
    (local / "results.csv").write_text("\n".join([lines[0], ",".join(broken), *lines[3:]]) + "\n")
    assert main(["bench", str(sweep), "--out", str(local), "--resume", "--workers", "1"]) == 0
    assert json.loads((local / "summary.json").read_text())["runs_this_call"] == 2
    assert rows_of(local / "results.csv") == want
    assert (local / "episodes.csv").read_text() == (dask / "episodes.csv").read_text()


HANG_HEX = ":03000000020000FB\n:00000001FF\n"  # LJMP 0000: never boots


def test_a_failing_or_timed_out_run_is_a_row_with_its_error(tmp_path):
    tiny(tmp_path, episodes=5000, stop=False)
    write(tmp_path, "hang.ihx", HANG_HEX)
    sweep = write(tmp_path, "sweep.yaml", f"scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1]\n"
                  f"firmwares: {{main: {IMAGE}, hang: hang.ihx}}\ntimeout_s: 2\n")
    # the rows and the report are written, and the sweep says it is not a clean one: exit 1 (issue 23)
    assert main(["bench", str(sweep), "--out", str(tmp_path / "out"), "--workers", "2"]) == 1
    rows = {r["firmware"]: r for r in rows_of(tmp_path / "out" / "results.csv")}
    assert rows["main"]["error"] == "timed out after 2 s"
    assert rows["hang"]["error"].startswith("RigInputError: ") and "BOOT" in rows["hang"]["error"].upper()
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["errors"] == 2 and all(c["runs"] == 0 and c["errors"] == 1 for c in s["cells"])


# ---- statistics --------------------------------------------------------------------------------------

def test_median_interval_counts_a_run_that_never_converged_as_slower_than_all():
    d = R.median_ci([10, 20, 30, math.inf, math.inf], "x")
    assert d["median"] == 30
    lo, hi = d["ci"]
    assert lo in (10, 20, 30) and hi == math.inf
    assert R.median_ci([5, math.inf, math.inf], "y")["median"] == math.inf
    assert R.median_ci([7.0] * 9, "z") == {"median": 7.0, "ci": (7.0, 7.0)}
    r = R.ratio_ci([50.0] * 10, [100.0] * 10, "r")
    assert r == {"ratio": 0.5, "ci": (0.5, 0.5)}
    lo, hi = R.wilson(30, 30)
    assert hi == 1.0 and 0.88 < lo < 0.89  # Wilson's 95 % interval for 30/30


def test_bootstrap_interval_covers_the_true_median_and_is_reproducible():
    import numpy as np
    x = list(np.random.default_rng(1).exponential(100.0, size=30))
    a, b = R.median_ci(x, "cell"), R.median_ci(x, "cell")
    assert a == b
    lo, hi = a["ci"]
    assert lo < 100 * math.log(2) < hi and lo < a["median"] < hi
    # each cell's resamples come from a generator seeded by its name (not one stream shared in report order)
    assert R._rng("cell").integers(1 << 62) != R._rng("another cell").integers(1 << 62)
