#!/usr/bin/env python3
"""Watches a hil run without taking part: prints a few signals at 10 Hz of simulated time.

    python3 tools/python/examples/observer.py --run-id demo

The state service takes one observer beside the controller; the plant does not wait for it,
and an observer that falls behind only misses states (they are counted as skipped).
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hil_client import Connection, Observer, PlantGone, wire  # noqa: E402

KMH_PER_MPS = 3.6
PA_PER_BAR = 1.0e5
STEPS_PER_LINE = 100  # 10 Hz of simulated time at the 1 kHz step


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--run-id", help="run id; reads <runs-dir>/<run id>/connection.json")
    g.add_argument("--connection", help="path of the run's connection.json")
    ap.add_argument("--runs-dir", default="runs")
    ap.add_argument("--timeout-s", type=float, default=30.0)
    a = ap.parse_args()
    conn = (
        Connection.read(a.connection, a.timeout_s)
        if a.connection
        else Connection.for_run(a.run_id, a.runs_dir, a.timeout_s)
    )
    obs = Observer(conn)
    obs.wait_for_plant(a.timeout_s)
    print("     t_s   v_km/h  gear  phase     line_bar   soc    faults")
    next_step = 0
    try:
        while True:
            s = obs.receive()
            if s.header.step < next_step:
                continue
            next_step = s.header.step - s.header.step % STEPS_PER_LINE + STEPS_PER_LINE
            print(
                f"{s.header.sim_time_s:8.1f} {s.vehicle_speed_mps * KMH_PER_MPS:8.2f} {s.gear:5d}  "
                f"{wire.ShiftPhase(s.shift_phase).name:8s} {s.line_pressure_pa / PA_PER_BAR:8.2f} "
                f"{s.soc:7.4f} {s.fault_flags:#06x}",
                flush=True,
            )
    except PlantGone:
        print(f"observer: the run ended; {obs.skipped} states skipped", file=sys.stderr)
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
