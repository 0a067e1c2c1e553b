"""`./nfs replay --check`: recompute each bag's fix and compare it with the NorthFix it recorded.

The regression gate a CI job runs over a folder of recorded fixes: for every bag, the replay (with
the parameters recorded in the bag, unless overridden) must give the recorded azimuth and every
recorded variance term (``variance``, ``variance_noise``, ...) to a relative tolerance (1e-9):

- azimuth: ``|Δ wrapped to ±π| <= tol * max(1 rad, |azimuth|)``;
- each variance term against itself: ``|Δ| <= tol * max(|recorded|, |replayed|)``.

Live and replay feed the same code the same samples (in batches of whatever size: the sums do
not depend on it, core/accumulator.py), so a bag replays to its live fix bit for bit on the
same build. The tolerance is for another build (numpy, BLAS, CPU) than the one that recorded:
the terms' sensitivities are analytic (core.model.rate_sensitivities), so even a term far below
the total (``variance_scale_factor`` of a balanced scheme, ~1e-9 of it) moves by ~1e-12 of
itself when its inputs move by an ulp.

A bag that cannot be read or replayed, or that recorded no NorthFix, fails the gate too.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nfs_ros.errors import NfsError

DEFAULT_TOLERANCE = 1e-9
OK, MISMATCH, ERROR, NO_FIX = "ok", "mismatch", "error", "no-fix"


@dataclass(frozen=True)
class Difference:
    """One compared quantity: recorded and replayed values (rad or rad²) and relative error."""

    recorded: float
    replayed: float
    relative: float

    def within(self, tolerance: float) -> bool:
        """True when the relative error is within ``tolerance`` (NaN never is)."""
        return self.relative <= tolerance


@dataclass(frozen=True)
class CheckResult:
    """The verdict on one bag.

    Attributes:
        bag: the bag's path as given or found.
        status: "ok", "mismatch", "error" (unreadable, no fix possible) or "no-fix" (nothing
            recorded to compare with).
        message: the reason when not ok ("" when ok).
        differences: compared quantity -> Difference ("azimuth", "variance", "variance_noise"...).
        params_source: where the replay's parameters came from.
        seconds: time spent on this bag.
    """

    bag: str
    status: str
    message: str = ""
    differences: dict[str, Difference] = field(default_factory=dict)
    params_source: str = ""
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        """True when the replay reproduced the recorded fix."""
        return self.status == OK

    def worst(self) -> tuple[str, float]:
        """The quantity with the largest relative error, and that error (("", 0) if none)."""
        if not self.differences:
            return "", 0.0
        name = max(self.differences, key=lambda k: _sortable(self.differences[k].relative))
        return name, self.differences[name].relative

    def to_json(self) -> dict[str, Any]:
        """One JSON line of ``--check --json`` (NaN as null)."""
        return {
            "bag": self.bag,
            "status": self.status,
            "message": self.message,
            "params_source": self.params_source,
            "seconds": round(self.seconds, 4),
            "differences": {
                k: {
                    "recorded": _json_number(d.recorded),
                    "replayed": _json_number(d.replayed),
                    "relative": _json_number(d.relative),
                }
                for k, d in self.differences.items()
            },
        }


def _sortable(value: float) -> float:
    return math.inf if math.isnan(value) else value


def _json_number(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _relative(recorded: float, replayed: float, floor: float = 0.0) -> float:
    scale = max(abs(recorded), abs(replayed), floor)
    delta = abs(replayed - recorded)
    if delta == 0.0:
        return 0.0
    return delta / scale if scale > 0.0 else math.inf


def find_bags(paths: Iterable[Path]) -> list[Path]:
    """The bags named by ``paths``: each a bag (directory or .mcap/.db3 file) or a directory
    holding bags at any depth (directories with a metadata.yaml, loose .mcap/.db3 files).

    A path that does not exist is kept, so that it is reported as an error.
    """
    found: list[Path] = []
    for path in paths:
        if not path.is_dir() or _is_bag_dir(path):
            found.append(path)
            continue
        inside = [d for d in sorted(path.rglob("metadata.yaml")) if _is_bag_dir(d.parent)]
        bag_dirs = [m.parent for m in inside]
        found.extend(bag_dirs)
        for file in sorted([*path.rglob("*.mcap"), *path.rglob("*.db3")]):
            if not any(d in file.parents for d in bag_dirs):
                found.append(file)
    return found


def _is_bag_dir(path: Path) -> bool:
    if (path / "metadata.yaml").is_file():
        return True
    return any(path.glob("*.mcap")) or any(path.glob("*.db3"))


def check_bag(
    path: Path,
    *,
    overrides: Mapping[str, Any] | None = None,
    overrides_name: str = "--params",
    latitude_override_deg: float | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
) -> CheckResult:
    """Replay one bag and compare with its recorded NorthFix; never raises for a bad bag."""
    from nfs_ros.bag.reader import read_bag
    from nfs_ros.bag.replay import replay

    start = time.perf_counter()
    try:
        contents = read_bag(path)
        result = replay(
            path,
            contents=contents,
            overrides=overrides,
            overrides_name=overrides_name,
            latitude_override_deg=latitude_override_deg,
        )
    except NfsError as exc:
        return CheckResult(str(path), ERROR, str(exc), seconds=time.perf_counter() - start)
    recorded = result.recorded
    elapsed = time.perf_counter() - start
    if recorded is None:
        return CheckResult(
            str(path), NO_FIX, "the bag recorded no NorthFix to compare with",
            params_source=result.params_source, seconds=elapsed,
        )  # fmt: skip
    delta = math.remainder(result.azimuth - recorded.azimuth, math.tau)
    differences = {
        "azimuth": Difference(
            recorded.azimuth, result.azimuth, _relative(0.0, delta, max(1.0, recorded.azimuth))
        )
    }
    missing: list[str] = []
    for name, value in recorded.variances.items():
        term = name.removeprefix("variance").removeprefix("_")
        replayed = result.fix.variance if not term else result.fix.budget.get(term)
        if replayed is None:
            missing.append(name)
            continue
        relative = _relative(value, replayed)
        differences[name] = Difference(value, replayed, relative)
    bad = [k for k, d in differences.items() if not d.within(tolerance)]
    message = ""
    if bad or missing:
        parts = [f"{k} off by {differences[k].relative:.3g} (relative)" for k in bad]
        parts += [f"{k} not computed by this solver" for k in missing]
        message = "; ".join(parts)
    return CheckResult(
        str(path),
        MISMATCH if message else OK,
        message,
        differences,
        result.params_source,
        time.perf_counter() - start,
    )


def format_row(result: CheckResult, tolerance: float) -> str:
    """One table line: status, worst relative error, time, bag, reason."""
    worst, error = result.worst()
    shown = f"{error:9.2e} {worst:<22}" if worst else f"{'-':>9} {'':<22}"
    line = f"{result.status:<9}{shown}{result.seconds:7.2f}s  {result.bag}"
    if result.message:
        line += f"\n{'':9}{result.message}"
    return line


TABLE_HEADER = f"{'status':<9}{'worst rel':>9} {'quantity':<22}{'time':>8}  bag"


def summary_line(results: list[CheckResult], tolerance: float, seconds: float) -> str:
    """The closing line of the table."""
    counts = {s: sum(r.status == s for r in results) for s in (OK, MISMATCH, ERROR, NO_FIX)}
    shown = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
    return (
        f"{len(results)} bags in {seconds:.1f} s: {shown or 'none'} "
        f"(tolerance {tolerance:g} relative)"
    )


def check_bags(
    bags: Sequence[Path],
    *,
    jobs: int = 1,
    overrides: Mapping[str, Any] | None = None,
    overrides_name: str = "--params",
    latitude_override_deg: float | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
) -> Iterator[CheckResult]:
    """``check_bag`` of every bag, in order; ``jobs`` > 1 spreads them over that many worker
    processes (each checks many bags: no interpreter start per bag)."""
    options = {
        "overrides": overrides,
        "overrides_name": overrides_name,
        "latitude_override_deg": latitude_override_deg,
        "tolerance": tolerance,
    }
    if jobs <= 1 or len(bags) <= 1:
        for bag in bags:
            yield check_bag(bag, **options)  # type: ignore[arg-type]
        return
    import functools
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import nfs_ros.bag.replay  # noqa: F401  (imported once, before the fork: not per worker)

    work = functools.partial(check_bag, **options)  # type: ignore[arg-type]
    context = multiprocessing.get_context("fork")  # the workers inherit the imports
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
        yield from pool.map(work, bags, chunksize=1)
