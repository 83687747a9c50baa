#!/usr/bin/env python3
"""A readable external controller for a hil run.

    hil run --controller external --run-id demo --duration 30 &
    python3 tools/python/examples/simple_controller.py --run-id demo

Control law, one call per 1 ms step:
  * motor torque follows the pedals: wheel torque demand accel * full_accel(v), carried to the
    input shaft through the engaged gear and the final drive, clamped to the motor's limits;
  * the brake pedal goes to the friction brakes: brake * full_brake (no regeneration);
  * line pressure fixed at Pmax (zero current on the normal-high line-pressure solenoid), the
    engaged gear's elements at Pmax, every other element released;
  * gear by vehicle speed with a hysteresis (simple_controller.toml);
  * engine off (EV only), electric oil pump off.
It reports itself as strategy 0xFFFFFFFF (none of the built-in strategies) and a calibration
id: CRC-32 of the parameter and calibration files it read.
"""

import argparse
import sys
import time
import tomllib
import zlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from hil_client import Connection, Controller, wire  # noqa: E402

BAR_TO_PA = 1.0e5
KMH_PER_MPS = 3.6
NOT_A_BUILTIN_STRATEGY = 0xFFFFFFFF


def interp(x, xs, ys):
    if x <= xs[0]:
        return ys[0]
    for i in range(1, len(xs)):
        if x <= xs[i]:
            f = (x - xs[i - 1]) / (xs[i] - xs[i - 1])
            return ys[i - 1] + f * (ys[i] - ys[i - 1])
    return ys[-1]


class SimpleController:
    def __init__(self, params_path: Path, calibration_dir: Path):
        files = [params_path, calibration_dir / "line_pressure.toml", calibration_dir / "controller.toml"]
        raw = [f.read_bytes() for f in files]
        params, lp, ctrl = (tomllib.loads(b.decode()) for b in raw)
        self.calibration_id = zlib.crc32(b"".join(raw)) & 0xFFFFFFFF
        self.p_max_pa = lp["p_max_bar"] * BAR_TO_PA
        self.gears = {g["number"]: g for g in lp["gear"] if g["number"] >= 1}
        self.final_drive = ctrl["vehicle"]["final_drive_ratio"]
        self.pedal_speed_kmh = ctrl["pedal"]["speed_kmh"]
        self.full_accel_nm = ctrl["pedal"]["full_accel_wheel_torque_nm"]
        self.full_brake_nm = ctrl["pedal"]["full_brake_wheel_torque_nm"]
        self.upshift_kmh = params["shift"]["upshift_kmh"]
        self.hyst_kmh = params["shift"]["downshift_hysteresis_kmh"]
        if len(self.upshift_kmh) != max(self.gears) - 1:
            raise SystemExit(
                f"{params_path}: [shift] upshift_kmh has {len(self.upshift_kmh)} values; "
                f"the gear train has {max(self.gears)} forward gears, so {max(self.gears) - 1} are needed"
            )
        self.gear_cmd = 1

    def choose_gear(self, v_kmh: float) -> int:
        g = self.gear_cmd
        if g < len(self.upshift_kmh) + 1 and v_kmh > self.upshift_kmh[g - 1]:
            g += 1
        elif g > 1 and v_kmh < self.upshift_kmh[g - 2] - self.hyst_kmh:
            g -= 1
        self.gear_cmd = g
        return g

    def __call__(self, s):
        v_kmh = s.vehicle_speed_mps * KMH_PER_MPS
        gear = self.choose_gear(v_kmh)
        engaged = self.gears.get(s.gear) or self.gears[gear]
        wheel_nm = s.accel_pedal * interp(v_kmh, self.pedal_speed_kmh, self.full_accel_nm)
        motor_nm = wheel_nm / (engaged["ratio"] * self.final_drive)
        motor_nm = min(max(motor_nm, s.motor_min_torque_nm), s.motor_max_torque_nm)

        c = wire.ControlCommand()
        c.motor_torque_nm = motor_nm
        c.friction_brake_torque_nm = s.brake_pedal * self.full_brake_nm
        c.lcsv_current_a = 0.0  # normal-high solenoid: zero current is Pmax
        c.line_pressure_target_pa = self.p_max_pa
        for slot in self.gears[gear]["engaged_slots"]:
            c.element_pressure_pa[slot] = self.p_max_pa
        c.eop_speed_rad_s = 0.0
        c.input_torque_est_nm = motor_nm
        c.gear_cmd = gear
        c.engine_run = 0
        c.hpcu_mode = wire.HpcuMode.EV
        c.strategy = NOT_A_BUILTIN_STRATEGY
        c.calibration_id = self.calibration_id
        return c


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--run-id", help="run id; reads <runs-dir>/<run id>/connection.json")
    g.add_argument("--connection", help="path of the run's connection.json")
    ap.add_argument("--runs-dir", default="runs", help="where hil run keeps run directories")
    ap.add_argument("--wait", default="auto", choices=["auto", "event", "yield", "spin"])
    ap.add_argument("--params", default=str(HERE / "simple_controller.toml"))
    ap.add_argument("--calibration", default=str(HERE.parents[2] / "controller" / "calibration"))
    ap.add_argument("--timeout-s", type=float, default=30.0, help="wait this long for the run")
    a = ap.parse_args()
    try:
        law = SimpleController(Path(a.params), Path(a.calibration))
    except (OSError, KeyError, tomllib.TOMLDecodeError) as e:
        print(f"simple_controller: bad input: {e}", file=sys.stderr)
        return 2
    if a.connection:
        conn = Connection.read(a.connection, a.timeout_s)
    else:
        conn = Connection.for_run(a.run_id, a.runs_dir, a.timeout_s)
    ctl = Controller(conn, wait=a.wait)
    ctl.wait_for_plant(a.timeout_s)
    print(f"simple_controller: attached to run {conn.run_id} (wait {ctl.wait})", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    n = ctl.run(law)
    wall = time.monotonic() - t0
    print(
        f"simple_controller: answered {n} states of run {conn.run_id} in {wall:.3f} s "
        f"({n / wall if wall > 0 else 0:.0f} steps/s), wait {ctl.wait}, skipped {ctl.skipped}, "
        f"calibration id {law.calibration_id:08x}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
