"""rig view: MCAP run log -> rerun recording, checked with rerun's own tools (rerun rrd verify/print/stats/
compare). The logs are synthetic test data written through the real writer (tests/support/synthlog.py)."""

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from rig.cli import main as rig_main
from rig.log import channels as M
from rig.view import rerun_view as V
from tests.support.synthlog import write_synthetic_log

RERUN = V.rerun_executable()
ENV = dict(os.environ, RERUN_ANALYTICS="0", RUST_LOG="error")
TIMELINES = {V.TIMELINE_STEP, V.TIMELINE_EPISODE, V.TIMELINE_TIME}
CHUNK_LINE = re.compile(r"^Chunk\(\S+\) with (\d+) rows \([^)]*\) - (\S+) - ")

# What the recording must show (docs/viewing-and-checks.md)
STATIC_ENTITIES = {"/world/grid/walls", "/world/grid/obstacles", "/world/grid/start", "/world/grid/goal",
                   "/world/grid/cells", "/world/shortest_path", "/run/scenario", "/q/final/heatmap",
                   "/q/final/policy"}
# each curve on the timeline it is a function of; everything else that changes on all three
EPISODE_CURVES = {"/curves/episode/reward", "/curves/episode/steps", "/curves/episode/collisions",
                  "/curves/episode/battery_cycle", "/curves/episode/max_q", "/curves/evaluation/path_length",
                  "/curves/evaluation/shortest", "/curves/evaluation/collisions"}
STEP_CURVES = {"/curves/step/energy", "/curves/step/step_cycles"}
TIMED_ENTITIES = {"/world/robot", "/world/robot/heading", "/world/path/learn", "/world/path/evaluation",
                  "/q/heatmap", "/q/policy", "/log/rig", "/log/power", "/log/serial/tx",
                  "/log/serial/rx", M.EEPROM_STATS.topic, "/run/result"} | EPISODE_CURVES | STEP_CURVES


def rrd(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([RERUN, "rrd", *args], capture_output=True, text=True, env=ENV, timeout=120)


def chunks(path: Path) -> dict[str, dict]:
    """entity -> {rows, timelines} of the recording's data store, from `rerun rrd print -vv`."""
    p = rrd("print", "-vv", str(path))
    assert p.returncode == 0, p.stderr
    out: dict[str, dict] = {}
    current = None
    store = None
    for line in p.stdout.splitlines():
        if "Blueprint," in line:
            store = "blueprint"
        elif "Recording," in line:
            store = "recording"
        m = CHUNK_LINE.match(line)
        if m:
            current = out.setdefault(m.group(2), {"rows": 0, "timelines": set(), "chunks": 0, "store": store})
            current["rows"] += int(m.group(1))
            current["chunks"] += 1
            continue
        if current is not None:
            current["timelines"].update(re.findall(r"index_name: (\w+)", line))
    return out


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    d = tmp_path_factory.mktemp("view")
    log = write_synthetic_log(d / "run.mcap")
    stats = V.mcap_to_rrd(log, d / "run.rrd")
    return log, d / "run.rrd", stats


def test_recording_verifies_and_has_the_expected_entities(converted):
    log, path, stats = converted
    p = rrd("verify", str(path))
    assert p.returncode == 0, p.stderr
    found = chunks(path)
    missing = (STATIC_ENTITIES | TIMED_ENTITIES) - set(found)
    assert not missing, missing
    assert set(stats.entities) >= STATIC_ENTITIES | TIMED_ENTITIES


def test_every_timed_entity_is_on_all_three_timelines_and_static_ones_on_none(converted):
    _, path, _ = converted
    found = chunks(path)
    for e in TIMED_ENTITIES - EPISODE_CURVES - STEP_CURVES:
        assert found[e]["timelines"] == TIMELINES, (e, found[e]["timelines"])
    for e in EPISODE_CURVES:  # the series style (colour, name) is static: the data chunk has the timeline
        assert found[e]["timelines"] == {V.TIMELINE_EPISODE}, (e, found[e]["timelines"])
    for e in STEP_CURVES:
        assert found[e]["timelines"] == {V.TIMELINE_STEP, V.TIMELINE_TIME}, (e, found[e]["timelines"])
    for e in STATIC_ENTITIES:
        assert found[e]["timelines"] == set(), e


def test_curves_sharing_a_view_have_distinct_colours():
    bp_views = {
        "collisions and battery": ("/curves/episode/collisions", "/curves/episode/battery_cycle"),
        "evaluation": ("/curves/evaluation/path_length", "/curves/evaluation/shortest",
                       "/curves/evaluation/collisions"),
    }
    for entities in bp_views.values():
        colours = [V.CURVE_COLORS[e] for e in entities]
        assert len(set(colours)) == len(colours)
    assert set(V.CURVE_COLORS) == EPISODE_CURVES | STEP_CURVES


def test_row_counts_follow_the_log(converted):
    from rig.log import read_log
    log, path, stats = converted
    d = read_log(log)
    found = chunks(path)
    assert found["/world/robot"]["rows"] == len(d.topic(M.WORLD_STATE.topic))
    assert found["/curves/episode/reward"]["rows"] == len(d.topic(M.EPISODE_SUMMARY.topic)) + 1  # + its series style
    assert found["/q/policy"]["rows"] == found["/q/heatmap"]["rows"] - 1 == len(d.topic(M.Q_TABLE.topic))  # + format
    assert found["/world/path/evaluation"]["rows"] == len(d.topic(M.EVALUATION.topic))
    assert found["/log/serial/tx"]["rows"] == len(d.topic(M.SERIAL_TX.topic))
    # bulk: one chunk per entity (send_columns), not one per row
    assert found["/world/robot"]["chunks"] == 1
    assert stats.rows["/world/robot"] == len(d.topic(M.WORLD_STATE.topic))


def test_default_blueprint_is_embedded(converted):
    _, path, _ = converted
    found = chunks(path)
    assert "/viewport" in found and found["/viewport"]["store"] == "blueprint"
    views = [e for e, c in found.items() if e.startswith("/view/") and c["store"] == "blueprint"]
    assert len(views) >= 4 * 3  # world, Q, three plots, three text views: several chunks each


def test_stats_tool_reads_the_recording(converted):
    """rerun's stats agree with its chunk listing: every chunk and row the recording holds is read back."""
    log, path, _ = converted
    p = rrd("stats", str(path))
    assert p.returncode == 0, p.stderr
    overview = dict(re.findall(r"^(num_chunks|num_rows|num_entity_paths) = (.+)$", p.stdout, re.M))
    figures = {k: int(re.sub(r"\D", "", v)) for k, v in overview.items()}  # "2 278": digits in groups
    found = chunks(path)
    assert figures == {"num_chunks": sum(c["chunks"] for c in found.values()),
                       "num_rows": sum(c["rows"] for c in found.values()), "num_entity_paths": len(found)}
    per_entity = dict(re.findall(r"^(/\S+): (\d+)$", p.stdout.split("Num chunks per entity", 1)[1], re.M))
    assert {e: int(n) for e, n in per_entity.items() if e in found} == {e: c["chunks"] for e, c in found.items()}
    from rig.log import read_log
    assert found["/log/serial/tx"]["rows"] == len(read_log(log).topic(M.SERIAL_TX.topic))


def test_same_log_gives_the_same_recording(converted, tmp_path):
    log, path, stats = converted
    again = V.mcap_to_rrd(log, tmp_path / "again.rrd")
    assert again.recording_id == stats.recording_id == V.recording_id_for(log)
    assert again.rows == stats.rows
    assert rrd("compare", str(path), str(tmp_path / "again.rrd")).returncode == 0


def test_another_log_gives_another_recording(converted, tmp_path, synthetic_log):
    log, path, stats = converted
    other = synthetic_log("other.mcap", seed=4)
    o = V.mcap_to_rrd(other, tmp_path / "other.rrd")
    assert o.recording_id != stats.recording_id
    assert rrd("compare", str(path), str(tmp_path / "other.rrd")).returncode != 0


def test_moving_obstacles_are_shown_when_the_world_has_them(tmp_path, synthetic_log):
    from tests.support.synthlog import SCENARIO_TEXT
    text = SCENARIO_TEXT.replace("  map: |", "  moving:\n    - path: [[1, 1], [1, 2], [1, 3]]\n      period_steps: 2\n"
                                             "      mode: bounce\n  map: |")
    log = synthetic_log("m.mcap", scenario_text=text)
    stats = V.mcap_to_rrd(log, tmp_path / "m.rrd")
    assert stats.rows["/world/moving_obstacles"] == stats.rows["/world/robot"]


def test_cli_view_save(converted, tmp_path, capsys):
    log, _, _ = converted
    out = tmp_path / "cli.rrd"
    assert rig_main(["view", str(log), "--save", str(out)]) == 0
    assert out.exists() and "entities" in capsys.readouterr().out
    assert not Path(str(out) + ".partial").exists()


@pytest.mark.parametrize("content", [None, b"not an mcap file\n", b""])
def test_cli_view_bad_input_is_one_line_exit_2(tmp_path, capsys, content):
    bad = tmp_path / "bad.mcap"
    if content is not None:
        bad.write_bytes(content)
    assert rig_main(["view", str(bad), "--save", str(tmp_path / "x.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.mcap" in err and "Traceback" not in err
    assert not (tmp_path / "x.rrd").exists()


def test_save_into_a_missing_directory_is_bad_input(converted, tmp_path):
    log, _, _ = converted
    with pytest.raises(V.ViewError, match="does not exist"):
        V.mcap_to_rrd(log, tmp_path / "nope" / "x.rrd")


needs_screen = pytest.mark.skipif(
    not (os.environ.get("DISPLAY") or shutil.which("xvfb-run")),
    reason="no display and no xvfb-run (Debian xvfb; a GPU-less machine also needs mesa-vulkan-drivers)")


@needs_screen
@pytest.mark.slow  # a software renderer: 1-3 min
def test_screenshot_shows_the_layout(converted, tmp_path, capsys):
    """`rig view LOG --screenshot OUT.png`: a picture of the viewer, not a blank one: the world view's
    filled cells and the plots' colours are in it."""
    import numpy as np
    from PIL import Image
    log, _, _ = converted
    out = tmp_path / "shot.png"
    assert rig_main(["view", str(log), "--screenshot", str(out)]) == 0, capsys.readouterr().err
    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert img.shape[0] >= V.SCREENSHOT_SIZE[1] and img.shape[1] >= V.SCREENSHOT_SIZE[0]
    assert img.std() > 20  # not a blank or black frame
    colours = {tuple(c) for c in img.reshape(-1, 3)[::7]}
    assert len(colours) > 200
    # the free cells' grey (the world view) and a curve colour (the plots) are drawn
    def near(rgb, tol=12):
        return bool((np.abs(img - np.array(rgb)).max(axis=2) <= tol).any())
    assert near(V.COLOR_FREE)
    assert near(V.CURVE_COLORS["/curves/episode/steps"][:3])


def test_a_viewer_that_hangs_ends_the_screenshot_with_one_error(converted, tmp_path, monkeypatch):
    """The viewer (here a stand-in that never finishes and leaves a child holding its output) is killed with
    its whole process group at the timeout: one ViewError, promptly, never a wait on inherited pipes."""
    import time
    fake = tmp_path / "rerun"
    fake.write_text("#!/bin/sh\nsleep 600 &\nsleep 600\n")
    fake.chmod(0o755)
    monkeypatch.setattr(V, "rerun_executable", lambda: str(fake))
    monkeypatch.setattr(V, "SCREENSHOT_TIMEOUT_S", 1)
    monkeypatch.setenv("DISPLAY", ":99")  # no xvfb-run: the stand-in is the whole group
    log, _, _ = converted
    t0 = time.monotonic()
    with pytest.raises(V.ViewError, match="took more than 1 s"):
        V.screenshot(log, tmp_path / "shot.png")
    assert time.monotonic() - t0 < 30
    assert not (tmp_path / "shot.png").exists()


def _spatial_views(node, out):
    import rerun.blueprint as rrb
    for c in getattr(node, "contents", None) or []:
        _spatial_views(c, out)
    if isinstance(node, rrb.Spatial2DView):
        out.append(node)
    return out


@pytest.mark.skipif(not V.spatial_tooltips_supported(), reason="this rerun-sdk's Spatial2DView has no tooltips option")
def test_the_screenshot_recording_has_no_hover_tooltips_and_the_default_one_has(converted, tmp_path, monkeypatch):
    """The pointer of a headless display rests over the world view: its tooltip would cover the grid."""
    views = _spatial_views(V.blueprint(tooltips=False).root_container, [])
    assert len(views) == 3 and all(str(v.tooltips) == "False" for v in views)
    assert all(v.tooltips in (None, True) or str(v.tooltips) == "True"
               for v in _spatial_views(V.blueprint().root_container, []))
    seen = {}
    real = V.mcap_to_rrd

    def spy(mcap, rrd, **kw):
        seen.update(kw)
        return real(mcap, rrd, **kw)
    fake = tmp_path / "rerun"
    fake.write_text("#!/bin/sh\nexit 3\n")   # a viewer that makes no picture: only the recording matters here
    fake.chmod(0o755)
    monkeypatch.setattr(V, "mcap_to_rrd", spy)
    monkeypatch.setattr(V, "rerun_executable", lambda: str(fake))
    monkeypatch.setenv("DISPLAY", ":99")
    with pytest.raises(V.ViewError):
        V.screenshot(converted[0], tmp_path / "shot.png")
    assert seen == {"tooltips": False}
