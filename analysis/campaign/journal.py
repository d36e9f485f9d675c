"""The campaign's journal: every finished trial as one JSON line, written as
it finishes, so that an interrupted campaign keeps what it did and
``--resume`` runs only what is missing.

The file is JSON Lines (one JSON object per line, UTF-8, standard JSON:
NaN and infinities are written as null):

- line 1, the campaign's identity: ``{"journal": "singularity-osc
  campaign", "format": 2, "robot", "seed", "duration", "trials",
  "controllers", "singularity_osc", "drake"}`` (the last two: versions);
- then one line per finished run (a trial index with one controller), in
  the order they finished: ``{"index", "controller", "attempts", "trial":
  {...}}`` (the dict of ``run_trial``), or, for a run that was lost (its
  worker died on every attempt, or the trial function raised),
  ``{"index", "controller", "attempts", "lost": "reason"}``.

Each line is flushed and synced to disk as it is written; a half-written last
line (the writing process was killed) is dropped when the journal is read
and cut off before anything is appended. A run that has a ``trial`` line
is done; a lost one is run again by ``--resume`` (a worker death may have
had an outside cause), and a later line of the same index and controller
replaces it.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import json
import os
from pathlib import Path

import singularity_osc
from singularity_osc.analysis.outputs import json_ready

JOURNAL_KIND = "singularity-osc campaign"
JOURNAL_FORMAT = 2  # 2: runs per controller (1: the paper controller's only)


class JournalError(Exception):
    """A journal that cannot be used: another campaign's, damaged, or one
    that exists when no resume was asked for (``JournalExists``)."""


class JournalExists(JournalError):
    """The journal exists and no resume was asked for (nothing is
    overwritten). Attributes: ``path``, ``done`` (runs done in it),
    ``runs`` (of its campaign: trials x controllers, None if unknown)."""

    def __init__(self, path: Path, done: int, runs: int | None):
        super().__init__(
            f"the journal {path} exists ({done} of {runs} runs done); "
            "resume it, or delete it to start over"
        )
        self.path, self.done, self.runs = path, done, runs


@dataclasses.dataclass(frozen=True)
class CampaignIdentity:
    """What makes two campaigns the same one: the runs are reproducible
    from these (``controllers``: the variants each trial runs with, in
    ``core.osc.VARIANTS`` order; the versions: of this package and of
    Drake)."""

    robot: str
    seed: int
    duration: float
    trials: int
    controllers: tuple[str, ...]
    singularity_osc: str
    drake: str

    @classmethod
    def of(
        cls,
        robot: str,
        seed: int,
        duration: float,
        trials: int,
        controllers: tuple[str, ...],
    ) -> CampaignIdentity:
        """The identity of a campaign run with the installed versions."""
        return cls(
            robot=robot,
            seed=int(seed),
            duration=float(duration),
            trials=int(trials),
            controllers=tuple(controllers),
            singularity_osc=singularity_osc.__version__,
            drake=importlib.metadata.version("drake"),
        )

    @property
    def runs(self) -> int:
        return self.trials * len(self.controllers)

    def _fields(self) -> dict:
        """The fields as JSON has them (lists, not tuples)."""
        return {
            name: list(value) if isinstance(value, tuple) else value
            for name, value in dataclasses.asdict(self).items()
        }

    def header(self) -> dict:
        return {"journal": JOURNAL_KIND, "format": JOURNAL_FORMAT, **self._fields()}

    def differences(self, header: dict) -> list[str]:
        """``"name: X in the journal, Y here"`` for each field where
        ``header`` (a journal's first line) differs from this identity
        (``controllers`` as comma-separated names)."""

        def shown(value):
            if isinstance(value, list):
                return ",".join(map(str, value))
            return repr(value)

        return [
            f"{name}: {shown(header.get(name))} in the journal, {shown(value)} here"
            for name, value in self._fields().items()
            if header.get(name) != value
        ]


@dataclasses.dataclass(frozen=True)
class TrialOutcome:
    """How one run of a campaign (a trial index with one controller) ended.

    Attributes:
        index: the trial's index.
        attempts: the times it was started (more than 1: its worker died
            under it and it was run again).
        trial: the dict of the trial function (``run_trial``); None when the
            run was lost.
        lost: why the run has no result (its worker died on every
            attempt, or the trial function raised); None when it has one.
        controller: the controller variant it ran with.
    """

    index: int
    attempts: int
    trial: dict | None = None
    lost: str | None = None
    controller: str = "paper"

    def __post_init__(self):
        if (self.trial is None) == (self.lost is None):
            raise ValueError("a TrialOutcome has either a trial or a lost reason")

    @property
    def done(self) -> bool:
        return self.trial is not None

    @property
    def key(self) -> tuple[int, str]:
        """``(index, controller)``: the run it is the outcome of."""
        return (self.index, self.controller)

    @property
    def name(self) -> str:
        """``"trial I (controller)"``, as messages name the run."""
        return run_name(self.key)

    def to_json(self) -> dict:
        out = {
            "index": self.index,
            "controller": self.controller,
            "attempts": self.attempts,
        }
        if self.trial is not None:
            out["trial"] = self.trial
        else:
            out["lost"] = self.lost
        return out

    @classmethod
    def from_json(cls, record: dict) -> TrialOutcome:
        controller = record["controller"]
        if not isinstance(controller, str):
            raise ValueError(f"controller {controller!r} is not a name")
        return cls(
            index=int(record["index"]),
            attempts=int(record["attempts"]),
            trial=record.get("trial"),
            lost=record.get("lost"),
            controller=controller,
        )

    def json_line(self) -> str:
        """One line of standard JSON (NaN and infinities as null)."""
        return json.dumps(json_ready(self.to_json()), allow_nan=False)

    def as_journaled(self) -> TrialOutcome:
        """This outcome as it reads back from the journal (NaN -> None,
        tuples -> lists): a resumed campaign and an uninterrupted one hold
        the same values."""
        return TrialOutcome.from_json(json.loads(self.json_line()))


def run_name(key: tuple[int, str]) -> str:
    """``"trial I (controller)"`` of the run ``(index, controller)``."""
    index, controller = key
    return f"trial {index} ({controller})"


@dataclasses.dataclass
class JournalContents:
    """What ``read_journal`` found: the header (None for an empty file), the
    outcome of each run ``(index, controller)`` (a done run wins over a lost
    one), the byte length of its complete records, whether a half-written
    last line was dropped and whether the last record lacks its newline."""

    header: dict | None
    outcomes: dict[tuple[int, str], TrialOutcome]
    valid_bytes: int = 0
    dropped_partial_line: bool = False
    missing_newline: bool = False

    @property
    def done(self) -> int:
        """The number of done runs."""
        return sum(o.done for o in self.outcomes.values())


def _header(record: dict, path: Path) -> dict:
    if record.get("journal") != JOURNAL_KIND:
        raise JournalError(
            f"{path} is not a campaign journal (its first line is not a journal header)"
        )
    if record.get("format") != JOURNAL_FORMAT:
        raise JournalError(
            f"{path} has journal format {record.get('format')!r}; this version "
            f"reads format {JOURNAL_FORMAT}"
        )
    return record


def read_journal(path: Path) -> JournalContents:
    """Reads a journal, tolerating a half-written last line (dropped).

    Raises:
        JournalError: the first line is not a journal header, or a line
            other than the last is not a journal record.
    """
    path = Path(path)
    data = path.read_bytes()
    contents = JournalContents(None, {})
    offset, number = 0, 0
    while offset < len(data):
        number += 1
        end = data.find(b"\n", offset)
        stop = len(data) if end < 0 else end
        last = end < 0 or end + 1 == len(data)
        try:
            record = json.loads(data[offset:stop])
            if not isinstance(record, dict):
                raise ValueError("not a JSON object")
            if contents.header is None:
                contents.header = _header(record, path)
            else:
                outcome = TrialOutcome.from_json(record)
                previous = contents.outcomes.get(outcome.key)
                if previous is None or not previous.done:
                    contents.outcomes[outcome.key] = outcome
        except (ValueError, KeyError, TypeError) as e:
            if not last:
                raise JournalError(
                    f"{path} line {number} is not a journal record ({e})"
                ) from None
            contents.dropped_partial_line = True  # its writer was killed
            break
        # A JSON object is complete only with its closing brace: a line that
        # parses was written whole, even when its newline is missing.
        contents.missing_newline = end < 0
        offset = contents.valid_bytes = stop if end < 0 else end + 1
    return contents


class Journal:
    """An open journal: ``write(outcome)`` appends one line, flushed and
    synced to disk. ``open_journal`` creates or resumes one."""

    def __init__(self, path: Path, file):
        self.path = Path(path)
        self._file = file

    def write(self, outcome: TrialOutcome) -> None:
        self._append(outcome.json_line())

    def _append(self, line: str) -> None:
        self._file.write(line.encode() + b"\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *_) -> None:
        self.close()


def _runs(header: dict | None) -> int | None:
    """The runs of the campaign of a journal's header (None if unknown)."""
    header = header or {}
    trials, controllers = header.get("trials"), header.get("controllers")
    if not isinstance(trials, int) or not isinstance(controllers, list):
        return None
    return trials * len(controllers)


def open_journal(
    path: Path, identity: CampaignIdentity, *, resume: bool
) -> tuple[Journal, JournalContents]:
    """Creates the journal of ``identity`` at ``path`` or, with ``resume``,
    continues the one there (a missing or empty one is started anew).

    Returns the open journal and what it already held (nothing for a new
    one). A half-written last line is cut off before anything is appended.

    Raises:
        JournalExists: ``path`` exists and ``resume`` is false.
        JournalError: the journal is of another campaign (the differing
            fields are named), or it is damaged.
    """
    path = Path(path)
    if path.is_dir():
        raise JournalError(f"the journal {path} is a folder; give a file name")
    exists = path.is_file() and path.stat().st_size > 0
    contents = read_journal(path) if exists else JournalContents(None, {})
    if exists and not resume:
        raise JournalExists(path, contents.done, _runs(contents.header))
    if contents.header is not None:
        differences = identity.differences(contents.header)
        if differences:
            raise JournalError(
                f"the journal {path} is of another campaign: " + "; ".join(differences)
            )
    path.parent.mkdir(parents=True, exist_ok=True)
    file = open(path, "r+b" if exists else "wb")  # closed by Journal.close
    journal = Journal(path, file)
    try:
        file.truncate(contents.valid_bytes)
        file.seek(contents.valid_bytes)
        if contents.header is None:
            journal._append(json.dumps(identity.header()))
        elif contents.missing_newline:
            file.write(b"\n")
        file.flush()
        os.fsync(file.fileno())
    except BaseException:
        file.close()
        raise
    return journal, contents
