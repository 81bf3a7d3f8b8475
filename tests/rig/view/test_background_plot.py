"""rig run's PNGs drawn in a forked child (rig/view/plots.py BackgroundPlotter): the same bytes and the same
errors as drawn in process, and no child left behind."""

from __future__ import annotations

import os

import pytest

from rig.view import plots as PL
from tests.support.synthlog import write_synthetic_log


@pytest.fixture(scope="module")
def curves(tmp_path_factory):
    d = tmp_path_factory.mktemp("bgplot")
    return (PL.load_curves(write_synthetic_log(d / "improved.mcap", seed=7)),
            PL.load_curves(write_synthetic_log(d / "simplified.mcap", seed=1, method="simplified")))


def test_the_child_draws_the_bytes_drawn_in_process(curves, tmp_path):
    plotter = PL.BackgroundPlotter()
    try:
        one = plotter.plot_curves(curves[0], tmp_path / "child.png")
        both = plotter.plot_comparison_curves(list(curves), tmp_path / "child-cmp.png")
        pid = plotter._pid
        assert pid and pid != os.getpid()
    finally:
        plotter.close()
    assert one.read_bytes() == PL.plot_curves(curves[0], tmp_path / "here.png").read_bytes()
    assert both.read_bytes() == PL.plot_comparison_curves(list(curves), tmp_path / "here-cmp.png").read_bytes()
    with pytest.raises(ChildProcessError):  # reaped
        os.waitpid(pid, os.WNOHANG)


def test_a_plot_that_cannot_be_written_raises_what_the_in_process_draw_raises(curves, tmp_path):
    """A place that is gone (or a disk that is full) is the OSError drawing in process gives, with its errno and
    file: rig run's one line about it (rig/files/outputs.py write_failure) is the same either way."""
    png = tmp_path / "no" / "such" / "dir.png"
    with pytest.raises(FileNotFoundError) as here:
        PL.plot_curves(curves[0], png)
    with PL.BackgroundPlotter() as plotter, pytest.raises(FileNotFoundError) as child:
        plotter.plot_curves(curves[0], png)
    assert (child.value.errno, child.value.filename) == (here.value.errno, here.value.filename)


def test_without_the_child_it_draws_in_process(curves, tmp_path):
    plotter = PL.BackgroundPlotter()
    plotter.close()  # as when the child died: the PNG is still drawn
    assert plotter.plot_curves(curves[0], tmp_path / "p.png").read_bytes() == \
        PL.plot_curves(curves[0], tmp_path / "q.png").read_bytes()
