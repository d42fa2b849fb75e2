"""``rover-harness keygen DIR``: make an Ed25519 key pair for signing verdicts.

Writes ``DIR/rover.key`` (PKCS#8 PEM, mode 0600) and ``DIR/rover.pub`` (SubjectPublicKeyInfo
PEM). Exit status: 0 written, 2 keys already there (without ``--force``) or not writable.
"""

from __future__ import annotations

import argparse
from typing import Any

from harness.cli._options import path_argument


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "keygen",
        help="generate an Ed25519 key pair for signing verdicts",
        description=(
            "Write DIR/rover.key (private, mode 0600) and DIR/rover.pub (public). Sign with "
            "`rover-harness run --key DIR/rover.key`; verify with "
            "`rover-harness verify --key DIR/rover.pub`."
        ),
    )
    p.add_argument("directory", type=path_argument, metavar="DIR", help="folder for the key pair")
    p.add_argument("--force", action="store_true", help="replace keys that already exist")
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    from harness.verdict import generate_keypair

    pair = generate_keypair(args.directory, force=args.force)
    print(f"private key: {pair.private_path}")
    print(f"public key:  {pair.public_path}")
    return 0
