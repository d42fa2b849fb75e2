"""The test suite's root: conftest files are pytest's, not modules whose doctests to collect
(``--doctest-modules`` would import every one of them under the one name ``conftest``)."""

collect_ignore = ["conftest.py"]
collect_ignore_glob = ["*/conftest.py"]
