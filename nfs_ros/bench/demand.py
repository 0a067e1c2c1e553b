"""`./nfs bench demand`: accuracy on demand, the time to a σ target against the Cramér–Rao minimum.

Each fix runs the orchestrator's own decisions (core.demand.DemandPlanner: coarse circle, fine
legs re-planned from the heading so far, the predicted σ looked at every CHECK_PERIOD s of
measuring, as nfs_ros/orchestration/sequence.py does live) over the physics world
(sim.physics.FixRun, sample by sample, one run per fix, on the simulated clock: moves at the stage
of `./nfs bench accuracy`, settling SETTLE s after each move; the table is already at the first
position). Nothing here uses the estimator's measurement model.

Per target σ (KVH grade at 45° latitude, headings drawn uniformly):
- measuring time (dwells only) against T_min = (N/(Ω_h σ))², the Cramér–Rao minimum of the best
  schedule (axis east-west all the time; THEORY.md); target: wall time ≤ 1.25·T_min + motion,
  i.e. measuring ≤ 1.25·T_min (motion = moves, settling, the simulator's sample slots);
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
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import chi2

from nfs_ros.bench.accuracy import ALL_SOURCES, GRADES, SETTLE, Setting, simulated_runs
from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.demand import (
    CHECK_PERIOD,
    STOP_MAX_TIME,
    STOP_REASONS,
    Demand,
    DemandPlanner,
)
from nfs_ros.core.estimators import solve
from nfs_ros.core.types import Dwell
from nfs_ros.core.units import EARTH_RATE, deg_per_sqrt_h_to_rad_per_sqrt_s, wrap_pi
from nfs_ros.errors import EstimationError
from nfs_ros.sim.physics import FixRun

TARGETS_DEG = (0.5, 0.3)
LATITUDE_DEG = 45.0
RUNS = 100
RATE_HZ = 50.0  # gyro samples/s of the simulation (white-noise statistics do not depend on it)
TIME_FACTOR = 1.25  # target: measuring ≤ 1.25·T_min
NEES_BAND = (0.8, 1.25)
BUDGET_FACTOR = 4.0  # max_time of each fix: this many T_min plus BUDGET_MOTION
BUDGET_MOTION = 60.0  # s


def t_min(sigma: float, latitude: float, grade: str = "kvh") -> float:
    """The Cramér–Rao minimum measuring time (N/(Ω_h·σ))² of a σ (rad) at a latitude (rad)."""
    arw = deg_per_sqrt_h_to_rad_per_sqrt_s(GRADES[grade][0])
    return (arw / (EARTH_RATE * math.cos(latitude) * sigma)) ** 2


def merge(chunks: Sequence[Dwell]) -> Dwell:
    """Back-to-back dwells at one angle as the one dwell the segmenter would have seen.

    Means weighted by sample counts; the variance of the mean as of independent chunks (white
    noise: exact; the fix's drifting-bias covariance comes from the times, not from here)."""
    if len(chunks) == 1:
        return chunks[0]
    n = np.array([c.sample_count for c in chunks], dtype=float)
    w = n / n.sum()
    k = np.array([c.duration for c in chunks])  # tilt samples ∝ duration
    wt = k / k.sum()

    def mean(name: str, weights: np.ndarray) -> float:
        return float(sum(wi * getattr(c, name) for wi, c in zip(weights, chunks, strict=True)))

    def var(name: str, weights: np.ndarray) -> float:
        return float(sum(wi**2 * getattr(c, name) for wi, c in zip(weights, chunks, strict=True)))

    first, last = chunks[0], chunks[-1]
    return Dwell(
        angle=first.angle,
        mean_rate=mean("mean_rate", w),
        mean_rate_variance=var("mean_rate_variance", w),
        duration=float(k.sum()),
        t_start=first.t_start,
        t_end=last.t_end,
        sample_count=int(n.sum()),
        roll=mean("roll", wt),
        pitch=mean("pitch", wt),
        tilt_variance=var("tilt_variance", wt),
        rate_std=mean("rate_std", w),
        role=first.role,
        roll_variance=var("roll_variance", wt),
    )


@dataclass(frozen=True)
class DemandFix:
    """One simulated fix on demand: error and reported σ (rad), why it ended, and its times (s):
    wall (first sample to the stop), measuring (dwells), motion = wall − measuring."""

    error: float
    sigma: float
    reason: str
    wall: float
    measuring: float
    dwells: int

    @property
    def motion(self) -> float:
        return self.wall - self.measuring


class _Driver:
    """The physics run of one fix driven by a DemandPlanner (the live sequence's loop)."""

    def __init__(self, run: FixRun, planner: DemandPlanner, rate_hz: float, budget: float):
        self.run, self.planner, self.rate_hz, self.budget = run, planner, rate_hz, budget
        self.dwells: list[Dwell] = []
        self.open: list[Dwell] = []  # chunks of the dwell the table stands at
        self.move_cost = 0.0

    @property
    def now(self) -> float:
        return self.run.samples / self.rate_hz

    def so_far(self) -> list[Dwell]:
        return self.dwells + ([merge(self.open)] if self.open else [])

    def visit(self, angle: float, dwell: float, role: str, *, move: bool) -> None:
        if not move and self.open:  # the dwell goes on in place
            self.open.append(self.run.stay(dwell, role)[0])
            return
        if self.open:
            self.dwells.append(merge(self.open))
        before = self.now
        settle = SETTLE if self.open else 0.0  # the table starts at the first position
        self.open = [self.run.visit([angle], [dwell], [role], settle=settle)[0][0]]
        self.move_cost = max(self.move_cost, self.now - before - dwell)

    def fix(self) -> str:
        """Run to the stop; the reason."""
        for p in self.planner.coarse_plan():
            self.visit(p.angle, p.dwell, p.role, move=True)
        while True:
            here = self.open[-1].angle
            reason = self.planner.stop(self.so_far(), self.budget - self.now, force=True)
            if reason:
                return reason
            leg = self.planner.next_leg(
                self.so_far(), here, self.budget - self.now, self.move_cost
            )
            if leg.dwell <= 0.0:
                return STOP_MAX_TIME
            move = not leg.extend
            left = leg.dwell
            while left > 1e-9:
                chunk = min(CHECK_PERIOD, left)
                self.visit(leg.angle, chunk, "fine", move=move)
                move, left = False, left - chunk
                reason = self.planner.stop(self.so_far(), self.budget - self.now)
                if reason:
                    return reason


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
    run, lat_used, _zero = simulated_runs(setting, gamma, phi, 1, rng, rate_hz=rate_hz)
    errors = cfg.error_model()
    planner = DemandPlanner(
        Demand(target, budget), latitude=float(lat_used[0]), errors=errors,
        min_dwell=cfg.min_dwell,
    )  # fmt: skip
    driver = _Driver(run, planner, rate_hz, budget)
    try:
        reason = driver.fix()
        dwells = driver.so_far()
        fix = solve("adaptive", dwells, latitude=float(lat_used[0]), errors=errors)
    except EstimationError:
        return None
    return DemandFix(
        error=float(wrap_pi(fix.azimuth - gamma)),
        sigma=math.sqrt(fix.variance),
        reason=reason,
        wall=driver.now,
        measuring=sum(d.duration for d in dwells),
        dwells=len(dwells),
    )


def nees_band(runs: int) -> tuple[float, float]:
    """Where a calibrated NEES of ``runs`` fixes falls 95 % of the time (χ²_runs / runs)."""
    return float(chi2.ppf(0.025, runs) / runs), float(chi2.ppf(0.975, runs) / runs)


def summarise(
    fixes: Sequence[DemandFix | None], target_deg: float, grade: str = "kvh"
) -> dict[str, Any]:
    """The figures of one target's fixes."""
    done = [f for f in fixes if f is not None]
    tm = t_min(math.radians(target_deg), math.radians(LATITUDE_DEG), grade)
    ratio = np.array([f.measuring / tm for f in done])
    nees = float(np.mean([(f.error / f.sigma) ** 2 for f in done])) if done else math.nan
    reached = [f for f in done if f.reason == "target"]
    return {
        "target_deg": target_deg,
        "fixes": len(fixes),
        "refused": len(fixes) - len(done),
        "t_min_s": tm,
        "measuring_over_t_min_mean": float(ratio.mean()) if done else math.nan,
        "measuring_over_t_min_p95": float(np.quantile(ratio, 0.95)) if done else math.nan,
        "measuring_over_t_min_max": float(ratio.max()) if done else math.nan,
        "within_time_target": float(np.mean(ratio <= TIME_FACTOR)) if done else math.nan,
        "wall_mean_s": float(np.mean([f.wall for f in done])) if done else math.nan,
        "motion_mean_s": float(np.mean([f.motion for f in done])) if done else math.nan,
        "dwells_mean": float(np.mean([f.dwells for f in done])) if done else math.nan,
        "sigma_mean_deg": math.degrees(float(np.mean([f.sigma for f in done]))),
        "sigma_max_over_target": max(math.degrees(f.sigma) / target_deg for f in reached)
        if reached
        else math.nan,
        "rms_error_deg": math.degrees(math.sqrt(float(np.mean([f.error**2 for f in done])))),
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
            out.append({"setting": name, **summarise(fixes, target)})
    return out


def table(rows: Sequence[dict[str, Any]]) -> str:
    lines = [
        f"accuracy on demand, KVH grade (ARW {GRADES['kvh'][0]} deg/sqrt(h)) at "
        f"{LATITUDE_DEG:g} deg latitude; T_min = (N/(Omega_h sigma))^2; target: measuring <= "
        f"{TIME_FACTOR} T_min (wall <= {TIME_FACTOR} T_min + motion), NEES in "
        f"[{NEES_BAND[0]}, {NEES_BAND[1]}]",
        f"{'setting':8s} {'target':>7s} {'T_min s':>8s} {'T/Tmin':>7s} {'p95':>6s} {'max':>6s}"
        f" {'<=1.25':>7s} {'wall s':>7s} {'motion':>7s} {'dwells':>6s} {'sigma':>7s}"
        f" {'rms':>7s} {'NEES':>6s} {'chance':>12s}  ended (target/max_time/floor)",
    ]
    for r in rows:
        band = r["nees_chance_band"]
        ended = r["reasons"]
        lines.append(
            f"{r['setting']:8s} {r['target_deg']:6.2f}° {r['t_min_s']:8.1f}"
            f" {r['measuring_over_t_min_mean']:7.3f} {r['measuring_over_t_min_p95']:6.3f}"
            f" {r['measuring_over_t_min_max']:6.3f} {100 * r['within_time_target']:6.0f}%"
            f" {r['wall_mean_s']:7.1f} {r['motion_mean_s']:7.1f} {r['dwells_mean']:6.1f}"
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

