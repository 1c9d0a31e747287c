"""The applications built on the library: the ``ocean-current`` command line, validation,
figures and the report, bag summaries and the float runs. The library below never imports these,
nor does the ROS package (the default dataset and split bag writing are library modules; the
benchmarks are the checkout's ``benchmarks/``, not installed)."""
