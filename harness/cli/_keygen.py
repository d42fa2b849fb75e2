"""``rover-harness keygen DIR``: make an Ed25519 key pair for signing verdicts.

Writes ``DIR/rover.key`` (PKCS#8 PEM, mode 0600) and ``DIR/rover.pub`` (SubjectPublicKeyInfo
PEM). Exit status: 0 written, 2 keys already there (without ``--force``) or not writable.
``--json`` prints both paths and the public key's id (the ``keyid`` its signatures carry).
"""

from __future__ import annotations

import argparse
from typing import Any

from harness.cli._options import path_argument
from harness.cli._output import add_json_option, print_json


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
    add_json_option(p, "the two paths and the public key's id")
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    from harness.verdict import generate_keypair, keyid, load_public_key

    pair = generate_keypair(args.directory, force=args.force)
    key_id = keyid(load_public_key(pair.public_path))
    if args.json:
        doc = {
            "private_key": str(pair.private_path),
            "public_key": str(pair.public_path),
            "keyid": key_id,
        }
        return print_json("keygen", doc, 0)
    print(f"private key: {pair.private_path}")
    print(f"public key:  {pair.public_path}")
    print(f"key id:      {key_id}")
    return 0
