"""SIL throughput: the full harness (plant, lockstep, model reference afterwards) against a raw
python-can ping-pong with the same node on the same bus, in one bus bring-up.  Prints only."""
import sys
import tempfile
from pathlib import Path


def main(cdir: str, steps: int = 3000):
    from dobgen.verify.sil.run import build_node, run_jobs
    c = Path(cdir).resolve()
    build_node(c)
    work = Path(tempfile.mkdtemp(prefix="dobgen-bench-sil-", dir=str(c.parent)))
    res, used, wall = run_jobs([{"dir": str(c), "steps": steps, "kind": "pingpong"},
                                {"dir": str(c), "steps": steps}], "auto", work)
    pp = res[0]["steps_s"]
    h = res[1]["phases"]["with"]["throughput_steps_s"]
    return used, wall, pp, h


if __name__ == "__main__":
    used, wall, pp, h = main(sys.argv[1])
    print(f"SIL bus: {used}; wall {wall:.1f} s")
    print(f"SIL: raw python-can ping-pong       {pp:9.0f} round trips/s")
    print(f"SIL: dobgen harness (DO on phase)   {h:9.0f} steps/s   ratio {h / pp:.2f}")
