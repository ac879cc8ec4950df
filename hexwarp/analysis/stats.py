"""Success rates per (method, terrain type, difficulty level) with Wilson intervals.

Evaluation episodes are few per cell (tens), and success rates sit near 0 or 1 on
easy/hard levels, where the normal-approximation interval collapses or leaves
[0, 1]; the Wilson score interval stays inside [0, 1] and keeps its coverage there.

The per-episode records CSV (``method, terrain_type, level, success``) is the
contract between the simulator-driven evaluation and the plotting here: whoever
runs episodes writes it with :func:`write_success_records_csv`, and
``hexwarp eval success --csv`` re-plots it.
"""

from __future__ import annotations

import csv
import gzip
import io
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from statistics import NormalDist
from typing import Any, TextIO

import numpy as np

from hexwarp.envs.energy import THROWN_ENERGY_J_PER_KG
from hexwarp.files import atomic_write

TERRAIN_TYPES: tuple[str, ...] = ("waves", "slopes", "random_uniform")
METHODS: tuple[str, ...] = ("cpg", "cpg_rl", "foot_rl")


def _z_score(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    return NormalDist().inv_cdf(0.5 + confidence / 2.0)


def wilson_interval(
    successes: int | np.ndarray, n: int | np.ndarray, confidence: float = 0.95
) -> tuple[Any, Any]:
    """Wilson score interval for a binomial proportion, elementwise over arrays.

    Returns ``(lo, hi)``: floats for scalar inputs, arrays (broadcast shape) otherwise.
    For ``n == 0`` there is no information, so the interval is the whole range
    ``(0.0, 1.0)`` (not nan), which plots as "unknown" and never breaks error bars.
    The bounds are exactly 0 at ``successes == 0`` and exactly 1 at ``successes == n``.
    """
    k = np.asarray(successes, dtype=np.float64)
    total = np.asarray(n, dtype=np.float64)
    if np.any(total < 0) or np.any(k < 0) or np.any(k > total):
        raise ValueError("need 0 <= successes <= n")
    z = _z_score(confidence)
    z2 = z * z
    safe_total = np.where(total > 0, total, 1.0)
    p = k / safe_total
    denominator = 1.0 + z2 / safe_total
    center = (p + z2 / (2.0 * safe_total)) / denominator
    half_width = z * np.sqrt(p * (1.0 - p) / safe_total + z2 / (4.0 * safe_total**2)) / denominator
    lo = np.where(k == 0, 0.0, np.clip(center - half_width, 0.0, 1.0))
    hi = np.where(k == total, 1.0, np.clip(center + half_width, 0.0, 1.0))
    lo = np.where(total == 0, 0.0, lo)
    hi = np.where(total == 0, 1.0, hi)
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi


@dataclass(frozen=True)
class SuccessRecord:
    """Outcome of one evaluation episode."""

    method: str
    terrain_type: str
    level: int
    success: bool
    outcome: str = ""  # how it ended where known (success, fell, stalled, thrown): a failure says why


@dataclass(frozen=True)
class SuccessCell:
    """Aggregate of the episodes of one (method, terrain type, level)."""

    method: str
    terrain_type: str
    level: int
    successes: int
    n: int
    rate: float
    ci_lo: float
    ci_hi: float


RecordLike = SuccessRecord | Mapping[str, Any] | Sequence[Any]
RECORD_COLUMNS = ("method", "terrain_type", "level", "success")
OUTCOME_COLUMN = "outcome"
"""Optional fifth column of the records CSV: written by success-eval, empty where unknown."""
TABLE_COLUMNS = ("method", "terrain_type", "level", "successes", "n", "rate", "ci_lo", "ci_hi")

_TRUE_STRINGS = {"1", "true", "yes", "y", "t"}
_FALSE_STRINGS = {"0", "false", "no", "n", "f"}


def parse_success(value: Any) -> bool:
    """Read a success flag from bool/int or a CSV string such as "1", "True", "false"."""
    if isinstance(value, str):
        text = value.strip().lower()
        if text in _TRUE_STRINGS:
            return True
        if text in _FALSE_STRINGS:
            return False
        raise ValueError(f"cannot read success flag {value!r}")
    return bool(value)


def as_record(row: RecordLike) -> SuccessRecord:
    """Accept a SuccessRecord, a mapping with RECORD_COLUMNS keys (and optionally OUTCOME_COLUMN),
    or a 4- or 5-sequence in that order."""
    if isinstance(row, SuccessRecord):
        return row
    if isinstance(row, Mapping):
        fields = [row[name] for name in RECORD_COLUMNS] + [row.get(OUTCOME_COLUMN) or ""]
    else:
        fields = list(row)
        if len(fields) not in (len(RECORD_COLUMNS), len(RECORD_COLUMNS) + 1):
            raise ValueError(f"record {row!r} must have fields {RECORD_COLUMNS} (and optionally {OUTCOME_COLUMN!r})")
        fields += [""] * (len(RECORD_COLUMNS) + 1 - len(fields))
    method, terrain_type, level, success, outcome = fields
    return SuccessRecord(str(method), str(terrain_type), int(level), parse_success(success), str(outcome))


def success_table(records: Iterable[RecordLike], confidence: float = 0.95) -> list[SuccessCell]:
    """Count successes per (method, terrain type, level), with rate and Wilson CI.

    Cells come back sorted by (method, terrain type, level); only cells with at
    least one episode exist, so every rate is defined.
    """
    counts: dict[tuple[str, str, int], list[int]] = {}
    for row in records:
        record = as_record(row)
        cell = counts.setdefault((record.method, record.terrain_type, record.level), [0, 0])
        cell[0] += int(record.success)
        cell[1] += 1
    keys = sorted(counts)
    successes = np.array([counts[key][0] for key in keys], dtype=np.int64)
    totals = np.array([counts[key][1] for key in keys], dtype=np.int64)
    lo, hi = wilson_interval(successes, totals, confidence) if keys else (np.empty(0), np.empty(0))
    return [
        SuccessCell(
            method=method,
            terrain_type=terrain_type,
            level=level,
            successes=int(k),
            n=int(total),
            rate=float(k / total),
            ci_lo=float(low),
            ci_hi=float(high),
        )
        for (method, terrain_type, level), k, total, low, high in zip(keys, successes, totals, lo, hi, strict=True)
    ]


@contextmanager
def open_csv(path: str | Path, mode: str = "r") -> Iterator[TextIO]:
    """A CSV file opened as text for `csv`, closed on exit; a name ending in .gz is gzip-compressed.

    Written gzip files carry no timestamp, so the same table gives the same bytes (diffable in git).
    """
    path = Path(path)
    if mode not in ("r", "w"):
        raise ValueError(f"mode must be 'r' or 'w', got {mode!r}")

    def opened(file_mode: str, **kwargs: Any):
        """A written table goes through a temp file renamed when complete: never half a table under its name."""
        return atomic_write(path, file_mode, **kwargs) if mode == "w" else path.open(file_mode, **kwargs)

    if path.suffix != ".gz":
        with opened(mode, newline="") as handle:
            yield handle
        return
    # GzipFile leaves a file object it was given open, so each layer is closed here, the text first
    with (opened(mode + "b") as raw,
          gzip.GzipFile(filename="", fileobj=raw, mode=mode + "b", mtime=0) as packed,
          io.TextIOWrapper(packed, encoding="utf-8", newline="") as text):
        yield text


def write_csv(path: str | Path, header: Sequence[str], rows: Iterable[Sequence]) -> Path:
    """One header line then the rows; the parent folder is created (gzip-compressed if PATH ends in .gz)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open_csv(path, "w") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)
    return path


def write_success_csv(path: str | Path, table: Iterable[SuccessCell]) -> None:
    """Write the aggregated success table, one row per cell (TABLE_COLUMNS)."""
    write_csv(path, TABLE_COLUMNS, ((c.method, c.terrain_type, c.level, c.successes, c.n, repr(c.rate),
                                     repr(c.ci_lo), repr(c.ci_hi)) for c in table))


def write_success_records_csv(path: str | Path, records: Iterable[RecordLike]) -> None:
    """Write per-episode records (RECORD_COLUMNS and OUTCOME_COLUMN); the evaluation's output format."""
    write_csv(path, (*RECORD_COLUMNS, OUTCOME_COLUMN), ((r.method, r.terrain_type, r.level, int(r.success), r.outcome)
                                                        for r in map(as_record, records)))


def read_success_records_csv(path: str | Path) -> list[SuccessRecord]:
    """Read per-episode records; the header must name RECORD_COLUMNS (OUTCOME_COLUMN is read where present,
    other columns are ignored)."""
    with open_csv(path) as handle:
        reader = csv.DictReader(handle)
        missing = [name for name in RECORD_COLUMNS if name not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: missing column(s) {missing}; expected {RECORD_COLUMNS}")
        return [as_record(row) for row in reader]


AIRBORNE_HEIGHT_M = 0.6
"""A base this high above the highest ground within its footprint had left its feet (it stands ~0.2 m high
and spawns ~0.33 m high): the robot was thrown, or tumbled down a face or bounced on its own. Which of the
two, the energy audit says (hexwarp.envs.energy). Either is a failure, named in the episodes CSV's
`outcome` column, never left out: dropping it would raise the rate of exactly the cells where it happens."""
OUTCOMES = ("success", "fell", "tumbled", "stalled", "thrown")
"""How an episode ended, as the episodes CSV's `outcome` column names it (only `success` is one)."""
ENERGY_COLUMN = "max_energy_gain_j_per_kg"
"""The episodes CSV's column of the energy audit (absent in CSVs written before it)."""
EPISODE_SCORE_COLUMNS = ("method", "terrain_type", "level", "success", "distance_m", "max_height_m")


def min_walk_distance(min_progress: float, slowest_speed: float, seconds: float) -> float:
    """Metres a robot must cover to count as walking: `min_progress` of what the slowest command asks.

    Without it a robot that stands still, or is stuck against a face, for the whole episode "succeeds"
    (no base contact). The distance is the straight line from the spawn, so the yaw-rate command
    (±0.1 rad/s bends a 20 s path to a chord of >= 0.84 of its length) must stay inside the margin."""
    if not 0.0 <= min_progress <= 1.0:
        raise ValueError(f"min_progress must lie in [0, 1], got {min_progress}")
    return float(min_progress * max(slowest_speed, 0.0) * seconds)


def is_thrown(max_height_m: float, max_energy_gain: float = math.nan) -> bool:
    """The contacts threw the robot: in some policy step it gained more than THROWN_ENERGY_J_PER_KG that its
    joints did not supply. Without an audit (nan: an episodes CSV written before it) the old rule stands:
    the base rose above AIRBORNE_HEIGHT_M, which also calls a tumble down a steep face thrown."""
    if math.isnan(max_energy_gain):
        return max_height_m > AIRBORNE_HEIGHT_M
    return max_energy_gain > THROWN_ENERGY_J_PER_KG


def episode_outcome(no_fall: bool, distance_m: float, max_height_m: float, min_distance_m: float,
                    max_energy_gain: float = math.nan) -> str:
    """One of OUTCOMES. thrown (the contacts' doing) wins over tumbled (the base left its feet on the robot's
    own energy: down a face, or a bounce), which wins over a fall that followed it; only success is one."""
    if is_thrown(max_height_m, max_energy_gain):
        return "thrown"
    if max_height_m > AIRBORNE_HEIGHT_M:
        return "tumbled"
    if not no_fall:
        return "fell"
    return "success" if distance_m >= min_distance_m else "stalled"


def read_episodes_as_records(path: str | Path, min_distance_m: float) -> tuple[list[SuccessRecord], int, int]:
    """Re-score a success-eval episodes CSV with a walking distance: (records, thrown, stalled).

    Thrown, tumbled and stalled episodes (no fall, less than `min_distance_m` covered) all count as
    failures; the counts say how many were thrown and stalled. With `min_distance_m` 0 this gives back
    the records CSV."""
    records, thrown, stalled = [], 0, 0
    with open_csv(path) as handle:
        reader = csv.DictReader(handle)
        missing = [name for name in EPISODE_SCORE_COLUMNS if name not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: missing column(s) {missing}; expected an episodes CSV with {EPISODE_SCORE_COLUMNS}")
        for row in reader:
            no_fall, distance = parse_success(row["success"]), float(row["distance_m"])
            height = float(row["max_height_m"])
            gain = float(row.get(ENERGY_COLUMN) or math.nan)
            outcome = episode_outcome(no_fall, distance, height, min_distance_m, gain)
            success = outcome == "success"
            thrown += outcome == "thrown"
            stalled += outcome == "stalled"
            records.append(SuccessRecord(row["method"], row["terrain_type"], int(row["level"]), success, outcome))
    return records, thrown, stalled


@dataclass(frozen=True)
class LevelSummary:
    """How far up the difficulty levels one method keeps walking on one terrain type."""

    method: str
    terrain_type: str
    highest_level: int  # highest L with rate >= min_rate on every evaluated level up to L; -1 if the lowest fails
    highest_any: int  # highest level with rate >= min_rate anywhere; -1 if none
    mean_rate: float  # success rate pooled over all the type's evaluated episodes
    n: int


SUMMARY_COLUMNS = ("method", "terrain_type", "min_rate", "highest_level", "highest_any", "mean_rate", "n")


def level_summary(table: Iterable[SuccessCell], min_rate: float = 0.8) -> list[LevelSummary]:
    """Per (method, terrain type): the levels it keeps walking at (rate >= min_rate).

    `highest_level` counts up from the lowest evaluated level (0 unless `--levels` starts higher, as a
    stress test of levels 5-9 does) and stops at the first level below min_rate or at a gap in the
    evaluated levels, so one lucky hard level cannot hide a failure on an easier one; `highest_any` is
    reported beside it.
    """
    if not 0.0 < min_rate <= 1.0:
        raise ValueError(f"min_rate must be in (0, 1], got {min_rate}")
    groups: dict[tuple[str, str], dict[int, SuccessCell]] = {}
    for cell in table:
        groups.setdefault((cell.method, cell.terrain_type), {})[cell.level] = cell
    out = []
    for (method, terrain_type), cells in sorted(groups.items()):
        highest, level = -1, min(cells)
        while level in cells and cells[level].rate >= min_rate:
            highest, level = level, level + 1
        passing = [level for level, cell in cells.items() if cell.rate >= min_rate]
        successes = sum(c.successes for c in cells.values())
        n = sum(c.n for c in cells.values())
        out.append(LevelSummary(method, terrain_type, highest, max(passing, default=-1), successes / n, n))
    return out


def write_level_summary(path: str | Path, summary: Iterable[LevelSummary], min_rate: float) -> Path:
    return write_csv(path, SUMMARY_COLUMNS, ((s.method, s.terrain_type, min_rate, s.highest_level, s.highest_any,
                                              repr(s.mean_rate), s.n) for s in summary))


def format_level_summary(summary: Iterable[LevelSummary], min_rate: float) -> str:
    lines = [f"highest level walked (success rate >= {min_rate:.0%} on it and on every easier evaluated level):"]
    for s in summary:
        lines.append(f"  {s.method:<16} {s.terrain_type:<15} level {s.highest_level:>2} "
                     f"(any level: {s.highest_any:>2}), pooled success {s.mean_rate:.1%} of {s.n}")
    return "\n".join(lines)


def report_level_summary(prefix: str | Path, table: Iterable[SuccessCell], min_rate: float) -> Path:
    """Print the level summary and write it to PREFIX_levels.csv (both success commands call this)."""
    prefix = Path(prefix)
    summary = level_summary(table, min_rate)
    print(format_level_summary(summary, min_rate))
    return write_level_summary(prefix.with_name(prefix.name + "_levels.csv"), summary, min_rate)
