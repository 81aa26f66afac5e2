"""``python -m benchmarks.harness --worker``: a worker process of :mod:`benchmarks.harness.worker`
(its first stdin line is the task; see :class:`~benchmarks.harness.worker.Worker`)."""

import os
import sys

# As every worker did when it was ``speed.py --worker``: JAX on the CPU unless told otherwise,
# and cold compiles (no persistent compilation cache), so compile times compare.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("R2I_XLA_CACHE", "off")

from benchmarks.harness.worker import worker_main  # noqa: E402

if __name__ == "__main__":
    if sys.argv[1:] != ["--worker"]:
        sys.exit("usage: python -m benchmarks.harness --worker (started by harness.Worker)")
    worker_main()
