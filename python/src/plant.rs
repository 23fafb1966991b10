//! A plant written in Python: any object with `hello()` and `step(pressures)` (and, if it
//! likes, `stop()`), as a [`softctl_core::Plant`].
//!
//! The object speaks the messages of the exec protocol (docs/protocol.md) as Python
//! values: `hello()` returns the hello's fields, `step(pressures)` the measurement's, as a
//! dict (NumPy arrays and numbers welcome) or as the JSON line itself. Each answer is
//! encoded as that JSON line (`softctl._plant.encode`) and checked by the protocol's own
//! validators (`softctl_hw::protocol`), so a Python plant is held to exactly what an
//! `exec:` plant is, with the same one-line errors ("plant output line 3 (answer to step
//! 2): …"; line n is the n-th answer, the hello being line 1). A Python exception in the
//! plant is a plant failure naming it; after any failure the plant is unusable, except
//! that the vent (a command of zeros) is still passed to it once, as `exec:` does.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use numpy::PyArray1;
use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;
use pyo3::types::{PyAny, PyTracebackMethods};
use softctl_core::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};
use softctl_hw::protocol::{Origin, ProtocolError, expect_hello, expect_measurement};

/// Set when the Python plant was interrupted (a `KeyboardInterrupt` in its code): the
/// caller raises it again once the run has vented and ended.
#[derive(Debug, Clone, Default)]
pub struct Interrupted(Arc<AtomicBool>);

impl Interrupted {
    fn set(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether the plant was interrupted.
    pub fn get(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// A Python object driven as a plant.
#[derive(Debug)]
pub struct PyPlant {
    obj: Py<PyAny>,
    encode: Py<PyAny>,
    info: PlantInfo,
    last_t: f64,
    steps: usize,
    failed: Option<String>,
    vented: bool,
    stopped: bool,
    interrupted: Interrupted,
}

/// `KeyError: 'x' (plant.py, line 12, in step)`: a Python exception as one phrase.
fn describe(py: Python<'_>, e: &PyErr) -> String {
    let name = e
        .get_type(py)
        .name()
        .map_or_else(|_| "Exception".to_string(), |n| n.to_string());
    let value = e
        .value(py)
        .str()
        .map_or_else(|_| String::new(), |s| s.to_string());
    let mut text = if value.is_empty() {
        name
    } else {
        format!("{name}: {value}")
    };
    let at = e
        .traceback(py)
        .and_then(|tb| tb.format().ok())
        .and_then(|tb| {
            tb.lines()
                .rfind(|l| l.trim_start().starts_with("File "))
                .map(|l| l.trim().trim_start_matches("File ").replace('"', ""))
        });
    if let Some(at) = at {
        text.push_str(&format!(" ({at})"));
    }
    text.replace('\n', " | ")
}

impl PyPlant {
    /// Calls the object's `hello()` and checks its answer as a hello line.
    pub fn open(obj: Py<PyAny>, interrupted: Interrupted) -> anyhow::Result<Self> {
        Python::attach(|py| {
            let encode = py.import("softctl._plant")?.getattr("encode")?.unbind();
            let bound = obj.bind(py);
            let hello = bound.call_method0("hello").map_err(|e| {
                if e.is_instance_of::<PyKeyboardInterrupt>(py) {
                    interrupted.set();
                }
                anyhow::anyhow!("the Python plant raised in hello(): {}", describe(py, &e))
            })?;
            let line: String = encode
                .bind(py)
                .call1((hello, "hello"))
                .and_then(|l| l.extract())
                .map_err(|e| {
                    anyhow::anyhow!(
                        "the Python plant's hello() is not a hello: {}",
                        describe(py, &e)
                    )
                })?;
            let h = expect_hello(1, &line)
                .map_err(|e| PlantError::protocol(e.with_context(" (hello)")))?;
            let description = match &h.name {
                Some(n) => format!("python: {n}"),
                None => format!(
                    "python: {}",
                    bound
                        .get_type()
                        .name()
                        .map_or_else(|_| "plant".to_string(), |n| n.to_string())
                ),
            };
            let info = PlantInfo {
                dt: h.dt,
                p_max: h.p_max_kpa.min(softctl_core::P_MAX_KPA),
                initial: h.initial(),
                description,
            };
            Ok(PyPlant {
                obj: obj.clone_ref(py),
                encode,
                last_t: h.t,
                info,
                steps: 0,
                failed: None,
                vented: false,
                stopped: false,
                interrupted,
            })
        })
    }

    fn exchange(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        let step = self.steps + 1;
        let line_no = step + 1;
        let channels = self.info.channels().get();
        let m = Python::attach(|py| -> Result<Measurement, PlantError> {
            let pressures = PyArray1::from_slice(py, command.kpa());
            let answer = self
                .obj
                .bind(py)
                .call_method1("step", (pressures,))
                .map_err(|e| {
                    if e.is_instance_of::<PyKeyboardInterrupt>(py) {
                        self.interrupted.set();
                    }
                    PlantError::disconnected(format!(
                        "the Python plant raised before answering step {step}: {}",
                        describe(py, &e)
                    ))
                })?;
            let line: String = self
                .encode
                .bind(py)
                .call1((answer, "measurement"))
                .and_then(|l| l.extract())
                .map_err(|e| {
                    PlantError::disconnected(format!(
                        "the Python plant's answer to step {step} is not a measurement: {}",
                        describe(py, &e)
                    ))
                })?;
            let in_step = |e: ProtocolError| {
                PlantError::protocol(e.with_context(format!(" (answer to step {step})")))
            };
            let m =
                expect_measurement(line_no, &line, self.last_t, self.info.dt).map_err(in_step)?;
            m.check_channels(channels)
                .map_err(|p| in_step(ProtocolError::new(Origin::PlantOutput, line_no, &line, p)))?;
            Ok(m.to_measurement())
        })?;
        self.steps = step;
        self.last_t = m.t;
        Ok(m)
    }

    /// The vent after a failure: passed to the object once, its answer and errors ignored.
    fn vent_after_failure(&mut self) -> bool {
        if self.vented {
            return false;
        }
        self.vented = true;
        let zero = vec![0.0; self.info.channels().get()];
        Python::attach(|py| {
            let pressures = PyArray1::from_slice(py, &zero);
            let _ = self.obj.bind(py).call_method1("step", (pressures,));
        });
        true
    }
}

impl Plant for PyPlant {
    fn info(&self) -> &PlantInfo {
        &self.info
    }

    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        if let Some(first) = &self.failed {
            let first = first.clone();
            let vent = command.kpa().iter().all(|p| *p == 0.0)
                && !self.stopped
                && self.vent_after_failure();
            let note = if vent { " (a vent was sent)" } else { "" };
            return Err(PlantError::disconnected(format!(
                "Python plant unusable after an earlier error: {first}{note}"
            )));
        }
        if self.stopped {
            return Err(PlantError::disconnected("Python plant was stopped"));
        }
        if command.channels() != self.info.channels() {
            return Err(PlantError::WrongChannels {
                expected: self.info.channels().get(),
                found: command.channels().get(),
            });
        }
        let p_max = self.info.p_max;
        if let Some((i, &value)) = command.kpa().iter().enumerate().find(|&(_, &v)| v > p_max) {
            return Err(PlantError::CommandOutOfRange {
                channel: i + 1,
                value,
                p_max,
            });
        }
        self.exchange(command).inspect_err(|e| {
            self.failed = Some(e.to_string());
        })
    }

    /// Calls the object's `stop()` if it has one. Safe to call twice.
    fn stop(&mut self) -> Result<(), PlantError> {
        if std::mem::replace(&mut self.stopped, true) {
            return Ok(());
        }
        Python::attach(|py| {
            let obj = self.obj.bind(py);
            if !obj.hasattr("stop").unwrap_or(false) {
                return Ok(());
            }
            obj.call_method0("stop").map(|_| ()).map_err(|e| {
                PlantError::disconnected(format!(
                    "the Python plant raised in stop(): {}",
                    describe(py, &e)
                ))
            })
        })
    }
}
