"""The shipped campaigns, rule files and policy checkpoints, as package data.

In a checkout these are the repository's ``campaigns/``, ``specs/`` and ``models/`` folders (this
package links to them); in an installed wheel they are copies inside the package. Campaign files
refer to their rule file and checkpoint by relative path (``../specs/turtlebot3.yaml``), so the
three folders keep their layout wherever they are: inside the package, or copied out by
``rover-harness examples DIR``.

>>> shipped_campaign("turtlebot_cert").name
'turtlebot_cert.yaml'
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from harness._files import atomic_write
from harness.errors import CampaignError

__all__ = [
    "FOLDERS",
    "campaign_path",
    "copy_examples",
    "examples_root",
    "shipped_campaign",
    "shipped_campaigns",
]

#: The folders shipped, each kept with its name so relative references keep working.
FOLDERS = ("campaigns", "specs", "models")


def examples_root() -> Path:
    """The folder holding ``campaigns/``, ``specs/`` and ``models/``."""
    return Path(str(files(__name__)))


def shipped_campaigns() -> dict[str, Path]:
    """Shipped campaign names (file stems) -> their files."""
    folder = examples_root() / "campaigns"
    return {p.stem: p for p in sorted(folder.glob("*.yaml"))}


def shipped_campaign(name: str) -> Path:
    """The shipped campaign called ``name`` (``turtlebot_cert`` or ``turtlebot_cert.yaml``).

    Raises:
        CampaignError: no shipped campaign has that name (the message lists them).
    """
    stem = name.removesuffix(".yaml").removesuffix(".yml")
    found = shipped_campaigns()
    if stem not in found:
        raise CampaignError(
            f"{name}: no such campaign file, and no shipped campaign of that name; shipped: "
            + ", ".join(found)
        )
    return found[stem]


def campaign_path(arg: str | Path) -> Path:
    """A campaign argument as a file: the path when it exists, else a shipped campaign's name.

    ``rover-harness run turtlebot_cert`` therefore works outside a checkout.

    Raises:
        CampaignError: neither a file nor a shipped campaign (the message lists those).
    """
    path = Path(arg).expanduser()
    if path.exists() or len(path.parts) > 1:
        return path
    return shipped_campaign(str(arg))


def copy_examples(dest: str | Path, *, force: bool = False) -> list[Path]:
    """Copy the shipped folders into ``dest`` (kept side by side); returns the files written.

    Raises:
        CampaignError: ``dest`` already holds one of the folders and ``force`` is not set.
    """
    out = Path(dest)
    root = examples_root()
    clash = [out / f for f in FOLDERS if (out / f).exists()]
    if clash and not force:
        raise CampaignError(
            f"{out}: already holds {', '.join(str(c) for c in clash)}; pass --force to overwrite"
        )
    written: list[Path] = []
    for folder in FOLDERS:
        src = root / folder
        for path in sorted(src.rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts:
                target = out / folder / path.relative_to(src)
                target.parent.mkdir(parents=True, exist_ok=True)
                atomic_write(target, path.read_bytes())
                written.append(target)
    return written
