"""Run a list of SIL jobs on a SocketCAN interface and write their results (one Python process).

python -m dobgen.verify.sil.batch JOBS.json RESULTS.json [CHANNEL | BUS-JSON]

BUS-JSON: a :class:`dobgen.verify.sil.bus.BusConfig` as JSON (interface, channel, bitrate, node).
Used natively and inside the SIL VM (one boot for all jobs).  Progress goes to stderr line
by line (in the VM: its log), each line stamped with the time since the guest booted.
"""

from __future__ import annotations

import json
import sys
import time
import traceback

from dobgen.app import progress
from dobgen.verify.sil.bus import BusConfig
from dobgen.verify.sil.harness import run_job, run_pingpong
from dobgen.verify.sil.multi_harness import run_multi_job

__all__ = ["main", "run_batch", "LineReporter"]

BAR_EVERY_S = 10.0  # a progress line at most this often during a phase


def _uptime() -> float:
    try:
        with open("/proc/uptime") as f:
            return float(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return float("nan")


class LineReporter(progress.Reporter):
    """Stage, detail and (every BAR_EVERY_S) bar lines on stderr, flushed as they come."""

    def __init__(self, stream=None):
        self.stream = stream
        self.label, self.total, self.done, self.last = "", 0, 0, 0.0

    def _line(self, text: str) -> None:
        out = self.stream if self.stream is not None else sys.stderr
        print(f"[guest {_uptime():.1f} s] {text}", file=out, flush=True)

    def stage(self, name: str) -> None:
        self._line(name)

    def detail(self, message: str) -> None:
        self._line(message)

    def bar_start(self, label: str, total: int) -> None:
        self.label, self.total, self.done, self.last = label, total, 0, time.monotonic()

    def bar_advance(self, n: int = 1) -> None:
        self.done += n
        now = time.monotonic()
        if now - self.last >= BAR_EVERY_S:
            self.last = now
            self._line(f"{self.label}: {self.done}/{self.total}")


def run_batch(argv: list[str]) -> int:
    """JOBS.json RESULTS.json [CHANNEL | BUS-JSON]: run the jobs, write their results; progress
    goes to the reporter installed by the caller."""
    jobs = json.loads(open(argv[0]).read())
    arg = argv[2] if len(argv) > 2 else "vcan0"
    channel = (
        BusConfig.from_dict(json.loads(arg)) if arg.startswith("{") else BusConfig(channel=arg)
    )
    results = []
    progress.stage(f"SIL batch: {len(jobs)} job(s) on {channel.label}")
    for i, job in enumerate(jobs):
        progress.stage(
            f"job {i + 1}/{len(jobs)}: {job.get('kind', 'loop')} {job.get('dir')} "
            f"{job.get('inject') or ''}".rstrip()
        )
        try:
            kind = job.get("kind")
            run = {"pingpong": run_pingpong, "multi": run_multi_job}.get(kind, run_job)
            results.append(run(job, channel))
        except Exception as e:  # report, never hang: the next job still runs
            progress.stage(f"job {i + 1} failed: {type(e).__name__}: {e}")
            results.append(
                {
                    "dir": job.get("dir"),
                    "inject": job.get("inject") or "",
                    "error": f"{type(e).__name__}: {e}",
                    "traceback": traceback.format_exc()[-3000:],
                }
            )
    progress.stage("SIL batch done")
    with open(argv[1], "w") as f:
        json.dump(results, f)
    return 0


def main(argv=None) -> int:
    """The module entry (a process of its own, e.g. in the VM): progress lines on stderr."""
    with progress.reporting(LineReporter()):
        return run_batch(sys.argv[1:] if argv is None else argv)


if __name__ == "__main__":
    sys.exit(main())
