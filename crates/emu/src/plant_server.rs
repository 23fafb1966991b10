//! The plant's side of the exec protocol (`docs/protocol.md`): any [`Plant`] offered on a
//! reader/writer pair, as `softctl serve-plant` does on stdin/stdout. The controller's side
//! is [`softctl_hw::ExecPlant`]; both read and write the messages of
//! [`softctl_hw::protocol`].

use std::io::{BufRead, Read, Write};

use softctl_core::{Plant, PlantError, PressureCommand};
use softctl_hw::exec::MAX_LINE_BYTES;
use softctl_hw::protocol::{
    EXCERPT_CHARS, Hello, MeasurementMsg, Message, Origin, Problem, ProtocolError, expect_command,
};

use crate::Error;

/// How a [`serve`] session went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServeSummary {
    /// Steps answered.
    pub steps: usize,
    /// `true` if the session ended with `{"type":"stop"}`, `false` at end of input.
    pub stop_received: bool,
    /// Input lines read (blank ones included).
    pub input_lines: usize,
}

fn write_line<W: Write>(output: &mut W, msg: &Message) -> Result<(), Error> {
    let line = msg.to_line().map_err(Error::Info)?;
    output
        .write_all(line.as_bytes())
        .and_then(|()| output.write_all(b"\n"))
        .and_then(|()| output.flush())
        .map_err(Error::Write)
}

/// Serves `plant` over the JSON-lines protocol: writes the hello from `plant.info()`, then
/// for each input line answers a `step` with a measurement (flushed at once) until `stop`
/// or end of input, and then calls [`Plant::stop`].
///
/// Blank input lines are ignored. A malformed line, or a command outside `[0, p_max]`,
/// ends the session with an [`Error::Protocol`] naming the input line and quoting it;
/// the plant is not stopped then (the caller drops it).
///
/// ```
/// use std::io::Cursor;
/// # use softctl_core::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};
/// # struct Still(PlantInfo);
/// # impl Plant for Still {
/// #     fn info(&self) -> &PlantInfo { &self.0 }
/// #     fn step(&mut self, _: PressureCommand) -> Result<Measurement, PlantError> {
/// #         Ok(Measurement { t: self.0.initial.t + self.0.dt, ..self.0.initial })
/// #     }
/// # }
/// # let initial = Measurement { t: 0.0, tip: None, pressure: softctl_core::Pressures::zeros(softctl_core::Channels::THREE) };
/// # let mut plant = Still(PlantInfo { dt: 0.02, p_max: 241.0, initial, description: "still".into() });
/// let input = Cursor::new("{\"type\":\"step\",\"pressure_cmd_kpa\":[10,0,0]}\n{\"type\":\"stop\"}\n");
/// let mut output = Vec::new();
/// let summary = softctl_emu::plant_server::serve(&mut plant, input, &mut output).unwrap();
/// assert_eq!(summary.steps, 1);
/// assert_eq!(String::from_utf8(output).unwrap().lines().count(), 2); // hello, measurement
/// ```
pub fn serve<P: Plant, R: BufRead, W: Write>(
    plant: &mut P,
    mut input: R,
    mut output: W,
) -> Result<ServeSummary, Error> {
    write_line(&mut output, &Message::Hello(Hello::from_info(plant.info())))?;
    let mut summary = ServeSummary {
        steps: 0,
        stop_received: false,
        input_lines: 0,
    };
    let mut buf = Vec::new();
    loop {
        buf.clear();
        let line_no = summary.input_lines + 1;
        let n = (&mut input)
            .take(MAX_LINE_BYTES as u64 + 1)
            .read_until(b'\n', &mut buf)
            .map_err(|source| Error::Read { line_no, source })?;
        if n == 0 {
            break;
        }
        summary.input_lines = line_no;
        let err = |line: &str, p| ProtocolError::new(Origin::Input, line_no, line, p);
        if buf.len() > MAX_LINE_BYTES {
            let start = String::from_utf8_lossy(&buf[..EXCERPT_CHARS]).into_owned();
            return Err(err(&start, Problem::TooLong(MAX_LINE_BYTES)).into());
        }
        let line = match std::str::from_utf8(&buf) {
            Ok(s) => s.trim_end_matches(['\n', '\r']),
            Err(_) => return Err(err(&String::from_utf8_lossy(&buf), Problem::NotUtf8).into()),
        };
        if line.trim().is_empty() {
            continue;
        }
        match expect_command(line_no, line)? {
            Message::Step(s) => {
                let step = summary.steps + 1;
                let channels = plant.info().channels().get();
                if s.pressure_cmd_kpa.len() != channels {
                    return Err(err(
                        line,
                        Problem::ChannelCount {
                            field: "pressure_cmd_kpa",
                            len: s.pressure_cmd_kpa.len(),
                            channels,
                        },
                    )
                    .into());
                }
                let command = PressureCommand::checked(s.pressure_cmd_kpa, plant.p_max())
                    .map_err(|e| err(line, command_problem(e)))?;
                let m = plant
                    .step(command)
                    .map_err(|source| Error::Plant { step, source })?;
                let msg = Message::Measurement(MeasurementMsg::from_measurement(&m));
                msg.check()
                    .map_err(|problem| Error::Measurement { step, problem })?;
                write_line(&mut output, &msg)?;
                summary.steps = step;
            }
            _ => {
                summary.stop_received = true;
                break;
            }
        }
    }
    plant.stop().map_err(Error::Stop)?;
    Ok(summary)
}

fn command_problem(e: PlantError) -> Problem {
    match e {
        PlantError::CommandOutOfRange {
            channel,
            value,
            p_max,
        } => Problem::CommandOutOfRange {
            channel,
            value,
            p_max,
        },
        PlantError::NonFiniteCommand { channel, value } => Problem::NonFinite {
            field: "pressure_cmd_kpa",
            index: Some(channel - 1),
            value,
        },
        other => Problem::Json(other.to_string()),
    }
}

#[cfg(test)]
#[allow(
    clippy::float_cmp,
    reason = "the fake plant's values are exact; they must come back bit for bit"
)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use softctl_core::{Measurement, PlantInfo};
    use softctl_hw::protocol::{Step, expect_hello, expect_measurement};
    use std::io::{self, Cursor};

    /// Tip moves 1 mm in z per kPa of chamber 1; drops the tip every third step.
    struct Fake {
        info: PlantInfo,
        t: f64,
        stopped: usize,
    }

    impl Fake {
        fn new() -> Self {
            let initial = Measurement {
                t: 0.0,
                tip: Some(Vector3::new(0.0, 0.0, 150.0)),
                pressure: softctl_core::Pressures::zeros(softctl_core::Channels::THREE),
            };
            Fake {
                info: PlantInfo {
                    dt: 0.02,
                    p_max: 200.0,
                    initial,
                    description: "fake".into(),
                },
                t: 0.0,
                stopped: 0,
            }
        }
    }

    impl Plant for Fake {
        fn info(&self) -> &PlantInfo {
            &self.info
        }
        fn step(&mut self, c: PressureCommand) -> Result<Measurement, PlantError> {
            self.t += self.info.dt;
            let k = (self.t / self.info.dt).round() as usize;
            let tip = (!k.is_multiple_of(3)).then(|| Vector3::new(0.0, 0.0, 150.0 + c.kpa()[0]));
            if c.kpa()[2] > 199.0 {
                return Err(PlantError::Fault("chamber 3 burst".into()));
            }
            Ok(Measurement {
                t: self.t,
                tip,
                pressure: c.pressures(),
            })
        }
        fn stop(&mut self) -> Result<(), PlantError> {
            self.stopped += 1;
            Ok(())
        }
    }

    fn step(p: [f64; 3]) -> String {
        Message::Step(Step {
            pressure_cmd_kpa: softctl_core::Pressures::three(p),
        })
        .to_line()
        .unwrap()
    }

    fn run(input: &str) -> (Result<ServeSummary, Error>, Vec<String>, Fake) {
        let mut plant = Fake::new();
        let mut out = Vec::new();
        let r = serve(&mut plant, Cursor::new(input.to_string()), &mut out);
        let lines = String::from_utf8(out)
            .unwrap()
            .lines()
            .map(String::from)
            .collect();
        (r, lines, plant)
    }

    #[test]
    fn answers_steps_and_round_trips_through_the_validators() {
        let mut input: String = (0..10).map(|i| step([i as f64, 0.0, 5.0]) + "\n").collect();
        input.push_str("\n{\"type\":\"stop\"}\n");
        input.push_str("this is never read\n");
        let (r, lines, plant) = run(&input);
        let summary = r.unwrap();
        assert_eq!(
            summary,
            ServeSummary {
                steps: 10,
                stop_received: true,
                input_lines: 12
            }
        );
        assert_eq!(plant.stopped, 1);
        assert_eq!(lines.len(), 11);
        let hello = expect_hello(1, &lines[0]).unwrap();
        assert_eq!(hello.name.as_deref(), Some("fake"));
        assert_eq!(hello.tip_mm, Some([0.0, 0.0, 150.0]));
        let mut t = hello.t;
        for (i, line) in lines[1..].iter().enumerate() {
            let m = expect_measurement(i + 2, line, t, hello.dt).unwrap();
            t = m.t;
            if (i + 1) % 3 == 0 {
                assert!(m.tip_mm.is_none(), "{line}");
                assert!(line.contains("\"tip_mm\":null"), "{line}");
            } else {
                assert_eq!(m.tip_mm, Some([0.0, 0.0, 150.0 + i as f64]));
            }
            assert_eq!(m.pressure_kpa.as_slice(), [i as f64, 0.0, 5.0]);
        }
    }

    #[test]
    fn end_of_input_ends_the_session() {
        let (r, lines, plant) = run(&(step([1.0, 2.0, 3.0]) + "\n"));
        let s = r.unwrap();
        assert!(!s.stop_received);
        assert_eq!(s.steps, 1);
        assert_eq!(lines.len(), 2);
        assert_eq!(plant.stopped, 1);
        let (r, lines, _) = run("");
        assert_eq!(r.unwrap().steps, 0);
        assert_eq!(lines.len(), 1);
    }

    #[test]
    fn malformed_input_names_the_line() {
        let input = format!(
            "{}\n\n{{\"type\":\"step\",\"pressure\":[1,2,3]}}\n",
            step([0.0; 3])
        );
        let (r, lines, plant) = run(&input);
        let e = r.unwrap_err().to_string();
        assert!(
            e.starts_with("input line 3: unknown field `pressure`"),
            "{e}"
        );
        assert!(
            e.ends_with(r#"the line was: {"type":"step","pressure":[1,2,3]}"#),
            "{e}"
        );
        assert_eq!(lines.len(), 2);
        assert_eq!(plant.stopped, 0);

        let (r, _, _) = run("garbage\n");
        let e = r.unwrap_err().to_string();
        assert!(e.starts_with("input line 1: not JSON"), "{e}");

        let (r, _, _) = run(&(step([0.0, 250.0, 0.0]) + "\n"));
        let e = r.unwrap_err().to_string();
        assert!(
            e.starts_with(
                "input line 1: pressure command for chamber 2 is 250 kPa, outside [0, 200]"
            ),
            "{e}"
        );

        let (r, _, _) = run("{\"type\":\"step\",\"pressure_cmd_kpa\":[1,2]}\n");
        assert!(
            r.unwrap_err()
                .to_string()
                .contains("`pressure_cmd_kpa` has 2 entries")
        );

        let (r, _, _) =
            run(r#"{"type":"measurement","t":0.02,"tip_mm":null,"pressure_kpa":[0,0,0]}"#);
        let e = r.unwrap_err().to_string();
        assert!(
            e.contains("unexpected message type `measurement`, expected `step` or `stop`"),
            "{e}"
        );

        let mut bad = Cursor::new(b"\xff\xfe\n".to_vec());
        let e = serve(&mut Fake::new(), &mut bad, Vec::new())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("input line 1: not valid UTF-8"), "{e}");
    }

    #[test]
    fn plant_failures_name_the_step() {
        let input = format!("{}\n{}\n", step([0.0; 3]), step([0.0, 0.0, 200.0]));
        let (r, lines, _) = run(&input);
        assert_eq!(
            r.unwrap_err().to_string(),
            "plant failed at step 2: chamber 3 burst"
        );
        assert_eq!(lines.len(), 2);
    }

    #[test]
    fn non_finite_output_is_refused() {
        let mut plant = Fake::new();
        plant.info.initial.pressure[1] = f64::NAN;
        let e = serve(&mut plant, Cursor::new(""), Vec::new())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("non-finite value NaN in `pressure_kpa[1]`"),
            "{e}"
        );
    }

    #[test]
    fn broken_output_is_an_error() {
        struct Closed;
        impl Write for Closed {
            fn write(&mut self, _: &[u8]) -> io::Result<usize> {
                Err(io::ErrorKind::BrokenPipe.into())
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let e = serve(&mut Fake::new(), Cursor::new(""), Closed).unwrap_err();
        assert!(matches!(e, Error::Write(_)), "{e}");
    }
}
