"""Run every benchmarks/bench_*.py in turn (same interpreter) and print their output.

Exit status is non-zero if any benchmark script failed; the others still run.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path


def main() -> int:
    here = Path(__file__).resolve().parent
    scripts = sorted(here.glob("bench_*.py"))
    if not scripts:
        print("no benchmarks/bench_*.py scripts found")
        return 0
    failed = []
    for script in scripts:
        print(f"=== {script.name} ===", flush=True)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, str(script)], check=False)
        print(f"--- {script.name}: exit {proc.returncode}, {time.perf_counter() - t0:.1f} s\n")
        if proc.returncode != 0:
            failed.append(script.name)
    if failed:
        print(f"FAILED: {', '.join(failed)}")
        return 1
    print(f"all {len(scripts)} benchmark(s) ran")
    return 0


if __name__ == "__main__":
    sys.exit(main())
