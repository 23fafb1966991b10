"""The wire form of a Python plant's answers (docs/python.md, docs/protocol.md).

softctl drives a plant written in Python through the messages of the exec protocol: its
``hello()`` answer is the hello line, each ``step(pressures)`` answer a measurement line.
:func:`encode` turns an answer into that JSON line, which the Rust side then checks with
the protocol's own validators, so an in-process plant and an ``exec:`` plant are held to
the same rules and fail with the same messages.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

__all__ = ["encode", "serve"]


def _default(value: Any) -> Any:
    """NumPy arrays and scalars as JSON values (anything with ``tolist``)."""
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return tolist()
    raise TypeError(f"{type(value).__name__} is not a JSON value")


def encode(answer: Any, kind: str) -> str:
    """One protocol line for a plant's answer.

    Parameters
    ----------
    answer : dict or str
        The fields of the message (``"type"`` may be left out), NumPy arrays and numbers
        allowed; or the JSON line itself.
    kind : {"hello", "measurement"}
        The message expected, used as ``"type"`` when the answer has none.

    Returns
    -------
    str
        The JSON line, without its newline. ``NaN`` is written as ``NaN`` (not JSON), so
        the check that follows names it, as it does for an ``exec:`` plant.
    """
    if isinstance(answer, str):
        return answer
    if isinstance(answer, Mapping):
        fields = {"type": kind}
        fields.update(answer)
        return json.dumps(fields, default=_default)
    return json.dumps(answer, default=_default)


def serve(plant: Any) -> None:
    """Offers ``plant`` on standard input and output as an ``exec:`` plant.

    The same object that :func:`softctl.track` drives in-process then runs as
    ``--plant 'exec:python3 my_rig.py'``: its hello, then one measurement per step
    command, until ``stop`` or the end of input (docs/protocol.md).

    Parameters
    ----------
    plant : object
        An object with ``hello()`` and ``step(pressures)`` (and optionally ``stop()``),
        as documented in docs/python.md.
    """
    import sys

    import numpy as np

    out = sys.stdout
    out.write(encode(plant.hello(), "hello") + "\n")
    out.flush()
    try:
        for line in sys.stdin:
            if not line.strip():
                continue
            msg = json.loads(line)
            if msg.get("type") == "stop":
                break
            pressures = np.asarray(msg["pressure_cmd_kpa"], dtype=np.float64)
            out.write(encode(plant.step(pressures), "measurement") + "\n")
            out.flush()
    finally:
        stop = getattr(plant, "stop", None)
        if callable(stop):
            stop()
