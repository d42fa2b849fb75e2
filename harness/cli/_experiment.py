"""``rover-harness experiment``: the paper's experiments, defined by the ``experiments`` package
(imported by name when the parser is built, so harness never imports it at module level)."""

from __future__ import annotations

import argparse
import importlib


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    importlib.import_module("experiments").register(subparsers)
