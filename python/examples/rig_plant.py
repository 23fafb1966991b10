"""A rig written in Python, driven by softctl in-process or as an ``exec:`` plant.

The class below has the shape of a lab's rig code: ``hello()`` says what the rig is,
``step(pressures)`` applies a command, waits out the period's I/O and returns the sample
at its end (docs/python.md). Here a simulated actuator stands in for the valves and the
motion capture, and ``time.sleep`` for their 3 ms of I/O.

In-process (the loop calls ``step`` directly, under the same supervisor)::

    softctl.track(model, SimulatedRig(), "helix", realtime=True)

As a process speaking the JSON-lines protocol (docs/protocol.md), the same object::

    softctl.track(model, "exec:python3 python/examples/rig_plant.py", "helix")
    softctl track --model model.json --plant 'exec:python3 python/examples/rig_plant.py' ...
"""

from __future__ import annotations

import os
import time

import softctl


class SimulatedRig:
    """A simulated actuator whose every step costs ``io_seconds`` of wall time.

    Parameters
    ----------
    unit, seed : int
        The simulated unit and its noise seed.
    io_seconds : float
        Time each step spends "talking to the hardware", s.
    """

    def __init__(self, unit: int = 0, seed: int = 0, io_seconds: float = 0.003) -> None:
        self.sim = softctl.Simulator(unit=unit, seed=seed)
        self.io_seconds = io_seconds

    def hello(self) -> dict:
        """The rig's hello: period, pressure limit, chambers, first sample."""
        hello = self.sim.hello()
        hello["name"] = "simulated rig"
        return hello

    def step(self, pressures) -> dict:
        """Applies ``pressures`` (kPa) for one period; the sample at its end."""
        time.sleep(self.io_seconds)  # valve box and motion capture I/O
        return self.sim.step(pressures)

    def stop(self) -> None:
        """Vents (nothing to release in a simulation)."""


if __name__ == "__main__":
    softctl.serve(
        SimulatedRig(
            unit=int(os.environ.get("RIG_UNIT", "0")),
            seed=int(os.environ.get("RIG_SEED", "0")),
            io_seconds=float(os.environ.get("RIG_IO_SECONDS", "0.003")),
        )
    )
