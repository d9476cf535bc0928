"""Speed benchmarks (``uivnav bench render|perception|pipeline``), kept out of the runtime
modules they time; :mod:`uivnav.bench.timing` is the one timing loop they all share."""
