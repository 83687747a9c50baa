"""An end-to-end scenario written from Python, as HIL test automation usually is.

Starts `hil run --controller external` on a slice of FTP-72, closes the loop with the example
controller in this process, and checks the run the way a test engineer would: it completed,
every state was answered, the vehicle stayed inside EPA's speed band, and the summary names
the controller as external with the calibration id it sent.

    python3 -m pytest tools/python/tests            # with pytest
    python3 tools/python/tests/test_scenario.py     # without

HIL_BIN names the hil executable (default: target/release/hil of this checkout).
"""

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "tools" / "python"))
sys.path.insert(0, str(ROOT / "tools" / "python" / "examples"))

from hil_client import Connection, Controller  # noqa: E402
from simple_controller import SimpleController  # noqa: E402

HIL = os.environ.get("HIL_BIN", str(ROOT / "target" / "release" / "hil"))
SLICE_S = 40  # FTP-72 idles for its first 20 s


def run_scenario(out_dir: Path):
    run_id = f"py-scenario-{os.getpid()}"
    hil = subprocess.Popen(
        [HIL, "run", "--controller", "external", "--duration", str(SLICE_S), "--run-id", run_id,
         "--out", str(out_dir), "--json", "--connect-timeout-s", "60"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        law = SimpleController(
            ROOT / "tools" / "python" / "examples" / "simple_controller.toml",
            ROOT / "controller" / "calibration",
        )
        conn = Connection.read(out_dir / "connection.json", timeout_s=60)
        speeds = []
        ctl = Controller(conn)
        answered = ctl.run(law, on_step=lambda s: speeds.append(s.vehicle_speed_mps))
        out, err = hil.communicate(timeout=120)
    finally:
        if hil.poll() is None:
            hil.kill()
    return hil.returncode, json.loads(out) if out.strip() else None, err, answered, law, speeds


def test_a_python_controller_drives_a_slice_of_ftp72_inside_the_epa_band():
    with tempfile.TemporaryDirectory() as d:
        code, summary, err, answered, law, speeds = run_scenario(Path(d) / "run")
    assert code == 0, err
    assert summary["exit_reason"] == "completed"
    assert summary["controller"] == "external"
    assert summary["steps"] == summary["total_steps"] == SLICE_S * 1000
    assert answered == summary["steps"], (answered, summary["steps"])
    assert summary["late_commands"] == 0 and summary["failsafe_steps"] == 0
    assert summary["calibration_id"] == f"{law.calibration_id:08x}"
    assert summary["out_of_band_s"] == 0.0, summary["out_of_band_s"]
    assert max(speeds) > 0.0, "the vehicle never moved"


if __name__ == "__main__":
    test_a_python_controller_drives_a_slice_of_ftp72_inside_the_epa_band()
    print("ok")
