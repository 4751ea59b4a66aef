"""Key expressions, all scoped under a run id so that swarms can run side by side.

    swarm/<run>/sense/<i>   world -> robot i      its own true state, the step and time
    swarm/<run>/act/<i>     robot i -> world      u_i, QP status, solve time, u_hat_j used
    swarm/<run>/share/<i>   robot i -> robots     id, seq, time stamp, p, v, u
    swarm/<run>/share/<cell>/<i>                  the same, scoped to a grid cell (geometry/cells.py)
    swarm/<run>/hello/<i>   robot i -> world      "I am up and subscribed" (repeated until sensed)
    swarm/<run>/stats/<i>   robot i -> world      its link statistics, once, after the stop
    swarm/<run>/alive/<i>   robot i's liveliness token (realtime): gone when its session is
    swarm/<run>/ctl         world -> all          stop
"""

from __future__ import annotations

import re

ROOT = "swarm"
_RUN_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
CHANNELS = ("sense", "act", "share", "hello", "stats", "alive")


def check_run_id(run_id: str) -> str:
    if not _RUN_ID.match(run_id):
        raise ValueError(f"run id must be 1-64 of [A-Za-z0-9_-]. Got: {run_id!r}")
    return run_id


def robot_key(run_id: str, channel: str, robot_id: int) -> str:
    if channel not in CHANNELS:
        raise ValueError(f"channel must be one of {CHANNELS}. Got: {channel!r}")
    return f"{ROOT}/{check_run_id(run_id)}/{channel}/{int(robot_id)}"


def channel_wildcard(run_id: str, channel: str) -> str:
    return f"{ROOT}/{check_run_id(run_id)}/{channel}/*"


def control_key(run_id: str) -> str:
    return f"{ROOT}/{check_run_id(run_id)}/ctl"


def id_from_key(key: str) -> int | None:
    """The robot id a key expression names (its last chunk), or None if it names none. Only
    the canonical ASCII form counts: `share/03` or `share/٣` (an Arabic-Indic three, which
    str.isdigit and int accept) are other keys, which an ACL on `share/3` does not cover."""
    last = key.rsplit("/", 1)[-1]
    if not (0 < len(last) <= 6 and last.isascii() and last.isdigit()) or (last[0] == "0" and last != "0"):
        return None
    return int(last)


def share_cell_key(run_id: str, cell_chunk: str, robot_id: int) -> str:
    """Robot i's share under a grid cell (`network.share_scope = "cells"`)."""
    return f"{ROOT}/{check_run_id(run_id)}/share/{cell_chunk}/{int(robot_id)}"


def share_cell_wildcard(run_id: str, cell_chunk: str) -> str:
    return f"{ROOT}/{check_run_id(run_id)}/share/{cell_chunk}/*"


def cell_chunk_of(key: str) -> str | None:
    """The cell chunk of a scoped share key (`.../share/<cell>/<i>`), or None for `share/<i>`."""
    chunks = key.split("/")
    return chunks[-2] if len(chunks) >= 5 and chunks[-3] == "share" else None
