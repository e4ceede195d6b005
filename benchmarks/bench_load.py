"""Load benchmark of the planner service (issue 14): N client processes x M requests each.

Starts a planner (`flexarm planner`, its own domain id, loopback) unless --no-planner, then N
client processes that each send M PlanTrajectory requests one after another, a seeded mix of
in-domain ``bpnn``, ``qc`` and invalid requests (10 kinds of bad field), and prints:

- lost: requests without a response after every attempt (attempt timeout --timeout, 10 s;
  --retries further attempts, 0 by default so that the transport's losses are counted raw);
- retried: attempts that timed out and were sent again;
- failed: valid requests answered success = false; accepted: invalid requests answered
  success = true; internal: responses whose message is an "internal planner error";
- latency p50 / p99 / max [ms] of the answered requests (send to response, client side),
  throughput [responses/s] over the whole run;
- first-1000 vs last-1000: p50 latency of the 1000 earliest and the 1000 latest requests (by
  send time over all clients; 10 % of the requests when there are fewer than 2000) and their
  ratio (no slow-down over time).

    .venv/bin/python benchmarks/bench_load.py                      # 8 x 1000, fixed QoS
    .venv/bin/python benchmarks/bench_load.py --executor single    # Python client executors
    .venv/bin/python benchmarks/bench_load.py --clients 8 --requests 125 --depth 10 \
        --client-depth 10 --mix bpnn=1 --executor single           # the issue's set-up, ROS QoS
    .venv/bin/python benchmarks/bench_load.py --json out.json      # also write the figures
    .venv/bin/python benchmarks/bench_load.py --param bpnn_refine_model:=paper   # the old default

Exit status 0 when the targets hold (0 lost, 0 internal, 0 failed, 0 accepted), 1 otherwise.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
os.environ.pop("ROS_STATIC_PEERS", None)

SERVICE = "/flexarm/plan_trajectory"
INTERNAL = "internal planner error"

#: the invalid kinds: (name, how the request is spoiled)
INVALID_KINDS = ("nan_goal", "goal_beyond_limit", "two_joints", "negative_duration",
                 "unknown_method", "padded_method", "huge_start_velocity", "inf_acceleration",
                 "wrong_joint_names", "huge_duration")


def _domain():
    """(goal_lo, goal_hi, T_lo, T_hi) of the shipped model's training domain (positions)."""
    from flexarm_planner.planning.bpnn import BpnnModel
    from flexarm_planner.resources import default_model_path

    d = BpnnModel.load(default_model_path()).domain
    glo, ghi = np.asarray(d["goal_lower"])[:, 0], np.asarray(d["goal_upper"])[:, 0]
    slo, shi = np.asarray(d["start_lower"])[:, 0], np.asarray(d["start_upper"])[:, 0]
    return slo, shi, glo, ghi, float(d["duration_lower"]), float(d["duration_upper"])


def make_request(rng: np.random.Generator, kind: str, dom):
    """A PlanTrajectory.Request of ``kind`` ('bpnn', 'qc' or one of INVALID_KINDS)."""
    from flexarm_interfaces.srv import PlanTrajectory
    from flexarm_planner.errors import MotorLimitError
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.planning.request import validate_request

    slo, shi, glo, ghi, tlo, thi = dom

    def inside(lo, hi):  # uniform in the middle 90 % of [lo, hi] (a point box stays a point)
        return lo + (hi - lo) * rng.uniform(0.05, 0.95, np.shape(lo))

    req = PlanTrajectory.Request()
    while True:  # the domain's requests keep the motor limits (the planner refuses the others)
        req.start.positions = np.atleast_1d(inside(slo, shi)).tolist()
        req.goal.positions = np.atleast_1d(inside(glo, ghi)).tolist()
        req.duration = float(inside(tlo, thi))
        try:
            validate_request(default_arm(), req.start.positions, req.goal.positions,
                             req.duration, "qc")
            break
        except MotorLimitError:
            continue
    req.method = "bpnn" if kind == "bpnn" else "qc"
    n = len(req.goal.positions)
    if kind == "nan_goal":
        req.goal.positions[int(rng.integers(n))] = float("nan")
    elif kind == "goal_beyond_limit":
        req.goal.positions[int(rng.integers(n))] = 50.0
    elif kind == "two_joints":
        req.goal.positions = req.goal.positions[:2]
    elif kind == "negative_duration":
        req.duration = -float(rng.uniform(0.1, 2.0))
    elif kind == "unknown_method":
        req.method = "rrt"
    elif kind == "padded_method":
        req.method = " bpnn "
    elif kind == "huge_start_velocity":
        req.method = "bpnn"
        req.start.velocities = [1e6, 0.0, 0.0][:n] + [0.0] * max(0, n - 3)
    elif kind == "inf_acceleration":
        req.goal.accelerations = [float("inf")] + [0.0] * (n - 1)
    elif kind == "wrong_joint_names":
        req.joint_names = [f"j{i}" for i in range(n)]
    elif kind == "huge_duration":
        req.duration = 1e9
    return req


# ---------------------------------------------------------------------------- worker process

def worker(args) -> int:
    """One client process: wait for the go file, send the requests, write the records."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from flexarm_interfaces.srv import PlanTrajectory
    from flexarm_planner.ros.client import call_with_retries
    from flexarm_planner.ros.qos import service_qos

    rng = np.random.default_rng([args.seed, args.worker])
    mix = dict(json.loads(args.mix_json))
    kinds, weights = list(mix), np.array(list(mix.values()), dtype=float)
    weights /= weights.sum()
    dom = _domain()
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(f"bench_load_{args.worker}_{os.getpid()}", context=ctx)
    cli = node.create_client(PlanTrajectory, SERVICE, qos_profile=service_qos(args.client_depth))
    if args.executor == "events":
        from rclpy.experimental import EventsExecutor

        ex = EventsExecutor(context=ctx)
    else:
        ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    records = []
    retried = [0]

    def wait(fut, timeout):
        ex.spin_until_future_complete(fut, timeout_sec=timeout)
        return fut.done()

    def log(line):
        retried[0] += 1
        print(f"worker {args.worker}: {line}", file=sys.stderr, flush=True)

    try:
        if not cli.wait_for_service(timeout_sec=60.0):
            print(f"worker {args.worker}: no service", file=sys.stderr, flush=True)
            return 1
        Path(args.ready_dir, f"ready{args.worker}").touch()
        go = Path(args.ready_dir, "go")
        while not go.exists():
            time.sleep(0.01)
        for i in range(args.requests):
            kind = kinds[int(rng.choice(len(kinds), p=weights))]
            if kind == "invalid":
                kind = INVALID_KINDS[int(rng.integers(len(INVALID_KINDS)))]
            req = make_request(rng, kind, dom)
            t_send = time.time()
            t0 = time.perf_counter()
            try:
                resp = call_with_retries(cli, req, wait, args.timeout, args.retries, log)
            except TimeoutError:
                resp = None
            lat = time.perf_counter() - t0
            records.append({"i": i, "kind": kind, "t_send": t_send, "latency": lat,
                            "answered": resp is not None,
                            "success": bool(resp.success) if resp is not None else None,
                            "message": resp.message[:300] if resp is not None else ""})
    finally:
        Path(args.out).write_text(json.dumps({"records": records, "retried": retried[0]}))
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return 0


# ---------------------------------------------------------------------------- main process

def _wait_line(log: Path, proc, needle: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if needle in log.read_text():
            return
        if proc.poll() is not None:
            raise RuntimeError(f"planner exited before {needle!r}:\n{log.read_text()}")
        time.sleep(0.1)
    raise TimeoutError(f"no {needle!r} from the planner within {timeout:g} s")


def summarise(records: list[dict], retried: int, wall: float) -> dict:
    valid = {"bpnn", "qc"}
    answered = [r for r in records if r["answered"]]
    lat = np.array([r["latency"] for r in answered]) * 1e3
    order = sorted(records, key=lambda r: r["t_send"])
    k = 1000 if len(order) >= 2000 else max(1, len(order) // 10)

    def p50(rs):
        a = [r["latency"] * 1e3 for r in rs if r["answered"]]
        return float(np.median(a)) if a else float("nan")

    first, last = p50(order[:k]), p50(order[-k:])
    out = {
        "requests": len(records), "answered": len(answered),
        "lost": sum(not r["answered"] for r in records),
        "lost_at": sorted({(r["kind"], r["i"]) for r in records if not r["answered"]})[:20],
        "retried": retried,
        "failed": sum(r["answered"] and r["kind"] in valid and not r["success"] for r in records),
        "accepted_invalid": sum(r["answered"] and r["kind"] not in valid and r["success"]
                                for r in records),
        "internal": sum(INTERNAL in r["message"] for r in records),
        "p50_ms": float(np.percentile(lat, 50)) if lat.size else float("nan"),
        "p99_ms": float(np.percentile(lat, 99)) if lat.size else float("nan"),
        "max_ms": float(lat.max()) if lat.size else float("nan"),
        "throughput": len(answered) / wall if wall > 0 else float("nan"),
        "wall_s": wall, "window": k, "first_p50_ms": first, "last_p50_ms": last,
        "last_first_ratio": last / first if first > 0 else float("nan"),
    }
    fails = [r for r in records if r["answered"] and (
        (r["kind"] in valid and not r["success"]) or (r["kind"] not in valid and r["success"])
        or INTERNAL in r["message"])]
    out["examples"] = [f"{r['kind']}: success={r['success']}: {r['message'][:160]}"
                       for r in fails[:8]]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--requests", type=int, default=1000, help="requests per client")
    ap.add_argument("--mix", default="bpnn=0.45,qc=0.45,invalid=0.10",
                    help="weights of bpnn, qc and invalid requests")
    ap.add_argument("--timeout", type=float, default=10.0, help="attempt timeout [s]")
    ap.add_argument("--retries", type=int, default=0, help="retries of a timed-out request")
    ap.add_argument("--depth", type=int, default=None,
                    help="planner parameter service_depth (default: the node's, 1000)")
    ap.add_argument("--client-depth", type=int, default=1000,
                    help="history depth of the clients' service QoS (ROS default: 10)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--executor", choices=("single", "events"), default="events",
                    help="the clients' executor: rclpy.experimental.EventsExecutor (default; "
                         "it discards the other clients' responses in C++) or rclpy's "
                         "SingleThreadedExecutor (one Python iteration per response of any "
                         "client: the clients fall behind, docs/robustness.md)")
    ap.add_argument("--no-planner", action="store_true", help="use a planner already running")
    ap.add_argument("--param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a further planner parameter (repeatable), e.g. "
                         "bpnn_refine_model:=paper")
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    ap.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--ready-dir", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--mix-json", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker is not None:
        return worker(args)

    mix = {}
    for part in args.mix.split(","):
        name, _, w = part.partition("=")
        if name not in ("bpnn", "qc", "invalid"):
            ap.error(f"--mix: unknown kind {name!r}")
        mix[name] = float(w)
    tmp = Path(tempfile.mkdtemp(prefix="bench_load_"))
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    planner = None
    print(f"bench_load: {args.clients} clients x {args.requests} requests, mix {mix}, attempt "
          f"timeout {args.timeout:g} s, retries {args.retries}, client depth "
          f"{args.client_depth}, planner depth {args.depth or 'default (1000)'}, client executor "
          f"{args.executor}, planner parameters {args.param or 'the shipped config'}, "
          f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.2f}", flush=True)
    try:
        if not args.no_planner:
            log = tmp / "planner.log"
            cmd = [sys.executable, "-m", "flexarm_planner.cli", "planner"]
            params = ([f"service_depth:={args.depth}"] if args.depth is not None else [])
            params += args.param
            if params:
                cmd += ["--ros-args"] + [a for p in params for a in ("-p", p)]
            planner = subprocess.Popen(cmd, env=env, stdout=open(log, "w"),
                                       stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
            _wait_line(log, planner, "planner ready", 120)
        workers = []
        for w in range(args.clients):
            cmd = [sys.executable, __file__, "--worker", str(w), "--ready-dir", str(tmp),
                   "--out", str(tmp / f"w{w}.json"), "--mix-json", json.dumps(list(mix.items())),
                   "--requests", str(args.requests), "--timeout", str(args.timeout),
                   "--retries", str(args.retries), "--client-depth", str(args.client_depth),
                   "--seed", str(args.seed), "--executor", args.executor]
            workers.append(subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL))
        deadline = time.monotonic() + 120
        while sum(Path(tmp, f"ready{w}").exists() for w in range(args.clients)) < args.clients:
            if time.monotonic() > deadline or any(p.poll() is not None for p in workers):
                raise RuntimeError("client processes did not come up")
            time.sleep(0.05)
        t0 = time.monotonic()
        Path(tmp, "go").touch()
        for p in workers:
            p.wait()
        wall = time.monotonic() - t0
        records, retried = [], 0
        for w in range(args.clients):
            d = json.loads(Path(tmp, f"w{w}.json").read_text())
            records += d["records"]
            retried += d["retried"]
        if planner is not None and planner.poll() is not None:
            print(f"bench_load: the planner DIED (exit {planner.returncode})", flush=True)
    finally:
        if planner is not None and planner.poll() is None:
            planner.send_signal(2)
            try:
                planner.wait(10)
            except subprocess.TimeoutExpired:
                planner.kill()
        if planner is not None:  # the node's own view: its periodic summaries (request_log)
            summaries = [ln.strip() for ln in (tmp / "planner.log").read_text().splitlines()
                         if "requests in the last" in ln]
            print("planner's summaries:" + "".join(f"\n  {ln}" for ln in summaries), flush=True)
        shutil.rmtree(tmp, ignore_errors=True)
    if not records:
        print("bench_load: no records (the client processes failed)", flush=True)
        return 1
    s = summarise(records, retried, wall)
    s["config"] = {"clients": args.clients, "requests": args.requests, "mix": mix,
                   "timeout": args.timeout, "retries": args.retries, "depth": args.depth,
                   "client_depth": args.client_depth, "load_average_end": os.getloadavg()[0]}
    print(f"requests {s['requests']}, answered {s['answered']}, lost {s['lost']}, retried "
          f"{s['retried']}, failed {s['failed']}, accepted invalid {s['accepted_invalid']}, "
          f"internal errors {s['internal']}")
    if s["lost"]:
        print(f"  lost (kind, request index of its client): {s['lost_at']}")
    for e in s["examples"]:
        print(f"  {e}")
    print(f"latency p50 {s['p50_ms']:.1f} ms, p99 {s['p99_ms']:.1f} ms, max {s['max_ms']:.1f} ms;"
          f" throughput {s['throughput']:.0f} responses/s over {s['wall_s']:.1f} s")
    print(f"p50 latency first {s['window']}: {s['first_p50_ms']:.1f} ms, last {s['window']}: "
          f"{s['last_p50_ms']:.1f} ms, ratio last/first {s['last_first_ratio']:.2f}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(s, indent=1))
    ok = s["lost"] == 0 and s["internal"] == 0 and s["failed"] == 0 and s["accepted_invalid"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
