"""The object split of the generalisation study (issue 36): 15 training objects and 5 unseen ones, 20 in all.

docs/objects.md gives each object's size, mass, source and why it is where it is. The unseen set holds two code-built
objects and three imported from mesh files (``python -m hot_warp.assets import-object``; their sources and licences
in ``assets_usd/objects/<name>/SOURCE.md``).
"""

from __future__ import annotations

TRAIN_OBJECTS: tuple[str, ...] = (
    "bottle", "box", "hammer", "sword", "cube",
    "can", "cylinder", "mug", "wineglass", "apple",
    "banana", "book", "screwdriver", "stapler", "torus",
)
"""The 15 objects the multi-object teachers and students train on (the paper's four meta-skill and long-horizon
objects bottle, box, hammer, sword and cube among them)."""

UNSEEN_OBJECTS: tuple[str, ...] = ("bowl", "flower", "pb_mug", "pb_blocks", "pb_blob")
"""The 5 objects no policy of the study trains on: evaluation only."""

SPLITS = {"train": TRAIN_OBJECTS, "unseen": UNSEEN_OBJECTS, "all": TRAIN_OBJECTS + UNSEEN_OBJECTS}
"""The split's object lists by name."""


def split_objects(name: str) -> tuple[str, ...]:
    """The objects of split ``name``: ``train``, ``unseen`` or ``all`` (training objects first).

    Raises:
        ValueError: an unknown split name.
    """
    if name not in SPLITS:
        raise ValueError(f"unknown object split {name!r} (known: {', '.join(SPLITS)})")
    return SPLITS[name]
