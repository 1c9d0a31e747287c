"""The project's benchmarks (issue 22: kept out of the installed packages, as numpy and scipy keep
theirs). Run from a checkout by the make targets: ``make bench`` (``python -m benchmarks.bench``
after ``benchmarks.bench_ingest``), ``make bench-ingest``, ``make bench-grids``, ``make bench-ros``
and ``make bench-big`` (``benchmarks.bench_big`` and ``benchmarks.bench_batch``). Helpers shared
by several are public names of :mod:`benchmarks.common` and :mod:`benchmarks.ros_client`."""
