"""The ten worst requests per request family and their causes (issue 34, item 3): prints one
markdown table per family, asserts nothing.

    PYTHONPATH=. .venv/bin/python benchmarks/worst_requests.py RUN [--reference REF] [--count 10]
        [--model models/default.npz] [--out FILE.md]

RUN is the ``families/`` folder of a ``flexarm evaluate ... --families N`` run with method bpnn;
REF the same folder of a run with method pso on the same requests (the same seed and N; default
RUN itself).  Each request is replanned with the model and diagnosed by
:func:`flexarm_planner.evaluation.worst.diagnose` (safety net, limits, refinement, proposal).
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from flexarm_planner.evaluation.worst import diagnose, worst_requests
from flexarm_planner.physics.arm import default_arm
from flexarm_planner.planning.planner import Planner


def _samples(folder: Path, family: str) -> list[dict]:
    with open(folder / family / "results.json") as f:
        return json.load(f)["samples"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path)
    p.add_argument("--reference", type=Path, default=None)
    p.add_argument("--count", type=int, default=10)
    p.add_argument("--model", default="models/default.npz")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    reference = args.reference or args.run
    planner = Planner(default_arm(), model=args.model)
    lines = [f"Worst requests per family: BPNN ({args.run}) against PSO ({reference}); "
             "suppression paper / coupled, %; gap = mean of the two gaps, points.", "",
             "Mean suppression per family (paper / coupled):", ""]
    families = sorted(d.name for d in args.run.iterdir() if (d / "results.json").exists()
                      and (reference / d.name / "results.json").exists())
    lines += ["| family | requests | BPNN | PSO | BPNN / PSO | BPNN worse than QC |",
              "| --- | --- | --- | --- | --- | --- |"]
    for family in families:
        rows = worst_requests(_samples(args.run, family), None, _samples(reference, family))
        b = np.array([w.bpnn for w in rows])
        q = np.array([w.pso for w in rows])
        share = 100 * b.mean(axis=0) / q.mean(axis=0)
        worse = int(np.sum(np.any(b < 0.0, axis=1)))
        lines.append(f"| {family} | {len(rows)} | {100 * b[:, 0].mean():.1f} / "
                     f"{100 * b[:, 1].mean():.1f} % | {100 * q[:, 0].mean():.1f} / "
                     f"{100 * q[:, 1].mean():.1f} % | {share[0]:.1f} / {share[1]:.1f} % | "
                     f"{worse} |")
    lines.append("")
    causes_all: Counter = Counter()
    for family in families:
        rows = worst_requests(_samples(args.run, family), args.count,
                              _samples(reference, family))
        lines += [f"### {family}", "",
                  "| # | request | T s | BPNN | PSO | gap | candidate | cause | detail |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        causes: Counter = Counter()
        for w in rows:
            cause, detail = diagnose(planner, w)
            causes[cause.value] += 1
            req = (f"[{', '.join(f'{x:.2f}' for x in w.start)}] -> "
                   f"[{', '.join(f'{x:.2f}' for x in w.goal)}]")
            lines.append(f"| {w.index} | {req} | {w.duration:.2f} | {100 * w.bpnn[0]:.1f} / "
                         f"{100 * w.bpnn[1]:.1f} | {100 * w.pso[0]:.1f} / {100 * w.pso[1]:.1f} | "
                         f"{100 * w.gap:.1f} | {w.candidate} | {cause.value} | {detail} |")
            print(f"{family} {w.index}: gap {100 * w.gap:.1f} points, {cause.value}", flush=True,
                  file=sys.stderr)
        causes_all.update(causes)
        lines += ["", "causes: " + ", ".join(f"{k} {v}" for k, v in causes.most_common()), ""]
    lines.append("all families: " + ", ".join(f"{k} {v}" for k, v in causes_all.most_common()))
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out is not None:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
