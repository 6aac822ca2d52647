"""Exports of a run, fed in-memory objects (a `slam.io.runfolder.Run` and its sequence): a rerun
recording (`app.exports.rerun`) and a map along a trajectory (`app.exports.map`)."""
