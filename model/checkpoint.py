"""Checkpoints: a network's state dict (`NAME.pt`, read with weights_only=True) and a JSON beside it
(`NAME.json`) of everything needed to use it. Every value that using a checkpoint reads is checked on
loading, so that anything wrong with either file is one InputError naming it; checkpoints written by
earlier versions (model/shipped/*.pt among them) load as they always have."""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import torch

from model.networks import ACTIVATIONS, ARCHITECTURES, build
from model.settings import BASES, FORMS, LOSSES, Trained, TrainSettings, check_form
from model.windows import CONTEXT_WIDTHS, ENCODINGS, Normaliser, input_width
from slam.core.checks import is_int, is_number, quoted
from slam.core.errors import InputError
from slam.io.formats import read_json
from slam.io.outputs import OutputKind, atomic_output_file, atomic_write_text, register_output, starts_with

# A checkpoint's state dict as torch.save writes it: a zip archive whose records include data.pkl.
CHECKPOINT = register_output(OutputKind("checkpoint", "a checkpoint", recognise=starts_with(b"PK\x03\x04", b"/data.pkl"),
                                        is_file=True))


def save_checkpoint(trained: Trained, path: Path, extra: dict | None = None) -> None:
    """The state dict and a JSON of everything needed to use it (`extra` added to it), each moved
    into place only when complete."""
    # torch names the archive's records after the file it writes (the partial sibling's name up to
    # its last suffix: `.NAME.pt`), as it always has here, so that the same network gives the same bytes.
    with atomic_output_file(path, CHECKPOINT) as partial:
        torch.save(trained.model.state_dict(), partial)
    meta = {"settings": asdict(trained.settings), "normaliser": trained.normaliser.as_dict(), **trained.metadata,
            "history": trained.history, **(extra or {})}
    atomic_write_text(path.with_suffix(".json"), json.dumps(meta, indent=1) + "\n")


def load_checkpoint(path: str | Path) -> Trained:
    """A checkpoint (`path`, a state dict) and its metadata (the .json beside it); anything wrong with
    either is one InputError naming the file."""
    path = Path(path)
    meta_path = path.with_suffix(".json")
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    if not meta_path.is_file():
        raise InputError(f"{meta_path}: the checkpoint's metadata (window, normalisation) is missing")
    meta = read_json(meta_path)
    settings, norm = _checkpoint_metadata(meta, meta_path)
    try:
        model = build(settings.architecture, settings.window, input_width(settings.context), **settings.overrides)
    except (TypeError, ValueError, KeyError, RuntimeError) as e:
        raise InputError(f"{meta_path}: its \"settings\" do not make a {settings.architecture} network "
                         f"({_first_line(e)})") from None
    # torch warns before some of its errors (e.g. on a TorchScript archive): kept back, so that a refused
    # checkpoint gives one line, and shown as usual when the checkpoint loads.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:  # a file that is not a torch checkpoint, or a damaged one
            raise InputError(f"{path}: not a readable checkpoint ({type(e).__name__}: {_first_line(e)}); expected a "
                             "state dict saved by slamscope") from None
    for w in caught:
        warnings.warn(w.message, w.category, stacklevel=2)
    try:
        model.load_state_dict(state)
    except (RuntimeError, TypeError, AttributeError, KeyError, ValueError) as e:
        arch = settings.architecture
        raise InputError(f"{path}: does not fit a {arch} network of window {settings.window} ({_first_line(e)})") from None
    return Trained(model, settings, norm, meta.get("history", []), meta)


def _first_line(e: BaseException) -> str:
    """The first sentence of a library's message (torch's run to paragraphs)."""
    text = str(e).strip()
    return text.splitlines()[0].split(". ")[0][:160] if text else type(e).__name__


# Generous bounds on a checkpoint's sizes (the paper's search tops out at 512 units and windows of 90):
# a damaged file must not make a network that exhausts memory.
MAX_WINDOW, MAX_UNITS, MAX_LAYERS, MAX_HEAD = 1000, 2048, 8, 8


# What each network override (model.networks.RecurrentRegressor's arguments) may be: a test and its words.
OVERRIDES = {
    "units": (lambda v: is_int(v) and 1 <= v <= MAX_UNITS, f"an integer 1-{MAX_UNITS}"),
    "layers": (lambda v: is_int(v) and 1 <= v <= MAX_LAYERS, f"an integer 1-{MAX_LAYERS}"),
    "head": (lambda v: isinstance(v, list | tuple) and len(v) <= MAX_HEAD and all(is_int(w) and 1 <= w <= MAX_UNITS for w in v),
             f"a list of at most {MAX_HEAD} integers 1-{MAX_UNITS}"),
    "dropout": (lambda v: is_number(v) and 0.0 <= v < 1.0, "a number in [0, 1)"),
    "bidirectional": (lambda v: isinstance(v, bool), "true or false"),
    "activation": (lambda v: v in ACTIVATIONS, f"one of {', '.join(ACTIVATIONS)}"),
}


# The error for a metadata value: bad(key, what it must be, what was found).
Refusal = Callable[[str, str, object], InputError]


def _checkpoint_metadata(meta: object, where: Path) -> tuple[TrainSettings, Normaliser]:
    """The TrainSettings and Normaliser of a checkpoint's metadata, every value that using it reads checked."""

    def bad(key: str, expected: str, found: object) -> InputError:
        return InputError(f"{where}: {key} must be {expected}, found {quoted(found)}")

    if not isinstance(meta, dict) or not isinstance(meta.get("settings"), dict):
        raise InputError(f"{where}: no \"settings\" object; expected the checkpoint's metadata as save_checkpoint "
                         "writes it (settings, normaliser)")
    settings = _checked_settings(meta["settings"], bad)
    try:
        check_form(settings)
    except InputError as e:
        raise InputError(f"{where}: {e}") from None
    return settings, _checked_normaliser(meta.get("normaliser"), input_width(settings.context), bad)


def _checked_settings(s: dict, bad: Refusal) -> TrainSettings:
    """The "settings" object as TrainSettings (keys it does not know left out), each value checked;
    `bad(key, expected, found)` makes the error."""
    defaults = TrainSettings()
    context = s.get("context", [])
    known = isinstance(context, list) and all(c in CONTEXT_WIDTHS for c in context)
    calibration_rows = 1 + (input_width(context) if known else 3)  # the motion (and context) channels and a constant
    checks = {
        "architecture": (lambda v: v in ARCHITECTURES, f"one of {', '.join(ARCHITECTURES)}"),
        "window": (lambda v: is_int(v) and 1 <= v <= MAX_WINDOW, f"an integer 1-{MAX_WINDOW}"),
        "encoding": (lambda v: v in ENCODINGS, f"one of {', '.join(ENCODINGS)}"),
        "form": (lambda v: v in FORMS, f"one of {', '.join(FORMS)}"),
        "loss": (lambda v: v in LOSSES, f"one of {', '.join(LOSSES)}"),
        "base": (lambda v: v in BASES, f"one of {', '.join(BASES)}"),
        "calibration": (lambda v: v is None or (isinstance(v, list) and len(v) == calibration_rows and all(
            isinstance(r, list) and len(r) == 3 and all(is_number(x) for x in r) for r in v)),
            f"null or {calibration_rows} rows of 3 numbers"),
        "chunk": (lambda v: is_int(v) and v >= 1, "a whole number of steps, 1 or more"),
        "gain": (lambda v: is_number(v) and 0.0 <= v <= 1.0, "a number 0-1"),
        "overrides": (lambda v: isinstance(v, dict), "an object"),
        "context": (lambda v: isinstance(v, list) and all(c in CONTEXT_WIDTHS for c in v),
                    f"a list of some of {', '.join(CONTEXT_WIDTHS)}"),
    }
    for key, (ok, expected) in checks.items():
        if not ok(s.get(key, getattr(defaults, key))):
            raise bad(f"settings.{key}", expected, s[key])
    for key, value in s.get("overrides", {}).items():
        if key not in OVERRIDES:
            raise bad("settings.overrides", f"some of {', '.join(OVERRIDES)}", key)
        ok, expected = OVERRIDES[key]
        if not ok(value):
            raise bad(f"settings.overrides.{key}", expected, value)
    return TrainSettings(**{k: v for k, v in s.items() if k in TrainSettings.__dataclass_fields__})


def _checked_normaliser(norm: object, width: int, bad: Refusal) -> Normaliser:
    """The "normaliser" object of a network reading `width` channels, its limits checked."""
    limits = [norm.get(k) if isinstance(norm, dict) else None for k in ("lo", "hi")]
    if not all(isinstance(v, list) and len(v) == width and all(is_number(x) for x in v) for v in limits):
        raise bad("normaliser", f'an object {{"lo": [{width} numbers], "hi": [{width} numbers]}}', norm)
    if not all(hi > lo for lo, hi in zip(*limits, strict=True)):
        raise bad("normaliser", "hi above lo in each input channel", norm)
    targets = [norm.get(k) for k in ("target_lo", "target_hi")]
    if targets != [None, None]:
        if not all(isinstance(v, list) and len(v) == 3 and all(is_number(x) for x in v) for v in targets):
            raise bad("normaliser", 'target_lo and target_hi as [3 numbers] each', norm)
        if not all(hi > lo for lo, hi in zip(*targets, strict=True)):
            raise bad("normaliser", "target_hi above target_lo in each of x, y and theta", norm)
    return Normaliser.from_dict(norm)
