"""Python and the `softctl` command agree: the same CSV identifies the same model file,
and the same Python rig tracks alike in-process and as an `exec:` plant."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

import softctl

from conftest import REPO

RIG = REPO / "python" / "examples" / "rig_plant.py"


def test_identify_is_bit_identical_to_the_command(cli, record_path, tmp_path):
    out = tmp_path / "cli.json"
    subprocess.run(
        [str(cli), "identify", "--data", str(record_path), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    cli_text = out.read_text()
    # the same path: the whole file, provenance included, byte for byte
    py_text = softctl.identify(str(record_path)).to_json()
    assert py_text == cli_text
    # the same data as a DataFrame: all but the dataset's name and hash
    from_frame = json.loads(softctl.identify(softctl.read_dataset(record_path)).to_json())
    cli_model = json.loads(cli_text)
    for d in (from_frame, cli_model):
        d["provenance"].pop("dataset")
        d["provenance"].pop("dataset_sha256")
    assert from_frame == cli_model


def test_collect_is_the_commands(cli, tmp_path):
    a, b = tmp_path / "cli.csv", tmp_path / "py.csv"
    subprocess.run(
        [str(cli), "collect", "--plant", "sim", "--unit", "2", "--seed", "4", "--seconds", "30",
         "--hold", "2", "--out", str(a), "--quiet"],
        check=True,
        capture_output=True,
    )
    softctl.Simulator(unit=2, seed=4).collect(seconds=30, hold=2, out=b)
    assert a.read_bytes() == b.read_bytes()


def test_errors_are_the_commands_one_line_messages(cli, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,P1_cmd\n0,1\n")
    run = subprocess.run(
        [str(cli), "identify", "--data", str(bad), "--out", str(tmp_path / "m.json")],
        capture_output=True,
        text=True,
    )
    assert run.returncode != 0
    line = [l for l in run.stderr.splitlines() if l.startswith("softctl: error: ")][0]
    with pytest.raises(softctl.SoftctlError) as e:
        softctl.identify(bad)
    assert str(e.value) == line.removeprefix("softctl: error: ")


@pytest.mark.slow
def test_a_python_rig_in_process_and_as_exec(model):
    """The rig of examples/rig_plant.py (3 ms per step): a 60 s helix on the wall clock
    in-process with no missed period, and the same RMSE through `exec:`."""
    sys.path.insert(0, str(RIG.parent))
    try:
        from rig_plant import SimulatedRig
    finally:
        sys.path.pop(0)
    start = time.perf_counter()
    _, inproc = softctl.track(model, SimulatedRig(seed=5), "helix", speed=10, duration=60.0,
                              realtime=True)
    wall = time.perf_counter() - start
    jitter = inproc["jitter"]
    assert jitter["overruns"] == 0, jitter
    assert jitter["periods"] >= 2999  # the intervals between 3000 periods
    assert wall >= 59.0
    _, via_exec = softctl.track(
        model, f"exec:RIG_SEED=5 {sys.executable} {RIG}", "helix", speed=10, duration=60.0
    )
    print(
        f"\nin-process (real time): RMSE {inproc['rmse_mm']:.4f} mm, jitter p99 "
        f"{jitter['p99_us']:.0f} µs, max {jitter['max_us']:.0f} µs, {jitter['overruns']} overruns; "
        f"exec: RMSE {via_exec['rmse_mm']:.4f} mm"
    )
    assert abs(inproc["rmse_mm"] - via_exec["rmse_mm"]) < 0.05
