"""``python -m benchmarks [--quick] [--only A,B] [--skip C]``: the whole suite (see run_all.py)."""
import sys

from benchmarks.run_all import main

if __name__ == "__main__":
    suite = main()
    sys.exit(1 if suite.get("counts", {}).get("failed") else 0)
