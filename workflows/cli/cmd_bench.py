"""``twoscale bench``: the benchmark suite, ``bench.json`` and ``bench.md`` (issue 10)."""

from __future__ import annotations

import shlex
import sys

from workflows.cli.common import writable_dir


def register(groups) -> None:
    p = groups[None].add_parser(
        "bench",
        help="measure the engines on real slope batches, the slope's time split, generation",
    )
    p.add_argument(
        "--quick", action="store_true", help="a smaller suite, under a minute (no LAMMPS slope)"
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        default="bench_results",
        help="write bench.json and bench.md into DIR (default: bench_results)",
    )
    p.set_defaults(run=run)


def run(args) -> int:
    from coupler.atomic_files import write_json, write_text
    from workflows.benchsuite.report import bench_markdown
    from workflows.benchsuite.suite import run_suite

    out = writable_dir(args.out)
    command = "twoscale bench" + (" --quick" if args.quick else "")

    def progress(line: str) -> None:
        print(f"bench: {line}", file=sys.stderr, flush=True)

    record = run_suite(quick=args.quick, progress=progress)
    record["argv"] = shlex.join(sys.argv)
    write_json(out / "bench.json", record)
    write_text(out / "bench.md", bench_markdown(record, command))
    failed = [c["target"] for c in record["checks"] if c["met"] is False]
    progress(f"wrote {out / 'bench.json'} and {out / 'bench.md'}")
    if failed:
        progress(f"targets missed: {', '.join(failed)}")
    return 0
