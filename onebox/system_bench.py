"""``fil-bench``: the system's figures in one run, each beside its baseline or target.

Runs the three benchmarks the other parts define, in this order, and then one summary table:
``sim.bench`` (frames/s in one and two processes), ``fil.bench`` (training samples/s per preset, a transfer
epoch on cached features against full back-propagation) and ``onebox.cloud_bench`` (uploads from 1, 10 and
50 robots at once through gunicorn, PostgreSQL and Redis, against the decoder plus a file write in one
process; a fusion round's time on 1k and 10k scenes). Writes ``bench.json`` and ``bench.md``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fil.clikit import interruptible, parse, parser


def _line(rows: list[tuple[str, str, str]], name: str, measured: str, baseline: str) -> None:
    rows.append((name, measured, baseline))
    print(f"  {name:58s} {measured:28s} {baseline}", flush=True)


def run_bench(quick: bool = False, out: Path = Path("reports/bench")) -> dict:
    from fil import bench as fil_bench  # noqa: PLC0415
    from onebox import cloud_bench  # noqa: PLC0415 (only this command needs the cloud)
    from sim import bench as sim_bench  # noqa: PLC0415

    out.mkdir(parents=True, exist_ok=True)
    print("== the world (sim.bench)", flush=True)
    s = sim_bench.run_bench(quick=quick)
    print("== the learning core (fil.bench)", flush=True)
    f = fil_bench.run_bench(quick=quick)
    print("== the cloud (onebox.cloud_bench)", flush=True)
    cloud_bench.main([*(["--quick"] if quick else []), "--out", str(out / "cloud")])
    c = json.loads((out / "cloud" / "bench.json").read_text())

    rows: list[tuple[str, str, str]] = []
    print("== summary", flush=True)
    r = s["render_fps"]
    _line(
        rows,
        "three-sensor render, frames/s (1 / 2 processes)",
        f"{r['1_process']:.0f} / {r['2_processes']:.0f}",
        "DESIGN.md: about 400 / 760",
    )
    r = s["collect_labelled_fps"]
    _line(
        rows,
        "collection, labelled frames/s (1 / 2 processes)",
        f"{r['1_process']:.0f} / {r['2_processes']:.0f}",
        f"target >= {sim_bench.COLLECT_TARGET_FPS:.0f} and >= {sim_bench.SCALING_TARGET}x",
    )
    for key, row in f["train"].items():
        target = f"target >= {fil_bench.FAST_TARGET_SPS:.0f}" if key.startswith("fast/") else ""
        _line(rows, f"training {key}, samples/s ({row['params']:,} params)", f"{row['samples_per_s']:,}", target)
    t = f["transfer"]
    _line(
        rows,
        f"transfer epoch, {t['frames']} frames: cached features",
        f"{t['cached_head_epoch_s']:.4f} s",
        f"full back-propagation {t['full_backprop_epoch_s']:.3f} s ({t['speedup']:.1f}x)",
    )
    base = c["decode_write"]
    for u in c["uploads"]:
        who = f"{u['robots']} robot{'s' if u['robots'] > 1 else ''}"
        _line(
            rows,
            f"uploads, {who} at once: p50 / p95",
            f"{u['p50_ms']:.1f} / {u['p95_ms']:.1f} ms",
            f"decode + write, one process: {base['p50_ms']:.1f} / {base['p95_ms']:.1f} ms",
        )
    for rd in c["rounds"]:
        per_k = rd["total_s"] / (rd["scenes"] / 1000)
        _line(
            rows,
            f"fusion round on {rd['scenes']:,} scenes ({rd['epochs']} guide epochs): per 1k scenes",
            f"{per_k:.1f} s (labelling {rd['labelling_s'] / (rd['scenes'] / 1000):.2f} s)",
            f"total {rd['total_s']:.1f} s",
        )
    curve = c.get("curve") or {}
    if curve.get("speedup"):
        sp = curve["speedup"]
        _line(
            rows,
            f"labelling {sp['uploads']} uploads in chunks: 2 workers against 1",
            f"{sp['labelling']:.2f}x",
            f"target >= {cloud_bench.CURVE_SPEEDUP_TARGET}x at {cloud_bench.CURVE_SPEEDUP_AT} uploads x 10k scenes",
        )
    for w, v in (curve.get("projection") or {}).get("workers", {}).items():
        _line(rows, f"projected round, 1,000 robots x 100k scenes, {w} worker(s)", f"{v['total_s'] / 3600:.2f} h", "")
    res = {"quick": quick, "sim": s, "fil": f, "cloud": c, "summary": [list(x) for x in rows]}
    (out / "bench.json").write_text(json.dumps(res, indent=1))
    md = ["| figure | measured | baseline or target (same run) |", "|---|---|---|"]
    md += [f"| {a} | {b} | {x} |" for a, b, x in rows]
    (out / "bench.md").write_text("\n".join(md) + "\n")
    print(f"wrote {out / 'bench.json'}, {out / 'bench.md'} and {out / 'cloud' / 'bench.png'}", flush=True)
    return res


def build_parser() -> argparse.ArgumentParser:
    from onebox import soak  # noqa: PLC0415

    p = parser("fil-bench", "The system's figures beside their baselines (fil-bench soak: the soak run).")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (about a minute less)")
    p.add_argument("--out", default="reports/bench", help="where bench.json, bench.md and cloud/ go")
    sub = p.add_subparsers(dest="command", required=False, metavar="{soak}")
    soak.add_parser(sub)
    return p


@interruptible
def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = parse(ap, argv)
    if args.command == "soak":
        from onebox import soak  # noqa: PLC0415

        soak.check_args(ap, args)
        res = soak.run_soak(args.minutes, args.robots, args.every, Path(args.out))
        return 0 if all(met is not False for _, met, _ in soak.targets(res)) else 1
    run_bench(quick=args.quick, out=Path(args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
