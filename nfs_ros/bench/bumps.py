"""`./nfs bench bumps`: fixes that survive bumps of the vehicle (disturbance recovery).

Offline (default): RUNS simulated fixes through the sample-level physics (sim.physics.FixRun,
every source of `bench accuracy`'s all-sources setting, KVH grade) and the replay path
(DwellSegmenter.for_config fed with the recorded streams, core.estimators.solve), with BUMPS
bumps of BUMP_DEG_S °/s (random sign, 0.1-0.5 s) at random times inside the planned dwells. The
dwells are extended as the live sequence does (nfs_ros/orchestration/steps.py: a dwell goes
on until it counts its planned time without the cut spans; more than disturbance.retries cuts
in one dwell fails the fix). Side by side, from the same seeds:
- ``quiet``: the same fixes without bumps (the reference);
- ``bumps, cut``: the bumps, cut out by the segmenter (what the orchestrator does);
- ``bumps, not cut``: the same recordings through a segmenter without the disturbance test.
Per row: fixes solved, failed, NEES (target in [0.8, 1.25]) with the band a calibrated NEES of
that many fixes falls in 95 % of the time, the largest |error|/σ and the fixes beyond 5σ (target
none). Each bumped fix's recording is also fed in one piece, in replay's order (joints, tilt,
rates), to a fresh segmenter: its dwells must equal the extended run's to the bit.

``--live``: one fix end to end through the in-process system (simulated devices over ptys,
drivers, DDS, the orchestrator) with three bumps of 0.2 °/s for 0.3 s, 3 s into each of its
first three dwells (``--dwell`` s, default 8), from a
`./nfs find-north --json` client process; then `./nfs replay --check` of its bag.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nfs_ros.bench.accuracy import ALL_SOURCES, SETTLE, Setting, simulated_runs
from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.estimators import solve
from nfs_ros.core.schemes import plan
from nfs_ros.core.segmenter import DwellSegmenter
from nfs_ros.core.types import Dwell
from nfs_ros.core.units import wrap_pi
from nfs_ros.errors import EstimationError
from nfs_ros.sim.physics import Disturbance, FixRun
from nfs_ros.sim.stage import move_time

SCHEMES = ("four_position", "symmetric_two_position", "two_position", "multi_position")
RUNS = 200
BUMPS = 3  # per fix
BUMP_DEG_S = 0.2
BUMP_SECONDS = (0.1, 0.5)
DWELL = 30.0  # s, dwell_time of every scheme
RATE_HZ = 100.0  # gyro samples/s of the simulation (the test scales with the data's scatter)
LATITUDE_DEG = 45.0
NEES_BAND = (0.8, 1.25)
SIGMA_LIMIT = 5.0
#: s a dwell may fall short of its plan and still count as held (one sample slot of the sim)
PLAN_SLACK = 0.02


@dataclass
class Outcome:
    """One fix of one row: the normalised error, or why it failed."""

    z: float = math.nan  # error / σ
    sigma_deg: float = math.nan
    failure: str = ""


def _setting() -> Setting:
    limit = float(OrchestratorConfig.from_mapping({}).tilt_limit_deg)
    return Setting("kvh", dict(ALL_SOURCES), 0.95 * limit, colored=True)


class RecordingFeed:
    """Feeds the new parts of a recording into a segmenter, chunk by chunk (as live)."""

    def __init__(self, run: FixRun, segmenter: DwellSegmenter) -> None:
        self.run, self.segmenter, self.done = run, segmenter, 0

    def __call__(self) -> None:
        rec = self.run.recording
        assert rec is not None
        for i in range(self.done, len(rec.gyro_t)):
            self.segmenter.feed_joints(rec.joint_t[i], rec.angle[i], rec.motion[i])
            if i < len(rec.tilt_t):
                self.segmenter.feed_tilts(rec.tilt_t[i], rec.roll[i], rec.pitch[i])
            self.segmenter.feed_rates(rec.gyro_t[i], rec.rate[i])
        self.done = len(rec.gyro_t)


def _replayed(run: FixRun, config: OrchestratorConfig) -> list[Dwell]:
    """The recording in one piece, in replay's order (nfs_ros/bag/replay.find_dwells)."""
    rec = run.recording
    assert rec is not None
    a = rec.arrays()
    segmenter = DwellSegmenter.for_config(config)
    segmenter.feed_joints(a["joint_t"], a["angle"], a["motion"])
    segmenter.feed_tilts(a["tilt_t"], a["roll"], a["pitch"])
    segmenter.feed_rates(a["gyro_t"], a["rate"])
    segmenter.close()
    return segmenter.dwells


def one_fix(
    scheme: str, seed: int, bumps: int, config: OrchestratorConfig
) -> tuple[Outcome, Outcome, bool, float]:
    """One fix with ``bumps`` bumps: (cut outcome, not-cut outcome, replay identical, s of
    dwell lost to cuts); with bumps == 0 the first is the quiet reference."""
    rng = np.random.default_rng(seed)
    gamma = rng.uniform(0.0, 2.0 * math.pi)
    phi = math.radians(LATITUDE_DEG)
    run, lat_used, _ = simulated_runs(
        _setting(), gamma, phi, 1, rng, rate_hz=RATE_HZ, record=True
    )
    positions = plan(scheme, DWELL, positions=6)
    where = rng.integers(0, len(positions), bumps)
    segmenter = DwellSegmenter.for_config(config)
    feed = RecordingFeed(run, segmenter)
    dt = 1.0 / RATE_HZ
    failure = ""
    table = run.table
    for j, position in enumerate(positions):
        now = run.samples * dt
        arrive = float(
            move_time(position.angle - float(run.theta[0]), table.max_rate, table.acceleration)
        )
        start = now + arrive + SETTLE
        run.disturbances = tuple(
            Disturbance(
                start + rng.uniform(0.05, 0.95) * position.dwell,
                rng.uniform(*BUMP_SECONDS),
                float(rng.choice((-1.0, 1.0))) * math.radians(BUMP_DEG_S),
            )
            for _ in range(int(np.sum(where == j)))
        )
        run.visit([position.angle], [position.dwell], [position.role], settle=SETTLE)
        run.disturbances = ()
        feed()
        while not failure:  # the live sequence: go on until the dwell holds its plan
            if len(segmenter.open_disturbances) > config.disturbance_retries:
                failure = "retries"
                break
            short = position.dwell - segmenter.open_dwell_duration
            if short <= PLAN_SLACK:
                break
            run.stay(short + 0.2, position.role)
            feed()
        if failure:
            break
    segmenter.close()
    lost = sum(d.cut_time for d in segmenter.dwells)
    cut = _solved(scheme, segmenter.dwells, len(positions), lat_used, config, gamma, failure)
    same = not bumps or failure != "" or _replayed(run, config) == segmenter.dwells
    uncut = Outcome(failure="not run")
    if bumps:
        rec = run.recording
        assert rec is not None
        a = rec.arrays()
        plain = DwellSegmenter(
            settle_time=config.settle_time,
            tolerance=math.radians(config.stationary_tolerance_deg),
            min_dwell=config.min_dwell,
            arw_floor=config.error_model().arw,
            stamp_gap=config.stream_timeout,
            settle_from_data=config.settle_from_data,
            noise_after_settle_window=config.noise_after_settle_window,
            settle_block_time=config.settle_block_time,
            settle_variance_ratio=config.settle_variance_ratio,
        )
        plain.feed_joints(a["joint_t"], a["angle"], a["motion"])
        plain.feed_tilts(a["tilt_t"], a["roll"], a["pitch"])
        plain.feed_rates(a["gyro_t"], a["rate"])
        plain.close()
        uncut = _solved(scheme, plain.dwells, len(positions), lat_used, config, gamma, failure)
    return cut, uncut, same, lost


def _solved(
    scheme: str,
    dwells: list[Dwell],
    expected: int,
    latitude: np.ndarray,
    config: OrchestratorConfig,
    gamma: float,
    failure: str,
) -> Outcome:
    if failure:
        return Outcome(failure=failure)
    if len(dwells) != expected:
        return Outcome(failure=f"{len(dwells)} dwells")
    try:
        fix = solve(scheme, dwells, latitude=float(latitude[0]), errors=config.error_model())
    except EstimationError as exc:
        return Outcome(failure=str(exc)[:60])
    sigma = math.sqrt(fix.variance)
    return Outcome(float(wrap_pi(fix.azimuth - gamma)) / sigma, math.degrees(sigma))


def _row(outcomes: list[Outcome]) -> dict[str, Any]:
    z = np.array([o.z for o in outcomes if not o.failure])
    failures: dict[str, int] = {}
    for o in outcomes:
        if o.failure:
            failures[o.failure] = failures.get(o.failure, 0) + 1
    return {
        "solved": int(z.size),
        "failed": failures,
        "nees": float(np.mean(z**2)) if z.size else math.nan,
        "median_sigma_deg": float(np.median([o.sigma_deg for o in outcomes if not o.failure]))
        if z.size
        else math.nan,
        "max_abs_z": float(np.max(np.abs(z))) if z.size else math.nan,
        "beyond_5_sigma": int(np.sum(np.abs(z) > SIGMA_LIMIT)),
    }


def offline(runs: int, seed: int) -> dict[str, Any]:
    config = _setting().config()
    quiet: list[Outcome] = []
    cut: list[Outcome] = []
    uncut: list[Outcome] = []
    identical = 0
    lost: list[float] = []
    started = time.monotonic()
    for i in range(runs):
        scheme = SCHEMES[i % len(SCHEMES)]
        reference, _, _, _ = one_fix(scheme, seed + i, 0, config)
        quiet.append(reference)
        with_cut, without, same, seconds = one_fix(scheme, seed + i, BUMPS, config)
        cut.append(with_cut)
        uncut.append(without)
        identical += int(same)
        lost.append(seconds)
    from scipy.stats import chi2

    return {
        "runs": runs,
        "schemes": list(SCHEMES),
        "bumps_per_fix": BUMPS,
        "bump_deg_s": BUMP_DEG_S,
        "dwell_s": DWELL,
        "quiet": _row(quiet),
        "bumps_cut": _row(cut),
        "bumps_not_cut": _row(uncut),
        "replay_identical": identical,
        "cut_s_per_fix": float(np.mean(lost)),
        "nees_chance_band": [float(chi2.ppf(q, runs) / runs) for q in (0.025, 0.975)],
        "wall_s": time.monotonic() - started,
    }


# -- live -------------------------------------------------------------------------------------


def live(dwell: float, bumps: int) -> dict[str, Any]:
    """One fix through the in-process system with ``bumps`` bumps inside its dwells; then
    `./nfs replay --check` of its bag."""
    import domain_coordinator

    from nfs_ros.bench.inprocess import InProcessSystem
    from nfs_ros.bench.processes import Process, nfs_command, run_nfs

    with (
        tempfile.TemporaryDirectory(prefix="nfs_bumps_") as tmp,
        domain_coordinator.domain_id() as domain,
    ):
        work = Path(tmp)
        with InProcessSystem(int(domain), work / "inprocess") as rig:
            system = rig.system
            outputs = system.orchestrator.outputs
            client = Process(
                nfs_command(
                    "find-north", "--domain-id", str(domain), "--dwell", f"{dwell:g}", "--json"
                ),
                work,
                "client",
            )
            states: list[str] = []
            given = 0
            last_bump = -math.inf
            position = -1
            deadline = time.monotonic() + 20.0 * dwell + 60.0
            while client.alive() and time.monotonic() < deadline:
                status = outputs.status
                if not states or states[-1] != status.state_name:
                    states.append(status.state_name)
                measuring = status.state_name == "measuring"
                now = time.monotonic()
                # one bump per position, 3 s into its measuring, the first three positions
                if measuring and given < bumps and status.position_index > position and (
                    now - last_bump > 1.0
                ):
                    position = int(status.position_index)
                    time.sleep(3.0)
                    system.rig.world.bump(math.radians(BUMP_DEG_S), 0.3)
                    given += 1
                    last_bump = time.monotonic()
                time.sleep(0.02)
            finished = client.wait(30.0)
        out: dict[str, Any] = {"bumps_given": given, "states": states}
        if finished is None or finished.returncode != 0:
            out["fix"] = "failed"
            out["client"] = "" if finished is None else finished.stderr.strip()[-300:]
            return out
        answer = json.loads(finished.stdout)
        out["fix"] = {k: answer.get(k) for k in ("azimuth_deg", "sigma_deg", "scheme")}
        bags = sorted((work / "inprocess" / "bags").glob("nfs_fix_*"))
        check = run_nfs(["replay", str(bags[-1]), "--check", "--json"], work, "check")
        out["replay_check"] = "ok" if check is not None and check.returncode == 0 else (
            "FAILED" if check is None else check.stdout[-300:] + check.stderr[-300:]
        )  # fmt: skip
        from nfs_ros.bag.replay import replay

        again = replay(bags[-1])
        out["dwells"] = [
            {"angle_deg": round(math.degrees(d.angle), 3), "duration_s": round(d.duration, 3),
             "parts": d.parts, "cut_s": round(d.cut_time, 3)}
            for d in again.dwells
        ]  # fmt: skip
        return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=int, default=RUNS, help="simulated fixes (offline)")
    parser.add_argument("--seed", type=int, default=1, help="first seed")
    parser.add_argument("--live", action="store_true", help="also one live fix with 3 bumps")
    parser.add_argument("--live-only", action="store_true", help="only the live fix")
    parser.add_argument("--dwell", type=float, default=8.0, help="dwell_time of the live fix")
    parser.add_argument("--json", action="store_true", help="one JSON document")


def run(args: argparse.Namespace) -> int:
    report: dict[str, Any] = {}
    ok = True
    if not args.live_only:
        res = offline(args.runs, args.seed)
        report["offline"] = res
        row = res["bumps_cut"]
        ok &= NEES_BAND[0] <= row["nees"] <= NEES_BAND[1] and row["beyond_5_sigma"] == 0
        ok &= res["replay_identical"] == res["runs"]
        if not args.json:
            print(
                f"offline: {res['runs']} fixes ({', '.join(res['schemes'])}; dwell "
                f"{res['dwell_s']:g} s, KVH grade, all sources, {LATITUDE_DEG:g} deg), "
                f"{res['bumps_per_fix']} bumps of {res['bump_deg_s']} deg/s per fix; NEES "
                f"target [{NEES_BAND[0]}, {NEES_BAND[1]}], chance band "
                f"[{res['nees_chance_band'][0]:.3f}, {res['nees_chance_band'][1]:.3f}]"
            )
            print(
                f"{'row':16} {'solved':>6} {'NEES':>7} {'max|z|':>8} {'>5 sigma':>8} "
                f"{'median sigma':>12}  failed"
            )
            for name in ("quiet", "bumps_cut", "bumps_not_cut"):
                r = res[name]
                print(
                    f"{name:16} {r['solved']:>6} {r['nees']:>7.3f} {r['max_abs_z']:>8.2f} "
                    f"{r['beyond_5_sigma']:>8} {r['median_sigma_deg']:>10.4f} deg  "
                    f"{r['failed'] or '-'}"
                )
            print(
                f"cut per fix {res['cut_s_per_fix']:.2f} s; replay of the bumped recordings in "
                f"one piece gave the same dwells bit for bit: {res['replay_identical']}/"
                f"{res['runs']}; {res['wall_s']:.0f} s"
            )
    if args.live or args.live_only:
        res = live(args.dwell, BUMPS)
        report["live"] = res
        ok &= res.get("fix") != "failed" and res.get("replay_check") == "ok"
        ok &= res["bumps_given"] == BUMPS
        if not args.json:
            print(f"live: {json.dumps(res)}")
    if args.json:
        print(json.dumps(report))
    sys.stdout.flush()
    return 0 if ok else 1

