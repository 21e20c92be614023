"""SIL throughput: the full harness (plant, lockstep, fault checks, model reference afterwards)
against raw round trips with the same node on the same bus, in one bus bring-up.  Prints only.

Baselines, each measured in the same VM (or native bus) as the harness:
- python-can: ``can.Bus.send`` of a ``can.Message`` and ``can.Bus.recv``, one frame in flight;
- socket: the harness's own raw SocketCAN transport, one frame in flight (no plant, no CRC
  check, no bookkeeping: the ceiling for any harness in Python on this bus).
The rounds alternate baseline and harness runs and each figure is the best of its rounds, so
that load from other processes on the host (bursts of seconds) biases neither side.

usage: python bench/bench_sil.py CODEGEN_DIR [STEPS] [ROUNDS]
"""

import shutil
import sys
import tempfile
from pathlib import Path

from dobgen.verify.sil.run import build_node, checked_node, run_jobs


def main(cdir: str, steps: int = 3000, rounds: int = 3):
    c, _ = checked_node(cdir)  # the folder and its model.json, as `dobgen sil` checks them
    build_node(c)
    work = Path(tempfile.mkdtemp(prefix="dobgen-bench-sil-", dir=str(c.parent)))
    try:
        return _measure(c, work, steps, rounds)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _measure(c: Path, work: Path, steps: int, rounds: int):
    jobs = []
    for _ in range(rounds):
        jobs += [
            {"dir": str(c), "steps": steps, "kind": "pingpong", "wire": "python-can"},
            {"dir": str(c), "steps": steps, "kind": "pingpong", "wire": "socket"},
            {"dir": str(c), "steps": steps},
        ]
    res, used, wall = run_jobs(jobs, "auto", work)
    for r in res:
        if "error" in r:
            raise SystemExit(f"bench_sil: a job failed: {r['error']}")
    pc = [r["steps_s"] for r in res if r.get("wire") == "python-can"]
    sock = [r["steps_s"] for r in res if r.get("wire") == "socket"]
    harness = [r["phases"]["with"]["throughput_steps_s"] for r in res if "phases" in r]
    exact = all(p.get("identical") for r in res if "phases" in r for p in r["phases"].values())
    return used, wall, max(pc), max(sock), max(harness), exact, rounds


if __name__ == "__main__":
    args = sys.argv[1:]
    used, wall, pc, sock, h, exact, rounds = main(args[0], *(int(a) for a in args[1:3]))
    print(f"SIL bus: {used}; wall {wall:.1f} s; best of {rounds} alternating rounds")
    print(f"SIL: raw python-can ping-pong       {pc:9.0f} round trips/s")
    print(f"SIL: raw socket ping-pong           {sock:9.0f} round trips/s")
    print(
        f"SIL: dobgen harness (DO on phase)   {h:9.0f} steps/s   ratio {h / pc:.2f} over "
        f"python-can, {h / sock:.2f} over the raw socket; traces identical to the model: {exact}"
    )
