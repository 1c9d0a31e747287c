"""The applications built on the library: the ``ocean-current`` command line, validation,
benchmarks, figures and the report, bag summaries, the default (synthetic) dataset and the
float runs. The library below never imports these."""
