"""Result files of a run (``metrics.json``, ``bench.json``): written atomically, never over old ones."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from htmnet.atomic import atomic_write_text


def write_new_json(folder: str | Path, stem: str, record: dict[str, Any]) -> Path:
    """Write ``record`` as ``folder/<stem>.json``, or ``<stem>-1.json``, ``-2``... if that exists.

    The file appears whole or not at all (written under a temporary name, then renamed).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.json"
    index = 1
    while path.exists():
        path = folder / f"{stem}-{index}.json"
        index += 1
    return atomic_write_text(path, json.dumps(record, indent=2) + "\n")
