"""`swarm bench soak`: a long default run, and the memory and CPU of every process in it.

The case study (realtime, 5 robots) runs for `--minutes`; the robots park at their goals
after ~12 s and go on sensing, solving and sharing at full rate, so any per-message state
that is not bounded shows up as growth. Every `--every` seconds of wall time the RSS of the
world and of each robot is read from /proc; the table gives it at each mark, its growth after
the first mark (the target: < 5 %), and each process's mean CPU over the run.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hocbf_swarm.bench import _children, _cpu_s, _rss_mb

GROWTH_TARGET_PCT = 5.0


def soak(minutes: float, every_s: float, out: Path, scenario: str = "case_study") -> dict:
    duration_s = minutes * 60.0
    launcher = subprocess.Popen([sys.executable, "-m", "hocbf_swarm", "run", scenario, "--out", str(out), "--quiet",
                                 "--set", f"duration_s={duration_s}"], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    n: int | None = None
    procs: list[int] = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and launcher.poll() is None:
        procs = _children(launcher.pid)
        log = out / "logs" / "world.log"
        if log.exists() and "READY" in log.read_text():
            n = len(procs) - 1
            break
        time.sleep(0.2)
    if n is None:
        launcher.kill()
        raise RuntimeError(f"the soak run did not start; see {out / 'logs'}")
    names = {p: _role(p) for p in procs}
    start = time.monotonic()
    cpu0 = {p: _cpu_s(p) for p in procs}
    marks: list[dict] = []
    next_mark = every_s
    while launcher.poll() is None:
        now = time.monotonic() - start
        if now >= next_mark:
            rss = {names[p]: round(_rss_mb(p), 1) for p in procs}
            cpu = {names[p]: round(100 * (_cpu_s(p) - cpu0[p]) / now, 1) for p in procs}
            marks.append({"wall_s": round(now, 1), "rss_mb": rss, "cpu_pct": cpu})
            print(json.dumps(marks[-1]), flush=True)
            next_mark += every_s
            if next_mark > duration_s - 1.0:  # the last mark before the run ends
                next_mark = float("inf")
        time.sleep(0.5)
    summary = json.loads((out / "summary.json").read_text())
    return {"marks": marks, "exit": launcher.returncode, "status": summary.get("status"),
            "collisions": summary.get("collisions"), "realtime": summary.get("realtime")}


def _role(pid: int) -> str:
    """world, or robot-I, from the process's command line."""
    argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    if b"agent" in argv:
        return f"robot-{argv[argv.index(b'--id') + 1].decode()}"
    return "world" if b"world" in argv else f"pid-{pid}"


def growth_table(marks: list[dict]) -> tuple[str, float]:
    """Markdown: RSS per process at each mark, growth after the first, mean CPU. Returns the
    table and the worst growth (%)."""
    if len(marks) < 2:
        return "(fewer than two marks: run longer than two --every periods)", float("nan")
    procs = list(marks[0]["rss_mb"])
    head = ["process"] + [f"{m['wall_s'] / 60:.1f} min" for m in marks] + ["growth after 1st mark", "CPU %"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    worst = 0.0
    for p in procs:
        first, last = marks[0]["rss_mb"][p], marks[-1]["rss_mb"][p]
        growth = 100 * (last - first) / first if first else float("nan")
        worst = max(worst, growth)
        lines.append("| " + " | ".join([p] + [f"{m['rss_mb'][p]:.1f}" for m in marks]
                                      + [f"{growth:+.2f} %", f"{marks[-1]['cpu_pct'][p]:.1f}"]) + " |")
    return "\n".join(lines), worst


def main_soak(minutes: float, every_s: float) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        result = soak(minutes, every_s, Path(tmp) / "soak")
    table, worst = growth_table(result["marks"])
    print()
    print(f"soak: case_study, realtime, {minutes:g} min; RSS in MB at each mark")
    print(table)
    print(f"run: exit {result['exit']}, status {result['status']}, collisions {result['collisions']}, "
          f"realtime {json.dumps(result['realtime'])}")
    ok = worst < GROWTH_TARGET_PCT
    print(f"worst RSS growth after the first mark: {worst:+.2f} % (target < {GROWTH_TARGET_PCT:g} %): "
          f"{'met' if ok else 'NOT met'}")
    return 0 if ok and result["exit"] == 0 else 1
