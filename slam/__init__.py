"""slamscope's SLAM library, a sub-package per stage: `core` (the shared records), `io` (readers,
formats, the safe writer, the run folder), `frontend` (detect, segment, observe), `backend`
(associate, iSAM2, batch), `eval` (ATE, RPE, reports), `sim` (the simulator); `pipeline` composes
them (`RunSettings`, `run()`), `live` re-runs the front-end at live values, `mapping` re-estimates a
map along a trajectory. Imports point down only, and nothing here imports `model/` or `app/`."""
