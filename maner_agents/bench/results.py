"""Results directory of a benchmark run: ``episodes.jsonl``, ``summary.json``, ``run.json``.

Layout of ``DIR``:

``run.json``
    The run specification (suite, policies with their import strings and keyword arguments,
    env configurations, seeds, time limit). A re-run with a different specification in the same
    directory is refused with a message listing what changed (or accepted with ``--extend``).
``episodes.jsonl``
    One JSON object per finished episode, appended as each finishes: the complete line is
    written, flushed and ``fsync``-ed before the next one. A run killed mid-write leaves at most
    one torn last line; :meth:`ResultsDir.load_records` ignores it and
    :meth:`ResultsDir.repair` truncates it before appending again, so resuming never produces a
    corrupt or duplicated record.
``summary.json``
    Written atomically (temporary file in ``DIR`` + ``os.replace``).

Episode records are keyed by ``(policy, config_key, seed)``; if a key appears twice (a retried
episode) the last record wins. A complete line that is a JSON object but lacks one of these keys
(or has a non-integer seed), and a ``run.json`` or ``summary.json`` that is not a JSON object,
raise :class:`ResultsFileError` naming the file and line: such a file was not written by this
module, and guessing what it meant could silently re-run or drop episodes.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "EPISODE_FIELDS",
    "KEY_FIELDS",
    "ResultsDir",
    "ResultsFileError",
    "SpecMismatchError",
    "atomic_write_json",
    "atomic_write_text",
    "episode_key",
    "plain_values",
    "read_jsonl",
    "read_records",
]

#: Fields every episode record has (the DESIGN.md "Benchmark results" contract plus extras).
EPISODE_FIELDS: tuple[str, ...] = (
    "policy", "n_agents", "n_objects", "task", "seed", "episode_index", "config_key",
    "placed", "n_targets", "success", "distance_m", "completion_time_s", "inference_time_s",
    "inference_wall_s", "steps", "failure_reason",
)


#: Fields that identify an episode record (:func:`episode_key`).
KEY_FIELDS: tuple[str, ...] = ("policy", "config_key", "seed")


class SpecMismatchError(RuntimeError):
    """``DIR/run.json`` describes a different run than the one requested."""


class ResultsFileError(ValueError):
    """A file of a results directory is malformed; the message names the file (and line)."""


def episode_key(record: Mapping[str, Any]) -> tuple[str, str, int]:
    """Identity of an episode: ``(policy, config_key, seed)``."""
    return (str(record["policy"]), str(record["config_key"]), int(record["seed"]))


def _to_jsonable(value: Any) -> Any:
    """Plain Python values; NaN/inf floats become ``None`` (strict JSON)."""
    if isinstance(value, dict):
        return {str(k): _to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_to_jsonable(v) for v in value]
    if hasattr(value, "item") and callable(value.item) and not isinstance(value, str):
        try:
            value = value.item()
        except (TypeError, ValueError):
            value = value.tolist()
            return _to_jsonable(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def plain_values(value: Any) -> Any:
    """``value`` with numpy arrays and scalars as lists / Python numbers and mappings as
    ``str``-keyed dicts (the form episode records hold; :func:`dumps` then writes strict
    JSON)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Mapping):
        return {str(k): plain_values(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain_values(v) for v in value]
    return value


def dumps(obj: Any, indent: int | None = None) -> str:
    """Strict JSON (no NaN), numpy scalars converted."""
    return json.dumps(_to_jsonable(obj), allow_nan=False, indent=indent,
                      sort_keys=indent is not None)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically: temp file in the same directory, fsync, replace.

    The file gets ``path``'s mode when it exists, else ``0o644`` (``mkstemp`` alone would leave
    results readable by their owner only)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        mode = path.stat().st_mode & 0o777
    except FileNotFoundError:
        mode = 0o644
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            os.fchmod(fh.fileno(), mode)
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """:func:`atomic_write_text` of ``obj`` as indented strict JSON."""
    atomic_write_text(path, dumps(obj, indent=2) + "\n")


def read_jsonl(path: str | os.PathLike[str]) -> tuple[list[dict[str, Any]], int]:
    """Parse a JSON-lines file written by :class:`ResultsDir`.

    Returns
    -------
    records : list of dict
        Every complete, parseable line in order.
    good_bytes : int
        Length of the valid prefix (everything up to and including the last good newline);
        a torn tail beyond it is ignored.

    Warns
    -----
    RuntimeWarning
        For an unparseable line in the middle of the file (skipped).
    """
    numbered, good = _read_numbered(Path(path))
    return [r for _, r in numbered], good


def read_records(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """:func:`read_jsonl` of an ``episodes.jsonl``, every record checked to be keyable.

    Raises
    ------
    ResultsFileError
        A line lacks one of :data:`KEY_FIELDS` or has a seed that is not an integer; the
        message names the file and the line number.
    """
    path = Path(path)
    numbered, _ = _read_numbered(path)
    for lineno, record in numbered:
        missing = [k for k in KEY_FIELDS if k not in record]
        if missing:
            raise ResultsFileError(
                f"{path}:{lineno}: episode record lacks the key(s) {missing} (every line needs "
                f"{list(KEY_FIELDS)}); remove or fix that line"
            )
        seed = record["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ResultsFileError(f"{path}:{lineno}: episode record has seed {seed!r}, "
                                   f"expected an integer; remove or fix that line")
    return [r for _, r in numbered]


def _read_numbered(path: Path) -> tuple[list[tuple[int, dict[str, Any]]], int]:
    """The parseable JSON-object lines of ``path`` with their 1-based line numbers, and the
    length of the valid prefix (see :func:`read_jsonl`)."""
    if not path.exists():
        return [], 0
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ResultsFileError(f"{path}: cannot be read: {exc}") from None
    records: list[tuple[int, dict[str, Any]]] = []
    good = 0
    pos = 0
    lineno = 0
    while pos < len(data):
        end = data.find(b"\n", pos)
        if end < 0:  # no newline: a torn last line from an interrupted write
            break
        lineno += 1
        line = data[pos:end].strip()
        pos = end + 1
        if not line:
            good = pos
            continue
        try:
            obj = json.loads(line)
            if not isinstance(obj, dict):
                raise ValueError("not a JSON object")
        except ValueError as exc:
            if pos >= len(data):  # torn (partly overwritten) last line
                break
            warnings.warn(f"{path}:{lineno}: skipping unparseable line ({exc})",
                          RuntimeWarning, stacklevel=3)
            good = pos
            continue
        records.append((lineno, obj))
        good = pos
    return records, good


def read_json_object(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a JSON file that must hold one object (``run.json``, ``summary.json``).

    Raises
    ------
    ResultsFileError
        The file cannot be read, is not valid JSON (truncated, edited) or not an object; the
        message names the file, and the line and column of a parse error.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ResultsFileError(f"{path}: cannot be read: {exc}") from None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ResultsFileError(
            f"{path}:{exc.lineno}:{exc.colno}: not valid JSON ({exc.msg}); the file is "
            f"truncated or was edited - restore it or use a new results directory"
        ) from None
    if not isinstance(obj, dict):
        raise ResultsFileError(f"{path}: expected a JSON object, got {type(obj).__name__}")
    return obj


class ResultsDir:
    """The files of one results directory (see module docstring).

    Parameters
    ----------
    path : str or PathLike
        The directory (created on first write).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    @property
    def episodes_path(self) -> Path:
        """``DIR/episodes.jsonl``."""
        return self.path / "episodes.jsonl"

    @property
    def summary_path(self) -> Path:
        """``DIR/summary.json``."""
        return self.path / "summary.json"

    @property
    def run_path(self) -> Path:
        """``DIR/run.json``."""
        return self.path / "run.json"

    # -- episode records ---------------------------------------------------------------------
    def load_records(self) -> list[dict[str, Any]]:
        """All episode records, de-duplicated by :func:`episode_key` (last wins, first order)."""
        return dedupe(read_records(self.episodes_path))

    def finished_keys(self) -> set[tuple[str, str, int]]:
        """Keys of the episodes already recorded."""
        return {episode_key(r) for r in self.load_records()}

    def repair(self) -> int:
        """Truncate a torn tail of ``episodes.jsonl``; returns the number of bytes removed."""
        path = self.episodes_path
        if not path.exists():
            return 0
        _, good = read_jsonl(path)
        size = path.stat().st_size
        if good < size:
            with open(path, "r+b") as fh:
                fh.truncate(good)
                fh.flush()
                os.fsync(fh.fileno())
        return size - good

    def append(self, record: Mapping[str, Any]) -> None:
        """Append one record as a complete line, flushed and fsync-ed."""
        line = dumps(record)
        if "\n" in line:
            raise ValueError("a JSON record must not contain a raw newline")
        self.path.mkdir(parents=True, exist_ok=True)
        with open(self.episodes_path, "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    # -- run specification -------------------------------------------------------------------
    def load_spec(self) -> dict[str, Any] | None:
        """The stored run specification, or ``None``."""
        if not self.run_path.exists():
            return None
        return read_json_object(self.run_path)

    def check_spec(self, spec: Mapping[str, Any], *, extend: bool = False) -> None:
        """Store ``spec`` in ``run.json``, or check it matches the stored one.

        Parameters
        ----------
        spec : mapping
            JSON-safe run specification.
        extend : bool
            Accept a different specification (new policies, configs or episodes) and replace
            ``run.json``; already recorded episodes are kept and skipped.

        Raises
        ------
        SpecMismatchError
            The stored specification differs and ``extend`` is False; the message lists the
            differing fields.
        """
        spec = json.loads(dumps(spec))  # normalise (tuples -> lists, numpy -> python)
        old = self.load_spec()
        if old is not None and _comparable(old) != _comparable(spec) and not extend:
            diffs = [
                f"  {key}: {old.get(key)!r} (stored) -> {spec.get(key)!r} (requested)"
                for key in sorted(set(old) | set(spec))
                if key not in _IGNORED_SPEC_KEYS and old.get(key) != spec.get(key)
            ]
            raise SpecMismatchError(
                f"{self.path} holds results of a different run specification:\n"
                + "\n".join(diffs)
                + "\nUse a new --out directory, or pass --extend to add the new episodes to it."
            )
        if old is None or _comparable(old) != _comparable(spec) or old != spec:
            atomic_write_json(self.run_path, spec)

    # -- summary -----------------------------------------------------------------------------
    def write_summary(self, summary: Mapping[str, Any]) -> None:
        """Write ``summary.json`` atomically."""
        atomic_write_json(self.summary_path, summary)

    def load_summary(self) -> dict[str, Any]:
        """Read ``summary.json`` (:class:`ResultsFileError` naming it when malformed)."""
        return read_json_object(self.summary_path)


#: run.json keys that do not define the episodes (may change between resumes).
_IGNORED_SPEC_KEYS = frozenset({"version", "backend", "workers", "created"})


def _comparable(spec: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in spec.items() if k not in _IGNORED_SPEC_KEYS}


def dedupe(records: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """De-duplicate records by :func:`episode_key`: last record wins, first-seen order kept."""
    out: dict[tuple[str, str, int], dict[str, Any]] = {}
    for r in records:
        out[episode_key(r)] = dict(r)
    return list(out.values())
