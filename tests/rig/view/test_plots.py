"""PNG plots of run logs (rig/view/plots.py): the three panels, determinism, comparison, bad input. Synthetic test
logs (tests/support/synthlog.py)."""

from pathlib import Path

import pytest

from rig.cli import main as rig_main
from rig.judge.judge import Verdict
from rig.log import channels as M
from rig.log import read_log
from rig.view import plots as PL
from tests.support.synthlog import write_synthetic_log

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("plots")
    return (write_synthetic_log(d / "improved.mcap", seed=7),
            write_synthetic_log(d / "simplified.mcap", seed=1, method="simplified"))


def png_size(path: Path) -> tuple[int, int]:
    raw = path.read_bytes()
    assert raw[:8] == PNG_MAGIC
    return int.from_bytes(raw[16:20], "big"), int.from_bytes(raw[20:24], "big")


def test_curves_come_from_the_log(logs):
    c = PL.load_curves(logs[0])
    d = read_log(logs[0])
    assert c.rewards == [s["reward_sum"] for s in d.data(M.EPISODE_SUMMARY.topic)]
    assert c.steps == [s["steps"] for s in d.data(M.EPISODE_SUMMARY.topic)]
    assert c.eval_lengths == [e["path_length"] for e in d.data(M.EVALUATION.topic)]
    assert c.shortest == d.data(M.WORLD_MAP.topic)[0]["shortest_path_length"]
    assert c.converged_episode == d.data(M.RUN_SUMMARY.topic)[0]["converged_episode"] is not None
    assert c.power_off_episodes == [10]  # the synthetic scenario cycles the power after episode 10


def test_plot_is_a_png_of_the_fixed_size_and_deterministic(logs, tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    PL.plot_log(logs[0], a)
    PL.plot_log(logs[0], b)
    assert png_size(a) == (PL.FIG_SIZE_IN[0] * PL.DPI, PL.FIG_SIZE_IN[1] * PL.DPI)
    assert a.read_bytes() == b.read_bytes()
    assert b"Matplotlib" not in a.read_bytes()  # no version metadata
    PL.plot_log(logs[1], b)
    assert a.read_bytes() != b.read_bytes()


def test_comparison_puts_both_methods_on_one_plot(logs, tmp_path):
    out = PL.plot_comparison(list(logs), tmp_path / "cmp.png")
    single = PL.plot_log(logs[0], tmp_path / "one.png")
    assert png_size(out) == png_size(single)
    assert out.read_bytes() != single.read_bytes()
    again = PL.plot_comparison(list(logs), tmp_path / "cmp2.png")
    assert again.read_bytes() == out.read_bytes()


def test_png_path_is_next_to_the_log():
    assert PL.png_path_for("logs/paper-8x8-empty.mcap") == Path("logs/paper-8x8-empty.png")


def panels_with_colour(path: Path, colour: str) -> list[bool]:
    """For each of the three panels (top to bottom thirds of the image): whether a pixel of that colour is
    drawn in it (the 2-pixel running mean's core pixels are the line's colour exactly)."""
    import numpy as np
    from matplotlib.colors import to_rgb
    from matplotlib.image import imread
    img = imread(path)[:, :, :3]
    hit = np.all(np.abs(img - np.array(to_rgb(colour))) < 0.02, axis=2)
    return _thirds(hit)


def panels_with_green(path: Path) -> list[bool]:
    """The same for clearly green pixels (the shortest-path line is drawn half transparent)."""
    from matplotlib.image import imread
    img = imread(path)[:, :, :3]
    r, g, b = img[:, :, 0], img[:, :, 1], img[:, :, 2]
    return _thirds((g - r > 0.15) & (g - b > 0.15))


def _thirds(hit) -> list[bool]:
    third = hit.shape[0] // 3
    return [bool(hit[i * third:(i + 1) * third].any()) for i in range(3)]


def test_cli_plot(logs, tmp_path, capsys):
    out = tmp_path / "x.png"
    assert rig_main(["plot", str(logs[0]), "--out", str(out)]) == 0
    assert out.read_bytes() == PL.plot_log(logs[0], tmp_path / "direct.png").read_bytes()
    assert png_size(out) == (PL.FIG_SIZE_IN[0] * PL.DPI, PL.FIG_SIZE_IN[1] * PL.DPI)
    # the method's curves are drawn in all three panels, the shortest path in the evaluation panel only
    assert panels_with_colour(out, PL.METHOD_COLORS["improved"]) == [True, True, True]
    assert panels_with_green(out) == [False, False, True]
    assert rig_main(["plot", str(logs[0]), str(logs[1])]) == 2  # a comparison needs --out
    cmp = tmp_path / "c.png"
    assert rig_main(["plot", str(logs[0]), str(logs[1]), "--out", str(cmp)]) == 0
    assert cmp.read_bytes() == PL.plot_comparison(list(logs), tmp_path / "c2.png").read_bytes()
    for method in ("improved", "simplified"):
        assert panels_with_colour(cmp, PL.METHOD_COLORS[method]) == [True, True, True], method


def test_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_text("nope")
    with pytest.raises(PL.PlotError, match="bad.mcap"):
        PL.plot_log(bad, tmp_path / "x.png")
    assert rig_main(["plot", str(tmp_path / "missing.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing.mcap" in err
    with pytest.raises(PL.PlotError):
        PL.plot_comparison([], tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_rig_run_writes_a_png_next_to_each_log_and_a_comparison(tmp_path, monkeypatch, capsys):
    """`rig run` on a comparison scenario, with the board run replaced by synthetic logs (the CLI part:
    one PNG per log, one comparison PNG)."""
    import rig.run.runner as R
    from tests.support.synthlog import SCENARIO_TEXT

    def fake_run(sc, method, opts, reporter=None, ask=None):
        write_synthetic_log(opts.out, method=method, seed=7 if method == "improved" else 1)
        log = read_log(opts.out)
        for m in log.messages:   # what the runner shows the reporter as it emits them
            if m.topic in reporter.channels:
                reporter.record(m.topic, m.log_time, m.data)
        summary = log.data(M.RUN_SUMMARY.topic)[0]
        return R.RunResult(sc.name, method, True, [Verdict.of("protocol", True, "synthetic")], summary, opts.out, None)

    monkeypatch.setattr(R, "run_scenario", fake_run)
    scenario = tmp_path / "cmp.yaml"
    scenario.write_text(SCENARIO_TEXT.replace("  method: improved", "  methods: [simplified, improved]"))
    out = tmp_path / "cmp.mcap"
    assert rig_main(["run", str(scenario), "--out", str(out)]) == 0
    for method in ("simplified", "improved"):
        assert png_size(tmp_path / f"cmp-{method}.png")
    assert png_size(tmp_path / "cmp-comparison.png")
    assert "comparison plot" in capsys.readouterr().out


@pytest.mark.slow
def test_rig_run_draws_the_png_of_its_log_from_the_run_itself(tmp_path):
    """`rig run` draws its PNG from the messages as the runner emits them (no reading the log back): the same
    bytes as `rig plot` of the log, on a run with power cycles (their markers) and evaluations."""
    out = tmp_path / "battery.mcap"
    assert rig_main(["run", str(Path(__file__).resolve().parents[3] / "scenarios" / "battery-cycles.yaml"),
                     "--out", str(out)]) == 0
    curves = PL.load_curves(out)
    assert curves.power_off_episodes and curves.eval_episodes
    assert PL.plot_log(out, tmp_path / "from-log.png").read_bytes() == PL.png_path_for(out).read_bytes()
