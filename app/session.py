"""Sessions: what the user was looking at, as JSON with a schema version, written atomically.

A damaged file, or one written by a newer slamscope, gives a one-line message and is never
overwritten. The sequence is a path (relative paths are taken from the session file's folder), or
`{"demo": {...}}` for the built-in simulated demo, made on first use.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from app.state import AppState, Bookmark
from app.tuning import Tuning
from slam.core.checks import is_int, quoted
from slam.core.errors import InputError
from slam.core.progress import SILENT, Progress
from slam.io.outputs import atomic_write_text
from slam.io.runfolder import stored_path
from slam.limits import check_settings, is_schema, settings_error
from slam.presets import PRESETS

# 2: the live parameters live in "settings" only; 1 also had a "tuning" object (still read). A schema-2
# session may hold a "pin" (B of the A/B view); one without it, or read by a slamscope that predates
# it, opens with nothing pinned, so the pin did not need a new schema.
SCHEMA = 2
KIND = "slamscope-session"


@dataclass
class Session:
    sequence: str | dict  # a path, or {"demo": {"frames": 900, "seed": 7}}
    settings: dict = field(default_factory=dict)  # RunSettings as a dict (detector, segmentation, ...), live values too
    model: str = "none"
    frame: int = 0
    bookmarks: list[dict] = field(default_factory=list)
    layers: dict = field(default_factory=dict)
    title: str = ""
    description: str = ""
    # B: {"settings": {...}} (a pinned solution, re-solved from them on opening) or {"run": "RUNDIR"}
    # (a compare run, read again; relative to the session file as the sequence is); None: nothing pinned.
    pin: dict | None = None
    # The run's warnings when it was saved (what `slamscope run` gives; the page works them out again on
    # opening, so they are kept for whoever reads the file: a teaching note, a bug report).
    warnings: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"kind": KIND, "schema": SCHEMA, **asdict(self)}


def read_session(path: str | Path) -> Session:
    """A session file with every value checked (type and range): a bad one is one InputError naming the
    file and the key, before anything is computed or served."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: no such session file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read the session ({e})") from None
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: line {e.lineno}: not a slamscope session (damaged JSON: {e.msg})") from None
    except RecursionError:
        raise InputError(f"{path}: not a slamscope session (JSON nested too deeply)") from None
    if not isinstance(data, dict) or data.get("kind") != KIND:
        raise InputError(f"{path}: not a slamscope session (expected \"kind\": \"{KIND}\")")
    schema = data.get("schema")
    if not is_schema(schema):
        raise InputError(f"{path}: expected an integer \"schema\" from 1, found {quoted(schema)}")
    if schema > SCHEMA:
        raise InputError(f"{path}: written by a newer slamscope (session schema {schema}; this one reads up to {SCHEMA})")
    if "sequence" not in data:
        raise InputError(f"{path}: expected the session's \"sequence\"")
    session = Session(**{k: v for k, v in data.items() if k in Session.__dataclass_fields__})

    bad = settings_error(path)
    _check_sequence(session.sequence, bad)
    check_settings(session.settings, bad, "settings.")
    if "tuning" in data:  # schema 1: the live values beside the settings; each now goes to its one home
        session.settings = _with_live_values(session.settings, Tuning.checked(data["tuning"], str(path)))
    for key in ("model", "title", "description"):
        if not isinstance(getattr(session, key), str):
            raise bad(key, "a string", getattr(session, key))
    if not is_int(session.frame) or session.frame < 0:
        raise bad("frame", "a frame number (an integer, 0 or more)", session.frame)
    if not isinstance(session.bookmarks, list):
        raise bad("bookmarks", "a list of {\"frame\": N, \"note\": \"...\"}", session.bookmarks)
    for k, b in enumerate(session.bookmarks):
        if not isinstance(b, dict) or not is_int(b.get("frame")) or b["frame"] < 0 or not isinstance(b.get("note", ""), str) \
                or not (b.get("detection") is None or is_int(b["detection"]) and b["detection"] >= 0):
            raise bad(f"bookmarks[{k}]", "{\"frame\": a frame number, \"note\": a string, \"detection\": a detection's "
                      "number or null}", b)
    session.bookmarks = [{"frame": b["frame"], "note": b.get("note", ""), "detection": b.get("detection")}
                         for b in session.bookmarks]
    if not isinstance(session.layers, dict) or not all(isinstance(v, bool) for v in session.layers.values()):
        raise bad("layers", "an object of layer names and true or false", session.layers)
    _check_pin(session.pin, bad)
    if not isinstance(session.warnings, list) or not all(isinstance(w, str) for w in session.warnings):
        raise bad("warnings", "a list of strings", session.warnings)
    session.model = _model_from(path.parent, session.model)
    return session


def _model_from(folder: Path, model: str) -> str:
    """A session's model: a shipped model's name or "none" as it is; a checkpoint's path as the session
    stores it (relative: from the session's folder where it is there, else, as sessions written before
    paths were stored absolute, from the working folder)."""
    return str(stored_path(folder, model)) if _is_checkpoint_path(model) else model


def _is_checkpoint_path(model: str) -> bool:
    """Whether a model names a checkpoint by its path (model.shipped.model_path's rule), not by a name."""
    return model != "none" and bool(Path(model).suffix or "/" in model)


def _check_pin(pin: object, bad: Callable[[str, str, object], InputError]) -> None:
    """null, {"settings": run settings} (checked as the session's are) or {"run": a path}."""
    expected = "null, {\"settings\": {...}} or {\"run\": \"RUNDIR\"}"
    if pin is None:
        return
    if not isinstance(pin, dict) or len(pin) != 1 or not pin.keys() <= {"settings", "run"}:
        raise bad("pin", expected, pin)
    if "run" in pin:
        if not isinstance(pin["run"], str) or not pin["run"]:
            raise bad("pin.run", "a run folder's path", pin["run"])
        return

    check_settings(pin["settings"], bad, "pin.settings.")


def _with_live_values(settings: dict, live: dict[str, float]) -> dict:
    out = {group: dict(v) if isinstance(v, dict) else v for group, v in settings.items()}
    for key, value in live.items():
        stage, name = Tuning.SETTING[key]
        out.setdefault(stage, {})[name] = value
    return out


DEMO_KEYS = ("frames", "seed", "trajectory", "world", "preset", "turn_skid")  # app.demo.demo_sequence's arguments


def _check_sequence(sequence: object, bad: Callable[[str, str, object], InputError]) -> None:
    """A path, or the built-in demo's spec {"demo": {"frames": N, "seed": N, ...}}."""
    if isinstance(sequence, str):
        if not sequence:
            raise bad("sequence", "a path or {\"demo\": {...}}", sequence)
        return
    demo = sequence.get("demo") if isinstance(sequence, dict) else None
    if not isinstance(demo, dict):
        raise bad("sequence", "a path or {\"demo\": {\"frames\": N, \"seed\": N}}", sequence)
    for key, ok, expected in (("frames", lambda v: is_int(v) and v >= 2, "an integer, 2 or more"),
                              ("seed", lambda v: is_int(v) and v >= 0, "an integer, 0 or more"),
                              ("trajectory", lambda v: isinstance(v, str), "a string"),
                              ("world", lambda v: isinstance(v, str), "a string"),
                              ("preset", lambda v: v in PRESETS, f"one of {', '.join(PRESETS)}"),
                              ("turn_skid", lambda v: isinstance(v, int | float) and not isinstance(v, bool)
                               and 0 <= v < float("inf"), "a finite number, 0 or more")):
        if key in demo and not ok(demo[key]):
            raise bad(f"sequence.demo.{key}", expected, demo[key])


def check_writable(path: Path) -> None:
    """Refuse to replace a file that is not one of our sessions, or a newer one."""
    if path.exists():
        read_session(path)


def write_session(session: Session, path: str | Path) -> None:
    """The session as JSON at `path`, atomically; a checkpoint's path stored absolute (a path relative to
    the working folder would not open from another)."""
    path = Path(path)
    check_writable(path)
    if _is_checkpoint_path(session.model) and not Path(session.model).is_absolute():
        session = replace(session, model=os.path.abspath(session.model))
    atomic_write_text(path, json.dumps(session.as_dict(), indent=1) + "\n")


def sequence_path(session: Session, session_file: Path | None, progress: Progress = SILENT) -> Path:
    if isinstance(session.sequence, dict):
        from app.demo import demo_sequence

        demo = session.sequence.get("demo")
        if not isinstance(demo, dict):
            raise InputError(f"{session_file}: a \"sequence\" object must be {{\"demo\": {{...}}}}")
        return demo_sequence(**{k: v for k, v in demo.items() if k in DEMO_KEYS}, progress=progress)
    path = Path(session.sequence).expanduser()
    if not path.is_absolute() and session_file is not None:
        path = session_file.parent / path
    if not path.exists():
        raise InputError(f"{session_file}: the session's sequence {path} is not there (edit \"sequence\")")
    return path


def checked_session(path: str | Path) -> Session:
    """A session file read and its model loaded: what refuses a bad session before anything runs (and,
    in `slamscope app`, before the server starts)."""
    from model.correction import load_model  # torch, only now

    session = read_session(path)
    try:
        load_model(session.model or "none")
    except InputError as e:
        raise InputError(f"{path}: its \"model\": {e}") from None
    return session


def open_session(path: str | Path, cache_dir: Path | None = None,
                 progress: Progress = SILENT) -> tuple[AppState, Session]:
    """A session's state; `progress` hears its preparation (a demo's simulation, the front-end)."""
    from slam.pipeline import run_settings_from_dict

    path = Path(path)
    session = checked_session(path)  # before the front-end runs: a bad session is refused at once
    settings = run_settings_from_dict(session.settings, path, "settings.")
    state = AppState.open(sequence_path(session, path, progress), settings, cache_dir, progress)
    state.bookmarks = [Bookmark(b["frame"], b["note"], b["detection"]) for b in session.bookmarks]
    state.frame = state.clamp(session.frame)
    state.set_model(session.model or "none")
    if session.pin is not None:
        _open_pin(state, session.pin, path)
    return state, session


def _open_pin(state: AppState, pin: dict, session_file: Path) -> None:
    """A saved pin as B: a compare run read again, or the pinned parameters re-solved."""
    from slam.pipeline import run_settings_from_dict

    if "run" in pin:
        run = Path(pin["run"]).expanduser()
        if not run.is_absolute():
            run = session_file.parent / run
        try:
            state.compare_run(run)
        except InputError as e:
            raise InputError(f"{session_file}: its \"pin\": {e}") from None
    else:
        state.pin_settings(run_settings_from_dict(pin["settings"], session_file, "pin.settings."))


def pin_of(state: AppState) -> dict | None:
    """What a session keeps of B: a compare run's folder, else the parameters it was solved with."""
    from slam.io.formats import to_json

    p = state.pinned
    if p is None:
        return None
    if p.run is not None:
        return {"run": str(p.run)}
    return {"settings": json.loads(to_json(asdict(p.settings)))}


def bookmark_entry(b: Bookmark) -> dict:
    """What a session keeps of a bookmark ("detection" only where it names one, as sessions before it)."""
    return {"frame": b.frame, "note": b.note, **({"detection": b.detection} if b.detection is not None else {})}


def session_of(state: AppState, sequence: str | dict, layers: dict | None = None, title: str = "",
               description: str = "") -> Session:
    from slam.io.formats import to_json

    return Session(sequence=sequence, settings=json.loads(to_json(asdict(state.settings))), model=state.model_name,
                   frame=state.frame, bookmarks=[bookmark_entry(b) for b in state.bookmarks],
                   layers=layers or {}, title=title, description=description, pin=pin_of(state),
                   warnings=state.findings().warnings)
