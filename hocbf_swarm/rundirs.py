"""Default output directories: `runs/<time>-<scenario>` and `sweeps/<time>`, claimed, not assumed.

A time stamp to the second names a directory, and two runs started in the same second (a
user's pytest with several workers, a shell loop with `&`) would otherwise share it: the
second would write over the first's time series, and a second sweep would "resume" the
first's cells as its own. `claim` makes the directory with an exclusive mkdir, which the file
system grants to one caller only, and takes the next free suffix (`-2`, `-3`, ...) otherwise.
An output directory the user names is used as given (a sweep's resumes into it).
"""

from __future__ import annotations

import itertools
from datetime import datetime
from pathlib import Path


def claim(parent: Path, stem: str) -> Path:
    """A new, empty directory `parent/stem` (or `parent/stem-2`, ...) that no other caller got."""
    parent.mkdir(parents=True, exist_ok=True)
    for k in itertools.count(1):
        path = parent / (stem if k == 1 else f"{stem}-{k}")
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise AssertionError("unreachable")


def stamp() -> str:
    """The local time to the second, as the default directories are named."""
    return datetime.now().strftime("%Y%m%d-%H%M%S")


def new_run_dir(scenario_name: str, parent: Path = Path("runs")) -> Path:
    return claim(parent, f"{stamp()}-{scenario_name}")


def new_sweep_dir(parent: Path = Path("sweeps")) -> Path:
    return claim(parent, stamp())
