"""``softhand compare A B``: two reconstructions of the same frames (docs/reconstruct.md, "compare")."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from batch.compare import PHI_MIN_THETA_DEG, compare
from batch.errors import BatchError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "compare",
        help="compare two reconstructions of the same frames",
        description=(
            "Compare two reconstructions of the same frames (folders with a frames.csv, or the files): per "
            "finger the θ and φ differences (median, p95, max), the frames that changed from ok to failed "
            "and back, the largest changes; writes compare.md/.html/.json, theta_diff.png and compare.rrd."
        ),
    )
    p.add_argument("a", type=Path, help="the first reconstruction (A)")
    p.add_argument("b", type=Path, help="the second (B); differences are B − A")
    p.add_argument("--out", type=Path, default=Path("comparison"), help="output folder (./comparison)")
    p.add_argument(
        "--phi-min-theta",
        type=float,
        default=PHI_MIN_THETA_DEG,
        help=f"compare φ only where both bend at least this much, degrees (default {PHI_MIN_THETA_DEG:g})",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_compare)


def _compare(args: argparse.Namespace) -> int:
    from batch.compare_report import write  # matplotlib and rerun only for this command

    try:
        result = compare(args.a, args.b, args.phi_min_theta)
    except BatchError as exc:
        print(f"softhand: error: {exc}", file=sys.stderr)
        return 2
    paths = write(result, args.out)
    s = result.summary()
    if args.json:
        print(json.dumps({**s, "files": {k: str(v) for k, v in paths.items()}}, indent=2))
        return 0
    print(
        f"{s['frames_compared']} frames compared; ok→failed {len(s['ok_to_failed'])}, failed→ok {len(s['failed_to_ok'])}"
    )
    for f, d in s["per_finger"].items():
        t = d["theta_deg"]
        if t["n"]:
            print(
                f"  {f}  Δθ median {t['median']:.2g}°  p95 {t['p95']:.2g}°  max {t['max']:.2g}°  ({t['n']} frames)"
            )
    print(f"report: {paths['html']}  recording: {paths['rrd']}")
    return 0
