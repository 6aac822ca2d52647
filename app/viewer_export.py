"""The app's current run written out: `export_state_rerun` (the viewer's "Export rerun recording")."""

from __future__ import annotations

import tempfile
from pathlib import Path

from app.state import AppState


def export_state_rerun(state: AppState, out: Path, every: int = 1) -> dict:
    """The app's current run (as re-solved, with its correction) as a rerun recording: written as a
    run folder to a temporary place, then through the same exporter as `slamscope export-rerun`."""
    from app.export_rerun import export_rerun
    from slam.core.trajectory import planar_tum
    from slam.io.formats import CORRECTED_HEADER, format_tum_trajectory
    from slam.io.outputs import atomic_write_text
    from slam.pipeline import write_run

    with tempfile.TemporaryDirectory(prefix="slamscope-export-") as tmp:
        rundir = Path(tmp) / "run"
        write_run(state.solution, state.sequence, state.settings, rundir, {}, state.frontend.odometry_source)
        fixed = state.correct()
        if fixed is not None:
            atomic_write_text(rundir / "corrected.txt", format_tum_trajectory(planar_tum(state.solution.stamps, fixed),
                                                                              f"{CORRECTED_HEADER}{state.model_name}"))
        path = getattr(state.sequence, "path", None)
        return export_rerun(rundir, out, every, sequence_path=Path(path) if path else None, progress=False)
