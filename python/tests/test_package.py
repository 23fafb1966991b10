"""The package: version, simulator, identification, model, controller, errors."""

from __future__ import annotations

import json
import re
import threading
import time

import numpy as np
import pandas as pd
import pytest

import softctl

from conftest import REPO


def test_version_is_the_crates():
    cargo = (REPO / "Cargo.toml").read_text()
    version = re.search(r'\[workspace\.package\][^\[]*?version = "([^"]+)"', cargo).group(1)
    assert softctl.__version__ == version


def test_error_type():
    assert issubclass(softctl.SoftctlError, Exception)
    assert softctl.SoftctlError.__module__.startswith("softctl")


def test_collect_is_the_dataset_layout(record_path):
    frame = softctl.read_dataset(record_path)
    assert list(frame.columns) == "t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z".split(",")
    assert len(frame) == 7500
    meta = frame.attrs["softctl"]
    assert meta["dt"] == 0.02 and meta["p_max"] == 241.0 and meta["complete"]
    assert meta["plant"]["kind"] == "sim"
    assert frame["t"].diff().dropna().between(0.0199, 0.0201).all()


def test_collect_other_excitations_and_chambers():
    frame = softctl.Simulator(unit=1, seed=2, chambers=6).collect(
        seconds=20, hold=1, excitation="ramps"
    )
    assert [c for c in frame.columns if c.endswith("_cmd")] == [f"P{i}_cmd" for i in range(1, 7)]
    assert frame.attrs["softctl"]["excitation"]["kind"] == "ramps"


def test_simulator_refuses_bad_settings():
    with pytest.raises(softctl.SoftctlError, match="chamber"):
        softctl.Simulator(chambers=9)
    with pytest.raises(ValueError, match="excitation"):
        softctl.Simulator().collect(seconds=10, excitation="noise")


def test_identify_from_path_frame_and_arrays_agree(record_path, model):
    def body(m):
        d = json.loads(m.to_json())
        d.pop("provenance")
        return d

    frame = softctl.read_dataset(record_path)
    from_frame = softctl.identify(frame)
    assert body(from_frame) == body(model)
    assert json.loads(from_frame.to_json())["provenance"]["dataset"] == "<DataFrame>"
    tips = frame[["x", "y", "z"]].to_numpy()
    commands = frame[["P1_cmd", "P2_cmd", "P3_cmd"]].to_numpy()
    meta = frame.attrs["softctl"]
    from_arrays = softctl.identify(
        commands=commands, tips=tips, t=frame["t"].to_numpy(), dt=meta["dt"],
        p_max=meta["p_max"], rest=meta["rest"],
    )
    assert body(from_arrays)["report"]["static_rmse"] == body(model)["report"]["static_rmse"]
    assert body(from_arrays)["residual"] == body(model)["residual"]


def test_model_reports(model):
    table = model.table_i
    assert list(table.index) == [1, 2, 3, 4]
    assert (table["rmse_mm"] > 0).all()
    assert table.loc[1, "rmse_mm"] > table.loc[2, "rmse_mm"]
    assert 0.0 < model.rho_a < 1.0
    assert model.dt == 0.02 and model.chambers == 3 and model.p_max == 241.0
    assert model.rest.shape == (3,)
    kp, ki = model.gains
    assert kp > 0 and ki > 0


def test_model_json_round_trip_is_byte_identical(model, tmp_path):
    text = model.to_json()
    again = softctl.Model.from_json(text)
    assert again.to_json() == text
    model.write(tmp_path / "m.json")
    assert softctl.Model.read(tmp_path / "m.json").to_json() == text


def test_stability_tune_predict(model, record_path):
    s = model.stability(2.0, 5.0)
    assert s["regime"] in ("stable", "marginal", "unstable")
    assert s["gains"]["kp"][0][0] == 2.0
    big = model.stability(50.0, 200.0)
    assert big["rho_A_aug"] > s["rho_A_aug"]
    tuned = model.tune("helix:100")
    assert tuned["rho_A_aug"] <= 0.98
    p = model.predict(record_path)
    assert p["one_step"]["total"] < p["static_only"]["total"]


def test_controller_steps(model):
    c = softctl.Controller.from_model(model)
    p = c.step(model.rest, model.rest)
    assert isinstance(p, np.ndarray) and p.dtype == np.float64 and p.shape == (3,)
    assert ((0 <= p) & (p <= c.p_max)).all()
    # lists, tuples, a dropout
    q = c.step([0.0, 0.0, 180.0], None)
    assert q.shape == (3,)
    assert c.p_ff is not None and c.p_fb is not None
    c.reset()
    assert np.all(c.integral == 0)
    k = softctl.Controller.from_model(model, kp=1.0, ki=2.0, mode="ff+fb", inversion="realtime")
    assert k.gains == (1.0, 2.0)


@pytest.mark.parametrize(
    "reference, measurement, error",
    [
        (np.zeros(2), None, ValueError),
        (np.zeros((3, 1)), None, (ValueError, TypeError)),
        ([0.0, np.nan, 150.0], None, ValueError),
        ([0.0, 0.0, 150.0], [np.inf, 0.0, 150.0], ValueError),
        ("abc", None, TypeError),
        (np.array(["a", "b", "c"]), None, TypeError),
        (None, None, TypeError),
    ],
)
def test_controller_bad_input_raises(model, reference, measurement, error):
    c = softctl.Controller.from_model(model)
    with pytest.raises(error):
        c.step(reference, measurement)


def test_controller_bad_settings(model):
    with pytest.raises(ValueError, match="mode"):
        softctl.Controller.from_model(model, mode="pid")
    with pytest.raises(ValueError, match="both"):
        softctl.Controller.from_model(model, kp=1.0)
    with pytest.raises(softctl.SoftctlError, match="gain"):
        softctl.Controller.from_model(model, kp=float("nan"), ki=1.0)


def test_identify_errors_are_the_commands(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(softctl.SoftctlError, match=r"bad\.csv"):
        softctl.identify(bad)
    with pytest.raises(softctl.SoftctlError, match="cannot read"):
        softctl.identify(tmp_path / "missing.csv")
    with pytest.raises(ValueError, match="shape"):
        softctl.identify(commands=np.zeros((10, 3)), tips=np.zeros((10, 4)))
    with pytest.raises(ValueError, match="rows"):
        softctl.identify(commands=np.zeros((10, 3)), tips=np.zeros((9, 3)))
    with pytest.raises(TypeError):
        softctl.identify(42)
    with pytest.raises(softctl.SoftctlError):
        softctl.Model.from_json("{}")
    with pytest.raises(softctl.SoftctlError):
        softctl.Model.from_json("not json")


def test_track_on_the_simulator(model):
    log, summary = softctl.track(model, softctl.Simulator(seed=1), "helix", speed=10)
    assert summary["complete"] and summary["trip"] is None
    assert 0.5 < summary["rmse_mm"] < 5.0
    assert {"t", "x_ref", "x", "P1_cmd", "x_true", "event"} <= set(log.columns)
    assert isinstance(log, pd.DataFrame) and len(log) > 1000


def test_track_refuses_unstable_gains_with_the_commands_message(model):
    with pytest.raises(softctl.SoftctlError, match="refused"):
        softctl.track(model, softctl.Simulator(), "helix", kp=50.0, ki=500.0)


def test_long_calls_release_the_gil(model):
    """While a run goes on in a thread, Python code keeps running in this one."""
    done = threading.Event()
    result = {}

    def run():
        result["summary"] = softctl.track(model, softctl.Simulator(), "helix", speed=10)[1]
        done.set()

    thread = threading.Thread(target=run)
    ticks = 0
    thread.start()
    start = time.perf_counter()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    elapsed = time.perf_counter() - start
    thread.join()
    assert result["summary"]["complete"]
    # with the lock held for the run, this loop would have stalled for all of it
    assert elapsed > 0.2 and ticks > 0.3 * elapsed / 0.001
