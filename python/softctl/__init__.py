"""softctl from Python: task-space control of soft pneumatic actuators.

A thin layer over softctl's Rust library (Kumar & Barth, *Control-Oriented Learning for
Dynamic Tracking and Stability Analysis of Soft Pneumatic Actuators*): every experiment
runs the same library function as the ``softctl`` command, on the same data, with NumPy
arrays and pandas DataFrames in and out. docs/python.md is the guide.

Examples
--------
>>> import softctl
>>> sim = softctl.Simulator(unit=0, seed=0)
>>> data = sim.collect(seconds=150, hold=3)              # doctest: +SKIP
>>> model = softctl.identify(data)                       # doctest: +SKIP
>>> log, summary = softctl.track(model, sim, "helix", speed=10)  # doctest: +SKIP
>>> summary["rmse_mm"]                                   # doctest: +SKIP
1.3
"""

from __future__ import annotations

import json
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np
import pandas as pd

from . import _softctl
from ._plant import serve
from ._softctl import Controller, SoftctlError, __version__

__all__ = [
    "Controller",
    "Model",
    "Simulator",
    "SoftctlError",
    "SoftctlWarning",
    "__version__",
    "collect",
    "identify",
    "read_dataset",
    "serve",
    "track",
]

PathLike = Union[str, "os.PathLike[str]"]

# every float read back as the double that was written (pandas 3 does so by default and
# deprecates the option)
_EXACT = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}


class SoftctlWarning(UserWarning):
    """A remark of softctl's (the warnings the ``softctl`` command prints)."""


def _warn(notes: Sequence[str]) -> None:
    for note in notes:
        warnings.warn(note.removeprefix("warning: "), SoftctlWarning, stacklevel=3)


def _meta_path(csv: Path) -> Path:
    return Path(str(csv) + ".meta.json")


def read_dataset(path: PathLike) -> pd.DataFrame:
    """Reads a dataset CSV (docs/datasets.md) and its sidecar.

    Parameters
    ----------
    path : str or os.PathLike
        The dataset CSV, as ``softctl collect`` writes it.

    Returns
    -------
    pandas.DataFrame
        One row per sample, the file's columns (``t, P1_cmd..Pn_cmd, P1..Pn, x, y, z``;
        an empty tip is ``NaN``). ``attrs["softctl"]`` holds the sidecar
        ``<path>.meta.json`` (``dt``, ``p_max``, ``rest``, the plant, the seed …) when
        there is one, so :func:`identify` of the frame finds the same facts as
        ``softctl identify`` of the file.
    """
    path = Path(path)
    frame = pd.read_csv(path, **_EXACT)
    meta = _meta_path(path)
    if meta.exists():
        frame.attrs["softctl"] = json.loads(meta.read_text())
    return frame


def _write_dataset(frame: pd.DataFrame, path: Path, meta: dict) -> None:
    """``frame`` as a dataset CSV (every float as its shortest round-trip text)."""
    frame.to_csv(path, index=False, na_rep="", float_format=None, lineterminator="\n")
    if meta:
        _meta_path(path).write_text(json.dumps(meta))


def _frame_from_arrays(
    commands: Any, tips: Any, t: Any = None, dt: Optional[float] = None
) -> pd.DataFrame:
    commands = np.asarray(commands, dtype=np.float64)
    tips = np.asarray(tips, dtype=np.float64)
    if commands.ndim != 2 or not 1 <= commands.shape[1] <= 8:
        raise ValueError(
            f"commands must be an array of shape (N, n) with n = 1 to 8 chambers, got shape {commands.shape}"
        )
    if tips.ndim != 2 or tips.shape[1] not in (2, 3):
        raise ValueError(
            f"tips must be an array of shape (N, 2) or (N, 3) in mm, got shape {tips.shape}"
        )
    if tips.shape[0] != commands.shape[0]:
        raise ValueError(
            f"commands has {commands.shape[0]} rows but tips has {tips.shape[0]}: row k is the command applied from t_k and the tip measured at t_k"
        )
    if t is None:
        step = 0.02 if dt is None else float(dt)
        t = np.arange(commands.shape[0]) * step
    t = np.asarray(t, dtype=np.float64)
    if t.shape != (commands.shape[0],):
        raise ValueError(f"t must have shape ({commands.shape[0]},), got {t.shape}")
    columns = {"t": t}
    for i in range(commands.shape[1]):
        columns[f"P{i + 1}_cmd"] = commands[:, i]
    for i, axis in enumerate("xyz"[: tips.shape[1]]):
        columns[axis] = tips[:, i]
    return pd.DataFrame(columns)


class Model(_softctl.Model):
    """A learned model: static map, EDMDc residual model, workspace, default gains.

    The in-memory form of a model file (docs/model-file.md). Build one with
    :func:`identify`, :meth:`from_json` or :meth:`read`.

    Parameters
    ----------
    text : str
        The text of a model file.

    Raises
    ------
    SoftctlError
        If the text is not a model file (the message names the field).

    Attributes
    ----------
    dt : float
        Sample period, s.
    p_max : float
        The pressure limit of the record, kPa.
    chambers : int
        Chamber count n.
    history : int
        Residual history t_r, periods.
    rho_a : float
        ρ(A), the spectral radius of the residual model.
    rest : numpy.ndarray
        The rest pose, mm, shape (3,).
    gains : tuple of float or None
        The default PI gains ``(kp, ki)``.
    """

    @classmethod
    def from_json(cls, text: str) -> "Model":
        """A model from the text of a model file.

        Parameters
        ----------
        text : str
            The model file's text (``softctl identify`` writes it).

        Returns
        -------
        Model
        """
        return cls(text)

    @classmethod
    def read(cls, path: PathLike) -> "Model":
        """Reads a model file.

        Parameters
        ----------
        path : str or os.PathLike

        Returns
        -------
        Model
        """
        return cls(Path(path).read_text())

    def write(self, path: PathLike) -> None:
        """Writes the model file, the bytes ``softctl identify`` writes.

        Parameters
        ----------
        path : str or os.PathLike
        """
        Path(path).write_text(self.to_json())

    @property
    def report(self) -> dict:
        """The identification's report (the model file's ``report``), as a dict."""
        return json.loads(self.to_json())["report"]

    @property
    def table_i(self) -> pd.DataFrame:
        """Table I: the static map's RMSE per degree d, in-sample and cross-validated.

        Returns
        -------
        pandas.DataFrame
            Indexed by degree d; columns ``rmse_mm`` and ``cv_rmse_mm`` (the Euclidean
            RMSE, mm) and the per-axis ``x, y, z`` of each (``cv_x`` …).
        """
        report = self.report
        rows = []
        for d, entry in sorted(report["static_rmse"].items(), key=lambda kv: int(kv[0])):
            cv = report["static_cv_rmse"].get(d, {})
            rows.append(
                {
                    "degree": int(d),
                    "rmse_mm": entry["total"],
                    "cv_rmse_mm": cv.get("total", float("nan")),
                    "x": entry["x"],
                    "y": entry["y"],
                    "z": entry["z"],
                    "cv_x": cv.get("x", float("nan")),
                    "cv_y": cv.get("y", float("nan")),
                    "cv_z": cv.get("z", float("nan")),
                }
            )
        return pd.DataFrame(rows).set_index("degree")

    def stability(
        self,
        kp: Optional[float] = None,
        ki: Optional[float] = None,
        *,
        feedback_map: str = "jacobian",
        at: Optional[Sequence[float]] = None,
        band: float = 0.02,
    ) -> dict:
        """Predicted closed-loop stability of the PI with K_P = kp·I, K_I = ki·I.

        ``softctl stability --kp KP --ki KI --json`` on this model (Section IV-C).

        Parameters
        ----------
        kp, ki : float, optional
            The gains (ki in 1/s); default: the model's.
        feedback_map : {"jacobian", "paper"}
            The M the feedback inverts.
        at : sequence of 3 floats, optional
            One operating point (tip, mm); default: the worst of 12 along the 0.1 Hz
            circle.
        band : float
            Half-width of the marginal band around ρ = 1.

        Returns
        -------
        dict
            ``rho_A_aug``, ``regime`` (``stable``, ``marginal``, ``unstable``),
            ``gain_margin``, ``eigenvalues``, ``operating_point``, ``rho_per_point``,
            ``gains``.
        """
        at3 = None if at is None else [float(v) for v in at]
        return json.loads(self._stability(kp, ki, feedback_map, at3, band))

    def tune(
        self,
        trajectories: str = "helix:100,lemniscate:100",
        *,
        structure: str = "diagonal",
        margin: float = 0.98,
        gain_margin: float = 1.3,
    ) -> dict:
        """PI gains tuned on the model under a ρ margin (``softctl tune --json``).

        Parameters
        ----------
        trajectories : str
            ``name:speed`` pairs (mm/s), comma separated.
        structure : {"diagonal", "full"}
        margin : float
            ρ(A_aug) must stay at or below this.
        gain_margin : float
            The gains scaled by this factor must still give ρ(A_aug) < 1.

        Returns
        -------
        dict
            ``gains`` (``kp``, ``ki`` rows), ``rho_A_aug``, ``tasks`` (predicted RMSE)…
        """
        return json.loads(self._tune(trajectories, structure, margin, gain_margin))

    def predict(self, data: Any, **meta: Any) -> dict:
        """One-step and open-loop prediction of a record (``softctl predict --json``).

        Parameters
        ----------
        data : pandas.DataFrame, path or list of paths
            The record, as for :func:`identify`.
        **meta
            ``dt``, ``p_max``, ``rest`` for a frame without a sidecar in its attrs.

        Returns
        -------
        dict
            ``static_only``, ``one_step``, ``open_loop`` RMSE (mm, per axis and
            ``total``), ``episodes`` and ``timing``.
        """
        with _Files(data, **meta) as files:
            return json.loads(self._predict([str(p) for p in files.paths]))


class _Files:
    """The dataset files of ``data``: paths as given, or a frame written to a scratch
    folder (with its sidecar) for the library's readers."""

    def __init__(self, data: Any, dt: Optional[float] = None, p_max: Optional[float] = None,
                 rest: Optional[Sequence[float]] = None) -> None:
        self.data = data
        self.meta_override = {k: v for k, v in (("dt", dt), ("p_max", p_max), ("rest", rest)) if v is not None}
        self.tmp: Optional[tempfile.TemporaryDirectory] = None
        self.paths: list = []
        self.name: Optional[str] = None

    def __enter__(self) -> "_Files":
        data = self.data
        if isinstance(data, (str, os.PathLike)):
            self.paths = [Path(data)]
        elif isinstance(data, pd.DataFrame):
            self.tmp = tempfile.TemporaryDirectory(prefix="softctl-")
            path = Path(self.tmp.name) / "data.csv"
            meta = dict(data.attrs.get("softctl", {}))
            meta.update(self.meta_override)
            if "rest" in meta and meta["rest"] is not None:
                meta["rest"] = [float(v) for v in meta["rest"]]
            _write_dataset(data, path, meta)
            self.paths = [path]
            self.name = "<DataFrame>"
        elif isinstance(data, (list, tuple)) and data and all(
            isinstance(p, (str, os.PathLike)) for p in data
        ):
            self.paths = [Path(p) for p in data]
        else:
            raise TypeError(
                f"data must be a pandas DataFrame, a dataset path or a list of paths, got {type(data).__name__}"
            )
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.tmp is not None:
            self.tmp.cleanup()


def identify(
    data: Any = None,
    *,
    commands: Any = None,
    tips: Any = None,
    t: Any = None,
    dt: Optional[float] = None,
    p_max: Optional[float] = None,
    rest: Optional[Sequence[float]] = None,
    degree: int = 2,
    history: Union[str, int] = "auto",
    lambda_static: float = 1e-4,
    lambda_edmd: float = 1e-4,
    holdout: float = 0.2,
    folds: int = 5,
    structure: str = "paper",
    out: Optional[PathLike] = None,
) -> Model:
    """Identifies a model from a record (``softctl identify``, Section III).

    The static map, the EDMDc residual model (t_r chosen from the data unless given), the
    workspace, and the default gains and MPC chosen on the model, exactly as the command
    computes them: the same CSV gives the same model file, bit for bit (but for the
    dataset's name in its provenance).

    Parameters
    ----------
    data : pandas.DataFrame, str, os.PathLike or list of paths, optional
        A dataset frame (docs/datasets.md columns; :meth:`Simulator.collect` and
        :func:`read_dataset` give one, its sidecar in ``attrs["softctl"]``), a dataset CSV
        or several (each file's episodes its own).
    commands : array_like, shape (N, n), optional
        Instead of ``data``: the command applied from t_k, kPa.
    tips : array_like, shape (N, 3) or (N, 2), optional
        With ``commands``: the tip measured at t_k, mm (``NaN`` rows: no measurement).
    t : array_like, shape (N,), optional
        With ``commands``: the sample times, s (default ``k * dt``).
    dt : float, optional
        The period, s (default: the sidecar's, else the rows' median interval).
    p_max : float, optional
        The pressure range the basis scales by (default: the sidecar's, else 241 kPa).
    rest : sequence of 3 floats, optional
        The rest pose, mm (default: the sidecar's, else the first tip).
    degree : int
        Degree d of the static map (paper: 2).
    history : "auto" or int
        Residual history t_r (the paper's: 2).
    lambda_static, lambda_edmd : float
        Ridge λ of the static map and of EDMDc.
    holdout : float
        Fraction of the record, at its end, held out for the prediction errors.
    folds : int
        Folds of the cross-validated static-map RMSE.
    structure : {"paper", "koopman", "auto"}
    out : str or os.PathLike, optional
        Also write the model file here.

    Returns
    -------
    Model

    Raises
    ------
    SoftctlError
        With the command's message when the record does not identify.
    ValueError, TypeError
        For arguments of the wrong shape or type.
    """
    if commands is not None or tips is not None:
        if data is not None:
            raise ValueError("give data, or commands and tips, not both")
        if commands is None or tips is None:
            raise ValueError("commands and tips go together")
        data = _frame_from_arrays(commands, tips, t, dt)
    if data is None:
        raise ValueError("identify needs data (a DataFrame or a path), or commands and tips")
    if history == "auto":
        hist: Optional[int] = None
    elif isinstance(history, (int, np.integer)) and not isinstance(history, bool):
        hist = int(history)
        if hist < 0:
            raise ValueError(f"history must be `auto` or 0 to 24 periods, got {hist}")
    else:
        raise ValueError(f"history must be `auto` or a number of periods, got {history!r}")
    with _Files(data, dt=dt, p_max=p_max, rest=rest) as files:
        with tempfile.TemporaryDirectory(prefix="softctl-") as scratch:
            target = Path(out) if out is not None else Path(scratch) / "model.json"
            text, notes = _softctl.identify(
                [str(p) for p in files.paths],
                str(target),
                degree=degree,
                history=hist,
                lambda_static=lambda_static,
                lambda_edmd=lambda_edmd,
                holdout=holdout,
                folds=folds,
                structure=structure,
                p_max=p_max,
                name=files.name,
            )
            if out is not None and files.name is not None:
                target.write_text(text)
    _warn(notes)
    return Model(text)


def collect(
    plant: Any = "sim",
    *,
    seconds: float = 500.0,
    hold: float = 3.0,
    excitation: str = "staircase",
    p_max: Optional[float] = None,
    seed: int = 0,
    rate_limit: Optional[float] = None,
    outputs: int = 3,
    out: Optional[PathLike] = None,
) -> pd.DataFrame:
    """Records an excitation on a plant (``softctl collect``, Section III-A).

    Parameters
    ----------
    plant : Simulator, str or object
        A :class:`Simulator`; a ``--plant`` string (``sim``, ``zoo:NAME``,
        ``exec:COMMAND``); or a plant written in Python (any object with ``hello()`` and
        ``step(pressures)``, docs/python.md), put behind the same safety supervisor as
        every other plant and vented however the record ends.
    seconds : float
        Length of the record, s.
    hold : float
        Hold time of each level, s.
    excitation : {"staircase", "ramps", "prbs", "chirp"}
    p_max : float, optional
        Highest level, kPa (default: the plant's limit).
    seed : int
        Seed of the levels (and of the noise) for a plant string; a Simulator's own.
    rate_limit : float, optional
        Safety supervisor: largest command change per chamber, kPa/s (default none: the
        staircase is a step by design; set one on a real rig).
    outputs : {3, 2}
        Tip coordinates recorded: 3, or 2 for the plant's planar view (x and y as
        measured, ``--outputs 2``; a plant written in Python too).
    out : str or os.PathLike, optional
        Keep the dataset CSV (and its ``.meta.json``) here.

    Returns
    -------
    pandas.DataFrame
        The dataset (docs/datasets.md): ``t, P1_cmd..Pn_cmd, P1..Pn, x, y[, z]``; the
        sidecar in ``attrs["softctl"]``.
    """
    unit, chambers = 0, None
    spec: Any = plant
    if isinstance(plant, Simulator):
        spec, unit, chambers, seed = "sim", plant.unit, plant.chambers, plant.seed
    elif isinstance(plant, str):
        spec = plant
    elif not (callable(getattr(plant, "hello", None)) and callable(getattr(plant, "step", None))):
        raise TypeError(
            f"plant must be a Simulator, a --plant string or an object with hello() and step(pressures), got {type(plant).__name__}"
        )
    with tempfile.TemporaryDirectory(prefix="softctl-") as scratch:
        path = Path(out) if out is not None else Path(scratch) / "data.csv"
        _softctl.collect(
            str(path),
            plant=spec,
            unit=unit,
            chambers=chambers,
            seed=seed,
            seconds=seconds,
            hold=hold,
            excitation=excitation,
            p_max=p_max,
            rate_limit=rate_limit,
            outputs=outputs,
        )
        return read_dataset(path)


class Simulator:
    """The built-in simulator of the paper's actuator (docs/simulator.md).

    As a plant of :func:`track` and :func:`collect`, each run starts a fresh simulated
    unit, seeded as the ``softctl`` command seeds it. It is also a plant with the Python
    plant interface (``hello()``, ``step(pressures)``), stepped live.

    Parameters
    ----------
    unit : int
        0 is the nominal actuator, any other number a differently fabricated one.
    seed : int
        Seed of the staircase levels and the measurement noise.
    chambers : int, optional
        Chamber count, 1 to 8 (default 3, the paper's).
    """

    def __init__(self, unit: int = 0, seed: int = 0, chambers: Optional[int] = None) -> None:
        self.unit = int(unit)
        self.seed = int(seed)
        self.chambers = None if chambers is None else int(chambers)
        self._live: Optional[_softctl.SimPlant] = None
        # a bad unit or chamber count is refused here, not at the first run
        _softctl.SimPlant(self.unit, self.seed, self.chambers)

    def __repr__(self) -> str:
        extra = "" if self.chambers is None else f", chambers={self.chambers}"
        return f"Simulator(unit={self.unit}, seed={self.seed}{extra})"

    def collect(
        self,
        seconds: float = 500.0,
        hold: float = 3.0,
        *,
        excitation: str = "staircase",
        p_max: Optional[float] = None,
        out: Optional[PathLike] = None,
    ) -> pd.DataFrame:
        """Records an excitation on a fresh unit (``softctl collect --plant sim``).

        Parameters
        ----------
        seconds, hold : float
            Length of the record and hold time of each level, s.
        excitation : {"staircase", "ramps", "prbs", "chirp"}
        p_max : float, optional
            Highest level, kPa.
        out : str or os.PathLike, optional
            Keep the CSV and its sidecar here.

        Returns
        -------
        pandas.DataFrame
            See :func:`collect`.
        """
        return collect(self, seconds=seconds, hold=hold, excitation=excitation, p_max=p_max, out=out)

    def hello(self) -> dict:
        """Starts a fresh live unit; returns its hello (docs/python.md).

        Returns
        -------
        dict
            ``dt``, ``p_max_kpa``, ``channels``, ``t``, ``tip_mm``, ``pressure_kpa``,
            ``name``.
        """
        self._live = _softctl.SimPlant(self.unit, self.seed, self.chambers)
        return self._live.hello()

    def step(self, pressures: Any) -> dict:
        """Holds ``pressures`` (kPa) for one period; returns the measurement at its end.

        Parameters
        ----------
        pressures : array_like, shape (n,)

        Returns
        -------
        dict
            ``t``, ``tip_mm`` (``None`` on a dropout), ``pressure_kpa``.
        """
        if self._live is None:
            self.hello()
        assert self._live is not None
        return self._live.step([float(p) for p in np.asarray(pressures, dtype=np.float64).ravel()])

    def ground_truth(self) -> Optional[np.ndarray]:
        """The noise-free tip behind the last measurement, mm (live unit only)."""
        return None if self._live is None else self._live.ground_truth()


def track(
    model: Model,
    plant: Any,
    trajectory: str = "helix",
    speed: float = 10.0,
    *,
    controller: str = "pi",
    mode: str = "ff+fb",
    kp: Optional[float] = None,
    ki: Optional[float] = None,
    feedback_map: str = "jacobian",
    inversion: str = "offline",
    plain_pi: bool = False,
    duration: Optional[float] = None,
    realtime: bool = False,
    no_guard: bool = False,
    allow_unstable: bool = False,
    rate_limit: Optional[float] = None,
    seed: int = 0,
    raise_on_trip: bool = True,
    out: Optional[PathLike] = None,
) -> Tuple[pd.DataFrame, dict]:
    """Tracks a trajectory on a plant (``softctl track``, Section IV-A).

    The library's one closed loop, with its safety supervisor and guards, whatever the
    plant: the simulator, a ``--plant`` string, or a plant written in Python. The
    interpreter's lock is released while the loop runs; a Python plant takes it back for
    each of its steps.

    Parameters
    ----------
    model : Model
    plant : Simulator, str or object
        A :class:`Simulator`; a ``--plant`` string (``sim``, ``zoo:NAME``,
        ``exec:COMMAND``, ``rig:FILE.toml``); or any object with ``hello()`` and
        ``step(pressures)`` (docs/python.md).
    trajectory : str
        ``staircase``, ``helix``, ``lemniscate``, ``circle`` or ``path:FILE.csv``.
    speed : float
        Path speed, mm/s.
    controller : {"pi", "mpc"}
    mode : {"ff+fb", "ff", "fb"}
    kp, ki : float, optional
        PI gains (default: the model's, refined for this path).
    feedback_map : {"jacobian", "paper"}
    inversion : {"offline", "realtime"}
    plain_pi : bool
        The paper's PI without anti-windup.
    duration : float, optional
        Stop after this many seconds.
    realtime : bool
        Pace the loop on the wall clock (the summary gains ``jitter``).
    no_guard : bool
        Without the divergence guard.
    allow_unstable : bool
        Run gains the model predicts unstable.
    rate_limit : float, optional
        Supervisor: largest command change per chamber, kPa/s.
    seed : int
        Noise seed for a plant string (a Simulator uses its own).
    raise_on_trip : bool
        A run stopped by a safety trip raises :class:`SoftctlError` (as the command
        fails); ``False`` returns it, ``summary["trip"]`` saying why.
    out : str or os.PathLike, optional
        Keep ``log.csv``, ``summary.json`` and the figures in this folder.

    Returns
    -------
    log : pandas.DataFrame
        The run log (docs/conventions.md): ``t, x_ref..z_ref, x..z, P*_ff, P*_fb,
        P*_cmd, saturated, x_true..z_true, event``, one row per period.
    summary : dict
        ``summary.json``: ``rmse_mm``, ``rmse_axis_mm``, ``max_error_mm``, ``trip``,
        ``jitter`` (realtime) …

    Raises
    ------
    SoftctlError
        The command's message: refused gains, a plant failure (a Python plant that
        raised or answered garbage), a trip (``raise_on_trip``).
    KeyboardInterrupt
        When a Python plant was interrupted (the plant was vented first).
    """
    unit, chambers = 0, None
    spec: Any = plant
    if isinstance(plant, Simulator):
        spec, unit, chambers, seed = "sim", plant.unit, plant.chambers, plant.seed
    elif isinstance(plant, str):
        pass
    elif not (callable(getattr(plant, "hello", None)) and callable(getattr(plant, "step", None))):
        raise TypeError(
            f"plant must be a Simulator, a --plant string or an object with hello() and step(pressures), got {type(plant).__name__}"
        )
    if not isinstance(model, _softctl.Model):
        raise TypeError(f"model must be a softctl.Model, got {type(model).__name__}")
    with tempfile.TemporaryDirectory(prefix="softctl-") as scratch:
        folder = Path(out) if out is not None else Path(scratch)
        summary, notes = _softctl.track(
            model,
            spec,
            trajectory,
            str(folder),
            speed=speed,
            seed=seed,
            unit=unit,
            chambers=chambers,
            controller=controller,
            mode=mode,
            kp=kp,
            ki=ki,
            feedback_map=feedback_map,
            inversion=inversion,
            plain_pi=plain_pi,
            duration=duration,
            realtime=realtime,
            no_guard=no_guard,
            allow_unstable=allow_unstable,
            rate_limit=rate_limit,
            raise_on_trip=raise_on_trip,
        )
        log = pd.read_csv(folder / "log.csv", **_EXACT)
    _warn(notes)
    return log, json.loads(summary)
