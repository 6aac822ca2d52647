"""The page's solutions: the exact one (`slamscope run`'s at the same settings, from slam.backend.solver,
resumed where a threshold change allows) and the preview that may show before it.

One `Solves` per app state. It keeps the Solver of the current front-end and non-threshold values
(its checkpoints make the next threshold change quick), and the last few exact solutions by their
settings (going back to a value tried before is at once)."""

from __future__ import annotations

import json
import time
from collections import OrderedDict
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from slam.backend.solve import resolve
from slam.backend.solver import Solver
from slam.core.progress import SILENT, Progress
from slam.core.types import FrontEnd, Solution
from slam.pipeline import RunSettings

KEPT = 8  # exact solutions kept by settings (a 4,600-frame one is a few MB beside the front-end's records)
PREVIEW_AFTER_S = 0.3  # an exact answer expected later than this has a preview shown first


def _key(frontend: FrontEnd, settings: RunSettings) -> str:
    return json.dumps([frontend.key, asdict(settings.association), asdict(settings.backend)], sort_keys=True)


@dataclass
class Solves:
    """The exact solutions of one app state's front-ends (see the module's docstring)."""

    solver: Solver | None = None
    kept: OrderedDict[str, Solution] = field(default_factory=OrderedDict)
    seconds_per_frame: float | None = None  # of the exact solves so far (the latest), to expect the next

    def known(self, frontend: FrontEnd, settings: RunSettings) -> Solution | None:
        """The exact solution at `settings` if it is at hand without solving, else None."""
        key = _key(frontend, settings)
        if key in self.kept:
            self.kept.move_to_end(key)
            return self.kept[key]
        solver = self._reusable(frontend, settings)
        if solver is not None and solver.first_change(settings.association.threshold) == solver.frames:
            return self.exact(frontend, settings, pose_covariances=False)
        return None

    def expected_seconds(self, frontend: FrontEnd, settings: RunSettings) -> float:
        """How long the exact solve at `settings` may take, from the solves so far (inf before any)."""
        if self.seconds_per_frame is None:
            return np.inf
        solver = self._reusable(frontend, settings)
        start = 0 if solver is None else solver.start_frame(settings.association.threshold)
        return self.seconds_per_frame * (len(frontend.records) - start)

    def exact(self, frontend: FrontEnd, settings: RunSettings, progress: Progress = SILENT,
              pose_covariances: bool = True) -> Solution:
        """`slamscope run`'s solution at `settings` over `frontend` (the poses' marginals may come later:
        `complete`)."""
        key = _key(frontend, settings)
        if key in self.kept:
            return self.kept[key]
        solver = self._reusable(frontend, settings)
        if solver is None:
            solver = self.solver = Solver(frontend, settings.association, settings.backend)
        t0 = time.perf_counter()
        solution = solver.solve(settings.association.threshold, progress, pose_covariances)
        assert solver.last is not None
        redone = solver.frames - solver.last.resumed_from
        if redone > 0:
            self.seconds_per_frame = (time.perf_counter() - t0) / redone
        self.keep(frontend, settings, solution)
        return solution

    def keep(self, frontend: FrontEnd, settings: RunSettings, solution: Solution) -> None:
        """An exact solution made elsewhere (the start's frame-by-frame solve), kept as if solved here."""
        self.kept[_key(frontend, settings)] = solution
        while len(self.kept) > KEPT:
            self.kept.popitem(last=False)

    def complete(self, solution: Solution) -> None:
        """The poses' marginals of an exact solution shown without them (the last solve's)."""
        solver = self.solver
        if solution.pose_covariances is None and solver is not None and solver.answer is solution:
            solver.pose_covariances()

    @staticmethod
    def preview(frontend: FrontEnd, settings: RunSettings, along: np.ndarray) -> Solution:
        """The preview: every frame associated from `along` (the last solution's trajectory), then one
        batch solve (slam.backend.solve.resolve); not `slamscope run`'s answer, labelled so in the page."""
        return resolve(frontend, along, settings.association, settings.backend, covariances=True)

    def _reusable(self, frontend: FrontEnd, settings: RunSettings) -> Solver | None:
        """The kept Solver where it solves `frontend` at these values but the threshold."""
        solver = self.solver
        if solver is None or solver.source is not frontend or solver.settings != settings.backend:
            return None
        if replace(solver.association, threshold=0.0) != replace(settings.association, threshold=0.0):
            return None
        return solver
