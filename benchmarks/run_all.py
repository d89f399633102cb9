"""Run every benchmark in this folder (``bench_*.py``) one after the other and print their tables.

    python benchmarks/run_all.py            # all of them
    python benchmarks/run_all.py image      # those whose name contains "image"

Each benchmark measures its own reference in the same run; copy the tables
into BENCHMARKS.md together with the date and the machine line printed here.
"""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    wanted = argv[1:]
    scripts = sorted(p for p in HERE.glob("bench_*.py") if not wanted or any(w in p.stem for w in wanted))
    print(
        f"date: {datetime.date.today().isoformat()}; machine: {platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}"
    )
    failures = 0
    for script in scripts:
        print(f"\n## {script.stem}\n\ncommand: python benchmarks/{script.name}\n", flush=True)
        failures += subprocess.call([sys.executable, str(script)]) != 0
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
