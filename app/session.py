"""Sessions: what the user was looking at, as JSON with a schema version, written atomically.

A damaged file, or one written by a newer slamscope, gives a one-line message and is never
overwritten. The sequence is a path (relative paths are taken from the session file's folder), or
`{"demo": {...}}` for the built-in simulated demo, made on first use.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from app.state import AppState, Bookmark, Tuning
from slam.errors import InputError
from slam.fileio import atomic_write_text

SCHEMA = 1
KIND = "slamscope-session"


@dataclass
class Session:
    sequence: str | dict  # a path, or {"demo": {"frames": 900, "seed": 7}}
    settings: dict = field(default_factory=dict)  # RunSettings as a dict (detector, segmentation, ...)
    tuning: dict = field(default_factory=dict)
    model: str = "none"
    frame: int = 0
    bookmarks: list[dict] = field(default_factory=list)
    layers: dict = field(default_factory=dict)
    title: str = ""
    description: str = ""

    def as_dict(self) -> dict:
        return {"kind": KIND, "schema": SCHEMA, **asdict(self)}


def read_session(path: str | Path) -> Session:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: no such session file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read the session ({e})") from None
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: line {e.lineno}: not a slamscope session (damaged JSON: {e.msg})") from None
    if not isinstance(data, dict) or data.get("kind") != KIND:
        raise InputError(f"{path}: not a slamscope session (expected \"kind\": \"{KIND}\")")
    schema = data.get("schema")
    if not isinstance(schema, int):
        raise InputError(f"{path}: expected an integer \"schema\", found {schema!r}")
    if schema > SCHEMA:
        raise InputError(f"{path}: written by a newer slamscope (session schema {schema}; this one reads up to {SCHEMA})")
    if "sequence" not in data:
        raise InputError(f"{path}: expected the session's \"sequence\"")
    known = Session.__dataclass_fields__
    try:
        session = Session(**{k: v for k, v in data.items() if k in known})
        session.frame = int(session.frame)
        session.bookmarks = [{"frame": int(b["frame"]), "note": str(b.get("note", ""))} for b in session.bookmarks]
    except (TypeError, ValueError, KeyError) as e:
        raise InputError(f"{path}: a field has the wrong type ({e})") from None
    return session


def check_writable(path: Path) -> None:
    """Refuse to replace a file that is not one of our sessions, or a newer one."""
    if path.exists():
        read_session(path)


def write_session(session: Session, path: str | Path) -> None:
    path = Path(path)
    check_writable(path)
    atomic_write_text(path, json.dumps(session.as_dict(), indent=1) + "\n")


def sequence_path(session: Session, session_file: Path | None) -> Path:
    if isinstance(session.sequence, dict):
        from app.demo import demo_sequence

        demo = session.sequence.get("demo")
        if not isinstance(demo, dict):
            raise InputError(f"{session_file}: a \"sequence\" object must be {{\"demo\": {{...}}}}")
        return demo_sequence(**{k: v for k, v in demo.items() if k in ("frames", "seed", "trajectory", "world")})
    path = Path(session.sequence).expanduser()
    if not path.is_absolute() and session_file is not None:
        path = session_file.parent / path
    if not path.exists():
        raise InputError(f"{session_file}: the session's sequence {path} is not there (edit \"sequence\")")
    return path


def open_session(path: str | Path, cache_dir: Path | None = None) -> tuple[AppState, Session]:
    from slam.run import run_settings_from_dict

    path = Path(path)
    session = read_session(path)
    settings = run_settings_from_dict(session.settings)
    state = AppState.open(sequence_path(session, path), settings, cache_dir)
    if session.tuning:
        state.retune(Tuning.from_dict({**state.tuning.as_dict(), **session.tuning}))
    state.bookmarks = [Bookmark(b["frame"], b["note"]) for b in session.bookmarks]
    state.frame = state.clamp(session.frame)
    state.set_model(session.model or "none")
    return state, session


def session_of(state: AppState, sequence: str | dict, layers: dict | None = None, title: str = "",
               description: str = "") -> Session:
    from slam.fileio import to_json

    return Session(sequence=sequence, settings=json.loads(to_json(asdict(state.settings))), tuning=state.tuning.as_dict(),
                   model=state.model_name, frame=state.frame,
                   bookmarks=[{"frame": b.frame, "note": b.note} for b in state.bookmarks], layers=layers or {},
                   title=title, description=description)
