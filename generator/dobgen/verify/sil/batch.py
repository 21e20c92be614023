"""Run a list of SIL jobs on a SocketCAN interface and write their results (one Python process).

python -m dobgen.verify.sil.batch JOBS.json RESULTS.json [CHANNEL | BUS-JSON]

BUS-JSON: a :class:`dobgen.verify.sil.bus.BusConfig` as JSON (interface, channel, bitrate, node).
Used natively and inside the SIL VM (one boot for all jobs).
"""
from __future__ import annotations

import json
import sys
import traceback

from dobgen.verify.sil.bus import BusConfig
from dobgen.verify.sil.harness import run_job, run_pingpong


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    jobs = json.loads(open(argv[0]).read())
    arg = argv[2] if len(argv) > 2 else "vcan0"
    channel = BusConfig.from_dict(json.loads(arg)) if arg.startswith("{") else BusConfig(channel=arg)
    results = []
    for job in jobs:
        try:
            results.append(run_pingpong(job, channel) if job.get("kind") == "pingpong" else run_job(job, channel))
        except Exception as e:  # report, never hang: the next job still runs
            results.append({"dir": job.get("dir"), "inject": job.get("inject") or "",
                            "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()[-3000:]})
    with open(argv[1], "w") as f:
        json.dump(results, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
