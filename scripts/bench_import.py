"""How long ``import htmnet; htmnet.load`` takes in a fresh interpreter, and what it loads.

    python scripts/bench_import.py [--src src] [--src OTHER/src] [--repeats 5]

Each round starts one interpreter per ``--src`` (interleaved, so that a change of the machine's
load hits all of them alike) that imports htmnet from that folder and resolves ``htmnet.load``;
prints, per folder, the median wall time and whether Lightning, ``htmnet.train``,
``htmnet.sweeps`` or the scene generator (``htmnet.data.synthetic``) were loaded.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PROBE = """
import json, sys, time
start = time.perf_counter()
import htmnet
htmnet.load
seconds = time.perf_counter() - start
roots = ("lightning", "htmnet.train", "htmnet.sweeps", "htmnet.data.synthetic")
loaded = sorted(root for root in roots if any(name == root or name.startswith(root + ".") for name in sys.modules))
print(json.dumps({"seconds": seconds, "loaded": loaded, "modules": len(sys.modules)}))
"""


def probe(src: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    result = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    return json.loads(result.stdout)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--src", type=Path, action="append", help="a folder holding the htmnet package (repeatable)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    sources = [path.resolve() for path in args.src or [REPO / "src"]]
    runs = {src: [] for src in sources}
    for _ in range(args.repeats):
        for src in sources:
            runs[src].append(probe(src))
    for src, records in runs.items():
        seconds = [record["seconds"] for record in records]
        print(f"{src}: import htmnet; htmnet.load  median {statistics.median(seconds):.2f} s "
              f"(min {min(seconds):.2f}, max {max(seconds):.2f}, {len(seconds)} runs), "
              f"{records[-1]['modules']} modules, loads {records[-1]['loaded'] or 'none of the training code'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
