"""FMPy check of hev_plant.fmu: validate_fmu finds no problem, and 10 s with constant inputs
(friction brakes applied, no torque, 1st gear commanded) keeps the vehicle at rest with every
output finite. Exit 0 on success, 1 with the reasons otherwise.

Usage: python3 fmpy_check.py PATH.fmu BRAKE_TORQUE_NM
"""

import math
import sys

from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu


def main() -> int:
    fmu, brake = sys.argv[1], float(sys.argv[2])
    problems = validate_fmu(fmu)
    if problems:
        print("validate_fmu:", *problems, sep="\n  ")
        return 1
    md = read_model_description(fmu)
    outputs = [v.name for v in md.modelVariables
               if v.causality == "output" and v.type != "String"]
    result = simulate_fmu(
        fmu,
        start_time=0.0,
        stop_time=10.0,
        output_interval=0.01,
        start_values={"cmd.friction_brake_torque_nm": brake, "cmd.gear_cmd": 1},
        output=outputs,
    )
    failures = []
    for name in outputs:
        col = result[name]
        if not all(math.isfinite(float(x)) for x in col):
            failures.append(f"{name}: not finite")
    speed = result["state.vehicle_speed_mps"]
    vmax = max(abs(float(x)) for x in speed)
    if vmax != 0.0:
        failures.append(f"state.vehicle_speed_mps: moved, max |v| = {vmax} m/s")
    t_end = float(result["time"][-1])
    if abs(t_end - 10.0) > 1e-9:
        failures.append(f"time: ended at {t_end} s, not 10 s")
    print(f"fmpy {__import__('fmpy').__version__}: {len(outputs)} outputs, {len(speed)} rows, "
          f"t_end {t_end} s, max |v| {vmax} m/s, line pressure at the end "
          f"{float(result['state.line_pressure_pa'][-1])} Pa")
    if failures:
        print(*failures, sep="\n")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
