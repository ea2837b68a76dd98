"""The benchmark's former command: ``python benchmarks/bench.py [--quick] [--out DIR] ...``.

The benchmark is the module ``pbvs_redundant.bench``; this runs it as
``python -m pbvs_redundant.bench`` does, with the same options (``--help`` lists them).
"""

import sys

from pbvs_redundant import bench

if __name__ == "__main__":
    # Importing the package loaded numpy: re-execute as ``python -m pbvs_redundant.bench`` with
    # single-threaded BLAS (returns at once when this process is already that).
    bench.exec_single_threaded(sys.argv[1:])
    sys.exit(bench.main())
