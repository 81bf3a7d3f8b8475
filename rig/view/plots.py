"""PNG plots of run logs: the paper's figures 4 and 7 (reward per episode), 8 (steps per episode) and the
greedy evaluation's path length against the shortest. The bytes depend only on the log: the Agg backend, a
fixed size and DPI, matplotlib's bundled font and no Software/date metadata (``PNG_METADATA``)."""

from __future__ import annotations

import os
from bisect import bisect_right
from dataclasses import dataclass
from itertools import accumulate
from pathlib import Path

from rig import log as L
from rig.errors import UsageError
from rig.log import channels as M

FIG_SIZE_IN = (8.0, 9.0)  # one log and a comparison alike
DPI = 100
# Margins (fractions of the figure) instead of matplotlib's constrained layout, which measured every artist's
# extent, in several passes, at each draw: 0.2 s of the 0.45 s a PNG of the 10x10 run took. The left one is
# fitted to the y axes' tick labels and labels (_fit_left_margin), the others hold texts of fixed height.
FIG_MARGINS = {"left": 0.1, "right": 0.985, "top": 0.965, "bottom": 0.055, "hspace": 0.08}
MARGIN_PAD_PX = 6   # between the widest y axis's texts and the figure's left edge
PNG_METADATA = {"Software": None}  # no matplotlib version in the file: the same log gives the same bytes
METHOD_COLORS = {"simplified": "tab:orange", "improved": "tab:blue"}
DEFAULT_COLOR = "tab:gray"
SMOOTH_EPISODES = 5  # the running mean drawn over the raw curves


class PlotError(UsageError):
    """A log that cannot be plotted (one line)."""


@dataclass
class Curves:
    label: str
    method: str
    episodes: list[int]
    rewards: list[int]
    steps: list[int]
    eval_episodes: list[int]
    eval_lengths: list[int]
    eval_reached: list[bool]
    shortest: int | None
    converged_episode: int | None
    power_off_episodes: list[int]


def png_path_for(mcap_path: str | os.PathLike) -> Path:
    """Where the rig writes the PNG of a log: next to it, same stem."""
    return Path(mcap_path).with_suffix(".png")


class CurveCollector:
    """The curves of one run from its messages (topic, t_ns, data), in the order they were logged: load_curves
    feeds it a log, `rig run` the run's messages as the runner emits them (Reporter.channels), so a run's PNG
    is drawn without reading its log back (the 10x10 run's log took 1.1-1.6 s of CPU to read). One derivation
    for both, like the judge's."""

    channels = frozenset({M.WORLD_MAP.topic, M.EPISODE_SUMMARY.topic, M.EVALUATION.topic, M.POWER.topic,
                          M.RUN_SUMMARY.topic})   # what feed uses (the others it ignores)

    def __init__(self) -> None:
        self._map: dict | None = None
        # per /episode/summary only what the curves draw (a soak's 10^5 summaries as dicts were ~80 MB)
        self._times: list[int] = []                    # its log time
        self._episodes: list[int] = []
        self._rewards: list[int] = []
        self._steps: list[int] = []
        self._evals: list[tuple[int, int, bool, bool]] = []   # (after_episode, path_length, reached_goal, converged)
        self._power_offs: list[int] = []               # the log times of the power-offs
        self._run: dict | None = None

    def feed(self, topic: str, t_ns: int, data: dict) -> None:
        if topic == M.EPISODE_SUMMARY.topic:
            self._times.append(t_ns)
            self._episodes.append(data["episode"])
            self._rewards.append(data["reward_sum"])
            self._steps.append(data["steps"])
        elif topic == M.EVALUATION.topic:
            self._evals.append((data["after_episode"], data["path_length"], data["reached_goal"], data["converged"]))
        elif topic == M.POWER.topic:
            if data["event"] == "off":
                self._power_offs.append(t_ns)
        elif topic == M.WORLD_MAP.topic:
            if self._map is None:
                self._map = data
        elif topic == M.RUN_SUMMARY.topic:
            self._run = data

    def curves(self, where: str | os.PathLike, name: str, method: str) -> Curves:
        """The curves of the run (`where`: the log, for PlotError); PlotError when it has no episode to plot."""
        if self._map is None:
            raise PlotError(f"{where}: no /world/map message (not a run log)")
        if not self._episodes:
            raise PlotError(f"{where}: no /episode/summary message: nothing to plot")
        evals = self._evals
        converged = self._run["converged_episode"] if self._run is not None else next(
            (e[0] for e in evals if e[3]), None)
        # The episode at each power-off: the last episode summary logged before it (the largest episode
        # among the summaries logged at or before it; their times only grow)
        highest = list(accumulate(self._episodes, max))
        power_offs = [highest[i - 1] if (i := bisect_right(self._times, off)) else 0 for off in self._power_offs]
        return Curves(label=f"{name} ({method or '?'})", method=method,
                      episodes=list(self._episodes), rewards=list(self._rewards), steps=list(self._steps),
                      eval_episodes=[e[0] for e in evals], eval_lengths=[e[1] for e in evals],
                      eval_reached=[e[2] for e in evals], shortest=self._map["shortest_path_length"],
                      converged_episode=converged, power_off_episodes=power_offs)


def load_curves(mcap_path: str | os.PathLike) -> Curves:
    """The curves of one log; PlotError when it is not a run log or has no episode to plot."""
    collector = CurveCollector()
    try:  # a stream decoding only the channels the curves use: the memory of one chunk, whatever the log
        with L.LogStream(mcap_path, topics=collector.channels) as log:
            feed = collector.feed
            for m in log:
                feed(m.topic, m.log_time, m.data)
    except L.LogError as e:
        raise PlotError(str(e)) from None
    scen = log.metadata.get(L.META_SCENARIO, {})
    return collector.curves(mcap_path, scen.get("name", Path(mcap_path).stem), scen.get("method", ""))


def _running_mean(values: list[int], n: int) -> list[float]:
    sums = [0, *accumulate(values)]
    return [(sums[i + 1] - sums[max(0, i + 1 - n)]) / min(i + 1, n) for i in range(len(values))]


def _figure():
    import matplotlib
    matplotlib.use("Agg", force=True)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=FIG_SIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)   # its renderer measures the y axes' texts (_fit_left_margin)
    fig.subplots_adjust(**FIG_MARGINS)
    return fig, fig.subplots(3, 1, sharex=True)


def _draw(axes, c: Curves, color: str, label_prefix: str = "", mark_events: bool = True) -> None:
    ax_r, ax_s, ax_e = axes
    for ax, values in ((ax_r, c.rewards), (ax_s, c.steps)):
        ax.plot(c.episodes, values, color=color, alpha=0.35, linewidth=1)
        ax.plot(c.episodes, _running_mean(values, SMOOTH_EPISODES), color=color, linewidth=2,
                label=f"{label_prefix}mean of {SMOOTH_EPISODES}")
    missed = [(e, n) for e, n, ok in zip(c.eval_episodes, c.eval_lengths, c.eval_reached, strict=True) if not ok]
    ax_e.plot(c.eval_episodes, c.eval_lengths, color=color, linewidth=1.5, marker="o", markersize=4,
              label=f"{label_prefix}greedy evaluation path")
    if missed:
        ax_e.plot([e for e, _ in missed], [n for _, n in missed], linestyle="none", marker="x", color="tab:red",
                  markersize=7, label=f"{label_prefix}goal missed")
    for ax in axes:
        if c.converged_episode is not None:
            ax.axvline(c.converged_episode, color=color, linestyle="--", linewidth=1)
        if mark_events:
            for e in c.power_off_episodes:
                ax.axvline(e + 0.5, color="tab:purple", linestyle=":", linewidth=1)


def _finish(fig, axes, title: str, shortest: int | None, png_path: str | os.PathLike, power_offs: bool) -> Path:
    ax_r, ax_s, ax_e = axes
    ax_r.set_title(title, fontsize=11)
    ax_r.set_ylabel("reward sum per episode")
    ax_s.set_ylabel("steps (actions) per episode")
    ax_e.set_ylabel("evaluation path length (moves)")
    ax_e.set_xlabel("learning episode")
    if shortest is not None:
        ax_e.axhline(shortest, color="tab:green", linewidth=2, alpha=0.6, label=f"shortest path ({shortest})")
    notes = ["dashed: convergence"] + (["dotted: power cycle"] if power_offs else [])
    ax_r.text(0.99, 0.03, ", ".join(notes), transform=ax_r.transAxes, ha="right", va="bottom", fontsize=8,
              color="0.35")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    _fit_left_margin(fig, axes)
    out = Path(png_path)
    tmp = out.with_name(out.name + ".partial")
    fig.savefig(tmp, format="png", metadata=PNG_METADATA)
    os.replace(tmp, out)
    return out


def _fit_left_margin(fig, axes) -> None:
    """Room on the left for the widest y axis (tick labels and label: their bounding box alone, measured once,
    where constrained layout measured every artist at each draw); what reaches past the axes' left edge does
    not change when the axes move sideways."""
    renderer = fig.canvas.get_renderer()
    width_px = fig.bbox.width
    overhang = max(ax.get_window_extent(renderer).x0 - ax.yaxis.get_tightbbox(renderer).x0 for ax in axes)
    fig.subplots_adjust(left=(overhang + MARGIN_PAD_PX) / width_px)


def plot_log(mcap_path: str | os.PathLike, png_path: str | os.PathLike) -> Path:
    """Reward per episode, steps per episode and evaluation path length against the shortest for one log."""
    return plot_curves(load_curves(mcap_path), png_path)


def plot_curves(c: Curves, png_path: str | os.PathLike) -> Path:
    """plot_log of the run these curves come from."""
    fig, axes = _figure()
    _draw(axes, c, METHOD_COLORS.get(c.method, DEFAULT_COLOR))
    conv = f"converged after episode {c.converged_episode}" if c.converged_episode else "not converged"
    return _finish(fig, axes, f"{c.label}: {len(c.episodes)} episodes, {conv}", c.shortest, png_path,
                   bool(c.power_off_episodes))


def plot_comparison(mcap_paths: list[str | os.PathLike], png_path: str | os.PathLike) -> Path:
    """The logs of a comparison run (one per method) on one plot (the paper's figure 8 and table 1)."""
    if not mcap_paths:
        raise PlotError("plot_comparison: no logs given")
    return plot_comparison_curves([load_curves(p) for p in mcap_paths], png_path)


def plot_comparison_curves(curves: list[Curves], png_path: str | os.PathLike) -> Path:
    """plot_comparison of the runs these curves come from."""
    fig, axes = _figure()
    for i, c in enumerate(curves):
        color = METHOD_COLORS.get(c.method, f"C{i}")
        _draw(axes, c, color, label_prefix=f"{c.method or c.label}: ", mark_events=False)
    shortest = {c.shortest for c in curves}
    conv = ", ".join(f"{c.method or c.label} "
                     f"{'episode ' + str(c.converged_episode) if c.converged_episode else 'not converged'}"
                     for c in curves)
    name = curves[0].label.rsplit(" (", 1)[0]
    return _finish(fig, axes, f"{name}: convergence {conv}", shortest.pop() if len(shortest) == 1 else None,
                   png_path, False)


# ---- CLI -------------------------------------------------------------------------------------------------


class BackgroundPlotter:
    """Draws the PNGs in a forked child process. Started before a run, the child imports matplotlib and
    makes a figure (about 0.7 s, more than the 10x10 run's 0.3 s draw) on the other core while the
    run goes on, at the run's priority (the command ends when both are done); when the run ends the curves are sent to it and the
    command waits for the PNG, which is then drawn by the code plot_curves runs in process, so its bytes are
    the same. Without fork (or when the child is gone) the PNG is drawn in process."""

    def __init__(self) -> None:
        self._pid = 0
        self._send = self._receive = None
        if not hasattr(os, "fork"):
            return
        jobs_r, jobs_w = os.pipe()
        results_r, results_w = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: warm up, then one job at a time until the pipe closes
            os.close(jobs_w)
            os.close(results_r)
            _plotter_child(jobs_r, results_w)
        os.close(jobs_r)
        os.close(results_w)
        self._pid = pid
        self._send, self._receive = os.fdopen(jobs_w, "wb"), os.fdopen(results_r, "rb")

    def _job(self, kind: str, curves, png_path: str | os.PathLike) -> Path:
        import pickle
        if self._send is not None:
            try:
                pickle.dump((kind, curves, os.fspath(png_path)), self._send)
                self._send.flush()
                ok, value = pickle.load(self._receive)
            except (OSError, EOFError, pickle.PickleError):
                self.close()   # the child is gone: draw here
            else:
                if ok is None:   # the write failed in the child: the same OSError as drawn here
                    raise OSError(*value)
                if not ok:
                    raise PlotError(value)
                return Path(value)
        return plot_curves(curves, png_path) if kind == "one" else plot_comparison_curves(curves, png_path)

    def plot_curves(self, c: Curves, png_path: str | os.PathLike) -> Path:
        return self._job("one", c, png_path)

    def plot_comparison_curves(self, curves: list[Curves], png_path: str | os.PathLike) -> Path:
        return self._job("comparison", curves, png_path)

    def close(self) -> None:
        for f in (self._send, self._receive):
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass
        self._send = self._receive = None
        if self._pid:  # every PNG asked for is written (each job waits for its reply): the child is not needed
            import signal
            try:
                os.kill(self._pid, signal.SIGKILL)
                os.waitpid(self._pid, 0)
            except (ProcessLookupError, ChildProcessError):
                pass
            self._pid = 0

    def __del__(self) -> None:  # a command that raised: the child is ended and reaped
        self.close()

    def __enter__(self) -> BackgroundPlotter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _plotter_child(jobs_fd: int, results_fd: int) -> None:
    """BackgroundPlotter's child: never returns (os._exit), whatever happens."""
    import pickle
    import signal
    code = 0
    try:
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # Ctrl-C: the parent draws no PNG anyway
        _figure()  # the warm-up: matplotlib imported, a figure made (0.74 s of the 1.27 s a PNG took in
        # process; drawing a figure first as well did not make the next one faster: 0.53 s against 0.51)
        with os.fdopen(jobs_fd, "rb") as jobs, os.fdopen(results_fd, "wb") as results:
            while True:
                try:
                    kind, curves, png = pickle.load(jobs)
                except EOFError:
                    break
                try:
                    out = (plot_curves(curves, png) if kind == "one" else plot_comparison_curves(curves, png))
                    reply = (True, str(out))
                except PlotError as e:
                    reply = (False, str(e))
                except OSError as e:  # a full disk, a place gone: the parent raises it as in process
                    reply = (None, (e.errno, e.strerror, e.filename) if e.errno is not None else (str(e),))
                except Exception as e:  # noqa: BLE001 - reported as a plot that could not be made
                    reply = (False, f"{png}: cannot draw the plot ({type(e).__name__}: {e})")
                pickle.dump(reply, results)
                results.flush()
    except BaseException:  # noqa: BLE001 - the parent then draws in process
        code = 1
    finally:
        os._exit(code)
