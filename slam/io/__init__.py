"""Reading and writing: `open_sequence(path)` picks the reader (TUM folder, .tgz archive, ROS bag),
the file formats (TUM trajectories and lists, JSON), the safe writer every output goes through
(`slam.io.outputs`), the per-frame records on disk, and the run folder read and written in one
place (`slam.io.runfolder`)."""

from slam.core.lazy import lazy_exports

_EXPORTS = {"format_tum_trajectory": "formats", "match_stamps": "formats", "read_json": "formats",
            "read_tum_trajectory": "formats", "to_json": "formats", "OutputKind": "outputs",
            "atomic_directory": "outputs", "atomic_output_file": "outputs", "check_output": "outputs",
            "register_output": "outputs", "Run": "runfolder", "open_run": "runfolder",
            "write_run_folder": "runfolder", "depth_scale_hint": "sources", "open_sequence": "sources"}
__all__ = sorted(_EXPORTS)
__getattr__ = lazy_exports(__name__, _EXPORTS)
