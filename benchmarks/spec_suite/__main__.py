"""``python -m benchmarks.spec_suite``: see the package's docstring (``--help``)."""
import sys

from benchmarks.spec_suite.suite import main

if __name__ == "__main__":
    result = main()
    sys.exit(1 if result.get("counts", {}).get("failed") else 0)
