"""`./nfs bench faults`: hostile users and faulty hardware against the running system.

Each case is tried on a real system (`./nfs bringup --sim` in its own process, or the same nodes
in this process where a simulated device must misbehave) through the real command line, and is
*handled* when it ends in one clear line on stderr and a non-zero exit (or, where the data still
allows a fix, a fix flagged unreliable with its reason), with no traceback, no client waiting
more than CLIENT_LIMIT s after Ctrl-C or its server's death, and the system serving the next
request. Groups: requests, params, bags, signals, clients, startup, devices.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import signal
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from nfs_ros.bench.processes import (
    Bringup,
    Finished,
    Observer,
    Process,
    nfs_command,
    run_nfs,
    wait_until,
    write_params,
)
from nfs_ros.cli.find_north import DEFAULT_WAIT

#: s a client may wait after Ctrl-C or after its server died (the issue's target).
CLIENT_LIMIT = 5.0
#: find-north's default --wait: a client started with no server says so after this (plus its
#: interpreter's start-up)
FRESH_WAIT = DEFAULT_WAIT
#: s a refusal may take (a refused request must not wait for anything).
REFUSAL_LIMIT = 30.0
#: s a fix of the fast simulated system may take before the case counts as jammed.
FIX_LIMIT = 90.0
GROUPS = ("requests", "params", "bags", "signals", "clients", "startup", "devices")


@dataclass
class Case:
    """One case tried: handled or not, and why."""

    group: str
    name: str
    handled: bool
    detail: str
    waited: float | None = None  # s from the fault (Ctrl-C, death) to the client's end
    #: the client started after the fault: its time is its start-up plus --wait (no server
    #: appears), not a wait on a server that went away, so CLIENT_LIMIT is not its target
    fresh: bool = False


class Matrix:
    """The cases tried so far, printed as they come."""

    def __init__(self, as_json: bool) -> None:
        self.cases: list[Case] = []
        self.as_json = as_json

    def add(self, case: Case) -> Case:
        self.cases.append(case)
        if self.as_json:
            print(json.dumps(asdict(case)), flush=True)
        else:
            mark = "handled" if case.handled else "FAILED "
            waited = f"{case.waited:5.2f} s" if case.waited is not None else "       "
            print(f"{mark} {waited}  {case.group:<9} {case.name:<44} {case.detail}", flush=True)
        return case

    def summary(self) -> dict[str, Any]:
        waits = [c.waited for c in self.cases if c.waited is not None and not c.fresh]
        fresh = [c.waited for c in self.cases if c.waited is not None and c.fresh]
        return {
            "tried": len(self.cases),
            "handled": sum(c.handled for c in self.cases),
            "failed": sum(not c.handled for c in self.cases),
            "max_client_wait_s": max(waits) if waits else None,
            "client_limit_s": CLIENT_LIMIT,
            "max_fresh_client_s": max(fresh) if fresh else None,
            "fresh_client_wait_s": FRESH_WAIT,
            "failed_cases": [
                f"{c.group}/{c.name}: {c.detail}" for c in self.cases if not c.handled
            ],
        }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="one JSON object per case")
    parser.add_argument("--groups", default=",".join(GROUPS), help="which groups to run")
    parser.add_argument("--runs", type=int, default=2, help="random points per signal kind")
    parser.add_argument("--seed", type=int, default=1, help="seed of the random fault times")
    parser.add_argument("--keep", type=Path, default=None, help="keep the logs and bags here")


def run(args: argparse.Namespace) -> int:
    import domain_coordinator

    groups = [g.strip() for g in args.groups.split(",") if g.strip()]
    unknown = sorted(set(groups) - set(GROUPS))
    if unknown:
        from nfs_ros.errors import ConfigError

        raise ConfigError(f"unknown group(s) {', '.join(unknown)}; known: {', '.join(GROUPS)}")
    matrix = Matrix(args.json)
    rng = random.Random(args.seed)
    with _workdir(args.keep) as work, domain_coordinator.domain_id() as domain:
        bench = FaultBench(work, int(domain), matrix, rng, args.runs)
        try:
            for group in groups:
                getattr(bench, f"group_{group}")()
        finally:
            bench.close()
    summary = matrix.summary()
    if args.json:
        print(json.dumps({"summary": summary}))
    else:
        print(
            f"\ncases tried {summary['tried']}, handled {summary['handled']}, failed "
            f"{summary['failed']}; longest client wait after a fault "
            f"{summary['max_client_wait_s'] or 0:.2f} s (target {CLIENT_LIMIT:.0f} s); a client "
            f"started after its server died: {summary['max_fresh_client_s'] or 0:.2f} s "
            f"(--wait {FRESH_WAIT:g} s + start-up)"
        )
    return 0 if summary["failed"] == 0 else 1


@contextmanager
def _workdir(keep: Path | None) -> Iterator[Path]:
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
        yield keep
    else:
        with tempfile.TemporaryDirectory(prefix="nfs_bench_faults_") as tmp:
            yield Path(tmp)


def refused(finished: Finished | None, *, code: int = 1, why: str = "") -> tuple[bool, str]:
    """A refusal: the exit code, one clear line, no traceback (and the reason, if named)."""
    if finished is None:
        return False, "did not end"
    last = finished.stderr.strip().splitlines()[-1:] or [""]
    ok = finished.returncode == code and finished.one_clear_line and why.lower() in last[0].lower()
    detail = f"exit {finished.returncode}: {last[0][:110]}"
    return ok, detail


class FaultBench:
    """The groups of cases, sharing one observer and (when alive) one bringup."""

    def __init__(
        self, work: Path, domain: int, matrix: Matrix, rng: random.Random, runs: int
    ) -> None:
        self.work = work
        self.domain = domain
        self.matrix = matrix
        self.rng = rng
        self.runs = max(1, runs)
        self.observer = Observer(domain)
        self.bringup: Bringup | None = None
        self.starts = 0
        self.good_bag: Path | None = None
        self.killed_bags: list[Path] = []

    def close(self) -> None:
        self._stop_bringup()
        self.observer.close()

    # -- the system -------------------------------------------------------------------------

    def system(self) -> Bringup:
        """The running bringup (started, and its streams seen, when there is none)."""
        if self.bringup is not None and self.bringup.process.alive():
            return self.bringup
        self._stop_bringup()
        self.starts += 1
        bringup = Bringup(self.work / f"system{self.starts}", self.domain, name="bringup")
        bringup.wait_running()
        count = len(self.observer.statuses)
        wait_until(lambda: len(self.observer.statuses) > count, 30.0)
        self.bringup = bringup
        return bringup

    def _stop_bringup(self) -> None:
        if self.bringup is not None:
            self._check_log(self.bringup)
            self.bringup.stop()
            self.bringup = None

    def _check_log(self, bringup: Bringup) -> None:
        """A bringup that logged a traceback did not handle something."""
        err = bringup.process.stderr()
        if "Traceback" in err:
            where = err[err.index("Traceback") :].splitlines()[-1][:110]
            self.add("system", f"bringup {bringup.workdir.name} log", False, f"traceback: {where}")

    def idle(self, limit: float = FIX_LIMIT) -> bool:
        return wait_until(lambda: self.observer.last_state() in ("idle", "done", "failed"), limit)

    def add(
        self,
        group: str,
        name: str,
        handled: bool,
        detail: str,
        waited: float | None = None,
        *,
        fresh: bool = False,
    ) -> Case:
        return self.matrix.add(Case(group, name, handled, detail, waited, fresh))

    def serves_next(self, group: str, after: str) -> bool:
        """The system answers a normal request with a fix (after ``after``)."""
        system = self.system()
        self.idle()
        finished = system.find_north("--dwell", "1", "--json", timeout=FIX_LIMIT, name="next")
        ok = finished.returncode == 0
        detail = "fix" if ok else f"exit {finished.returncode}: {finished.stderr.strip()[-110:]}"
        self.add(group, f"next request served after {after}", ok, detail)
        if ok and self.good_bag is None:
            bags = sorted(system.bag_dir.glob("nfs_fix_*"))
            self.good_bag = bags[-1] if bags else None
        return ok

    def measuring(self, since: int, position: int = 0, limit: float = 60.0) -> bool:
        return self._state_seen("measuring", since, position, limit)

    def _state_seen(self, state: str, since: int, position: int, limit: float = 60.0) -> bool:
        return wait_until(lambda: self.observer.state_seen([state], since, position), limit)

    # -- requests ---------------------------------------------------------------------------

    def group_requests(self) -> None:
        group = "requests"
        system = self.system()
        cli_cases = [
            ("--dwell nan", ["--dwell", "nan"], "dwell"),
            ("--dwell inf", ["--dwell", "inf"], "dwell"),
            ("--dwell -1", ["--dwell", "-1"], "dwell"),
            ("--latitude 95", ["--latitude", "95"], "latitude"),
            ("--scheme nonsense", ["--scheme", "nonsense"], "unknown scheme"),
            ("--dwell 1e9 (jams the system if accepted)", ["--dwell", "1e9"], "dwell"),
            ("--dwell 5000 (beyond dwell_time's range)", ["--dwell", "5000"], "dwell"),
            ("two_position --dwell 1 (quadrant below min_dwell)", ["--scheme", "two_position",
             "--dwell", "1"], "min_dwell"),
            ("multi_position --dwell 3000 (beyond max_fix_time)", ["--scheme", "multi_position",
             "--dwell", "3000"], "max_fix_time"),
        ]  # fmt: skip
        for name, argv, why in cli_cases:
            self.idle()
            finished = system.find_north(*argv, timeout=REFUSAL_LIMIT, name="bad")
            ok, detail = refused(finished, why=why)
            self.add(group, name, ok, detail)
            if finished.returncode == -9 or not self.idle(5.0):  # accepted: it jams
                self.add(group, f"{name}: system jammed", False, "restarting the bringup")
                self._stop_bringup()
                system = self.system()
        for name, fields, why in (
            ("raw request dwell_time=NaN", {"dwell_time": math.nan}, "dwell"),
            ("raw request dwell_time=inf", {"dwell_time": math.inf}, "dwell"),
            ("raw request latitude=3 rad", {"use_latitude": True, "latitude": 3.0}, "latitude"),
            ("raw request latitude=NaN", {"use_latitude": True, "latitude": math.nan}, "latitude"),
        ):
            ok, detail = self._raw_request(fields, why)
            self.add(group, name, ok, detail)
        first = system.client("--dwell", "2", name="first")
        since = len(self.observer.statuses)
        if self.measuring(since):
            second = system.find_north(timeout=REFUSAL_LIMIT, name="second")
            ok, detail = refused(second, why="busy")
            self.add(group, "second request while one runs (busy)", ok, detail)
        else:
            self.add(group, "second request while one runs (busy)", False, "no first fix")
        done = first.wait(FIX_LIMIT)
        ok = done is not None and done.returncode == 0
        self.add(group, "the first request still ends with its fix", ok, _exit(done))
        self.serves_next(group, "bad requests")

    def _raw_request(self, fields: dict[str, Any], why: str) -> tuple[bool, str]:
        """A request straight over ROS (no client-side checks): the server must refuse it."""
        from nfs_interfaces.srv import FindNorth

        node = self.observer.node
        client = node.create_client(FindNorth, "find_north")
        try:
            if not wait_until(client.service_is_ready, 10.0):
                return False, "no find_north service"
            future = client.call_async(FindNorth.Request(**fields))
            if not wait_until(future.done, REFUSAL_LIMIT):
                return False, f"no answer within {REFUSAL_LIMIT:.0f} s (accepted?)"
            response = future.result()
            ok = not response.success and why in response.message.lower()
            return ok, f"success={response.success}: {response.message[:100]}"
        finally:
            node.destroy_client(client)
            self.idle(FIX_LIMIT)

    # -- parameter files --------------------------------------------------------------------

    def group_params(self) -> None:
        group = "params"
        bag = self._bag_for_replay()
        files: dict[str, tuple[dict[str, Any], int, str]] = {
            "int for a float (dwell_time: 10) is accepted": ({"dwell_time": 10}, 0, ""),
            "string for a number": ({"settle_time": "fast"}, 1, "settle_time"),
            "string for a bool": ({"record": "yes please"}, 1, "record"),
            "value outside the declared range": ({"dwell_time": 1e6}, 1, "dwell_time"),
            "NaN": ({"settle_time": math.nan}, 1, "settle_time"),
            "inf": ({"rotate_timeout": math.inf}, 1, "rotate_timeout"),
            "unknown key (typo) named with the closest": ({"dwel_time": 3.0}, 0, "dwell_time"),
        }
        for name, (values, code, why) in files.items():
            path = write_params(self.work / f"params_{len(name)}.yaml", {"orchestrator": values})
            finished = run_nfs(["replay", str(bag), "--params", str(path)], self.work, "replay")
            if code == 0:
                ok = finished.returncode == 0 and "Traceback" not in finished.stderr
                ok = ok and why in finished.stderr if why else ok
                self.add(group, f"replay: {name}", ok, _exit(finished))
            else:
                ok, detail = refused(finished, why=why)
                self.add(group, f"replay: {name}", ok, detail)
        duplicate = self.work / "duplicate.yaml"
        duplicate.write_text(
            "/**/orchestrator:\n  ros__parameters:\n    dwell_time: 5.0\n    dwell_time: 7.0\n"
        )
        finished = run_nfs(["replay", str(bag), "--params", str(duplicate)], self.work, "dup")
        ok, detail = refused(finished, why="dwell_time")
        self.add(group, "replay: duplicate key", ok, detail)
        bad = write_params(self.work / "bad_bringup.yaml", {"orchestrator": {"settle_time": "x"}})
        self._stop_bringup()
        started = run_nfs(
            ["bringup", "--sim", "--domain-id", str(self.domain), "--params", str(bad)],
            self.work,
            "bad_bringup",
            timeout=60.0,
        )
        ok, detail = refused(started, why="settle_time")
        self.add(group, "bringup: string for a number", ok, detail)

    def _bag_for_replay(self) -> Path:
        if self.good_bag is None:
            self.serves_next("bags", "nothing (a bag to damage)")
        if self.good_bag is None:
            raise RuntimeError("no fix, hence no bag to work with")
        return self.good_bag

    # -- bags -------------------------------------------------------------------------------

    def group_bags(self) -> None:
        from nfs_ros.bench.bag_damage import copy_bag

        group = "bags"
        good = self._bag_for_replay()
        second = 1_000_000_000
        streams = ("gyro/rate", "turntable/joint_states", "inclinometer/tilt")
        mcap = sorted(good.glob("*.mcap"))[0]
        damaged: dict[str, tuple[Path, str, str]] = {}

        def make(name: str) -> Path:
            return self.work / "bags" / name.replace(" ", "_")

        truncated = make("truncated")
        truncated.mkdir(parents=True)
        data = mcap.read_bytes()
        (truncated / mcap.name).write_bytes(data[: len(data) // 2])
        (truncated / "metadata.yaml").write_bytes((good / "metadata.yaml").read_bytes())
        damaged["truncated (cut in half)"] = (truncated, "refuse", "truncated")
        empty = make("empty")
        empty.mkdir()
        damaged["empty directory"] = (empty, "refuse", "")
        text = make("text")
        text.mkdir()
        (text / "x.mcap").write_text("this is not a bag\n")
        damaged["not an MCAP file"] = (text, "refuse", "")
        gyro_only = make("no joint states")
        copy_bag(good, gyro_only, lambda t, i, log, s: (log, s), ("gyro/rate",),
                 only=("gyro/rate",))  # fmt: skip
        damaged["no turntable/joint_states topic"] = (gyro_only, "refuse", "joint_states")
        back = make("gyro 5 s back")
        copy_bag(good, back, lambda t, i, log, s: (log, s - 5 * second if 800 <= i < 900 else s),
                 ("gyro/rate",))  # fmt: skip
        damaged["gyro block stamped 5 s back"] = (back, "flag", "gyro/rate")
        swapped = make("joints out of order")
        copy_bag(good, swapped, lambda t, i, log, s: (log, s - second // 5 if i % 40 == 7 else s),
                 ("turntable/joint_states",))  # fmt: skip
        damaged["joint states out of order"] = (swapped, "flag", "joint_states")
        reverse = make("time reversed")
        copy_bag(good, reverse, lambda t, i, log, s: (log, 3_700_000_000 * second - s), streams)
        damaged["time reversed"] = (reverse, "refuse", "backwards")
        for i, path in enumerate(self.killed_bags[:2]):
            damaged[f"recording killed by SIGKILL #{i + 1}"] = (path, "refuse", "truncated")
        for name, (path, expect, why) in damaged.items():
            finished = run_nfs(["replay", str(path), "--json"], self.work, "replay")
            if expect == "refuse":
                ok, detail = refused(finished, why=why)
            else:
                ok, detail = _flagged(finished, why)
            self.add(group, name, ok, detail)
        for i, path in enumerate(self.killed_bags[:2]):
            finished = run_nfs(
                ["replay", str(path), "--allow-truncated", "--json"], self.work, "replay"
            )
            ok = finished.returncode in (0, 1) and finished.one_clear_line
            self.add(group, f"killed recording #{i + 1} with --allow-truncated", ok,
                     _exit(finished))  # fmt: skip

    # -- signals to the system --------------------------------------------------------------

    def group_signals(self) -> None:
        group = "signals"
        for signum in (signal.SIGKILL, signal.SIGTERM, signal.SIGSTOP):
            for run_index in range(self.runs):
                name = f"{signal.Signals(signum).name} at a random point of a fix #{run_index + 1}"
                self._signal_case(group, name, signum, action=run_index % 2 == 1)
        self.serves_next(group, "the signals")

    def _signal_case(self, group: str, name: str, signum: int, *, action: bool) -> None:
        system = self.system()
        self.idle()
        mode = ["--action"] if action else []
        since = len(self.observer.statuses)
        client = system.client(*mode, "--dwell", "2", name="signalled")
        if not self.measuring(since, 0):
            self.add(group, name, False, "the fix never started")
            client.end(1.0)
            return
        time.sleep(self.rng.uniform(0.0, 8.0))  # somewhere in the four positions (or after)
        state = self.observer.last_state()
        system.process.signal(signum)
        fault = time.monotonic()
        finished = None
        if signum == signal.SIGSTOP:
            # Freeze the server for 3-6 s, but time the client while it is frozen: it should give
            # up on the silent server before the freeze ends, and its exit time is the figure.
            freeze = fault + self.rng.uniform(3.0, 6.0)
            finished = client.wait(freeze - fault, since=fault)
            time.sleep(max(0.0, freeze - time.monotonic()))
            system.process.signal(signal.SIGCONT)
        if finished is None:
            finished = client.wait(FIX_LIMIT, since=fault)
        if finished is None:
            client.end(1.0)
            self.add(group, name, False, f"client still waiting (signal while {state})")
            return
        waited = finished.waited
        if finished.returncode == 0:  # the fix was over before the signal took
            ok = finished.waited < CLIENT_LIMIT and not finished.stderr.count("Traceback")
            self.add(group, name, ok, f"fix completed (signal while {state})", waited)
        else:
            ok, detail = refused(finished)
            ok = ok and waited <= CLIENT_LIMIT
            self.add(group, name, ok, f"while {state}: {detail}", waited)
        if signum == signal.SIGTERM:
            ended = system.process.wait(15.0)
            self._check_log(system)
            ok = ended is not None
            bag_ok, bag_detail = _bags_complete(system.bag_dir)
            self.add(group, f"{name}: bringup exits, bag complete", ok and bag_ok,
                     ("exited" if ok else "still running") + f"; {bag_detail}")  # fmt: skip
        elif signum == signal.SIGKILL:
            system.process.wait(5.0)
            bags = sorted(system.bag_dir.glob("nfs_fix_*"))
            if bags:
                self.killed_bags.append(bags[-1])
        else:
            self.serves_next(group, name)

    # -- clients ----------------------------------------------------------------------------

    def group_clients(self) -> None:
        group = "clients"
        for action in (False, True, False, True):
            kind = "action" if action else "service"
            name = f"Ctrl-C on the {kind} client at a random point"
            system = self.system()
            self.idle()
            since = len(self.observer.statuses)
            client = system.client(*(["--action"] if action else []), "--dwell", "2", name=kind)
            if not self.measuring(since, 0):
                self.add(group, name, False, "the fix never started")
                client.end(1.0)
                continue
            time.sleep(self.rng.uniform(0.0, 4.0))
            state = self.observer.last_state()
            client.signal(signal.SIGINT)
            finished = client.wait(FIX_LIMIT)
            if finished is None:
                client.end(1.0)
                self.add(group, name, False, f"still waiting after Ctrl-C while {state}")
                continue
            why = "cancelled" if action else "abandoned"
            ok, detail = refused(finished, code=130, why=why)
            if finished.returncode == 0:  # the fix ended first
                ok, detail = True, "fix completed before the Ctrl-C"
            ok = ok and finished.waited <= CLIENT_LIMIT
            self.add(group, f"{name} ({state})", ok, detail, finished.waited)
            if action and finished.returncode == 130:
                home = self.idle(30.0) and wait_until(
                    lambda: "cancelled" in self.observer.statuses[-1].last_failure, 5.0
                )
                self.add(group, "cancelled fix ends (turntable home)", home,
                         self.observer.statuses[-1].last_failure[:100])  # fmt: skip
        self.serves_next(group, "Ctrl-C on clients")
        self._stop_bringup()
        started = time.monotonic()
        finished = Process(
            nfs_command("find-north", "--domain-id", str(self.domain)), self.work, "none"
        ).wait(60.0)
        ok, detail = refused(finished, why="no find_north")
        self.add(group, "client with no system running", ok,
                 f"{detail} after {time.monotonic() - started:.1f} s")  # fmt: skip
        system = self.system()
        self.idle()
        system.process.signal(signal.SIGKILL)
        system.process.wait(5.0)
        killed = time.monotonic()
        client = Process(
            nfs_command("find-north", "--domain-id", str(self.domain), "--dwell", "1"),
            self.work,
            "stale",
        )
        finished = client.wait(60.0, since=killed)
        if finished is None:
            client.end(1.0)
            self.add(group, "client just after its server was SIGKILLed", False, "still waiting")
        else:
            ok, detail = refused(finished)
            self.add(group, "client just after its server was SIGKILLed", ok, detail,
                     finished.waited, fresh=True)  # fmt: skip
        self.bringup = None

    # -- start-up ---------------------------------------------------------------------------

    def group_startup(self) -> None:
        """A robot's bringup script: find-north the moment the system starts (issue 11 #5)."""
        group = "startup"
        for attempt in range(1, self.runs + 2):
            self._stop_bringup()
            self.starts += 1
            bringup = Bringup(self.work / f"system{self.starts}", self.domain, name="bringup")
            client = bringup.client("--wait", "60", "--dwell", "1", "--json", name="early")
            finished = client.wait(FIX_LIMIT + 60.0)
            self.bringup = bringup
            if finished is None:
                client.end(1.0)
            ok = finished is not None and finished.returncode == 0
            self.add(group, f"first request as the system starts #{attempt}", ok, _exit(finished))

    # -- devices (in this process: the simulated devices misbehave on command) --------------

    def group_devices(self) -> None:
        from nfs_ros.bench.inprocess import InProcessSystem

        group = "devices"
        self._stop_bringup()
        with InProcessSystem(self.domain, self.work / "inprocess") as rig:
            cases: list[tuple[str, str, Callable[[], None], Callable[[], None], str]] = [
                ("gyro port vanishes mid-dwell", "measuring", rig.gyro_vanish, rig.gyro_restore,
                 "gyro/rate"),
                ("inclinometer port vanishes mid-dwell", "measuring", rig.tilt_vanish,
                 rig.tilt_restore, "inclinometer/tilt"),
                ("turntable stalls mid-move", "rotating", rig.stall, rig.unstall, "turntable"),
                ("turntable port vanishes mid-move", "rotating", rig.table_vanish,
                 rig.table_restore, "turntable"),
            ]  # fmt: skip
            for name, when, fault, repair, why in cases:
                self.idle()
                since = len(self.observer.statuses)
                client = Process(
                    nfs_command("find-north", "--domain-id", str(self.domain), "--dwell", "3"),
                    self.work,
                    "device",
                )
                seen = self._state_seen(when, since, 1)
                if not seen:
                    client.end(1.0)
                    self.add(group, name, False, f"never {when}")
                    continue
                fault()
                finished = client.wait(FIX_LIMIT)
                repair()
                if finished is None:
                    client.end(1.0)
                    self.add(group, name, False, "client still waiting")
                    continue
                ok, detail = refused(finished, why=why)
                self.add(group, name, ok, detail)
                self.idle()
                again = Process(
                    nfs_command("find-north", "--domain-id", str(self.domain), "--dwell", "1"),
                    self.work,
                    "again",
                ).wait(FIX_LIMIT)
                ok = again is not None and again.returncode == 0
                self.add(group, f"next request served after: {name}", ok, _exit(again))
            alive = rig.spinning()
            self.add(group, "the nodes still spin", alive, "yes" if alive else "executor died")


def _exit(finished: Finished | None) -> str:
    if finished is None:
        return "did not end"
    last = finished.stderr.strip().splitlines()[-1:] or [""]
    return f"exit {finished.returncode}" + (f": {last[0][:100]}" if last[0] else "")


def _flagged(finished: Finished, why: str) -> tuple[bool, str]:
    """A fix the data still allows, flagged: exit 0, `reliable: false` naming ``why``, and the
    warning on stderr."""
    if finished.returncode != 0:
        return False, _exit(finished)
    try:
        out = json.loads(finished.stdout)
    except json.JSONDecodeError:
        return False, "no JSON"
    ok = not out["reliable"] and why in out["warning"] and "warning" in finished.stderr
    return ok, f"reliable={out['reliable']}: {out['warning'][:100]}"


def _bags_complete(bag_dir: Path) -> tuple[bool, str]:
    from nfs_ros.bag.reader import read_bag
    from nfs_ros.errors import NfsError

    bags = sorted(bag_dir.glob("nfs_fix_*"))
    if not bags:
        return True, "no bag"
    try:
        contents = read_bag(bags[-1])
    except NfsError as exc:
        return False, f"bag: {exc}"
    return bool(contents.complete), "bag complete" if contents.complete else "bag truncated"
