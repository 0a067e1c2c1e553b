"""`./nfs bench demand`: accuracy on demand, the time to a σ target against the Cramér–Rao minimum.

Each fix runs the orchestrator's own decisions (core.demand.DemandPlanner: coarse stops, fine
legs re-planned from the heading so far, the predicted σ looked at every CHECK_PERIOD s of
measuring, as nfs_ros/orchestration/on_demand.py does live) over the physics world
(sim.physics.FixRun, sample by sample, one run per fix, on the simulated clock, moves at the
stage of `./nfs bench accuracy`; the table is already at the first position). The recording goes
chunk by chunk into the orchestrator's own segmenter (core.segmenter.DwellSegmenter, settling
from the data after each move, as live and replay): the planner sees its dwells, and the fix is
solved from them. Nothing here uses the estimator's measurement model.

Per target σ (KVH grade at 45° latitude, headings drawn uniformly):
- the issue's quantity T = wall time − motion (the first sample to the stop, less the time the
  table moves: measuring, settling and what the segmenter drops count) against
  T_min = (N/(Ω_h σ))², the Cramér–Rao minimum of the best schedule (axis east-west all the
  time; THEORY.md); target T ≤ 1.25·T_min, i.e. wall time ≤ 1.25·T_min + motion; beside it the
  measuring time alone, and for the all-sources rows T against T_model, the least measuring time
  the error model itself allows (model_least_time: bias instability, RRW and drift raise it);
- NEES (achieved error² / reported variance; target in [0.8, 1.25]) and the band a calibrated
  NEES of that many fixes falls in 95 % of the time by chance alone;
- what ended each fix (target, max_time, floor).
Two settings: ``white`` (ARW only, level base: the bound's own assumptions) and ``all`` (every
source of `bench accuracy`'s all-sources section: tilted base, bias instability, rate random
walk, drift, scale factor, inclinometer, indexing, latitude error, stage ringing).

``--live``: one fix end to end through real processes (`./nfs bringup --sim`, `./nfs find-north
--action --target-sigma ... --json`, DDS between them), then `./nfs replay --check` of its bag.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.stats import chi2

from nfs_ros.bench.accuracy import ALL_SOURCES, GRADES, Setting, simulated_runs
from nfs_ros.bench.bumps import RecordingFeed
from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.demand import (
    CHECK_PERIOD,
    STOP_MAX_TIME,
    STOP_REASONS,
    Demand,
    DemandPlanner,
)
from nfs_ros.core.estimators import solve
from nfs_ros.core.segmenter import DwellSegmenter
from nfs_ros.core.types import Dwell
from nfs_ros.core.units import EARTH_RATE, deg_per_sqrt_h_to_rad_per_sqrt_s, wrap_2pi, wrap_pi
from nfs_ros.errors import EstimationError
from nfs_ros.orchestration.on_demand import MIN_DWELL_MARGIN
from nfs_ros.sim.physics import FixRun
from nfs_ros.sim.stage import move_time

TARGETS_DEG = (0.5, 0.3)
LATITUDE_DEG = 45.0
RUNS = 100
#: gyro samples/s of the simulation: 5 per block of the segmenter's settle test (white-noise
#: statistics do not depend on the rate; the test scales with the data's own scatter)
RATE_HZ = 100.0
MODEL_RATE_HZ = 10.0  # noise-free dwells of model_least_time
TIME_FACTOR = 1.25  # target: wall time − motion ≤ 1.25·T_min
#: s recorded after a move's arrival before the first look: the stage's ringing (τ = 0.2 s)
#: decays in it, and the segmenter's settle test decides from the data when samples count
AFTER_ARRIVAL = 1.0
NEES_BAND = (0.8, 1.25)
BUDGET_FACTOR = 4.0  # max_time of each fix: this many T_min plus BUDGET_MOTION
BUDGET_MOTION = 60.0  # s


def t_min(sigma: float, latitude: float, grade: str = "kvh") -> float:
    """The Cramér–Rao minimum measuring time (N/(Ω_h·σ))² of a σ (rad) at a latitude (rad)."""
    arw = deg_per_sqrt_h_to_rad_per_sqrt_s(GRADES[grade][0])
    return (arw / (EARTH_RATE * math.cos(latitude) * sigma)) ** 2


@dataclass(frozen=True)
class DemandFix:
    """One simulated fix on demand: error and reported σ (rad), why it ended, and its times (s):
    wall (first sample to the stop), motion (the table moving), measuring (the dwells' counted
    time); wall − motion − measuring is settling (from the data) and what the segmenter drops."""

    error: float
    sigma: float
    reason: str
    wall: float
    motion: float
    measuring: float
    dwells: int

    @property
    def standing(self) -> float:
        """The issue's quantity: wall time less motion (measuring, settling, the rest)."""
        return self.wall - self.motion


class _Driver:
    """The physics run of one fix driven by a DemandPlanner as the live sequence drives it
    (orchestration/on_demand.py, measure_on_demand): the recording goes chunk by chunk into the
    orchestrator's own segmenter, whose dwells (settled from the data) the planner sees, and a
    dwell lasts until the segmenter counts its time."""

    def __init__(
        self,
        run: FixRun,
        planner: DemandPlanner,
        config: OrchestratorConfig,
        rate_hz: float,
        budget: float,
    ) -> None:
        self.run, self.planner, self.rate_hz, self.budget = run, planner, rate_hz, budget
        self.segmenter = DwellSegmenter.for_config(config)
        self.feed = RecordingFeed(run, self.segmenter)
        self.least = config.min_dwell + MIN_DWELL_MARGIN  # a new dwell holds this before a stop
        self.here = 0.0  # encoder angle the table stands at (the first coarse position)
        self.motion = 0.0  # s the table moved
        self.move_cost = 0.0  # the worst move plus settling so far (the planner's budget)

    @property
    def now(self) -> float:
        return self.run.samples / self.rate_hz

    def remaining(self) -> float:
        return self.budget - self.now

    def so_far(self) -> list[Dwell]:
        dwells = self.segmenter.dwells
        snapshot = self.segmenter.snapshot_open_dwell()
        return [*dwells, snapshot] if snapshot is not None else dwells

    def measure(self, angle: float, dwell: float, *, extend: bool, look: bool) -> str:
        """Move to ``angle`` (unless ``extend``ing or there), then measure until the open dwell
        counts ``dwell`` s more, asking the planner after every CHECK_PERIOD when ``look``;
        the planner's STOP_* reason, or ''."""
        began = self.now
        moved = not extend and abs(math.remainder(angle - self.here, 2 * math.pi)) > 1e-9
        if moved:
            table = self.run.table
            self.motion += float(move_time(angle - self.here, table.max_rate, table.acceleration))
            self.run.visit([angle], [AFTER_ARRIVAL], settle=0.0)
            self.here = angle
            self.feed()
        goal = (0.0 if moved else self.segmenter.open_dwell_duration) + dwell
        reason = ""
        while not reason and self.remaining() > 0.0:
            short = goal - self.segmenter.open_dwell_duration
            if short < 0.5 / self.rate_hz:
                break
            self.run.stay(min(CHECK_PERIOD, short))
            self.feed()
            fresh = moved and self.segmenter.open_dwell_duration < self.least
            if look and not fresh:
                reason = self.planner.stop(self.so_far(), self.remaining())
        if moved:
            got = self.segmenter.open_dwell_duration
            self.move_cost = max(self.move_cost, self.now - began - got)
        return reason

    def fix(self) -> str:
        """Run to the stop; the reason. The segmenter is closed after it."""
        try:
            for p in self.planner.coarse_plan():
                self.measure(p.angle, p.dwell, extend=False, look=False)
            while True:
                reason = self.planner.stop(self.so_far(), self.remaining(), force=True)
                if reason:
                    return reason
                leg = self.planner.next_leg(
                    self.so_far(), self.here, self.remaining(), self.move_cost
                )
                if leg.dwell <= 0.0:
                    return STOP_MAX_TIME
                reason = self.measure(leg.angle, leg.dwell, extend=leg.extend, look=True)
                if reason:
                    return reason
        finally:
            self.segmenter.close()


def simulate_demand_fix(
    setting: Setting,
    target_deg: float,
    rng: np.random.Generator,
    *,
    latitude_deg: float = LATITUDE_DEG,
    rate_hz: float = RATE_HZ,
    budget: float | None = None,
) -> DemandFix | None:
    """One fix on demand at a uniformly drawn heading; None when the estimator refused it."""
    gamma = float(rng.uniform(0.0, 2 * math.pi))
    phi = math.radians(latitude_deg)
    target = math.radians(target_deg)
    budget = budget or BUDGET_FACTOR * t_min(target, phi, setting.grade) + BUDGET_MOTION
    cfg = setting.config()
    run, lat_used, _zero = simulated_runs(
        setting, gamma, phi, 1, rng, rate_hz=rate_hz, record=True
    )
    errors = cfg.error_model()
    planner = DemandPlanner(
        Demand(target, budget), latitude=float(lat_used[0]), errors=errors,
        min_dwell=cfg.min_dwell,
    )  # fmt: skip
    driver = _Driver(run, planner, cfg, rate_hz, budget)
    try:
        reason = driver.fix()
        dwells = driver.segmenter.dwells
        fix = solve("adaptive", dwells, latitude=float(lat_used[0]), errors=errors)
    except EstimationError:
        return None
    return DemandFix(
        error=float(wrap_pi(fix.azimuth - gamma)),
        sigma=math.sqrt(fix.variance),
        reason=reason,
        wall=driver.now,
        motion=driver.motion,
        measuring=sum(d.duration for d in dwells),
        dwells=len(dwells),
    )


def model_least_time(
    setting: Setting, target_deg: float, latitude_deg: float = LATITUDE_DEG, headings: int = 8
) -> float:
    """The least measuring time the error model itself allows (s): the smallest T at which the
    best schedule, axis east T/4, west T/2, east T/4 (A B B A: a linear drift cancels) with the
    heading known, has a predicted σ (estimators.solve over noise-free physics dwells, each with
    the variance N²/T of its own length, every other term the error model's) at the target;
    the mean over ``headings`` headings, the base tilt at half the setting's maximum."""
    phi = math.radians(latitude_deg)
    target = math.radians(target_deg)
    quiet = replace(setting, noise=False)
    errors = setting.config().error_model()
    tilt = np.array([0.5 * math.radians(setting.tilt_max_deg)])

    def sigma(total: float, gamma: float) -> float:
        rng = np.random.default_rng(0)
        run, lat_used, _ = simulated_runs(
            quiet, gamma, phi, 1, rng, rate_hz=MODEL_RATE_HZ, tilts=(tilt, np.array([gamma]))
        )
        east = wrap_2pi(gamma - math.pi / 2)
        west = wrap_2pi(east + math.pi)
        dwells = run.visit([east, west, east], [total / 4, total / 2, total / 4], settle=0.0)[0]
        # every scheme solves alike; this one takes dwells on one axis (the sign of the heading
        # is then ambiguous, its variance is not)
        fix = solve("symmetric_two_position", dwells, latitude=float(lat_used[0]), errors=errors)
        return math.sqrt(fix.variance)

    least = []
    for k in range(headings):
        gamma = 2 * math.pi * (k + 0.5) / headings
        lo, hi = 0.5 * t_min(target, phi, setting.grade), 2.0 * t_min(target, phi, setting.grade)
        while sigma(hi, gamma) > target and hi < 1e5:
            lo, hi = hi, 2.0 * hi
        for _ in range(20):  # to 2e-6 of the bracket
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if sigma(mid, gamma) <= target else (mid, hi)
        least.append(hi)
    return float(np.mean(least))


def nees_band(runs: int) -> tuple[float, float]:
    """Where a calibrated NEES of ``runs`` fixes falls 95 % of the time (χ²_runs / runs)."""
    return float(chi2.ppf(0.025, runs) / runs), float(chi2.ppf(0.975, runs) / runs)


def summarise(
    fixes: Sequence[DemandFix | None],
    target_deg: float,
    grade: str = "kvh",
    model_least: float = math.nan,
) -> dict[str, Any]:
    """The figures of one target's fixes; ``model_least``: the least measuring time the error
    model allows (model_least_time), NaN when not computed."""
    done = [f for f in fixes if f is not None]
    tm = t_min(math.radians(target_deg), math.radians(LATITUDE_DEG), grade)
    ratio = np.array([f.standing / tm for f in done])
    measuring = np.array([f.measuring / tm for f in done])
    nees = float(np.mean([(f.error / f.sigma) ** 2 for f in done])) if done else math.nan
    reached = [f for f in done if f.reason == "target"]

    def mean(values: Sequence[float] | np.ndarray) -> float:
        return float(np.mean(values)) if len(values) else math.nan

    return {
        "target_deg": target_deg,
        "fixes": len(fixes),
        "refused": len(fixes) - len(done),
        "t_min_s": tm,
        # the quantity: (wall time − motion) / T_min, target ≤ TIME_FACTOR
        "time_over_t_min_mean": mean(ratio),
        "time_over_t_min_p95": float(np.quantile(ratio, 0.95)) if done else math.nan,
        "time_over_t_min_max": float(ratio.max()) if done else math.nan,
        "within_time_target": mean(ratio <= TIME_FACTOR),
        "measuring_over_t_min_mean": mean(measuring),
        "model_least_s": model_least,
        "time_over_model_least_mean": mean([f.standing / model_least for f in done]),
        "wall_mean_s": mean([f.wall for f in done]),
        "motion_mean_s": mean([f.motion for f in done]),
        "settle_mean_s": mean([f.standing - f.measuring for f in done]),
        "dwells_mean": mean([f.dwells for f in done]),
        "sigma_mean_deg": math.degrees(mean([f.sigma for f in done])),
        "sigma_max_over_target": max(math.degrees(f.sigma) / target_deg for f in reached)
        if reached
        else math.nan,
        "rms_error_deg": math.degrees(math.sqrt(mean([f.error**2 for f in done]))),
        "nees": nees,
        "nees_chance_band": nees_band(len(done)) if done else (math.nan, math.nan),
        "reasons": {r: sum(f.reason == r for f in done) for r in STOP_REASONS},
    }


def settings() -> dict[str, Setting]:
    limit = float(OrchestratorConfig.from_mapping({}).tilt_limit_deg)
    return {
        "white": Setting("kvh", {}, 0.0, colored=False),
        "all": Setting("kvh", dict(ALL_SOURCES), 0.95 * limit, colored=True),
    }


def run_bench(
    runs: int,
    seed: int,
    targets: Sequence[float],
    names: Sequence[str],
    rate_hz: float,
    progress: Callable[[str], None] = lambda _s: None,
) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    out = []
    for name in names:
        setting = settings()[name]
        for target in targets:
            progress(f"{name}: {runs} fixes to {target:g} deg")
            fixes = [
                simulate_demand_fix(setting, target, rng, rate_hz=rate_hz) for _ in range(runs)
            ]
            least = model_least_time(setting, target) if setting.colored else math.nan
            out.append({"setting": name, **summarise(fixes, target, model_least=least)})
    return out


def table(rows: Sequence[dict[str, Any]]) -> str:
    lines = [
        f"accuracy on demand, KVH grade (ARW {GRADES['kvh'][0]} deg/sqrt(h)) at "
        f"{LATITUDE_DEG:g} deg latitude; T_min = (N/(Omega_h sigma))^2; T = wall time - motion "
        f"(measuring + settling + the rest); target: T <= {TIME_FACTOR} T_min, NEES in "
        f"[{NEES_BAND[0]}, {NEES_BAND[1]}]; T_model: the least measuring time the error model "
        "allows (A B B A east-west, heading known)",
        f"{'setting':8s} {'target':>7s} {'T_min s':>8s} {'T/Tmin':>7s} {'p95':>6s} {'max':>6s}"
        f" {'<=1.25':>7s} {'meas.':>6s} {'T_model':>7s} {'T/Tmod':>6s} {'wall s':>7s}"
        f" {'motion':>7s} {'settle':>6s} {'dwells':>6s} {'sigma':>7s} {'rms':>7s} {'NEES':>6s}"
        f" {'chance':>12s}  ended (target/max_time/floor)",
    ]
    for r in rows:
        band = r["nees_chance_band"]
        ended = r["reasons"]
        lines.append(
            f"{r['setting']:8s} {r['target_deg']:6.2f}° {r['t_min_s']:8.1f}"
            f" {r['time_over_t_min_mean']:7.3f} {r['time_over_t_min_p95']:6.3f}"
            f" {r['time_over_t_min_max']:6.3f} {100 * r['within_time_target']:6.0f}%"
            f" {r['measuring_over_t_min_mean']:6.3f} {r['model_least_s']:7.1f}"
            f" {r['time_over_model_least_mean']:6.3f} {r['wall_mean_s']:7.1f}"
            f" {r['motion_mean_s']:7.1f} {r['settle_mean_s']:6.1f} {r['dwells_mean']:6.1f}"
            f" {r['sigma_mean_deg']:6.3f}° {r['rms_error_deg']:6.3f}° {r['nees']:6.3f}"
            f" [{band[0]:.2f},{band[1]:.2f}]  {ended['target']}/{ended['max_time']}/"
            f"{ended['floor']} of {r['fixes'] - r['refused']} ({r['refused']} refused)"
        )
    return "\n".join(lines)


LIVE_TARGET_DEG = 1.0  # a KVH-grade fix of about a minute at 40° (the bringup's sim latitude)


def live_fix(target_deg: float = LIVE_TARGET_DEG) -> dict[str, Any]:
    """One fix on demand through real processes and DDS, and the replay check of its bag."""
    import tempfile
    from pathlib import Path

    import domain_coordinator

    from nfs_ros.bench.processes import Bringup, run_nfs

    with domain_coordinator.domain_id() as domain, tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        system = Bringup(work, int(domain), {"orchestrator": {"scheme": "four_position"}})
        try:
            system.wait_running()
            started = time.monotonic()
            answer = system.find_north(
                "--action", "--target-sigma", f"{target_deg:g}", "--max-time", "600", "--json",
                timeout=900.0,
            )  # fmt: skip
            wall = time.monotonic() - started
        finally:
            system.stop()
        out: dict[str, Any] = {"target_deg": target_deg, "exit": answer.returncode, "wall_s": wall}
        if answer.returncode != 0:
            out["error"] = answer.stderr.strip()[-300:]
            return out
        summary = json.loads(answer.stdout.strip().splitlines()[-1])
        out.update(
            sigma_deg=summary["sigma_deg"],
            stop_reason=summary.get("stop_reason"),
            azimuth_deg=summary["azimuth_deg"],
            scheme=summary["scheme"],
        )
        bags = sorted(system.bag_dir.glob("nfs_fix_*"))
        if bags:
            check = run_nfs(["replay", "--check", str(bags[-1])], work, "check", timeout=300.0)
            out["replay_check_exit"] = check.returncode
            out["replay_check"] = (check.stdout.strip() or check.stderr.strip())[-300:]
        return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `./nfs bench demand`."""
    parser.add_argument("--json", action="store_true", help="one JSON object per row")
    parser.add_argument("--runs", type=int, default=RUNS, help=f"fixes per target ({RUNS})")
    parser.add_argument(
        "--targets", default=",".join(f"{t:g}" for t in TARGETS_DEG), help="sigma targets, deg"
    )
    parser.add_argument("--settings", default="white,all", help="white, all (comma-separated)")
    parser.add_argument("--rate", type=float, default=RATE_HZ, help=f"gyro Hz ({RATE_HZ:g})")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--live", action="store_true", help="also one fix through real processes and DDS"
    )


def run(args: argparse.Namespace) -> int:
    """Run the benchmark; print the table (or JSON)."""
    try:
        targets = [float(t) for t in args.targets.split(",") if t]
    except ValueError:
        targets = []
    names = [s for s in args.settings.split(",") if s]
    if not targets or any(not 0 < t <= 10 for t in targets) or args.runs < 2:
        print("bench demand: --targets must be deg in (0, 10], --runs >= 2", file=sys.stderr)
        return 2
    if any(n not in settings() for n in names) or not args.rate > 0:
        print(f"bench demand: --settings from {sorted(settings())}, --rate > 0", file=sys.stderr)
        return 2
    start = time.perf_counter()

    def progress(msg: str) -> None:
        print(f"  [{time.perf_counter() - start:6.1f} s] {msg}", file=sys.stderr, flush=True)

    rows = run_bench(args.runs, args.seed, targets, names, args.rate, progress)
    live = None
    if args.live:
        progress(f"live: one fix to {LIVE_TARGET_DEG:g} deg through ./nfs bringup --sim")
        live = live_fix()
    if args.json:
        for r in rows:
            print(json.dumps(r))
        if live is not None:
            print(json.dumps({"live": live}))
        return 0
    print(table(rows))
    if live is not None:
        print(f"\nlive (real processes, DDS, sim devices at 40 deg): {json.dumps(live)}")
    print(
        f"\n{args.runs} fixes per row, gyro at {args.rate:g} Hz on the simulated clock, "
        f"{time.perf_counter() - start:.0f} s."
    )
    return 0

