"""The page's "Sweep" panel: the curves of one live value, made by `slamscope sweep`'s own function
(slam.sweep.sweep_over: the exact solve at each value over the app's front-end), drawn as they come,
with the current value and the best ones marked. viser's plots report no clicks, so a swept value is
picked with the slider under the curves and applied with a button (or the best one at once); the
live slider then moves to it and the page re-solves."""

from __future__ import annotations

import os
import threading
import traceback
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import viser.uplot as uplot

from app.style import TRAJECTORY_COLOURS, hex_colour
from slam.core.progress import Progress
from slam.sweep import PARAMETERS, Sweep, parse_range, sweep_over, values_of

if TYPE_CHECKING:
    import viser

    from app.state import AppState

# The live values a sweep can take: the Tuning field it moves, its label, and the default range.
SWEEPS = {"assoc-threshold": ("threshold", "association threshold (m)", "0.1:3.0:0.1"),
          "gate": ("gate", "Mahalanobis gate", "1:30:1"),
          "odometry-scale": ("odometry_noise", "odometry noise ×", "0.2:5.0:0.2"),
          "measurement-scale": ("measurement_noise", "measurement noise ×", "0.2:5.0:0.2"),
          "min-confidence": ("min_confidence", "detection confidence", "0.25:0.95:0.05"),
          "cluster-tolerance": ("cluster_tolerance", "cluster tolerance (m)", "0.02:0.3:0.02"),
          "miss-rate": ("miss_rate", "sim. miss rate", "0.0:0.6:0.05"),
          "box-jitter": ("box_jitter", "sim. box jitter (px)", "0:12:1")}


class SweepPanel:
    def __init__(self, gui: viser.GuiApi, state: Callable[[], AppState], live_keys: list[str],
                 apply: Callable[[str, float], None]) -> None:
        """`live_keys`: the Tuning fields the page's sliders move (a sweep is offered for those);
        `apply(key, value)` moves a slider and re-solves."""
        self.state, self.apply = state, apply
        self.options = {SWEEPS[f][1]: f for f in SWEEPS if SWEEPS[f][0] in live_keys}
        self.result: Sweep | None = None
        self.cancel = threading.Event()
        self.thread: threading.Thread | None = None
        with gui.add_folder("Sweep", expand_by_default=False):
            first = next(iter(self.options))
            self.parameter = gui.add_dropdown("value", list(self.options), initial_value=first)
            self.range = gui.add_text("range", SWEEPS[self.options[first]][2], hint="START:STOP:STEP or a,b,c")
            self.parameter.on_update(lambda _: setattr(self.range, "value", SWEEPS[self.flag][2]))
            self.buttons = gui.add_button_group("sweep", ("Run sweep", "Cancel"))
            self.buttons.on_click(lambda _: self.start() if self.buttons.value == "Run sweep" else self.cancel.set())
            self.bar = gui.add_progress_bar(0.0, animated=False)
            self.status = gui.add_markdown("_exact solves at each value, over this page's front-end_")
            # Ranges of our own: uPlot's automatic one turns NaN while a series is all NaN (no sweep yet).
            self.errors_plot = gui.add_uplot(*self._empty(2), title="error (m)", aspect=2.0, scales=_scales(1.0))
            self.truth_plot = gui.add_uplot(*self._empty(3), title="association vs truth", aspect=2.0, scales=_scales(1.05))
            self.pick = gui.add_slider("pick a value", 0, 1, 1, 0, disabled=True)
            self.pick.on_update(lambda _: self._show_pick())
            # (viser's button groups cannot be disabled, nor enabled later: before a sweep they do nothing)
            self.use = gui.add_button_group("use", ("Use this value", "Use the best"))
            self.use.on_click(lambda _: self._use(self.use.value == "Use the best"))
            self.readout = gui.add_markdown("")

    @property
    def flag(self) -> str:
        return self.options[self.parameter.value]

    # -- running -------------------------------------------------------------------------------------
    def start(self) -> None:
        if self.thread is not None and self.thread.is_alive():
            self.status.content = "_a sweep is running: cancel it first_"
            return
        try:
            values = parse_range(self.range.value, self.flag)
        except Exception as e:  # one line in the page, never a traceback in the server
            self.status.content = f"**not started:** {e}"
            return
        self.cancel.clear()
        self.thread = threading.Thread(target=self._run, args=(self.flag, values), daemon=True, name="sweep")
        self.thread.start()

    def _run(self, flag: str, values: list[float]) -> None:
        s = self.state()
        self.status.content = f"_sweeping {len(values)} values of {SWEEPS[flag][1]}…_"
        live = s.live_frontend() if PARAMETERS[flag][2] else None
        progress = Progress(lambda step, share: self._progress(step, share, len(values)))
        try:
            result = sweep_over(s.frontend, s.sequence, s.settings, flag, values, live, os.cpu_count(),
                                progress=progress, cancel=self.cancel)
        except Exception as e:
            traceback.print_exc()
            self.status.content = f"**sweep failed:** {type(e).__name__}: {e}"
            return
        self.result = result
        done = len(result.rows)
        self.status.content = (f"{done} of {len(values)} values solved" + (" (cancelled)" if done < len(values) else "")
                               + ("" if result.missing is None else f"  \n_{result.missing}_"))
        self.bar.value = 100.0
        self.show(s)

    def _progress(self, step: str, share: float, n: int) -> None:
        self.bar.value = 100.0 * share
        self.status.content = f"_{step}: {round(share * n)} of {n} values_"

    # -- drawing -------------------------------------------------------------------------------------
    @staticmethod
    def _empty(curves: int) -> tuple:
        colours = ["#1e6ee6", "#ff8c00", "#2ca02c"]
        series = [uplot.Series(label="value"), *(uplot.Series(label=f"{k}", stroke=colours[k], width=1.5) for k in range(curves))]
        return (np.zeros(1), *(np.full(1, np.nan) for _ in range(curves))), tuple(series)

    def show(self, s: AppState) -> None:
        """The curves of the last sweep, the current value and the best ones marked."""
        r = self.result
        if r is None or not r.rows:
            return
        x = np.array([row.value for row in r.rows])
        key = SWEEPS[r.flag][0]
        current = float(getattr(s.tuning, key))
        now = np.where(np.isclose(x, current), values_of(r.rows, "slam_ate_mean"), np.nan)
        ate = hex_colour(TRAJECTORY_COLOURS["estimate"])
        self.errors_plot.series = (uplot.Series(label=SWEEPS[r.flag][1]),
                                   uplot.Series(label="SLAM mean ATE", stroke=ate, width=1.5),
                                   uplot.Series(label="landmark error", stroke="#ff8c00", width=1.5),
                                   uplot.Series(label="now", stroke="#000000", width=0, points={"show": True, "size": 9}))
        self.errors_plot.data = (x, values_of(r.rows, "slam_ate_mean"), values_of(r.rows, "landmark_error_mean"), now)
        top = np.nanmax([*self.errors_plot.data[1], *self.errors_plot.data[2], 0.0])
        self.errors_plot.scales = _scales(1.1 * top if top > 0 else 1.0)
        self.truth_plot.series = (uplot.Series(label=SWEEPS[r.flag][1]),
                                  uplot.Series(label="precision", stroke="#2ca02c", width=1.5),
                                  uplot.Series(label="recall", stroke="#9467bd", width=1.5),
                                  uplot.Series(label="merges / 100", stroke="#d62728", width=1.0))
        self.truth_plot.data = (x, values_of(r.rows, "association_precision"), values_of(r.rows, "association_recall"),
                                values_of(r.rows, "merges") / 100.0)
        self.pick.max, self.pick.disabled = max(1, len(x) - 1), False
        self.pick.value = int(np.argmin(np.abs(x - current)))
        self._show_pick()

    def _show_pick(self) -> None:
        r = self.result
        if r is None or not r.rows:
            return
        row = r.rows[min(int(self.pick.value), len(r.rows) - 1)]
        best = ", ".join(f"{k.replace('_', ' ')} **{v:g}**" for k, v in r.best().items())
        cells = ", ".join(f"{k.replace('_', ' ')} {'–' if v is None else f'{v:.4g}'}" for k, v in row.as_dict().items())
        self.readout.content = f"{cells}  \nbest: {best}"

    def _use(self, best: bool) -> None:
        r = self.result
        if r is None or not r.rows:
            return
        if best:
            picks = r.best()
            value = picks.get("association_f1", picks.get("slam_ate_mean"))
            if value is None:
                return
        else:
            value = r.rows[min(int(self.pick.value), len(r.rows) - 1)].value
        self.apply(SWEEPS[r.flag][0], float(value))


def _scales(top: float) -> dict:
    return {"x": {"time": False}, "y": {"range": [0.0, float(top)]}}
