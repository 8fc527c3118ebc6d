"""The run's curves in the GUI panel: global reward and TEC per episode, as uPlot charts.

The charts start from the server's downsampled series (``/metrics?max_points=``, which keeps
the extremes) and grow with the live stream's points. Past ``2 * MAX_POINTS`` points they ask
to be refetched, so a long run costs a bounded number of points in the browser.
"""

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser
import viser.uplot

MAX_POINTS = 2000


@dataclass(frozen=True)
class Curve:
    """One chart: a metric series as the API names it, and how it is shown."""

    series: str
    title: str
    label: str
    colour: str


#: The charts, top to bottom. ``reward`` is the global reward, ``tec`` the UAV-threat zone
#: collisions of an episode (docs/metrics.md).
CURVES = (
    Curve("reward", "Global reward", "reward", "#0072B2"),
    Curve("tec", "TEC (threat-zone collisions)", "TEC", "#D55E00"),
)


@dataclass
class Points:
    steps: list[float] = field(default_factory=list)
    values: list[float] = field(default_factory=list)


class Curves:
    """The uPlot charts and the points they show, per series."""

    def __init__(self, gui: viser.GuiApi) -> None:
        self.points = {curve.series: Points() for curve in CURVES}
        self.needs_refetch = False
        self.charts: dict[str, viser.GuiUplotHandle] = {}
        for curve in CURVES:
            self.charts[curve.series] = gui.add_uplot(
                data=(np.zeros(0), np.zeros(0)),
                series=(
                    viser.uplot.Series(label="episode"),
                    viser.uplot.Series(label=curve.label, stroke=curve.colour, width=1.5),
                ),
                title=curve.title,
                scales={"x": viser.uplot.Scale(time=False, auto=True)},
                legend=viser.uplot.Legend(show=False),
                aspect=1.6,
            )

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.points)

    def replace(self, series: Mapping[str, Mapping[str, Any]]) -> None:
        """Every chart from a ``/metrics`` answer's ``series`` (nulls left out)."""
        for name, points in self.points.items():
            found = series.get(name) or {}
            pairs = [
                (float(s), float(v))
                for s, v in zip(found.get("step", []), found.get("value", []), strict=False)
                if v is not None
            ]
            points.steps = [s for s, _ in pairs]
            points.values = [v for _, v in pairs]
        self.needs_refetch = False
        self._push(self.points)

    def extend(self, points: Iterable[Mapping[str, Any]]) -> None:
        """Append a live ``points`` message's points ({step, values}), in step order."""
        touched = set()
        for point in points:
            values = point.get("values") or {}
            for name, series in self.points.items():
                value = values.get(name)
                if value is None:
                    continue
                step = float(point["step"])
                if series.steps and step <= series.steps[-1]:
                    continue  # a re-sent point, or one the refetch already had
                series.steps.append(step)
                series.values.append(float(value))
                touched.add(name)
                if len(series.steps) > 2 * MAX_POINTS:
                    self.needs_refetch = True
        self._push({name: self.points[name] for name in touched})

    def _push(self, which: Mapping[str, Points]) -> None:
        for name, series in which.items():
            self.charts[name].data = (
                np.asarray(series.steps, np.float64),
                np.asarray(series.values, np.float64),
            )
