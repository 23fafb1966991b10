"""Plants written in Python: the same loop, the same supervisor, the same errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

import softctl


class Wrapped:
    """The simulator behind the Python plant interface, recording what it was sent."""

    def __init__(self, seed=0):
        self.sim = softctl.Simulator(seed=seed)
        self.commands = []
        self.stopped = False

    def hello(self):
        return self.sim.hello()

    def step(self, pressures):
        assert isinstance(pressures, np.ndarray) and pressures.dtype == np.float64
        self.commands.append(pressures.copy())
        return self.sim.step(pressures)

    def stop(self):
        self.stopped = True


def test_a_python_plant_runs_the_same_loop_as_the_built_in_one(model):
    """The simulator as a Python plant tracks exactly as the simulator does natively."""
    native_log, native = softctl.track(model, softctl.Simulator(seed=3), "helix", speed=10)
    plant = Wrapped(seed=3)
    log, summary = softctl.track(model, plant, "helix", speed=10)
    assert summary["rmse_mm"] == native["rmse_mm"]
    assert summary["max_error_mm"] == native["max_error_mm"]
    cmd = [c for c in log.columns if c.endswith("_cmd")]
    assert np.array_equal(log[cmd].to_numpy(), native_log[cmd].to_numpy())
    # one command per logged period, then the supervisor's vent at the end of the run
    assert plant.stopped and len(plant.commands) == len(log) + 1
    assert np.all(plant.commands[-1] == 0.0)


class Failing(Wrapped):
    def __init__(self, at, answer=None, exc=None):
        super().__init__()
        self.at, self.answer, self.exc = at, answer, exc

    def step(self, pressures):
        m = super().step(pressures)
        if len(self.commands) == self.at:
            if self.exc is not None:
                raise self.exc
            return self.answer(m) if callable(self.answer) else self.answer
        return m


def _run(model, plant):
    return softctl.track(model, plant, "helix", speed=10)


def test_a_plant_that_raises_fails_the_run_and_is_vented(model):
    plant = Failing(at=50, exc=KeyError("valve 3"))
    with pytest.raises(softctl.SoftctlError) as e:
        _run(model, plant)
    msg = str(e.value)
    assert "plant failed at t = " in msg
    assert "the Python plant raised before answering step 50: KeyError: 'valve 3'" in msg
    assert "test_plants.py" in msg  # where it raised
    assert "\n" not in msg
    # after the failure, the vent still reached the plant
    assert np.all(plant.commands[-1] == 0.0)
    assert plant.stopped


@pytest.mark.parametrize(
    "answer, problem",
    [
        (None, "not a JSON object"),
        ("garbage", "not JSON"),
        ({"t": 1.0, "pressure_kpa": [0, 0, 0]}, "missing field `tip_mm`"),
        (lambda m: {**m, "tip_mm": [float("nan"), 0.0, 150.0]}, "not JSON"),
        (lambda m: {**m, "pressure_kpa": [0.0, 0.0]}, "2 entries"),
        (lambda m: {**m, "t": m["t"] + 1.0}, "t"),
        (lambda m: {**m, "extra": 1}, "unknown field `extra`"),
        (lambda m: {**m, "tip_mm": "here"}, "tip_mm"),
        (lambda m: {**m, "tip_mm": [object(), 0, 0]}, "not a measurement"),
    ],
)
def test_a_plant_that_answers_garbage_fails_with_the_protocols_message(model, answer, problem):
    plant = Failing(at=20, answer=answer)
    with pytest.raises(softctl.SoftctlError) as e:
        _run(model, plant)
    msg = str(e.value)
    assert problem in msg
    if "not a measurement" not in msg:
        assert "plant output line 21 (answer to step 20)" in msg


class BadHello(Wrapped):
    def __init__(self, hello):
        super().__init__()
        self._hello = hello

    def hello(self):
        return self._hello(super().hello())


@pytest.mark.parametrize(
    "hello, problem",
    [
        (lambda h: {**h, "channels": 9}, "channels"),
        (lambda h: {**h, "dt": -1.0}, "dt"),
        (lambda h: {k: v for k, v in h.items() if k != "tip_mm"}, "missing field `tip_mm`"),
        (lambda h: 42, "not a JSON object"),
    ],
)
def test_a_bad_hello_is_refused(model, hello, problem):
    with pytest.raises(softctl.SoftctlError, match="plant output line 1 \\(hello\\)") as e:
        _run(model, BadHello(hello))
    assert problem in str(e.value)


def test_a_hello_that_raises(model):
    def boom(_):
        raise RuntimeError("no valve box on /dev/ttyUSB0")

    with pytest.raises(softctl.SoftctlError, match="raised in hello\\(\\): RuntimeError: no valve box"):
        _run(model, BadHello(boom))


def test_not_a_plant(model):
    with pytest.raises(TypeError, match="hello"):
        softctl.track(model, object(), "helix")


def test_a_plant_interrupted_raises_keyboard_interrupt_after_the_vent(model):
    plant = Failing(at=30, exc=KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        _run(model, plant)
    assert np.all(plant.commands[-1] == 0.0)


def test_the_supervisor_limits_a_python_plants_commands(model):
    """A rate limit set for the run acts on the Python plant's commands."""
    plant = Wrapped()
    softctl.track(model, plant, "helix", speed=10, rate_limit=100.0, duration=20.0)
    # (the last command is the vent at the end of the run, which no limit holds back)
    assert np.all(plant.commands[-1] == 0.0)
    steps = np.abs(np.diff(np.array(plant.commands[:-1]), axis=0))
    assert steps.max() <= 100.0 * 0.02 + 1e-9


def test_a_panic_in_the_library_is_an_exception(model, monkeypatch):
    """track's test hook panics mid-run: the plant is vented and Python gets an error."""
    monkeypatch.setenv("SOFTCTL_TEST_PANIC_AFTER_ROWS", "100")
    plant = Wrapped()
    with pytest.raises(softctl.SoftctlError, match="a panic"):
        _run(model, plant)
    assert np.all(plant.commands[-1] == 0.0)


def test_a_python_plant_records_the_same_dataset_as_the_built_in_one():
    """collect on the simulator as a Python plant writes exactly the simulator's record."""
    native = softctl.collect(softctl.Simulator(seed=5), seconds=30, hold=2)
    # collect draws the simulator's noise from seed ^ 0x6e6f69736521 (lab's collect::noise_seed)
    plant = Wrapped(seed=5 ^ 0x6E6F_6973_6521)
    data = softctl.collect(plant, seconds=30, hold=2, seed=5)
    cmd = [c for c in native.columns if c.endswith("_cmd")]
    assert list(data.columns) == list(native.columns)
    assert np.array_equal(data[cmd].to_numpy(), native[cmd].to_numpy())
    tip = ["x", "y", "z"]
    assert np.array_equal(
        data[tip].to_numpy(), native[tip].to_numpy(), equal_nan=True
    )
    # the sidecar says which plant it was; the plant was vented and stopped at the end
    assert data.attrs["softctl"]["plant"]["kind"] == "embedded"
    assert plant.stopped and np.all(plant.commands[-1] == 0.0)


def test_a_python_plant_that_raises_during_a_record_is_vented():
    plant = Failing(at=40, exc=RuntimeError("valve box lost"))
    with pytest.raises(softctl.SoftctlError) as e:
        softctl.collect(plant, seconds=30, hold=2)
    assert "valve box lost" in str(e.value)
    assert np.all(plant.commands[-1] == 0.0)
    assert plant.stopped


def test_a_python_plant_is_viewed_planar_for_a_planar_record_and_model():
    """outputs=2 gives a Python plant the planar view, as ``--outputs 2`` gives any plant:
    the record has x, y as measured and no z; a planar model then tracks on it."""
    native = softctl.collect(softctl.Simulator(seed=5), seconds=60, hold=2, outputs=2)
    plant = Wrapped(seed=5 ^ 0x6E6F_6973_6521)
    data = softctl.collect(plant, seconds=60, hold=2, seed=5, outputs=2)
    assert "z" not in data.columns and list(data.columns) == list(native.columns)
    assert np.array_equal(
        data[["x", "y"]].to_numpy(), native[["x", "y"]].to_numpy(), equal_nan=True
    )
    model = softctl.identify(data, holdout=0.0)
    assert json.loads(model.to_json())["outputs"] == 2
    # the Python plant reports its z (about 200 mm); the planar view drops it, and the
    # run is exactly the built-in plant's, which gets the same view
    native_log, native_summary = softctl.track(model, softctl.Simulator(seed=1), "circle")
    log, summary = softctl.track(model, Wrapped(seed=1), "circle")
    assert np.all(log["z"].dropna() == 0.0)
    assert summary["rmse_mm"] == native_summary["rmse_mm"]
    cmd = [c for c in log.columns if c.endswith("_cmd")]
    assert np.array_equal(log[cmd].to_numpy(), native_log[cmd].to_numpy())
    with pytest.raises(softctl.SoftctlError, match="outputs"):
        softctl.collect(Wrapped(), seconds=10, hold=2, outputs=4)
