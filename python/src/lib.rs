//! `softctl._softctl`: the extension module behind the `softctl` Python package
//! (docs/python.md).
//!
//! A thin layer over the library crates: every experiment is `softctl_lab`'s (the same
//! function the `softctl` command runs, on the same files), every controller
//! `softctl_core`'s, the simulator `softctl_sim`'s. What is here is the translation:
//! arguments in, NumPy arrays and JSON out, errors as `softctl.SoftctlError` with the
//! command's one-line message, panics caught before they reach the interpreter, and the
//! interpreter's lock released for every call that runs a loop or a fit.
//!
//! | item | what it wraps |
//! |---|---|
//! | [`Model`] | `softctl_core::model::LearnedModel`; `stability`, `tune`, `predict` through `softctl_lab` |
//! | [`PyController`] (`Controller`) | `softctl_core::control::controller::Controller`, one period per `step` |
//! | [`SimPlant`] | `softctl_sim::Simulator`, stepped from Python with the plant interface of docs/python.md |
//! | [`identify`], [`collect`], [`track`] | `softctl_lab::identify::identify_file`, `collect::collect`, `track::track_on` |
//! | [`plant::PyPlant`] | any Python object with `hello()` / `step(pressures)` as a `softctl_core::Plant` |

mod plant;

use std::panic::AssertUnwindSafe;
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::Vector3;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::{PyException, PyKeyboardInterrupt, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyAny;
use softctl_core::control::controller::{ControlOutput, Controller, ControllerConfig, Mode};
use softctl_core::control::feedback::{FeedbackMap, Gains};
use softctl_core::control::inversion::{OfflineInverter, RealTimeInverter};
use softctl_core::model::LearnedModel;
use softctl_core::{Measurement, Plant};
use softctl_lab::observe::{Observer, Progress, one_line};

pyo3::create_exception!(
    softctl,
    SoftctlError,
    PyException,
    "An error of softctl: the same one-line message the `softctl` command prints."
);

/// The error of a library call as Python sees it.
fn error(e: &anyhow::Error) -> PyErr {
    SoftctlError::new_err(one_line(e))
}

/// Runs `f`, turning a panic into a `SoftctlError` (no panic crosses into the interpreter).
fn guarded<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match std::panic::catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic".into());
            Err(SoftctlError::new_err(format!(
                "softctl failed (a panic): {what}"
            )))
        }
    }
}

/// Runs the library call `f` without the interpreter's lock (other Python threads run
/// meanwhile; a Python plant takes the lock back for each of its steps), panics caught.
fn released<T: Send>(py: Python<'_>, f: impl FnOnce() -> anyhow::Result<T> + Send) -> PyResult<T> {
    py.detach(|| guarded(|| f().map_err(|e| error(&e))))
}

/// What a library call told its observer, for Python's `warnings`.
#[derive(Debug, Default)]
struct Notes(Mutex<Vec<String>>);

impl Observer for Notes {
    fn begin(&self, _: &str, _: u64) -> Box<dyn Progress> {
        Box::new(softctl_lab::observe::Silent)
    }

    fn note(&self, text: &str) {
        self.0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(text.to_string());
    }
}

impl Notes {
    fn take(self) -> Vec<String> {
        self.0.into_inner().unwrap_or_else(|e| e.into_inner())
    }
}

/// A fresh folder under the system's temporary folder, removed when dropped: where a
/// model travels as a file to the library functions that take a model file.
#[derive(Debug)]
struct Scratch(PathBuf);

impl Scratch {
    fn new() -> anyhow::Result<Self> {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let dir = std::env::temp_dir().join(format!(
            "softctl-py-{}-{}-{nanos}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::SeqCst)
        ));
        std::fs::create_dir_all(&dir)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
        Ok(Scratch(dir))
    }

    /// `model` written as `model.json` here (the bytes `softctl identify` writes).
    fn model(&self, model: &LearnedModel) -> anyhow::Result<PathBuf> {
        let path = self.0.join("model.json");
        softctl_lab::model_io::write_model(&path, model)?;
        Ok(path)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A learned model: static map, residual model, workspace, default gains and MPC, and the
/// identification's report (the model file of docs/model-file.md).
#[pyclass(module = "softctl._softctl", subclass, frozen)]
#[derive(Debug, Clone)]
pub struct Model {
    inner: LearnedModel,
}

#[pymethods]
impl Model {
    /// Reads a model from the text of a model file (docs/model-file.md).
    #[new]
    fn new(text: &str) -> PyResult<Self> {
        guarded(|| {
            LearnedModel::from_json(text)
                .map(|inner| Model { inner })
                .map_err(|e| error(&anyhow::Error::new(e).context("not a model file")))
        })
    }

    /// The model file's text, byte for byte what `softctl identify` writes.
    fn to_json(&self) -> PyResult<String> {
        guarded(|| self.inner.to_json().map_err(|e| error(&e.into())))
    }

    /// Sample period, s.
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt
    }

    /// Pressure limit the model was identified with, kPa.
    #[getter]
    fn p_max(&self) -> f64 {
        self.inner.p_max
    }

    /// Chamber count n.
    #[getter]
    fn chambers(&self) -> usize {
        self.inner.map.channels().get()
    }

    /// Residual history t_r, periods.
    #[getter]
    fn history(&self) -> usize {
        self.inner.residual.history
    }

    /// ρ(A) of the residual model.
    #[getter]
    fn rho_a(&self) -> f64 {
        self.inner.report.rho_a
    }

    /// The rest pose measured before the record's first command, mm.
    #[getter]
    fn rest<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.rest.as_slice())
    }

    /// The default PI gains `(kp, ki)` (the means of the diagonals), or `None`.
    #[getter]
    fn gains(&self) -> Option<(f64, f64)> {
        self.inner
            .default_gains()
            .map(|g| (g.k_p.diagonal().mean(), g.k_i.diagonal().mean()))
    }

    /// `softctl stability --kp --ki --json` on this model: its JSON object.
    #[pyo3(signature = (kp=None, ki=None, feedback_map="jacobian", at=None, band=0.02))]
    fn _stability(
        &self,
        py: Python<'_>,
        kp: Option<f64>,
        ki: Option<f64>,
        feedback_map: &str,
        at: Option<[f64; 3]>,
        band: f64,
    ) -> PyResult<String> {
        let feedback_map = map_arg(feedback_map)?;
        let model = self.inner.clone();
        released(py, move || {
            let scratch = Scratch::new()?;
            let spec = softctl_lab::stability::StabilitySpec {
                model: scratch.model(&model)?,
                kp,
                ki,
                feedback_map,
                at: at.map(|p| format!("{},{},{}", p[0], p[1], p[2])),
                band,
                ..Default::default()
            };
            match softctl_lab::stability::stability(&spec, &softctl_lab::observe::Silent)? {
                softctl_lab::stability::Stability::Single(s) => Ok(serde_json::to_string(&s)?),
                softctl_lab::stability::Stability::Screen(s) => Ok(s.json().to_string()),
            }
        })
    }

    /// `softctl tune --json` on this model (no verification on a plant).
    #[pyo3(signature = (trajectories="helix:100,lemniscate:100", structure="diagonal", margin=0.98, gain_margin=1.3))]
    fn _tune(
        &self,
        py: Python<'_>,
        trajectories: &str,
        structure: &str,
        margin: f64,
        gain_margin: f64,
    ) -> PyResult<String> {
        use softctl_lab::tune::StructureArg;
        let structure = match structure {
            "diagonal" => StructureArg::Diagonal,
            "full" => StructureArg::Full,
            other => {
                return Err(PyValueError::new_err(format!(
                    "structure `{other}`: use `diagonal` or `full`"
                )));
            }
        };
        let model = self.inner.clone();
        let trajectories = trajectories.to_string();
        released(py, move || {
            let scratch = Scratch::new()?;
            let spec = softctl_lab::tune::TuneSpec {
                model: scratch.model(&model)?,
                trajectories,
                structure,
                margin,
                gain_margin,
                ..Default::default()
            };
            let tuned = softctl_lab::tune::tune(&spec)?;
            Ok(serde_json::to_string(&tuned.report)?)
        })
    }

    /// `softctl predict --json` of the dataset files `paths` with this model.
    fn _predict(&self, py: Python<'_>, paths: Vec<PathBuf>) -> PyResult<String> {
        let model = self.inner.clone();
        released(py, move || {
            let scratch = Scratch::new()?;
            let spec = softctl_lab::predict::PredictSpec {
                model: scratch.model(&model)?,
                data: paths,
                json: true,
            };
            Ok(serde_json::to_string(&softctl_lab::predict::predict(
                &spec,
            )?)?)
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "<softctl.Model: {} chambers, dt {} s, t_r {}, ρ(A) {:.3}, from {}>",
            self.inner.map.channels(),
            self.inner.dt,
            self.inner.residual.history,
            self.inner.report.rho_a,
            self.inner.provenance.dataset
        )
    }
}

fn map_arg(s: &str) -> PyResult<softctl_lab::track::MapArg> {
    match s {
        "jacobian" => Ok(softctl_lab::track::MapArg::Jacobian),
        "paper" => Ok(softctl_lab::track::MapArg::Paper),
        other => Err(PyValueError::new_err(format!(
            "feedback_map `{other}`: use `jacobian` or `paper`"
        ))),
    }
}

fn mode_arg(s: &str) -> PyResult<softctl_lab::track::ModeArg> {
    use softctl_lab::track::ModeArg;
    match s {
        "ff" => Ok(ModeArg::Ff),
        "fb" => Ok(ModeArg::Fb),
        "ff+fb" => Ok(ModeArg::FfFb),
        other => Err(PyValueError::new_err(format!(
            "mode `{other}`: use `ff`, `fb` or `ff+fb`"
        ))),
    }
}

fn inversion_arg(s: &str) -> PyResult<softctl_lab::track::InversionArg> {
    use softctl_lab::track::InversionArg;
    match s {
        "offline" => Ok(InversionArg::Offline),
        "realtime" => Ok(InversionArg::Realtime),
        other => Err(PyValueError::new_err(format!(
            "inversion `{other}`: use `offline` or `realtime`"
        ))),
    }
}

/// Identifies a model from the dataset files `paths` (`softctl identify`), writing the
/// model file to `out`; returns the model file's text (with `name` as the dataset's name
/// when given) and the warnings the command would print.
#[pyfunction]
#[pyo3(signature = (paths, out, *, degree=2, history=None, lambda_static=1e-4, lambda_edmd=1e-4, holdout=0.2, folds=5, structure="paper", p_max=None, name=None))]
#[allow(clippy::too_many_arguments)]
fn identify(
    py: Python<'_>,
    paths: Vec<PathBuf>,
    out: PathBuf,
    degree: usize,
    history: Option<usize>,
    lambda_static: f64,
    lambda_edmd: f64,
    holdout: f64,
    folds: usize,
    structure: &str,
    p_max: Option<f64>,
    name: Option<String>,
) -> PyResult<(String, Vec<String>)> {
    use softctl_lab::identify::{HistoryArg, IdentifySpec, StructureArg};
    let structure = match structure {
        "paper" => StructureArg::Paper,
        "koopman" => StructureArg::Koopman,
        "auto" => StructureArg::Auto,
        other => {
            return Err(PyValueError::new_err(format!(
                "structure `{other}`: use `paper`, `koopman` or `auto`"
            )));
        }
    };
    let history = match history {
        None => HistoryArg::Auto,
        Some(h) => format!("{h}").parse().map_err(PyValueError::new_err)?,
    };
    let spec = IdentifySpec {
        data: paths,
        out,
        degree,
        history,
        lambda: lambda_static,
        edmd_lambda: lambda_edmd,
        holdout,
        folds,
        json: false,
        structure,
        p_max,
    };
    released(py, move || {
        let notes = Notes::default();
        let (_, mut model) = softctl_lab::identify::identify_file(&spec, &notes)?;
        if let Some(name) = name {
            // the data came from memory (a DataFrame, arrays): its file was a scratch one
            model.provenance.dataset = name;
        }
        Ok((model.to_json()?, notes.take()))
    })
}

/// Collects a record on a plant (`softctl collect`) into the dataset CSV `out` and its
/// sidecar; returns the sidecar's JSON. `plant` is a `--plant` string or a Python object
/// with `hello()` and `step(pressures)`, put behind the same supervisor.
#[pyfunction]
#[pyo3(signature = (out, *, plant=None, unit=0, chambers=None, seed=0, seconds=500.0, hold=3.0, excitation="staircase", p_max=None, rate_limit=None, outputs=3))]
#[allow(clippy::too_many_arguments)]
fn collect(
    py: Python<'_>,
    out: PathBuf,
    plant: Option<&Bound<'_, PyAny>>,
    unit: u64,
    chambers: Option<usize>,
    seed: u64,
    seconds: f64,
    hold: f64,
    excitation: &str,
    p_max: Option<f64>,
    rate_limit: Option<f64>,
    outputs: usize,
) -> PyResult<String> {
    use softctl_lab::collect::{CollectSpec, ExcitationArg};
    let excitation = match excitation {
        "staircase" => ExcitationArg::Staircase,
        "ramps" => ExcitationArg::Ramps,
        "prbs" => ExcitationArg::Prbs,
        "chirp" => ExcitationArg::Chirp,
        other => {
            return Err(PyValueError::new_err(format!(
                "excitation `{other}`: use `staircase`, `ramps`, `prbs` or `chirp`"
            )));
        }
    };
    // a plant string is a `--plant`; anything else is a plant written in Python
    let (spec_plant, mut python_plant) = match plant {
        None => ("sim".to_string(), None),
        Some(p) => match p.extract::<String>() {
            Ok(s) => (s, None),
            Err(_) => ("python".to_string(), Some(p.clone().unbind())),
        },
    };
    let interrupted = plant::Interrupted::default();
    let flag = interrupted.clone();
    let spec = CollectSpec {
        plant: softctl_lab::plant_spec::PlantSpec {
            plant: spec_plant,
            unit,
            chambers,
            rate_limit,
            outputs: Some(outputs),
            ..Default::default()
        },
        excitation,
        seed,
        seconds,
        hold,
        p_max,
        out,
        quiet: true,
    };
    let result = released(py, move || {
        let mut open =
            |s: &softctl_lab::plant_spec::PlantSpec,
             seed: u64|
             -> anyhow::Result<(Box<dyn Plant>, softctl_lab::plant_spec::PlantRecord)> {
                match python_plant.take() {
                    Some(obj) => {
                        let p = plant::PyPlant::open(obj, flag.clone())?;
                        let description = p.info().description.clone();
                        let viewed = softctl_lab::plant_spec::view(Box::new(p), s)?;
                        Ok((
                            softctl_lab::plant_spec::supervise(viewed, s.rate_limit)?,
                            softctl_lab::plant_spec::PlantRecord::Embedded { description },
                        ))
                    }
                    None => softctl_lab::plant_spec::open(s, seed),
                }
            };
        let c = softctl_lab::collect::collect_on(&spec, &softctl_lab::observe::Silent, &mut open)?;
        Ok(serde_json::to_string(&c.meta)?)
    });
    if interrupted.get() {
        return Err(PyKeyboardInterrupt::new_err(
            "the Python plant was interrupted; softctl vented it and ended the record",
        ));
    }
    result
}

/// Runs a tracking experiment (`softctl track`) on `plant`: a `--plant` string (`sim`,
/// `zoo:NAME`, `exec:COMMAND`) or a Python object with `hello()` and `step(pressures)`,
/// put behind the same supervisor. Writes `log.csv`, `summary.json` and the figures to
/// `out`; returns the summary's JSON and the warnings.
#[pyfunction]
#[pyo3(signature = (model, plant, trajectory, out, *, speed=10.0, seed=0, unit=0, chambers=None, controller="pi", mode="ff+fb", kp=None, ki=None, feedback_map="jacobian", inversion="offline", plain_pi=false, duration=None, realtime=false, no_guard=false, allow_unstable=false, rate_limit=None, raise_on_trip=true))]
#[allow(clippy::too_many_arguments)]
fn track(
    py: Python<'_>,
    model: &Model,
    plant: &Bound<'_, PyAny>,
    trajectory: String,
    out: PathBuf,
    speed: f64,
    seed: u64,
    unit: u64,
    chambers: Option<usize>,
    controller: &str,
    mode: &str,
    kp: Option<f64>,
    ki: Option<f64>,
    feedback_map: &str,
    inversion: &str,
    plain_pi: bool,
    duration: Option<f64>,
    realtime: bool,
    no_guard: bool,
    allow_unstable: bool,
    rate_limit: Option<f64>,
    raise_on_trip: bool,
) -> PyResult<(String, Vec<String>)> {
    use softctl_lab::track::{ControllerArg, TrackSpec};
    let controller = match controller {
        "pi" => ControllerArg::Pi,
        "mpc" => ControllerArg::Mpc,
        other => {
            return Err(PyValueError::new_err(format!(
                "controller `{other}`: use `pi` or `mpc`"
            )));
        }
    };
    // a plant string is a `--plant`; anything else is a plant written in Python
    let (spec_plant, mut python_plant) = match plant.extract::<String>() {
        Ok(s) => (s, None),
        Err(_) => ("python".to_string(), Some(plant.clone().unbind())),
    };
    let interrupted = plant::Interrupted::default();
    let mut spec = TrackSpec {
        plant: softctl_lab::plant_spec::PlantSpec {
            plant: spec_plant,
            unit,
            chambers,
            rate_limit,
            ..Default::default()
        },
        seed,
        trajectory,
        speed,
        controller,
        mode: mode_arg(mode)?,
        gains: softctl_lab::gains::GainSpec {
            kp,
            ki,
            gains: None,
            allow_unstable,
            no_refine: false,
        },
        feedback_map: map_arg(feedback_map)?,
        inversion: inversion_arg(inversion)?,
        plain_pi,
        duration,
        out,
        json: true,
        no_guard,
        realtime,
        ..Default::default()
    };
    let model = model.inner.clone();
    let flag = interrupted.clone();
    let result = released(py, move || {
        let scratch = Scratch::new()?;
        spec.model = scratch.model(&model)?;
        let notes = Notes::default();
        let mut open =
            |s: &softctl_lab::plant_spec::PlantSpec, seed: u64| -> anyhow::Result<Box<dyn Plant>> {
                match python_plant.take() {
                    Some(obj) => {
                        let p = plant::PyPlant::open(obj, flag.clone())?;
                        let viewed = softctl_lab::plant_spec::view(Box::new(p), s)?;
                        softctl_lab::plant_spec::supervise(viewed, s.rate_limit)
                    }
                    None => softctl_lab::plant_spec::open(s, seed).map(|(p, _)| p),
                }
            };
        let (summary, _) = if raise_on_trip {
            softctl_lab::track::track_on(&spec, &notes, &mut open)?
        } else {
            softctl_lab::track::track_with_trips_on(&spec, &notes, &mut open)?
        };
        Ok((serde_json::to_string(&summary)?, notes.take()))
    });
    if interrupted.get() {
        return Err(PyKeyboardInterrupt::new_err(
            "the Python plant was interrupted; softctl vented it and ended the run",
        ));
    }
    result
}

/// The paper's controller as an object stepped from Python.
enum Pi {
    Offline(Controller<OfflineInverter>),
    Realtime(Controller<RealTimeInverter>),
}

impl Pi {
    fn control(&mut self, r: &Vector3<f64>, m: Option<&Vector3<f64>>, dt: f64) -> ControlOutput {
        match self {
            Pi::Offline(c) => c.control(r, m, dt),
            Pi::Realtime(c) => c.control(r, m, dt),
        }
    }

    fn reset(&mut self) {
        match self {
            Pi::Offline(c) => c.reset(),
            Pi::Realtime(c) => c.reset(),
        }
    }

    fn p_max(&self) -> f64 {
        match self {
            Pi::Offline(c) => c.p_max(),
            Pi::Realtime(c) => c.p_max(),
        }
    }

    fn gains(&self) -> Gains {
        match self {
            Pi::Offline(c) => *c.gains(),
            Pi::Realtime(c) => *c.gains(),
        }
    }

    fn integral(&self) -> Vector3<f64> {
        match self {
            Pi::Offline(c) => c.integral(),
            Pi::Realtime(c) => c.integral(),
        }
    }
}

/// The paper's controller (feedforward inversion of the static map + task-space PI
/// through the residual model's M), one control period per `step`.
#[pyclass(name = "Controller", module = "softctl._softctl")]
pub struct PyController {
    pi: Pi,
    dt: f64,
    last: Option<ControlOutput>,
}

impl std::fmt::Debug for PyController {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Controller(dt {})", self.dt)
    }
}

/// A tip position from a NumPy array (float64, 3 entries) or any sequence of 3 numbers.
fn point(v: &Bound<'_, PyAny>, what: &str) -> PyResult<Vector3<f64>> {
    let p = if let Ok(a) = v.cast::<PyArray1<f64>>() {
        let ro: PyReadonlyArray1<'_, f64> = a.readonly();
        let s = ro
            .as_slice()
            .map_err(|e| PyValueError::new_err(format!("{what}: {e}")))?;
        if s.len() != 3 {
            return Err(PyValueError::new_err(format!(
                "{what} must have 3 entries (x, y, z in mm), got {}",
                s.len()
            )));
        }
        Vector3::new(s[0], s[1], s[2])
    } else {
        let s: Vec<f64> = v.extract().map_err(|_| {
            PyTypeError::new_err(format!(
                "{what} must be 3 numbers (x, y, z in mm), got {}",
                v.get_type()
                    .name()
                    .map_or_else(|_| "?".to_string(), |n| n.to_string())
            ))
        })?;
        if s.len() != 3 {
            return Err(PyValueError::new_err(format!(
                "{what} must have 3 entries (x, y, z in mm), got {}",
                s.len()
            )));
        }
        Vector3::new(s[0], s[1], s[2])
    };
    if let Some(i) = p.iter().position(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{what}[{i}] is not finite ({}); pass None for a sample without a tip",
            p[i]
        )));
    }
    Ok(p)
}

#[pymethods]
impl PyController {
    /// The controller of `model`: its static map, its M, its pressure limit and its default
    /// gains unless `kp`, `ki` are given. The feedforward inversion defaults to the
    /// real-time one (warm-started Gauss-Newton, a few µs a period; `offline`, the
    /// multi-start solve `track` uses by default, costs tens of µs).
    #[staticmethod]
    #[pyo3(signature = (model, *, kp=None, ki=None, mode="ff+fb", feedback_map="jacobian", inversion="realtime", anti_windup=true, p_max=None))]
    #[allow(clippy::too_many_arguments)]
    fn from_model(
        model: &Model,
        kp: Option<f64>,
        ki: Option<f64>,
        mode: &str,
        feedback_map: &str,
        inversion: &str,
        anti_windup: bool,
        p_max: Option<f64>,
    ) -> PyResult<Self> {
        guarded(|| {
            let gains = match (kp, ki) {
                (None, None) => None,
                (Some(kp), Some(ki)) => Some(Gains::diagonal(kp, ki)),
                _ => return Err(PyValueError::new_err("give both kp and ki, or neither")),
            };
            let mode: Mode = mode_arg(mode)?.into();
            let feedback_map = match map_arg(feedback_map)? {
                softctl_lab::track::MapArg::Jacobian => FeedbackMap::Jacobian,
                softctl_lab::track::MapArg::Paper => FeedbackMap::Paper,
            };
            let config = ControllerConfig {
                mode,
                feedback_map,
                gains,
                anti_windup,
                p_max,
                ..ControllerConfig::default()
            };
            let m = &model.inner;
            let fail = |e: softctl_core::control::controller::ControllerError| {
                error(&anyhow::Error::new(e).context("cannot build the controller"))
            };
            let pi = match inversion_arg(inversion)? {
                softctl_lab::track::InversionArg::Offline => {
                    Pi::Offline(Controller::from_model(m, config).map_err(fail)?)
                }
                softctl_lab::track::InversionArg::Realtime => {
                    Pi::Realtime(Controller::from_model(m, config).map_err(fail)?)
                }
            };
            Ok(PyController {
                pi,
                dt: m.dt,
                last: None,
            })
        })
    }

    /// One control period: the reference and the measured tip (mm; `None` when the tip
    /// was not measured) → the pressure command, kPa, one per chamber.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        reference: &Bound<'py, PyAny>,
        measurement: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let r = point(reference, "reference")?;
        let m = if measurement.is_none() {
            None
        } else {
            Some(point(measurement, "measurement")?)
        };
        let dt = self.dt;
        let out = guarded(|| Ok(self.pi.control(&r, m.as_ref(), dt)))?;
        self.last = Some(out);
        Ok(PyArray1::from_slice(py, out.command.kpa()))
    }

    /// Clears the integral, the warm start and the last command.
    fn reset(&mut self) {
        self.pi.reset();
        self.last = None;
    }

    /// Control period, s (the model's).
    #[getter]
    fn dt(&self) -> f64 {
        self.dt
    }

    /// Pressure limit of the commands, kPa.
    #[getter]
    fn p_max(&self) -> f64 {
        self.pi.p_max()
    }

    /// `(kp, ki)`: the means of the diagonals of K_P and K_I.
    #[getter]
    fn gains(&self) -> (f64, f64) {
        let g = self.pi.gains();
        (g.k_p.diagonal().mean(), g.k_i.diagonal().mean())
    }

    /// The integral state E, mm·s.
    #[getter]
    fn integral<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.pi.integral().as_slice())
    }

    /// The last step's feedforward pressure P_FF, kPa (`None` before the first step).
    #[getter]
    fn p_ff<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.last
            .map(|o| PyArray1::from_slice(py, o.p_ff.as_slice()))
    }

    /// The last step's feedback pressure P_FB, kPa (`None` before the first step).
    #[getter]
    fn p_fb<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.last
            .map(|o| PyArray1::from_slice(py, o.p_fb.as_slice()))
    }

    /// Whether the last command was saturated in any chamber.
    #[getter]
    fn saturated(&self) -> bool {
        self.last.is_some_and(|o| o.saturated)
    }
}

/// The built-in simulator, stepped from Python through the plant interface of
/// docs/python.md (`hello()`, `step(pressures)`, `stop()`).
#[pyclass(module = "softctl._softctl")]
pub struct SimPlant {
    sim: softctl_sim::Simulator,
}

impl std::fmt::Debug for SimPlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SimPlant")
    }
}

fn json_to_py<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

#[pymethods]
impl SimPlant {
    /// Simulated unit `unit` (0: nominal) with `chambers` chambers (default 3), noise seed
    /// `seed`.
    #[new]
    #[pyo3(signature = (unit=0, seed=0, chambers=None))]
    fn new(unit: u64, seed: u64, chambers: Option<usize>) -> PyResult<Self> {
        guarded(|| {
            let spec = softctl_lab::plant_spec::PlantSpec {
                unit,
                chambers,
                ..Default::default()
            };
            let params = softctl_lab::plant_spec::sim_params(&spec).map_err(|e| error(&e))?;
            let sim = softctl_sim::Simulator::new(params, seed)
                .map_err(|e| error(&anyhow::Error::new(e)))?
                .with_description(format!("sim unit {unit}, noise seed {seed}"));
            Ok(SimPlant { sim })
        })
    }

    /// The plant's hello (docs/protocol.md): `dt`, `p_max_kpa`, `channels`, the initial
    /// `t`, `tip_mm` and `pressure_kpa`, and `name`.
    fn hello<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let h = softctl_hw::protocol::Hello::from_info(self.sim.info());
        let text = serde_json::to_string(&h).map_err(|e| error(&e.into()))?;
        json_to_py(py, &text)
    }

    /// Holds `pressures` (kPa, one per chamber) for one period; returns the measurement
    /// at its end: `t`, `tip_mm` (`None` on a dropout) and `pressure_kpa`.
    fn step<'py>(&mut self, py: Python<'py>, pressures: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        let m: Measurement = guarded(|| {
            let c = softctl_core::PressureCommand::checked(&pressures, self.sim.p_max())
                .map_err(|e| PyValueError::new_err(e.to_string()))?;
            self.sim.step(c).map_err(|e| error(&anyhow::Error::new(e)))
        })?;
        let msg = softctl_hw::protocol::MeasurementMsg::from_measurement(&m);
        let text = serde_json::to_string(&msg).map_err(|e| error(&e.into()))?;
        json_to_py(py, &text)
    }

    /// The noise-free tip behind the last measurement, mm.
    fn ground_truth<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.sim
            .ground_truth()
            .map(|p| PyArray1::from_slice(py, p.as_slice()))
    }
}

/// The module: `SoftctlError`, `Model`, `Controller`, `SimPlant`, `identify`, `collect`,
/// `track` and `__version__` (the crates' version).
#[pymodule]
fn _softctl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("SoftctlError", m.py().get_type::<SoftctlError>())?;
    m.add_class::<Model>()?;
    m.add_class::<PyController>()?;
    m.add_class::<SimPlant>()?;
    m.add_function(wrap_pyfunction!(identify, m)?)?;
    m.add_function(wrap_pyfunction!(collect, m)?)?;
    m.add_function(wrap_pyfunction!(track, m)?)?;
    Ok(())
}
