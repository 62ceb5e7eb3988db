"""`make bench`: every benchmark of the core, one Markdown section each.

Run on a quiet machine: the figures are wall-clock times. Each section's module can also be run
alone (``python -m lt_core.benchmarks.<name> --help``).
"""

from __future__ import annotations

import argparse
import platform

import torch

from . import geometry, models, people, pipeline, sync


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="fewer repeats, no paper preset")
    args = parser.parse_args(argv)
    repeats = "2" if args.quick else "5"
    print(
        f"# lt_core benchmarks\n\ntorch {torch.__version__}, {platform.processor() or platform.machine()}, "
        f"{torch.get_num_threads()} default threads, run with {args.threads}\n"
    )
    print("## Triangulation and unprojection\n")
    geometry.main(["--threads", str(args.threads), "--repeats", repeats])
    print("\n## Models, one 4-view frame\n")
    models.main(["--threads", str(args.threads), "--repeats", repeats] + ([] if args.quick else ["--paper"]))
    print("\n## Whole pipeline, 4 cameras at 1000x1000\n")
    pipeline.main(["--threads", str(args.threads), "--repeats", repeats])
    print("\n## Several people: a tracked set of the real footage with P people, 1 thread\n")
    people.main(["--repeats", repeats])
    print("\n## Stream synchronisation\n")
    print(sync.markdown_table(sync.benchmark_sync()))


if __name__ == "__main__":
    main()
