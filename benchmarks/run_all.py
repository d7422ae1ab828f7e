"""Run every benchmark script of this folder in turn (each prints its own table)."""

import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

if __name__ == "__main__":
    sys.path.insert(0, str(HERE))  # the scripts import benchmarks/common.py as a sibling
    for script in sorted(HERE.glob("bench_*.py")):
        print(f"\n== {script.name}")
        runpy.run_path(str(script), run_name="__main__")
