"""A client for the hil plant server: attach your own controller (or an observer) to a run.

    from hil_client import Connection, Controller, wire
    conn = Connection.for_run("my-run")            # runs/my-run/connection.json
    Controller(conn).run(lambda state: wire.ControlCommand())

`wire` is the generated ctypes mirror of the wire contract (hil_wire.py, from `hil bindings`).
"""

from . import hil_wire as wire
from .client import Connection, ConnectionError_, Controller, Observer, PlantGone

__all__ = ["wire", "Connection", "ConnectionError_", "Controller", "Observer", "PlantGone"]
